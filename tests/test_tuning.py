"""Gain tuning (:mod:`vtolpc.tuning`): the parametrisation keeps every iterate in the paper's
classes, the gradient through the loop matches finite differences, Adam lowers the objective, and
bad input fails clearly.

One tiny problem (2 training samples, 1 s at dt = 0.02, and a pool of 3, 0.4 s at 0.01; the
levels capped by the start's peak thrust) is shared by the module: its gradient is compiled once
(``eqx.filter_jit`` caches on the shapes; one to two minutes of CPU for its two scans, training
and pool, the price of reverse mode through eq. (6)'s nested JVPs), and ``tune`` reuses it, so the three tests that need it are marked slow and run together. The
caps themselves are tested without simulation in ``test_tuning_caps.py``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc
from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from vtolpc.control.attitude.lee import LeeAttitude
from vtolpc.control.extraction.paper import FixedHeadingExtraction
from vtolpc.control.pmpc.pd import SaturatedPD
from vtolpc.control.registry import build_controller
from vtolpc.scenarios.toml_file import parse_scenario_toml, scenario_toml
from vtolpc.sim.spec import SpecError, Timing
from vtolpc.tuning import baseline, optimise
from vtolpc.tuning.caps import thrust_bound
from vtolpc.tuning.parametrisation import NoTunableGains, controller_gains
from vtolpc.tuning.problem import penalised_loss
from vtolpc.tuning.report import tuned_scenario
from vtolpc.verify.sampling import sample_initial_conditions

SC = vtolpc.get_scenario("paper-case2")
PAPER = SC.build_controller()
GAINS = controller_gains(PAPER)
TINY = optimise.TuneSettings(
    steps=12,
    batch=2,
    timing=Timing(1.0, 0.02, "digital", 50.0),
    eval_every=4,
    pool_timing=Timing(0.4, 0.01, "digital", 100.0),
    pool_slots=1,
)


@pytest.fixture(scope="module")
def tiny():
    """The upside-down start (paper case 2) and one uniform draw, a pool of three short runs:
    ``(ic, pool, prepared)`` (:func:`optimise.prepare`)."""
    ic = sample_initial_conditions(6, SC.initial.x, seed=3)
    ic = type(ic)(*(a[[1, 5]] for a in (ic.x, ic.v, ic.q, ic.w)), ic.labels[1:2] + ("",))
    pool = sample_initial_conditions(3, SC.initial.x, seed=4, special=False)
    return ic, pool, optimise.prepare(PAPER, SC.vehicle, ic, TINY, pool)


# ----------------------------------------------------------------------------- parametrisation
def _assert_in_class(ctl):
    """The class conditions, read off the built modules: positive gains, M3 < g, distinct ordered a."""
    p, a = ctl.pmpc, ctl.attitude
    for k in (p.K1, p.K2, p.K3, p.saturation.bound):
        assert np.all(np.isfinite(k)) and np.all(np.asarray(k) > 0)
    assert float(p.lam) > 0 and float(p.saturation.bound[2]) < float(ctl.vehicle.gravity)
    assert np.all(np.diff(np.asarray(a.a)) > 0) and np.all(np.linalg.eigvalsh(np.asarray(a.K_R)) > 0)


@given(st.lists(st.floats(-1e300, 1e300, allow_nan=False), min_size=GAINS.size, max_size=GAINS.size))
def test_every_unconstrained_vector_builds_a_valid_controller(theta):
    """Even extreme vectors give finite gains inside the classes, accepted by the constructors."""
    _assert_in_class(GAINS.build(PAPER, np.asarray(theta)))


@given(st.lists(st.floats(-4.0, 4.0), min_size=GAINS.size, max_size=GAINS.size))
def test_round_trip_theta_gains_theta(theta):
    theta = np.asarray(theta)
    np.testing.assert_allclose(GAINS.encode(GAINS.build(PAPER, theta)), theta, atol=1e-6)


def test_the_start_is_the_paper_controller_and_apply_matches_build():
    """``encode`` of the paper's gains gives back exactly those gains, and the traced ``apply``
    puts the same values in place as the validated ``build``."""
    theta0 = GAINS.encode(PAPER)
    table = GAINS.table(theta0)
    for name, value in dict(
        K1_h=2.0, K2_v=0.4, K3_h=0.2, lam=0.4, M_h=5.0, M_v=5.0, K_R=200.0, K_w=8.0, a2=1.0
    ).items():
        assert table[name] == pytest.approx(value, rel=1e-12), name
    theta = theta0 + np.linspace(-1.0, 1.0, GAINS.size)
    built, applied = GAINS.build(PAPER, theta), GAINS.apply(PAPER, jnp.asarray(theta))
    for path in (
        lambda c: c.pmpc.K2,
        lambda c: c.pmpc.saturation.bound,
        lambda c: c.attitude.a,
        lambda c: c.attitude.K_R,
    ):
        np.testing.assert_allclose(np.asarray(path(applied)), np.asarray(path(built)), rtol=1e-12)


def test_tuned_scenario_file_round_trips_through_the_constructors():
    theta = GAINS.encode(PAPER) + 0.3
    ctl = GAINS.build(PAPER, theta)
    text = scenario_toml(tuned_scenario(SC, ctl, "settle"))
    sc = parse_scenario_toml(text, "tuned.toml")
    np.testing.assert_allclose(sc.pmpc.K1, ctl.pmpc.K1, rtol=1e-15)
    np.testing.assert_allclose(sc.pmpc.saturation.bound, ctl.pmpc.saturation.bound, rtol=1e-15)
    np.testing.assert_allclose(sc.attitude.a, ctl.attitude.a, rtol=1e-15)
    np.testing.assert_allclose(sc.attitude.K_w, ctl.attitude.K_w, rtol=1e-15)


# ----------------------------------------------------------------------------- gradient and descent
@pytest.mark.slow  # shares one compiled gradient (1-2 min of CPU to compile) with the two tests below
def test_gradient_matches_central_differences(tiny):
    """Reverse mode through the checkpointed loop against central differences of the same loss
    (each a forward run) on a minibatch of both training samples and the pool's worst one (its
    own step and limits), along the PMPC's K2, its capped level M_h, the AC's K_R, and a mixed one."""
    _, _, prep = tiny
    sub, pool_sub = prep.minibatch([0, 1], prep.worst)
    theta0 = jnp.asarray(prep.theta0) + 0.1
    args = (prep.limits, prep.pool_limits, "settle", 0.0)
    (_, _), grad = optimise._value_and_grad(sub, pool_sub, theta0, *args)

    def loss(t):
        costs, pool = optimise._costs(sub, t), optimise._costs(pool_sub, t)
        return float(penalised_loss(costs, prep.limits, "settle", 0.0, pool, prep.pool_limits)[0])

    names = prep.gains.names
    eye = np.eye(prep.gains.size)
    directions = [eye[names.index(n)] for n in ("K2_h", "M_h", "K_R")]
    directions.append(np.random.default_rng(0).normal(size=prep.gains.size))
    h = 1e-5
    for d in directions:
        d = jnp.asarray(d)
        fd = (loss(theta0 + h * d) - loss(theta0 - h * d)) / (2 * h)
        assert float(jnp.dot(grad, d)) == pytest.approx(fd, rel=1e-5, abs=1e-9)


@pytest.mark.slow
def test_adam_lowers_the_objective_and_keeps_the_limits(tiny):
    ic, pool, prep = tiny
    start, _, _ = prep.evaluate(prep.theta0)
    result = optimise.tune(PAPER, SC.vehicle, ic, TINY, pool=pool)
    full = [r["full_loss"] for r in result.history if "full_loss" in r]
    assert full[-1] < start and result.history[-1]["objective"] < 1.0  # the start's objective is 1
    assert result.feasible and all(v >= 0 for v in result.margins.values())
    _assert_in_class(result.controller)
    bound = result.controller.pmpc.saturation.bound  # the thrust cap holds on every state, not only these
    assert float(thrust_bound(bound[0], bound[2], 2.0, 9.81)) < result.limits["thrust"]


@pytest.mark.slow
def test_a_limit_no_gains_can_meet_is_reported(tiny):
    """A 1 N m torque limit cannot be met (flipping over takes torque): the result says so, with
    the best margin found (hundreds of N m short), instead of returning gains as if they met it."""
    ic, pool, _ = tiny
    settings = dataclasses.replace(TINY, steps=2, eval_every=1, max_torque=1.0)
    result = optimise.tune(PAPER, SC.vehicle, ic, settings, pool=pool)
    assert not result.feasible
    assert result.best_margins["torque"] < -100


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "change, field, words",
    [
        (lambda: dict(objective="fastest"), "objective", ["objective", "'settle'", "'ise'", "'effort'"]),
        (lambda: dict(steps=0), "steps", ["steps", "positive"]),
        (lambda: dict(batch=-1), "batch", ["batch", "positive"]),
        (lambda: dict(learning_rate=0.0), "learning_rate", ["learning_rate", "> 0"]),
        (lambda: dict(cvar=1.0), "cvar", ["cvar", "[0, 1)"]),
        (lambda: dict(timing=Timing(0.61, 0.02)), "t_final", ["t_final", "whole number"]),
        (lambda: dict(timing=Timing(1.0, 0.02, "hybrid")), "control", ["control", "'digital'"]),
        (lambda: dict(timing=1.0), "timing", ["timing must be a Timing"]),
        (lambda: dict(max_tilt_deg=270.0), "max_tilt_deg", ["max_tilt_deg", "180"]),
        (
            lambda: dict(timing=Timing(1.0, 0.01, "digital", 100.0), pool_timing=Timing(2.0, 0.01, "digital", 100.0)),
            "pool_timing",
            ["pool's horizon 2 s", "must not exceed the training horizon 1 s"],
        ),
        (lambda: dict(pool_timing=Timing(0.5, 0.01)), "pool_timing", ["pool_timing must be a digital Timing"]),
        (
            lambda: dict(pool_timing=Timing(0.5, 0.01, "digital", 50.0)),
            "pool_timing",
            ["one plant step per control period"],
        ),
        (lambda: dict(pool_slots=-1), "pool_slots", ["pool_slots", ">= 0"]),
    ],
)
def test_bad_settings(change, field, words):
    """Each bad setting is refused when the settings (or their timings) are made, naming its field."""
    with pytest.raises(SpecError) as err:
        optimise.TuneSettings(**change())
    assert err.value.field == field
    for w in words:
        assert w in str(err.value)


def test_default_pool_timing_is_a_second_at_the_training_step():
    settings = optimise.TuneSettings(timing=Timing(2.0, 0.02, "digital", 50.0))
    assert settings.pool == Timing(1.0, 0.02, "digital", 50.0) and settings.pool_steps == 50
    assert settings.n_steps == 100
    short = optimise.TuneSettings(timing=Timing(0.4, 0.01, "digital", 100.0))
    assert short.pool == Timing(0.4, 0.01, "digital", 100.0)  # never past the training horizon


def test_a_plans_default_pool_flies_at_the_evaluations_rate():
    """``plan_tuning`` checks the limits at the rate the comparison flies (as ``vtolpc tune``);
    a pool timing given in the settings is kept."""
    from vtolpc.tuning.study import plan_tuning
    from vtolpc.verify.config import VerifyConfig

    settings = optimise.TuneSettings(steps=2, batch=2, timing=Timing(2.0, 0.02, "digital", 50.0))
    evaluation = VerifyConfig(Timing(45.0, 2e-3, "digital", 500.0))
    plan = plan_tuning(
        "paper-case2", "paper", settings, samples=2, eval_samples=2, pool_samples=2, evaluation=evaluation
    )
    assert plan.settings.pool == Timing(1.0, 2e-3, "digital", 500.0)
    given = dataclasses.replace(settings, pool_timing=Timing(0.5, 0.02, "digital", 50.0))
    plan = plan_tuning("paper-case2", "paper", given, samples=2, eval_samples=2, pool_samples=2, evaluation=evaluation)
    assert plan.settings.pool == Timing(0.5, 0.02, "digital", 50.0)


def test_non_positive_budget_of_the_baseline():
    ic = sample_initial_conditions(2, SC.initial.x, seed=3)
    with pytest.raises(ValueError, match="budget_s must be a finite number > 0"):
        baseline.cma_es(PAPER, SC.vehicle, ic, TINY, 0.0)


@pytest.mark.parametrize("name", ["px4", "lee-geometric"])
def test_baselines_have_no_module_gains(name):
    ctl = build_controller(name, SC.vehicle, SC.target)
    with pytest.raises(NoTunableGains, match="not a composition of eq. \\(6\\)"):
        controller_gains(ctl, name)


def test_composition_without_tunable_modules():
    ctl = vtolpc.PositionController(SaturatedPD(), FixedHeadingExtraction(), LeeAttitude(), SC.vehicle, SC.target)
    with pytest.raises(NoTunableGains, match="no tunable gains.*SaturatedPD.*LeeAttitude"):
        controller_gains(ctl)


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--controller", "px4"], ["--controller px4", "no module gains"]),
        (["--controller", "nope"], ["--controller", "unknown controller 'nope'"]),
        (["--objective", "fastest"], ["--objective", "'settle'"]),
        (["--steps", "0"], ["--steps", "positive"]),
        (["--cvar", "1"], ["--cvar: cvar must be a fraction in [0, 1)"]),
        (["--samples", "0"], ["--samples", "positive"]),
        (["--batch", "300"], ["--batch: batch 300 must not exceed samples 256"]),
        (["--lr", "-1"], ["--lr", "> 0"]),
        (["--eval-rate", "0"], ["--eval-rate"]),
        (["--max-thrust", "15"], ["--max-thrust: max_thrust = 15 N cannot be met", "hover thrust m g = 19.62 N"]),
        (["--pool-samples", "-1"], ["--pool-samples", ">= 0"]),
        (
            ["--pool-horizon", "20"],
            ["--pool-horizon: the pool's horizon 20 s must not exceed the training horizon 15 s"],
        ),
        (["--pool-slots", "-1"], ["--pool-slots", ">= 0"]),
        (["--eval-rate", "300"], ["--eval-dt: dt = 0.001 s must divide the control period 1/300 Hz"]),
    ],
)
def test_cli_bad_input(tmp_path, extra, words):
    result = invoke("tune", "paper-case2", *extra, "--out", tmp_path / "t")
    assert_one_line_error(result, 2, *words)


def test_cli_rejects_a_perturbed_scenario(tmp_path):
    result = invoke("tune", "paper-case1-disturbed", "--out", tmp_path / "t")
    assert_one_line_error(result, 2, "not a plain set-point scenario")
