"""Shared fixtures of the library test suite.

The two paper trajectories (continuous mode, dt = 1 ms, 45 s) are simulated once per session
and reused by every module that needs closed-loop data: the simulator compiles one function per
(controller structure, step count, mode), and both cases share it.

Hypothesis profiles: ``default`` (no deadline: the first call of a JAX function compiles it, which
would trip the per-example deadline), ``ci`` (more examples), ``quick`` and ``mutants`` (quick, no
shrinking); choose one with
``HYPOTHESIS_PROFILE=ci``.
"""

from __future__ import annotations

import ctypes
import gc
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings

sys.path.insert(0, str(Path(__file__).parent))  # the test helpers in _support.py

# The commands run by the tests (in-process and as subprocesses, which inherit this) leave JAX's
# persistent compilation cache off: each program compiles once per worker anyway, and jaxlib 0.10
# can crash writing an executable to that cache on AVX-512 CPUs. The native kernels stay cached,
# in a folder of this test run (shared by its xdist workers, removed at the end), not the user's.
os.environ.setdefault("VTOLPC_JAX_CACHE", "off")
# (made by the controlling process; its xdist workers, started after, inherit the variable)
_RUN_CACHE = Path(tempfile.gettempdir()) / f"vtolpc-tests-{os.getuid()}-{os.getpid()}"
if "VTOLPC_CACHE_DIR" not in os.environ:
    _RUN_CACHE.mkdir(mode=0o700, exist_ok=True)
    os.environ["VTOLPC_CACHE_DIR"] = str(_RUN_CACHE)


def pytest_sessionfinish(session):
    """The process that made the run's kernel cache removes it."""
    if os.environ.get("VTOLPC_CACHE_DIR") == str(_RUN_CACHE) and not hasattr(session.config, "workerinput"):
        shutil.rmtree(_RUN_CACHE, ignore_errors=True)


import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # the library sets no JAX option; its users enable float64

import vtolpc  # noqa: E402
from vtolpc.engines import clear_loop_cache  # noqa: E402
from vtolpc.sim.spec import Timing  # noqa: E402

_common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# "default" (what `make test` and CI run) draws the same examples every run, so that a green suite
# stays green on a fresh machine; "explore" draws new ones each run, "ci" more of them.
settings.register_profile("default", max_examples=40, derandomize=True, **_common)
settings.register_profile("explore", max_examples=40, **_common)
settings.register_profile("ci", max_examples=200, **_common)
settings.register_profile("quick", max_examples=10, derandomize=True, **_common)
# "mutants" (tools/mutants.py): quick, and a failing example is reported as found, not shrunk, since
# a mutant only needs a failure and shrinking eager JAX calls can take minutes.
settings.register_profile(
    "mutants", max_examples=10, derandomize=True, phases=(Phase.explicit, Phase.reuse, Phase.generate), **_common
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

# The standard long run: every module that simulates the paper cases for the "full" duration uses
# these settings so that the compiled simulator is shared.
PAPER_T_FINAL = 45.0
PAPER_DT = 1e-3


@pytest.fixture(scope="session")
def scenario1():
    return vtolpc.get_scenario("paper-case1")


@pytest.fixture(scope="session")
def scenario2():
    return vtolpc.get_scenario("paper-case2")


@pytest.fixture(scope="session")
def controller1(scenario1):
    return scenario1.build_controller()


@pytest.fixture(scope="session")
def controller2(scenario2):
    return scenario2.build_controller()


@pytest.fixture(scope="session")
def traj1(scenario1, controller1):
    """Paper case 1 (upright start, 90 deg heading change), continuous control, dt = 1 ms, 45 s."""
    return vtolpc.simulate(controller1, scenario1.initial, timing=Timing(t_final=PAPER_T_FINAL, dt=PAPER_DT))


@pytest.fixture(scope="session")
def traj2(scenario2, controller2):
    """Paper case 2 (upside-down start), continuous control, dt = 1 ms, 45 s."""
    return vtolpc.simulate(controller2, scenario2.initial, timing=Timing(t_final=PAPER_T_FINAL, dt=PAPER_DT))


@pytest.fixture(scope="session", params=["paper-case1", "paper-case2"])
def paper_case(request):
    """Both paper cases in turn, as ``(scenario, controller, trajectory)``."""
    n = "1" if request.param == "paper-case1" else "2"
    return tuple(request.getfixturevalue(f"{kind}{n}") for kind in ("scenario", "controller", "traj"))


@pytest.fixture
def rng():
    return np.random.default_rng(20140901)


@pytest.fixture(autouse=True)
def _persistent_cache_off_around_each_test():
    """Every test starts and ends with JAX's persistent compilation cache off, whatever an earlier
    test (or a command it ran in-process) turned on: only a test about the cache compiles with it.

    With the cache on, jaxlib 0.10 has crashed the process (SIGSEGV inside the XLA:CPU compile of
    an unrelated program) on AVX-512 machines; a crash kills a whole pytest-xdist worker.
    """
    _cache_off()
    yield
    _cache_off()


def _cache_off():
    if jax.config.jax_compilation_cache_dir is not None or jax.config.jax_enable_compilation_cache:
        from vtolpc.cache import _reset

        jax.config.update("jax_compilation_cache_dir", None)
        jax.config.update("jax_enable_compilation_cache", False)
        _reset()


#: A worker larger than this after a module frees the programs it compiled (bytes of resident memory).
RELEASE_ABOVE = 3 << 30


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs_after_each_module():
    """Free the compiled programs once a module is done, when the worker has grown large.

    JAX keeps every compiled executable of a jitted function in memory for the life of the
    process, and a worker runs many modules: without a release a worker of the full suite grew
    past 6 GiB. Releasing after every module would make later modules compile again what they
    share with earlier ones (the paper cases' simulators), so it happens only above
    :data:`RELEASE_ABOVE`. Session fixtures (the paper trajectories) are arrays and stay.
    """
    yield
    if _resident_bytes() > RELEASE_ABOVE:
        jax.clear_caches()
        clear_loop_cache()
        gc.collect()
        if _libc is not None:
            _libc.malloc_trim(0)  # hand the freed heap back to the system


def _resident_bytes() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _load_libc():
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.malloc_trim  # noqa: B018 - glibc only
        return libc
    except (OSError, AttributeError):
        return None


_libc = _load_libc()
