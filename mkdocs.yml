# The documentation site: `make docs` builds it (`mkdocs build --strict`: a broken link, a missing
# snippet or an unresolved API reference fails the build). Install with `pip install -e ".[docs]"`.
site_name: vtolpc
site_description: Modular two-stage position control of underactuated VTOL vehicles (Roza & Maggiore, IEEE TAC 2014), with a fast JAX simulator.
docs_dir: docs
site_dir: site
strict: true
# The hook is build code, not a page.
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/sphinx_roles.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Theory in brief: theory.md
  - Modules and baselines: modules.md
  - Integral action and the unknown mass: integral-action.md
  - Disturbances, sensors and actuators: perturbations.md
  - How-to:
      - Write your own module: how-to/own-module.md
      - Compare controllers: how-to/compare.md
      - Track a trajectory: how-to/tracking.md
      - Fly on estimates (sensors and observers): how-to/observers.md
      - Verify almost-global stability: how-to/verify.md
      - Hybrid attitude stabilisers: how-to/hybrid.md
      - Tune gains: how-to/tune.md
      - Scenario files: how-to/scenario-files.md
      - The native engine and its cache: how-to/native-engine.md
      - Export a controller as C99: how-to/export-c.md
      - Animate a run: how-to/animate.md
      - Replay and re-fly real flights: how-to/flight-logs.md
  - Verify, decisions and measurements: verify-decisions.md
  - Conventions, errata and design: design.md
  - Architecture: architecture.md
  - Tests: testing.md
  - Derivations: derivations.md
  - References: references.md
  - Performance: performance.md
  - API reference:
      - api/index.md
      - Model: api/model.md
      - Control: api/control.md
      - References: api/references.md
      - Simulation: api/sim.md
      - Sensors and estimators: api/estimation.md
      - Deployment: api/deploy.md
      - Flight logs: api/flightlogs.md
      - Scenarios: api/scenarios.md
      - Analysis: api/analysis.md
      - Verification: api/verify.md
      - Tuning: api/tuning.md
      - Plots and animation: api/plots.md
      - Geometry: api/geometry.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
