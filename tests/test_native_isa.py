"""The native kernel's instruction set and lane width follow the machine, and can be forced.

``VTOLPC_NATIVE_ISA=generic|avx2|avx512`` selects the path; each path computes what XLA
computes (the kitchen-sink body of :mod:`test_native`), its lane width and ISA are in the
toolchain record and in the kernel cache key, and a path the machine cannot run is an error
that says which ones it can.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import vtolpc.engines.native as _native
import vtolpc.engines.toolchain as tc
from test_native import _assert_same, _example, _kitchen_sink

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")

_WIDTH = {"generic": 2, "avx2": 4, "avx512": 8}  # float64 lanes
_REFERENCE = jax.jit(jax.vmap(_kitchen_sink))


def _isa(name):
    if name not in tc.machine_isas():
        pytest.skip(f"this machine cannot run {name} kernels (it runs {', '.join(tc.machine_isas())})")
    return name


@pytest.mark.parametrize("isa", ["generic", "avx2", "avx512"])
@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-12), (np.float32, 2e-5)])
def test_each_isa_computes_what_xla_computes(monkeypatch, isa, dtype, rtol):
    monkeypatch.setenv(tc.ISA_ENV, _isa(isa))
    carry = _example(37, dtype, 5)  # not a multiple of any width: the last vector is padded
    loop = _native.NativeLoop(_kitchen_sink, jax.tree_util.tree_map(lambda x: x[0], carry), dtype)
    assert loop.isa == isa and loop.lanes == _WIDTH[isa] * (2 if dtype == np.float32 else 1)
    assert ("_ZGV" in loop.source) == (isa != "generic" and loop.mvec)
    _assert_same(loop(carry, 1), _REFERENCE(carry), rtol, rtol)
    rec = tc.toolchain_record()
    assert rec["isa"] == isa and rec["lanes"]["float64"] == _WIDTH[isa]
    assert ("-march=native" in rec["flags"]) == (isa != "generic")


def test_the_default_is_the_widest_the_machine_runs(monkeypatch):
    monkeypatch.delenv(tc.ISA_ENV, raising=False)
    assert tc.selected_isa() == tc.machine_isas()[-1]


def test_the_isa_is_part_of_the_cache_key(monkeypatch):
    source = 'extern "C" int vtolpc_answer() { return 42; }\n'
    paths = set()
    for isa in tc.machine_isas():
        monkeypatch.setenv(tc.ISA_ENV, isa)
        paths.add(tc.load_kernel(source, tc.kernel_target(np.float64))[1].name)
    assert len(paths) == len(tc.machine_isas())


def test_a_forced_isa_the_machine_lacks_or_an_unknown_name_is_an_error(monkeypatch):
    monkeypatch.setenv(tc.ISA_ENV, "sse9")
    with pytest.raises(ValueError, match="VTOLPC_NATIVE_ISA must be one of generic, avx2, avx512"):
        tc.selected_isa()
    monkeypatch.setattr(tc, "machine_isas", lambda: ("generic",))
    monkeypatch.setenv(tc.ISA_ENV, "avx512")
    with pytest.raises(ValueError, match="cannot run avx512 kernels .it runs generic."):
        tc.selected_isa()
