"""Where the examples write their files: ``argv[1]``, else ``$VTOLPC_EXAMPLES_OUT``, else ``examples/out/``."""

import os
import sys
from pathlib import Path

ENV_VAR = "VTOLPC_EXAMPLES_OUT"


def output_dir() -> Path:
    """The output directory of this example run (created if missing)."""
    default = Path(__file__).resolve().parent / "out"
    out = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get(ENV_VAR, default))
    out.mkdir(parents=True, exist_ok=True)
    return out
