"""Tests of the thesis' Lyapunov functions (5.17), (5.56), (5.119), hapto_sim.control.lyapunov."""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction as Fr

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hapto_sim.control import (
    FORCE_MODE_INITIAL_STATE_5_40,
    ZERO_INITIAL_STATE,
    CombinedController,
    CombinedGains,
    ForceModeController,
    FreeMotionController,
    FreeMotionGains,
    closed_loop_dynamics,
    combined_lyapunov,
    definiteness,
    equilibrium_vector,
    force_mode_lyapunov,
    force_state_to_plant,
    free_motion_lyapunov,
    largest_increase,
    lyapunov,
    lyapunov_definiteness,
    lyapunov_matrix,
    lyapunov_rate,
    matched_pressure_gain,
    thesis_lyapunov_rate,
)
from hapto_sim.control.lyapunov import combined_lyapunov_matrix, free_motion_lyapunov_matrix
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.rig.params import RigParams

P = RigParams()
F_H = 0.4
K_S = 125e3
SCALES = np.array([1e-2, 1e-1, 1e6, 1e-4, 1e-2, 1e-1])

CASES = [
    ("force", ForceModeController(), K_S),
    ("free", FreeMotionController(), 0.0),
    ("combined-free", CombinedController(), 0.0),
    ("combined-contact", CombinedController(), K_S),
]


def _exact_matched(ctrl):
    """Same controller with K_p4 = K_p3 C/A exactly (the thesis prints 5 digits)."""
    if isinstance(ctrl, ForceModeController):
        return ctrl
    g = replace(
        ctrl.gains, K_p4=matched_pressure_gain(ctrl.gains.K_p3, P.piston_area, P.compliance)
    )
    return type(ctrl)(g, ctrl.params)


# ---------------------------------------------------------------- V as printed, exact arithmetic


def _printed_5_17(e, g, k_s):
    e = [Fr(v) for v in e]
    kp, kps, tau = Fr(g.k_p), Fr(g.K_ps), Fr(P.valve_time_constant)
    return (
        kp * Fr(k_s) / 2 * e[0] ** 2
        + kp * Fr(P.piston_mass) / 2 * e[1] ** 2
        + kp * Fr(P.compliance) / 2 * e[2] ** 2
        + tau * Fr(P.orifice_gain) / (2 * Fr(P.spool_gain)) * e[3] ** 2
        + (Fr(P.arm_stiffness) / (2 * Fr(P.master_mass)) + kps**2 / (8 * tau**2)) * e[4] ** 2
        + Fr(1, 2) * (kps / (2 * tau) * e[4] + e[5]) ** 2
    )


def _printed_5_56_or_5_119(e, g, k_s, which):
    e1, e2, e3, e4, e5, e6 = (Fr(v) for v in e)
    k1, k2, k3 = Fr(g.K_p1), Fr(g.K_p2), Fr(g.K_p3)
    a, c, kh = Fr(P.piston_area), Fr(P.compliance), Fr(P.arm_stiffness)
    kv, tau, ksp = Fr(P.orifice_gain), Fr(P.valve_time_constant), Fr(P.spool_gain)
    ms, mm = Fr(P.piston_mass), Fr(P.master_mass)
    d = k2 * a - k1 * c
    common = (
        (2 * k1 * c + d) / (4 * d) * e3**2
        + k1 * a / d * e1 * e3
        + ms / (2 * c) * e2**2
        + a * kv * tau / (2 * ksp * c * d) * e4**2
        + Fr(1, 4) * (e3 - 2 * k1 * a / d * e5) ** 2
        + k1 * a * a * mm / (2 * c * k3 * d) * e6**2
    )
    if which == "5.56":
        return (
            common
            + (a * (k1 * a - k2 * c) + k1 * c * c) / (2 * c * d) * e1**2
            + Fr(1, 2) * (e1 - k1 * a * a / (c * d) * e5) ** 2
            + ((k1 * a * a * c * k3 + k1 * a * a * kh * c) * d - 2 * k1**2 * a * a * c * c * k3
               - k1**2 * a**4 * k3) / (2 * c * c * k3 * d * d) * e5**2
        )  # fmt: skip
    return (
        common
        + (7 * k1 * a * a / (16 * c * d) + Fr(k_s) / (2 * c)) * e1**2
        + k1 * a * a / (16 * c * d) * (e1 - 8 * e5) ** 2
        + ((-7 * k1 * a * a * k3 + k1 * a * a * kh) * d - 2 * k1**2 * a * a * c * k3)
        / (2 * c * k3 * d * d) * e5**2
    )  # fmt: skip


@pytest.mark.parametrize(("label", "ctrl", "k_s"), CASES)
def test_matrix_form_equals_printed_formula(label, ctrl, k_s):
    """eᵀPe reproduces the printed V, evaluated exactly (the printed e5² terms cancel ~1e21)."""
    rng = np.random.default_rng(3)
    Pm = lyapunov_matrix(ctrl, k_s)
    assert np.allclose(Pm, Pm.T)
    for _ in range(4):
        e = rng.normal(size=6) * SCALES * 0.1
        if label == "force":
            ref = _printed_5_17(e, ctrl.gains, k_s)
        else:
            ref = _printed_5_56_or_5_119(e, ctrl.gains, k_s, "5.56" if label == "free" else "")
        assert float(e @ Pm @ e) == pytest.approx(float(ref), rel=1e-9)


def test_5_56_is_5_119_without_contact():
    """(5.56) and (5.119) with k_s = 0 are the same quadratic form (checked for both gain sets)."""
    for g in (FreeMotionController().gains, CombinedController().gains):
        free = free_motion_lyapunov_matrix(FreeMotionGains(g.K_p1, g.K_p2, g.K_p3, g.K_p4), P)
        comb = combined_lyapunov_matrix(CombinedGains(g.K_p1, g.K_p2, g.K_p3, g.K_p4), P, 0.0)
        np.testing.assert_allclose(free, comb, rtol=1e-12, atol=0.0)


def test_wrappers_take_plant_states():
    x = [0.03, 0.01, 1e6, 1e-5, 0.025, 0.0]
    c = CombinedController()
    assert combined_lyapunov(x, c.gains, P, F_H, K_S) == lyapunov(c, x, F_H, K_S)
    f = FreeMotionController()
    assert free_motion_lyapunov(x, f.gains, P, F_H) == lyapunov(f, x, F_H)
    fm = ForceModeController()
    assert force_mode_lyapunov(x, fm.gains, P, F_H, K_S) == lyapunov(fm, x, F_H, K_S)


@pytest.mark.parametrize(("label", "ctrl", "k_s"), CASES)
def test_v_zero_at_equilibrium_positive_elsewhere(label, ctrl, k_s):
    x_eq = equilibrium_vector(ctrl.equilibrium(F_H, k_s))
    assert lyapunov(ctrl, x_eq, F_H, k_s) == pytest.approx(0.0, abs=1e-20)
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = list(np.asarray(x_eq) + rng.normal(size=6) * SCALES * 0.1)
        assert lyapunov(ctrl, x, F_H, k_s) > 0.0


# ---------------------------------------------------------------- definiteness


@pytest.mark.parametrize(("label", "ctrl", "k_s"), CASES)
def test_thesis_v_positive_definite_for_thesis_gains(label, ctrl, k_s):
    """FINDING: all three V are positive definite with the thesis gains, although those gains
    violate (5.96) and (5.137); those conditions are only sufficient (thesis' V1+V2 split)."""
    d = lyapunov_definiteness(ctrl, k_s)
    assert d.positive_definite
    assert all(p > 0 for p in d.pivots) and d.min_eigenvalue > 0


def test_force_mode_v_not_definite_without_contact():
    d = lyapunov_definiteness(ForceModeController(), 0.0)
    assert not d.positive_definite  # e1 has zero weight in (5.17) when k_s = 0
    assert d.min_eigenvalue == pytest.approx(0.0, abs=1e-20)


def test_definiteness_flags_an_indefinite_form():
    Pm = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    Pm[0, 4] = Pm[4, 0] = 3.0  # det of the (1,5) block = 5 - 9 < 0
    d = definiteness(Pm, scales=[1.0] * 6)
    assert not d.positive_definite and d.min_eigenvalue < 0
    w = np.asarray(d.witness)
    assert w @ Pm @ w < 0


# ---------------------------------------------------------------- derivative


@pytest.mark.parametrize(("label", "ctrl", "k_s"), CASES)
def test_printed_derivative_is_exact_when_k_p4_is_matched(label, ctrl, k_s):
    """(5.27), (5.85), (5.135) equal the true dV/dt when K_p4 = K_p3 C/A exactly."""
    c = _exact_matched(ctrl)
    rng = np.random.default_rng(11)
    x_eq = np.asarray(equilibrium_vector(c.equilibrium(F_H, k_s)))
    for _ in range(5):
        x = list(x_eq + rng.normal(size=6) * SCALES * 0.1)
        true = lyapunov_rate(c, x, F_H, k_s)
        assert true == pytest.approx(thesis_lyapunov_rate(c, x, F_H, k_s), rel=1e-7)
        assert true <= 0.0


def test_printed_k_p4_leaves_an_indefinite_residual():
    """FINDING: with the printed (rounded) K_p4 = 1.5798e-8, dV/dt of (5.56) = (5.85)
    + (2 P66/m_m) δ e3 e6, δ = K_p4 - K_p3 C/A ≈ 2.1e-13 m², which is positive for small e6 of
    the right sign: V̇ is not negative semi-definite, although the effect is tiny."""
    c = FreeMotionController()
    g = c.gains
    delta = g.K_p4 - g.K_p3 * P.compliance / P.piston_area
    assert delta / g.K_p4 == pytest.approx(1.34e-5, rel=1e-2)
    e3 = 1e6
    e6 = delta * e3 / (2 * P.master_damping)  # maximises -k_d e6² + δ e3 e6
    x = c.plant_state([0.0, 0.0, e3, 0.0, 0.0, e6], F_H)
    rate = lyapunov_rate(c, x, F_H)
    p66 = lyapunov_matrix(c)[5, 5]
    expected = 2 * p66 / P.master_mass * delta**2 * e3**2 / (4 * P.master_damping)
    assert rate == pytest.approx(expected, rel=1e-6)
    assert rate > 0.0
    assert thesis_lyapunov_rate(c, x, F_H) < 0.0
    assert rate / lyapunov(c, x, F_H) < 1e-8  # relative growth rate [1/s]: negligible


# ---------------------------------------------------------------- along runs


def _run(ctrl, x0, k_s, t_end=10.0, n=2001):
    """Closed loop by DOP853 (explicit): unlike Radau, whose Newton iterations hold the spool at
    sgn(0) = 0 for about 0.5 s from a start with x_sp = 0, it follows the switching law."""
    sol = solve_ivp(
        lambda t, x: closed_loop_dynamics(ctrl, x, F_H, k_s),
        (0.0, t_end),
        list(x0),
        method="DOP853",
        rtol=1e-10,
        atol=1e-12 * SCALES,
        dense_output=True,
    )
    assert sol.success
    ts = np.linspace(0.0, t_end, n)
    return ts, sol.sol(ts)


def _v_along_run(ctrl, x0, k_s, t_end=10.0, n=2001):
    _, xs = _run(ctrl, x0, k_s, t_end, n)
    return np.array([lyapunov(ctrl, xs[:, k], F_H, k_s) for k in range(n)])


def test_5_17_non_increasing_from_5_40():
    c = ForceModeController()
    x0 = force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, 1.0)
    ts, xs = _run(c, x0, K_S)
    # The trajectory is not stuck at sgn(0): the spool leaves zero within 5 ms.
    assert abs(xs[3, np.searchsorted(ts, 5e-3)]) > 1e-6
    v = np.array([lyapunov(c, xs[:, k], F_H, K_S) for k in range(len(ts))])
    inc = largest_increase(v)
    assert inc.max_increase <= 0.0
    assert v[-1] < 1e-4 * v[0]


@pytest.mark.parametrize(("label", "ctrl", "k_s"), CASES[1:])
def test_displacement_v_non_increasing_from_zero(label, ctrl, k_s):
    """(5.56) and (5.119) along constant-F_h runs from (5.98)/(5.140), printed gains."""
    v = _v_along_run(ctrl, ZERO_INITIAL_STATE, k_s)
    inc = largest_increase(v)
    # V starts at ~1e15-1e17; allow integration noise of 1e-12 relative, nothing more
    assert inc.relative <= 1e-12
    assert v[-1] < 1e-9 * v[0]


def test_largest_increase():
    r = largest_increase([5.0, 4.0, 4.5, 1.0])
    assert r.max_increase == pytest.approx(0.5) and r.index == 1
    assert r.relative == pytest.approx(0.1)
    assert largest_increase([3.0, 2.0, 1.0]).max_increase == pytest.approx(-1.0)
    with pytest.raises(InvalidParameter):
        largest_increase([1.0])
    with pytest.raises(InvalidParameter):
        largest_increase([1.0, float("nan")])


@pytest.mark.parametrize("name", ["force", "free", "combined"])
def test_lyapunov_along_equals_the_per_row_function(name: str) -> None:
    """The array post-pass (one expression over the run) equals lyapunov() row by row."""
    from hapto_sim.control import lyapunov_along, make_controller

    ks = 0.0 if name == "free" else 125e3
    ctrl = make_controller(name, None, RigParams(env_stiffness=ks))
    rng = np.random.default_rng(7)
    scale = np.array([0.04, 0.05, 5e6, 1e-3, 0.04, 0.05])
    states = rng.normal(size=(200, 6)) * scale
    fh = rng.uniform(0.0, 0.8, 200)
    fast = lyapunov_along(ctrl, states, fh, ks)
    slow = np.array([lyapunov(ctrl, x.tolist(), f, ks) for x, f in zip(states, fh, strict=True)])
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12 * np.abs(slow).max())
    with pytest.raises(InvalidParameter):
        lyapunov_along(ctrl, states[:, :5], fh, ks)
