"""The README's Python examples run as written and do what they say."""

import pathlib
import re

import numpy as np
import pytest

from vtolpc.sim.spec import Timing

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_examples():
    assert len(_python_blocks()) >= 2


@pytest.mark.slow
def test_readme_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in _python_blocks():
        exec(compile(block, str(README), "exec"), namespace)
    vp = namespace["vp"]
    # the first example converges; the custom AC of the second composes with no other change
    traj = vp.simulate(namespace["controller"], namespace["initial"], timing=Timing(t_final=30.0, dt=1e-3))
    assert traj.position_error()[-1] < 0.05
    assert (tmp_path / "run.npz").exists()
    assert np.isfinite(traj.u).all()
