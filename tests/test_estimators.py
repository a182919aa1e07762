"""Tests of the Section 5.2.3.2 measurement options, hapto_sim.control.estimators."""

from __future__ import annotations

import math

import pytest

from hapto_sim.control import (
    ForceModeController,
    ForceModeGains,
    OperatorForceEstimator,
    RegressionDifferentiator,
    StiffnessEstimator,
)
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.rig.params import RigParams

P = RigParams()


def test_operator_force_estimate_5_13():
    est = OperatorForceEstimator.for_force_mode(ForceModeGains(), P)
    assert est.gain == pytest.approx(2.0 * 10.0 * 1.0)  # α k_h K_ps [N/m]
    # consistent with the equilibrium (5.13): at x_m,eq the estimate returns F_h
    eq = ForceModeController().equilibrium(0.4, 125e3)
    assert est(eq["xm"]) == pytest.approx(0.4)
    est2 = OperatorForceEstimator.for_force_mode(ForceModeGains(K_ps=2.0, alpha=1.5), P)
    assert est2(0.01) == pytest.approx(1.5 * 10.0 * 2.0 * 0.01)
    with pytest.raises(InvalidParameter):
        OperatorForceEstimator(-1.0)


def test_regression_exact_on_quadratic():
    dt = 1e-3
    d = RegressionDifferentiator(20, dt)
    a0, a1, a2 = 0.01, -0.3, 4.0
    for k in range(50):
        t = k * dt
        v, a = d.update(a0 + a1 * t + a2 * t * t)
        if k >= 2:  # a quadratic is recovered exactly once 3 samples are in
            assert v == pytest.approx(a1 + 2 * a2 * t, rel=1e-7, abs=1e-9)
            assert a == pytest.approx(2 * a2, rel=1e-6)
    assert d.count == 20
    assert d.smoothed() == pytest.approx(a0 + a1 * t + a2 * t * t, rel=1e-9)


@pytest.mark.parametrize(("freq", "v_tol", "a_tol"), [(0.13, 5e-5, 0.015), (1.0, 3e-3, 0.1)])
def test_regression_on_sine(freq, v_tol, a_tol):
    """20-point quadratic fit at 1 kHz on 10 mm sines at the thesis' 0.13 Hz and 1 Hz."""
    d = RegressionDifferentiator(20, 1e-3)
    w, amp = 2 * math.pi * freq, 0.01
    ev = ea = 0.0
    for k in range(3000):
        t = k * 1e-3
        v, a = d.update(amp * math.sin(w * t))
        if k >= 19:
            ev = max(ev, abs(v - amp * w * math.cos(w * t)))
            ea = max(ea, abs(a + amp * w * w * math.sin(w * t)))
    assert ev / (amp * w) < v_tol
    assert ea / (amp * w * w) < a_tol


def test_regression_warm_up_and_reset():
    d = RegressionDifferentiator(20, 0.01)
    assert d.update(1.0) == (0.0, 0.0)
    v, a = d.update(1.5)  # two samples: a line
    assert v == pytest.approx(50.0) and a == 0.0
    d.reset()
    assert d.count == 0 and math.isnan(d.smoothed())
    for bad in (2, 0, 2.5):
        with pytest.raises(InvalidParameter):
            RegressionDifferentiator(bad, 1e-3)
    with pytest.raises(InvalidParameter):
        RegressionDifferentiator(20, 0.0)


def test_stiffness_estimate_on_linear_spring():
    k_true = 180e3
    est = StiffnessEstimator(initial=125e3, min_compression=0.5e-3)
    for i in range(201):
        x = i * 1e-4  # 0 .. 20 mm
        k = est.update(k_true * x, x)
        if x < 0.5e-3 - 1e-12:
            assert k == 125e3  # held below the threshold
        else:
            assert k == pytest.approx(k_true)
    # back to ~0: the last estimate is held, no division blow-up
    assert est.update(0.0, 1e-9) == pytest.approx(k_true)
    # a non-physical (negative) quotient is rejected
    assert est.update(-50.0, 2e-3) == pytest.approx(k_true)
    est.reset()
    assert est.value == 125e3


def test_stiffness_estimate_with_contact_offset():
    est = StiffnessEstimator(initial=0.0, contact_position=0.02)
    assert est.update(0.0, 0.015) == 0.0  # before contact: F_l = 0, quotient 0 rejected
    assert est.update(400e3 * 0.004, 0.024) == pytest.approx(400e3)
    with pytest.raises(InvalidParameter):
        StiffnessEstimator(min_compression=0.0)
