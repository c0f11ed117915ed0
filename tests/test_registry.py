"""The one registry of named modules and controllers, and the shared validators.

* one table of position laws: :data:`PMPC_LAWS` is its view on the paper's laws (eqs. 9-11), every
  law builds by name with its default gains, and the class-PMPC flag matches the law's own check;
* every controller is a composition of registered modules (kind from the position law's class
  flag) or a baseline, and builds from a nominal vehicle and target alone (no scenario);
* ``check_choice`` / ``check_seed`` give one-line messages naming the parameter and the choices.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import vtolpc as v
from vtolpc.control import registry as reg
from vtolpc.validation import check_choice, check_seed

VEH = v.Vehicle.paper()


def test_pmpc_laws_is_the_paper_view_of_the_position_law_table():
    assert reg.PMPC_LAWS == {n: law.cls for n, law in reg.POSITION_LAWS.items() if law.equation is not None}
    assert list(reg.PMPC_LAWS) == ["nested-saturation", "nested-integral", "pid-antiwindup"]
    assert v.PMPC_LAWS is reg.PMPC_LAWS and v.POSITION_LAWS is reg.POSITION_LAWS


@pytest.mark.parametrize("name", list(reg.POSITION_LAWS))
def test_every_position_law_builds_and_its_flags_are_true(name):
    entry = reg.POSITION_LAWS[name]
    law = reg.build_position_law(name)
    assert type(law) is entry.cls
    assert hasattr(law, "saturation") == entry.saturation
    with warnings.catch_warnings():
        warnings.simplefilter("error", v.OutsideClassWarning)
        if entry.in_class:
            law.check_vehicle(VEH)
        else:
            with pytest.raises(v.OutsideClassWarning):
                law.check_vehicle(VEH)


@pytest.mark.parametrize("name", list(reg.CONTROLLERS))
def test_controllers_build_from_vehicle_and_target(name):
    spec = reg.CONTROLLERS[name]
    target = v.Target(np.array([1.0, 2.0, 3.0]), np.eye(3))
    ctl = reg.build_controller(name, VEH, target)
    assert isinstance(ctl, v.AbstractController)
    if spec.baseline is None:
        assert isinstance(ctl, v.PositionController) and type(ctl.pmpc) is reg.POSITION_LAWS[spec.pmpc].cls
        assert spec.kind == ("composition" if reg.POSITION_LAWS[spec.pmpc].in_class else "composition (outside PMPC)")
    else:
        assert spec.kind == "baseline" and not isinstance(ctl, v.PositionController)
    assert reg.controller_kind(name) == spec.kind and reg.controller_summary(name) == spec.summary


def test_unknown_names_list_the_known_ones():
    with pytest.raises(reg.UnknownController, match="unknown controller 'nope'; known controllers: paper, "):
        reg.build_controller("nope", VEH, v.Target())
    with pytest.raises(reg.UnknownLaw, match="unknown extraction map 'nope'; known: fixed-heading, "):
        reg.ControllerSpec("a typo", extraction="nope")
    with pytest.raises(reg.UnknownLaw, match="unknown position law 'pd'; known: .*saturated-pd, linear-pd"):
        reg.build_position_law("pd")


def test_check_choice_and_check_seed():
    assert check_choice("precision", "float32", ("float64", "float32")) == "float32"
    with pytest.raises(ValueError, match=r"^precision must be 'float64' or 'float32', got 'f16'\.$"):
        check_choice("precision", "f16", ("float64", "float32"))
    with pytest.raises(ValueError, match=r"^engine must be 'auto', 'native' or 'xla', got \['x'\]\.$"):
        check_choice("engine", ["x"], ("auto", "native", "xla"))
    with pytest.raises(ValueError, match=r"attitude must be 'full' \(R\* itself\) or 'tilt' \(R\* e3 only\), got 'x'"):
        check_choice("attitude", "x", {"full": "R* itself", "tilt": "R* e3 only"})
    assert check_seed(np.uint32(2**32 - 1)) == 2**32 - 1 and type(check_seed(np.int64(3))) is int
    for bad in (-1, 2**32, True, 1.0, "1"):
        with pytest.raises(ValueError, match=r"^--seed must be an integer in \[0, 2\*\*32\), got "):
            check_seed(bad, "--seed")
