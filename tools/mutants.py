"""Mutation testing of the control and simulation core with cosmic-ray (``make mutants``).

Each mutant is one small change of the source (an operator swapped, a number changed, a comparison
flipped, ...) made by cosmic-ray's operators. The driver applies it to a scratch copy of the tree
(``.mutants/tree``; the checkout is never edited), runs the fast tests that exercise the mutated
module in a fresh interpreter, and records whether they failed (the mutant is *killed*) or passed
(it *survived*). A fresh process per mutant matters here: JAX traces and compiles a function once
per process, so a runner that forks one warm process would reuse the unmutated traces.

Commands::

    python tools/mutants.py run [--sample N --seed S] [--module PATTERN ...] [--timeout-factor F]
    python tools/mutants.py report [--survivors]
    python tools/mutants.py coverage [--module PATTERN ...]

``run`` creates the session (``.mutants/session.sqlite``) on first use, with every mutant of the
modules in :data:`TARGETS`; a later ``run`` resumes it (mutants with a result are not run again;
``--fresh`` starts over). ``--sample N`` runs a seeded uniform random sample of ``N`` mutants of
the whole population instead of all of them, so that the score of the sample estimates the score
of the population; ``report`` prints that score with its exact (Clopper-Pearson) 95 % interval.
A mutant listed in :data:`EQUIVALENT` (one that no test can kill: it computes the same function)
is left out of the score; ``docs/testing.md`` gives the reason for each.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK = ROOT / ".mutants"
TREE = WORK / "tree"
SESSION = WORK / "session.sqlite"
EQUIVALENT_FILE = Path(__file__).with_name("mutants_equivalent.json")
ANNOTATION = "inside a postponed annotation (never evaluated)"


@dataclass(frozen=True)
class Target:
    """Modules to mutate (globs relative to ``src/vtolpc``) and the fast tests that exercise them.

    ``tests`` are pytest arguments (files, node ids, ``-k`` expressions) chosen to run in a few
    seconds and to reach every function of the modules."""

    name: str
    modules: tuple[str, ...]
    tests: tuple[str, ...]


TARGETS: tuple[Target, ...] = (
    Target(
        "composition",
        ("control/composition.py",),
        ("tests/test_controller.py",),
    ),
    Target(
        "pmpc",
        ("control/pmpc/*.py",),
        (
            "tests/test_modules.py",
            "tests/test_module_zoo.py",
            "tests/test_references.py",
            "tests/test_integral_laws.py",
            "-k",
            "saturation or pd or registered or authority or acceleration or hover_deficit or point_mass or "
            "linearisation or hover or offset or validation or printed_sign or vertical_bound or mass_ratio or "
            "test_integral_laws or test_references",
        ),
    ),
    Target(
        "extraction",
        ("control/extraction/*.py",),
        (
            "tests/test_modules.py",
            "tests/test_module_zoo.py",
            "tests/test_heading_hold.py",
            "-k",
            "extraction or heading or target_facing",
        ),
    ),
    Target(
        "attitude",
        ("control/attitude/*.py",),
        ("tests/test_modules.py", "tests/test_module_zoo.py", "tests/test_hybrid_attitude.py", "-k", "not extraction"),
    ),
    Target(
        "integrator",
        ("sim/integrate.py",),
        (
            "tests/test_integrator.py",
            "tests/test_simulate.py::test_rk4_convergence_order_case2",
            "tests/test_simulate.py::test_agrees_with_scipy_dop853",
            "tests/test_simulate.py::test_attitude_stays_orthogonal_60s",
            "tests/test_module_zoo.py::test_ac_law_stabilises_bare_rigid_body_from_random_attitudes",
        ),
    ),
    Target(
        "loop",
        ("sim/loop.py",),
        (
            "tests/test_crosschecks.py",
            "tests/test_simulate.py",
            "tests/test_observer_loop.py",
            "tests/test_disturbances.py",
            "tests/test_hybrid_loop.py",
            "tests/test_controller.py",
            "-k",
            "holds_the_input or (several_plant_steps and xla) or zero_perturbation or deterministic or falling or "
            "absurd or non_finite or nan_initial or meta_is_passed or flies_on_the_estimate or rotor_lag or f_over_m or "
            "held_per_millisecond or imu_samples or jump_map_acts or accelerometer_reads or documented_stream or "
            "digital_mode_updates or test_actuators or test_disturbances or test_observer_loop or divergence_rule",
        ),
    ),
    Target(
        "scalarise",
        ("engines/scalarise.py",),
        (
            "tests/test_native_primitives.py",
            "tests/test_native_semantics.py",
            "tests/test_native_identities.py",
            "tests/test_native_loops.py",
            "tests/test_native_random.py::test_random_streams_bit_for_bit",
            "tests/test_native_random.py::test_erf_inv_is_xlas_at_the_edges",
            "tests/test_native_random.py::test_lane_wide_unsigned_order_is_refused_and_auto_falls_back",
        ),
    ),
)

PYTEST_OPTIONS = ("-x", "-q", "-n", "0", "-p", "no:cacheprovider", "-m", "not slow")


def _copy_tree() -> None:
    """A fresh scratch copy of the sources and tests (what the mutants are applied to), with the
    documents and examples that some tests read (the documented examples are run)."""
    if TREE.exists():
        shutil.rmtree(TREE)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", ".hypothesis")
    for part in ("src", "tests", "docs", "examples"):
        shutil.copytree(ROOT / part, TREE / part, ignore=ignore)
    for name in ("pyproject.toml", "README.md", "mkdocs.yml"):
        shutil.copy2(ROOT / name, TREE / name)


def _modules(target: Target) -> list[Path]:
    base = TREE / "src" / "vtolpc"
    found = sorted({p for pattern in target.modules for p in base.glob(pattern)})
    return [p for p in found if p.name != "__init__.py" or p.stat().st_size > 0]


def _target_of(module_path: str) -> Target:
    rel = Path(module_path).resolve().relative_to((TREE / "src" / "vtolpc").resolve()).as_posix()
    for target in TARGETS:
        if any(fnmatch.fnmatch(rel, pattern) for pattern in target.modules):
            return target
    raise KeyError(module_path)


def _command(target: Target) -> str:
    import shlex

    return shlex.join([sys.executable, "-m", "pytest", *PYTEST_OPTIONS, *target.tests])


def _environment() -> None:
    """The tests' environment: this copy's sources first, few hypothesis examples and no shrinking."""
    os.environ["PYTHONPATH"] = str(TREE / "src")
    os.environ["HYPOTHESIS_PROFILE"] = "mutants"
    os.environ["VTOLPC_CACHE_DIR"] = str(WORK / "cache")  # native kernels are keyed by their source
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    os.environ.setdefault("JAX_PLATFORMS", "cpu")


def _annotation_spans(path: Path) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """The source spans of the annotations of a module that postpones them (PEP 563).

    With ``from __future__ import annotations`` an annotation is kept as a string and never
    evaluated (nothing in vtolpc calls ``typing.get_type_hints``), so a mutant inside one, such as
    ``dict | None`` made ``dict & None``, computes the same program: it is equivalent by
    construction and is not run."""
    import ast

    tree = ast.parse(path.read_text())
    postponed = any(
        isinstance(node, ast.ImportFrom)
        and node.module == "__future__"
        and any(a.name == "annotations" for a in node.names)
        for node in tree.body
    )
    if not postponed:
        return []
    spans = []
    for node in ast.walk(tree):
        found = []
        if isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
        elif isinstance(node, ast.arg) and node.annotation is not None:
            found.append(node.annotation)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.returns is not None:
            found.append(node.returns)
        spans += [((a.lineno, a.col_offset), (a.end_lineno, a.end_col_offset)) for a in found]
    return spans


def _in_annotation(mutation, spans) -> bool:
    start, end = tuple(mutation.start_pos), tuple(mutation.end_pos)
    return any(lo <= start and end <= hi for lo, hi in spans)


def _init(db, selected: list[Target]) -> None:
    """Every mutant of the selected modules; those inside postponed annotations are skipped."""
    from cosmic_ray.commands.init import init
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    paths = [p for target in selected for p in _modules(target)]
    init(paths, db, {})
    spans = {str(p): _annotation_spans(p) for p in paths}
    skipped = [
        i.job_id for i in db.work_items if _in_annotation(i.mutations[0], spans[str(i.mutations[0].module_path)])
    ]
    db.set_multiple_results(skipped, WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output=ANNOTATION))


def _key(item) -> tuple:
    m = item.mutations[0]
    return (Path(m.module_path).name, str(m.module_path), m.operator_name, m.occurrence)


def _rel(module_path: str) -> str:
    return Path(module_path).resolve().relative_to((TREE / "src").resolve()).as_posix()


def _line(item) -> int:
    return item.mutations[0].start_pos[0]


def _site(item) -> tuple[str, str, str, int]:
    """Where a mutant is, in terms that an edit elsewhere in its module leaves alone: ``(module,
    operator, the source line stripped, the column in it)`` (cosmic-ray's occurrence counts the
    operator's sites from the top of the module, so any edit above renumbers it)."""
    m = item.mutations[0]
    line_no, col = m.start_pos
    text = Path(m.module_path).read_text().splitlines()[line_no - 1]
    return (_rel(m.module_path), m.operator_name, text.strip(), col - (len(text) - len(text.lstrip())))


def _equivalent() -> dict[tuple[str, str, str, int], dict]:
    """:func:`_site` ``-> entry`` for the mutants that compute the same function."""
    if not EQUIVALENT_FILE.exists():
        return {}
    rows = json.loads(EQUIVALENT_FILE.read_text())
    return {(r["module"], r["operator"], r["line"], int(r["column"])): r for r in rows}


def _mutated_line(diff: str) -> str:
    """The first line a mutant's diff adds, without any whitespace (cosmic-ray's unparser spaces
    a replaced number its own way, e.g. ``reshape(- 2)``)."""
    added = [ln[1:] for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return "".join(added[0].split()) if added else ""


def _is_equivalent(item, result, equivalent) -> bool:
    """Whether the mutant is listed as equivalent. An operator that makes several mutants at one
    site (``NumberReplacer`` adds and subtracts one) is matched by the mutated line too, when the
    entry gives it (``mutated``, whitespace removed): the other mutant there may not be equivalent."""
    entry = equivalent.get(_site(item))
    if entry is None:
        return False
    return "mutated" not in entry or "".join(entry["mutated"].split()) == _mutated_line(result.diff or "")


def _tests_digest() -> str:
    import hashlib

    digest = hashlib.sha256()
    for path in sorted((TREE / "tests").rglob("*")):
        if path.is_file():
            digest.update(path.relative_to(TREE).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _baseline(selected: list[Target]) -> dict[str, float]:
    """Each target's tests on the unmutated copy: they must pass, and their time sets the limit.

    Kept in ``.mutants/baseline.json`` for the same sources, tests and command."""
    from cosmic_ray.testing import run_tests
    from cosmic_ray.work_item import TestOutcome

    cache_file = WORK / "baseline.json"
    cache = json.loads(cache_file.read_text()) if cache_file.exists() else {}
    stamp = _sources_digest() + _tests_digest()
    seconds = {}
    for target in selected:
        key = stamp + _command(target)
        if key not in cache:
            start = time.monotonic()
            outcome, output = run_tests(_command(target), 1800)
            if outcome != TestOutcome.SURVIVED:
                sys.exit(f"the unmutated tests of {target.name!r} fail; fix them first:\n{output[-3000:]}")
            cache[key] = time.monotonic() - start
            cache_file.write_text(json.dumps(cache))
        seconds[target.name] = cache[key]
        print(f"baseline {target.name}: {seconds[target.name]:.1f} s", flush=True)
    return seconds


def _sources_digest() -> str:
    import hashlib

    digest = hashlib.sha256()
    for target in TARGETS:
        for path in _modules(target):
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _select(db, args) -> list:
    """The mutants a command works on, in the order they run: the whole population (less the
    skipped), or the seeded sample of it, optionally restricted to some modules."""
    from cosmic_ray.work_item import WorkerOutcome

    skipped = {job_id for job_id, r in db.results if r.worker_outcome == WorkerOutcome.SKIPPED}
    items = sorted((i for i in db.work_items if i.job_id not in skipped), key=_key)
    if args.module:
        items = [i for i in items if any(fnmatch.fnmatch(_rel(i.mutations[0].module_path), p) for p in args.module)]
    if args.sample is not None:
        # A prefix of a uniform random sample is itself one: a run stopped by --deadline still
        # estimates the population's score.
        items = random.Random(args.seed).sample(items, min(args.sample, len(items)))
    return items


def run(args) -> None:
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome

    WORK.mkdir(exist_ok=True)
    stamp = WORK / "sources.sha256"
    if args.fresh and SESSION.exists():
        SESSION.unlink()
    new = not SESSION.exists()
    _copy_tree()
    if not new and (not stamp.exists() or stamp.read_text() != _sources_digest()):
        sys.exit("the mutated modules changed since this session was made: run again with --fresh")
    _environment()
    os.chdir(TREE)
    with use_db(str(SESSION), WorkDB.Mode.create) as db:
        if new:
            _init(db, list(TARGETS))
            stamp.write_text(_sources_digest())
        results = dict(db.results)
        items = _select(db, args)
        if args.survivors:
            todo = [i for i in items if i.job_id in results and results[i.job_id].test_outcome == TestOutcome.SURVIVED]
        else:
            todo = [i for i in items if i.job_id not in results]
        print(f"{len(db.work_items)} mutants in the session; {len(items)} selected, {len(todo)} to run", flush=True)
        needed = {_target_of(i.mutations[0].module_path).name for i in todo}
        limits = _baseline([t for t in TARGETS if t.name in needed])
        for n, item in enumerate(todo, 1):
            target = _target_of(item.mutations[0].module_path)
            timeout = min(args.timeout_factor * limits[target.name] + 30.0, args.max_timeout)
            start = time.monotonic()
            result = mutate_and_test(item.mutations, _command(target), timeout)
            db.set_result(item.job_id, result)
            m = item.mutations[0]
            print(
                f"[{n}/{len(todo)}] {_rel(m.module_path)}:{_line(item)} {m.operator_name} #{m.occurrence}: "
                f"{result.test_outcome or result.worker_outcome} ({time.monotonic() - start:.1f} s)",
                flush=True,
            )
            if args.deadline and time.time() > args.deadline:
                print("deadline reached; `run` again with the same options resumes", flush=True)
                break


def _clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    from scipy.stats import beta

    a = (1 - level) / 2
    low = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return low, high


def report(args) -> None:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    if not SESSION.exists():
        sys.exit("no session: run `python tools/mutants.py run` first")
    equivalent = _equivalent()
    with use_db(str(SESSION), WorkDB.Mode.open) as db:
        results = dict(db.results)
        selected = [i for i in _select(db, args) if i.job_id in results]
        per: dict[str, list[int]] = {}
        survivors = []
        for item in selected:
            result = results[item.job_id]
            m = item.mutations[0]
            rel = _rel(m.module_path)
            row = per.setdefault(rel, [0, 0, 0, 0])  # killed, survived, equivalent, not run
            if result.worker_outcome == WorkerOutcome.NO_TEST:
                row[3] += 1
            elif _is_equivalent(item, result, equivalent):
                row[2] += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                row[1] += 1
                survivors.append((rel, m.operator_name, m.occurrence, result.diff))
            else:
                row[0] += 1
        total = len(_select(db, argparse.Namespace(module=args.module, sample=None, seed=None)))
    print(f"{'module':40s} {'killed':>7s} {'survived':>9s} {'equiv.':>7s}")
    for rel in sorted(per):
        k, s, e, _ = per[rel]
        print(f"{rel:40s} {k:7d} {s:9d} {e:7d}")
    k = sum(r[0] for r in per.values())
    n = k + sum(r[1] for r in per.values())
    e = sum(r[2] for r in per.values())
    if n:
        low, high = _clopper_pearson(k, n)
        print(
            f"{n + e} of {total} mutants run; {e} equivalent; score {k}/{n} = {k / n:.1%} of the non-equivalent "
            f"killed, 95 % interval [{low:.1%}, {high:.1%}]"
        )
    if args.survivors:
        for rel, op, occ, diff in survivors:
            print(f"\n--- survived: {rel} {op} #{occ}\n{diff}")


def coverage(args) -> None:
    """The lines and branches of each target's modules that its fast tests never execute.

    A mutant there survives whatever it changes, so these are the first gaps to close (a cheap
    sweep: one run of each selection, not one per mutant). Each selection runs in this checkout
    under ``coverage run --branch``, with the environment of a mutant's run."""
    import subprocess

    base = os.environ.copy()
    base.update(HYPOTHESIS_PROFILE="mutants", JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT / "src"))
    WORK.mkdir(exist_ok=True)
    gaps = 0
    for target in TARGETS:
        if args.module and not any(fnmatch.fnmatch(f"vtolpc/{m}", g) for m in target.modules for g in args.module):
            continue
        data = WORK / f"coverage.{target.name}"
        include = ",".join(str(ROOT / "src" / "vtolpc" / m) for m in target.modules)
        env = dict(base, COVERAGE_FILE=str(data))
        tests = [sys.executable, "-m", "coverage", "run", "--branch", f"--include={include}", "-m", "pytest"]
        done = subprocess.run([*tests, *PYTEST_OPTIONS, *target.tests], cwd=ROOT, env=env, capture_output=True)
        if done.returncode != 0:
            sys.exit(f"{target.name}: the unmutated selection fails (exit {done.returncode}); fix it first")
        shown = subprocess.run(
            [sys.executable, "-m", "coverage", "report", "-m", "--skip-covered", "--fail-under=100"],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
        gaps += shown.returncode != 0
        print(f"== {target.name}\n{shown.stdout.strip()}", flush=True)
    if gaps:
        print(f"{gaps} selection(s) leave lines or branches unexecuted: a mutant there cannot be killed")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the mutants (all, or a seeded sample)")
    p = sub.add_parser("report", help="the score, per module and in total, with its 95 % interval")
    c = sub.add_parser("coverage", help="lines and branches that each module's fast tests never execute")
    c.add_argument("--module", action="append", help="only targets with modules matching this glob (relative to src/)")
    for q in (r, p):
        q.add_argument("--sample", type=int, help="a seeded uniform random sample of this many mutants")
        q.add_argument("--seed", type=int, default=20140901, help="seed of the sample")
        q.add_argument("--module", action="append", help="only modules matching this glob (relative to src/)")
    r.add_argument("--survivors", action="store_true", help="run again the selected mutants that survived")
    r.add_argument("--timeout-factor", type=float, default=3.0, help="time limit: this many baseline runs + 30 s")
    r.add_argument("--max-timeout", type=float, default=600.0, help="the time limit of one mutant's tests at most (s)")
    r.add_argument("--deadline", type=float, help="stop after this Unix time (a later run resumes)")
    r.add_argument("--fresh", action="store_true", help="discard the session and start over")
    p.add_argument("--survivors", action="store_true", help="print the diff of every surviving mutant")
    args = parser.parse_args()
    if getattr(args, "sample", None) is not None and args.sample < 1:
        parser.error("--sample must be at least 1")
    {"run": run, "report": report, "coverage": coverage}[args.command](args)


if __name__ == "__main__":
    main()
