"""The mutation driver's bookkeeping (``tools/mutants.py``): which mutants count as equivalent,
and the score's interval. Its runs are not part of the suite (``make mutants``)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from scipy.stats import binomtest

_PATH = Path(__file__).resolve().parents[1] / "tools" / "mutants.py"
_spec = importlib.util.spec_from_file_location("mutants_tool", _PATH)
mutants = importlib.util.module_from_spec(_spec)
sys.modules["mutants_tool"] = mutants  # its dataclasses look their module up
_spec.loader.exec_module(mutants)


def _item(tmp_path, line, column, operator="core/NumberReplacer"):
    src = tmp_path / "src" / "vtolpc" / "engines" / "mod.py"
    src.parent.mkdir(parents=True, exist_ok=True)
    src.write_text(f"def f(x):\n    {line}\n")
    mutation = SimpleNamespace(module_path=str(src), operator_name=operator, start_pos=(2, 4 + column))
    return SimpleNamespace(mutations=[mutation])


def test_a_replaced_number_is_equivalent_only_with_the_listed_mutated_line(tmp_path, monkeypatch):
    """A site of a replaced number has two mutants (one up, one down): an entry with ``mutated``
    matches only the mutant whose added line it is, whatever cosmic-ray's spacing; an entry
    without it matches both."""
    monkeypatch.setattr(mutants, "_rel", lambda path: "vtolpc/engines/mod.py")
    item = _item(tmp_path, "flat = operand.reshape(-1)", 24)
    site = ("vtolpc/engines/mod.py", "core/NumberReplacer", "flat = operand.reshape(-1)", 24)
    listed = {site: {"mutated": "flat = operand.reshape(-2)"}}
    down = SimpleNamespace(
        diff="--- a\n+++ b\n@@ -2 +2 @@\n-    flat = operand.reshape(-1)\n+    flat = operand.reshape(- 2)\n"
    )
    up = SimpleNamespace(
        diff="--- a\n+++ b\n@@ -2 +2 @@\n-    flat = operand.reshape(-1)\n+    flat = operand.reshape(0)\n"
    )
    assert mutants._is_equivalent(item, down, listed)
    assert not mutants._is_equivalent(item, up, listed)
    assert mutants._is_equivalent(item, up, {site: {}})
    assert not mutants._is_equivalent(_item(tmp_path, "flat = operand.reshape(-1)", 23), down, listed)


@pytest.mark.parametrize(("k", "n"), [(208, 215), (0, 10), (10, 10), (84, 100)])
def test_the_score_interval_is_clopper_pearsons(k, n):
    """The exact binomial interval, as SciPy's ``binomtest`` computes it."""
    low, high = mutants._clopper_pearson(k, n)
    ref = binomtest(k, n).proportion_ci(0.95, method="exact")
    assert low == pytest.approx(ref.low, abs=1e-12) and high == pytest.approx(ref.high, abs=1e-12)
