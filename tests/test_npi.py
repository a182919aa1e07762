"""NPI and PI joint controllers: gain schedule, anti-windup, dead-band compensation, closed loop."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from hapto_sim.control.npi import NPIController, NPIGains, tanh_ratio
from hapto_sim.control.pi import PIController, PIGains, antiwindup_update, smoothstep
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.hydraulics import HydraulicActuators, compile_model, installed
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.paths import MODELS_DIR

DT = 1e-3
TEST_JOINT = MODELS_DIR / "test_joint"

#: The gains of benchmarks/npi_vs_pi.py (tuned on models/test_joint).
NPI = NPIGains(
    kp_small=900.0,
    kp_large=550.0,
    kp_width=0.002,
    ki_small=3500.0,
    ki_large=700.0,
    ki_width=0.002,
    deadband_voltage=1.0,
    deadband_threshold=1.4e-3,
    reversal_time=0.003,
)
#: The PI that benchmarks/npi_vs_pi.py selects: best RMS of its grid within the NPI's overshoot.
PI = PIGains(kp=1000.0, ki=300.0)

ERRORS = np.concatenate([-np.logspace(-6, 1, 400)[::-1], [0.0], np.logspace(-6, 1, 400)])


# ----------------------------------------------------------------------------- gain schedule
@pytest.mark.parametrize("kp_small, kp_large", [(1000.0, 400.0), (200.0, 800.0), (300.0, 300.0)])
def test_proportional_schedule_is_bounded_monotone_and_continuous(
    kp_small: float, kp_large: float
) -> None:
    g = replace(NPI, kp_small=kp_small, kp_large=kp_large)
    kp = np.array([g.kp(e) for e in ERRORS])
    lo, hi = min(kp_small, kp_large), max(kp_small, kp_large)
    assert np.all(kp >= lo - 1e-9) and np.all(kp <= hi + 1e-9)
    assert g.kp(0.0) == pytest.approx(kp_small)
    assert g.kp(10.0) == pytest.approx(kp_large, rel=1e-3)
    np.testing.assert_allclose(kp, kp[::-1])  # even in e
    pos = kp[ERRORS > 0]  # |e| increasing
    step = np.diff(pos) * np.sign(kp_large - kp_small)
    assert np.all(step >= -1e-9)  # monotone from kp_small towards kp_large
    # Continuity: a 1e-7 rad change in e moves K_p by a bounded amount.
    for e in (-0.01, -1e-4, 0.0, 1e-4, 0.003, 0.02):
        assert abs(g.kp(e + 1e-7) - g.kp(e)) < 1e-7 * abs(kp_small - kp_large) / g.kp_width + 1e-9
    # The P action K_p(e)·e is monotone increasing in e for any positive K_pS, K_pL.
    p_action = np.array([g.proportional(e) for e in ERRORS])
    assert np.all(np.diff(p_action) > 0.0)
    np.testing.assert_allclose(p_action, kp * ERRORS, rtol=1e-9, atol=1e-12)


def test_integral_gain_is_high_near_the_set_point_and_low_far_from_it() -> None:
    ki = np.array([NPI.ki(e) for e in ERRORS])
    assert NPI.ki(0.0) == pytest.approx(NPI.ki_small)
    assert NPI.ki(1.0) == pytest.approx(NPI.ki_large)
    assert np.all(ki <= NPI.ki_small + 1e-9) and np.all(ki >= NPI.ki_large - 1e-9)
    assert np.all(np.diff(ki[ERRORS > 0]) <= 1e-9)
    assert np.all(np.diff(ki[ERRORS < 0]) >= -1e-9)
    np.testing.assert_allclose(ki, ki[::-1])


def test_helpers() -> None:
    assert tanh_ratio(0.0) == 1.0
    assert tanh_ratio(1e-5) == pytest.approx(math.tanh(1e-5) / 1e-5, rel=1e-12)
    assert tanh_ratio(2.0) == pytest.approx(math.tanh(2.0) / 2.0)
    assert [smoothstep(x) for x in (-1.0, 0.0, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.5, 1.0, 1.0]


@pytest.mark.parametrize(
    "change",
    [
        {"ki_small": 10.0, "ki_large": 20.0},
        {"kp_small": 0.0},
        {"kp_large": -1.0},
        {"kp_width": 0.0},
        {"ki_width": float("nan")},
        {"ki_large": -1.0},
        {"deadband_voltage": 10.0},
        {"deadband_voltage": -0.1},
        {"deadband_threshold": 0.0},
        {"reversal_time": 0.0},
        {"tracking_time": float("inf")},
        {"kp_small": True},
    ],
)
def test_invalid_npi_gains_raise(change: dict) -> None:
    with pytest.raises(InvalidParameter):
        replace(NPI, **change)


@pytest.mark.parametrize(
    "kwargs",
    [{"kp": 0.0, "ki": 1.0}, {"kp": 1.0, "ki": -1.0}, {"kp": 1.0, "ki": 1.0, "max_voltage": 0}],
)
def test_invalid_pi_gains_raise(kwargs: dict) -> None:
    with pytest.raises(InvalidParameter):
        PIGains(**kwargs)


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan")])
def test_invalid_period_raises(dt: float) -> None:
    with pytest.raises(InvalidParameter):
        NPIController(NPI, dt)
    with pytest.raises(InvalidParameter):
        PIController(PI, dt)


# ----------------------------------------------------------------------------- anti-windup
@pytest.mark.parametrize("make", [lambda: NPIController(NPI, DT), lambda: PIController(PI, DT)])
@pytest.mark.parametrize("start", [0.0, 4.0, -4.0])
def test_integrator_does_not_grow_while_saturated(make, start: float) -> None:
    ctrl = make()
    ctrl.reset(start)
    previous = abs(ctrl.integral)
    for k in range(3000):
        e = 0.5 if k < 2000 else -0.5  # far beyond the linear band: always saturated
        cmd = ctrl.update(e, 0.0)
        assert cmd.saturated
        assert abs(cmd.voltage) == 10.0
        assert abs(ctrl.integral) <= previous + 1e-12
        previous = abs(ctrl.integral)
    assert abs(ctrl.integral) < abs(start) + 1e-12


@pytest.mark.parametrize("make", [lambda: NPIController(NPI, DT), lambda: PIController(PI, DT)])
def test_output_leaves_saturation_as_soon_as_the_error_reverses(make) -> None:
    """After 5 s saturated, a small opposite error gives an opposite voltage at once."""
    ctrl = make()
    for _ in range(5000):
        ctrl.update(1.0, 0.0)
    cmd = ctrl.update(0.0, 0.002)
    assert -10.0 < cmd.voltage < 0.0
    assert not cmd.saturated


def test_antiwindup_update_rules() -> None:
    # Not saturated: plain integration.
    assert antiwindup_update(1.0, 0.5, 3.0, 3.0, 0.02, 10.0) == 1.5
    # Saturated high and the increment pushes further: no integration, the integrator bleeds.
    assert antiwindup_update(4.0, 0.5, 12.0, 10.0, 0.02, 10.0) == pytest.approx(4.0 - 0.04)
    # Saturated high with an integrator of the other sign: left alone (it is not the cause).
    assert antiwindup_update(-1.0, 0.5, 12.0, 10.0, 0.02, 10.0) == -1.0
    # Saturated high but the increment pulls back in: integrate.
    assert antiwindup_update(4.0, -0.5, 12.0, 10.0, 0.0, 10.0) == 3.5
    # Back-calculation never drives the integrator through zero.
    assert antiwindup_update(0.01, 0.0, 60.0, 10.0, 1.0, 10.0) == 0.0
    # The integrator stays within the saturation.
    assert antiwindup_update(9.9, 0.5, 9.9, 9.9, 0.02, 10.0) == 10.0


# ----------------------------------------------------------------------------- NPI features
def test_deadband_compensation_is_smooth_odd_and_optional() -> None:
    g = NPI
    th, u = g.deadband_threshold, g.deadband_voltage
    assert g.deadband_compensation(0.0) == 0.0
    assert g.deadband_compensation(0.9 * th) == 0.0
    assert g.deadband_compensation(2.0 * th) == pytest.approx(u)
    assert g.deadband_compensation(-5.0 * th) == pytest.approx(-u)
    es = np.linspace(-4 * th, 4 * th, 4001)
    comp = np.array([g.deadband_compensation(e) for e in es])
    np.testing.assert_allclose(comp, -comp[::-1], atol=1e-9)
    assert np.max(np.abs(np.diff(comp))) < 0.01 * u  # no jump anywhere
    off = replace(g, deadband_voltage=0.0)
    assert all(off.deadband_compensation(e) == 0.0 for e in es)
    # In the controller: the first output differs by exactly the compensation.
    for e in (0.5 * th, 1.5 * th, 3.0 * th, -3.0 * th):
        with_db = NPIController(g, DT).update(e, 0.0).voltage
        without = NPIController(off, DT).update(e, 0.0).voltage
        assert with_db - without == pytest.approx(g.deadband_compensation(e), abs=1e-12)
        assert with_db == pytest.approx(g.proportional(e) + g.deadband_compensation(e))


def test_reversal_bleeds_an_integrator_that_opposes_the_error() -> None:
    with_bleed = NPIController(NPI, DT)
    without = NPIController(replace(NPI, reversal_time=None), DT)
    for ctrl in (with_bleed, without):
        ctrl.reset(3.0)
        for _ in range(20):
            ctrl.update(-0.02, 0.0)  # error opposes the charged integrator
    assert 0.0 < with_bleed.integral < without.integral < 3.0
    # Agreeing signs: no bleed, both integrate alike.
    a, b = NPIController(NPI, DT), NPIController(replace(NPI, reversal_time=None), DT)
    a.reset(1.0)
    b.reset(1.0)
    for _ in range(20):
        a.update(0.001, 0.0)
        b.update(0.001, 0.0)
    assert a.integral == pytest.approx(b.integral)


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def joint() -> tuple[mujoco.MjModel, HydraulicActuators]:
    model = compile_model(TEST_JOINT / "scene.xml")
    params = load_actuator_params(TEST_JOINT / "hydraulics.toml")
    shoulder = params["shoulder"]
    # The benchmark conditions: stiction and a valve flow dead-band are on.
    assert shoulder.friction.static > shoulder.friction.coulomb > 0.0
    assert shoulder.valve.overlap / shoulder.valve.spool_gain == pytest.approx(1.0)
    return model, HydraulicActuators(model, params)


def _track(joint, ctrl, offsets: np.ndarray) -> np.ndarray:
    """Error θ_d − θ [rad] per 1 ms, θ_d = home + offsets, from rest at home."""
    model, actuators = joint
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    actuators.hold_pose(data)
    target = model.key_qpos[0, 0] + offsets
    error = np.empty(len(target))
    with installed():
        for k, sp in enumerate(target):
            data.ctrl[0] = ctrl.update(float(sp), float(data.qpos[0])).voltage
            mujoco.mj_step(model, data)
            error[k] = sp - data.qpos[0]
    return error


@pytest.mark.parametrize("step", [0.1, -0.1])
def test_npi_step_settles_with_bounded_overshoot_and_small_steady_error(joint, step) -> None:
    """A raw 0.1 rad step (5.7°) with stiction and dead-band: within ±2 mrad (2 %) by 0.5 s,
    overshoot below 10 mrad (10 %), and below 0.5 mrad of error from 1.5 s to 2.5 s.

    Measured: settles in 0.31 / 0.28 s, overshoot 8.3 / 5.3 mrad, late error < 0.08 mrad
    (up / down). The overshoot of a raw step is the joint's momentum at full valve speed
    (0.95 rad/s) against a 30 ms valve lag; rate-limited set points (the benchmark) overshoot
    less.
    """
    e = _track(joint, NPIController(NPI, DT), np.full(2500, step)) * math.copysign(1.0, step)
    outside = np.nonzero(np.abs(e) > 2e-3)[0]
    settle = (outside[-1] + 1) * DT
    assert settle < 0.5
    assert -e.min() < 0.010
    assert np.max(np.abs(e[1500:])) < 5e-4


def test_npi_tracks_reversals_better_than_the_pi(joint) -> None:
    """Triangle wave ±0.1 rad at 0.2 rad/s (two periods, four reversals), against the PI the
    benchmark selects. Measured RMS: NPI 2.9 mrad, PI 3.6 mrad."""
    t = np.arange(4000) * DT
    triangle = (0.2 / np.pi) * np.arcsin(np.sin(np.pi * t))
    rms = {}
    for name, ctrl in (("npi", NPIController(NPI, DT)), ("pi", PIController(PI, DT))):
        rms[name] = float(np.sqrt(np.mean(_track(joint, ctrl, triangle) ** 2)))
    assert rms["npi"] < 0.9 * rms["pi"]
    assert rms["npi"] < 3.5e-3
