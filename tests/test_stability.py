"""Tests of the stability conditions and the linearisation, hapto_sim.control.stability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hapto_sim.control import (
    CombinedController,
    CombinedGains,
    ForceModeController,
    ForceModeGains,
    FreeMotionController,
    FreeMotionGains,
    combined_conditions,
    conditions,
    equilibrium_vector,
    force_mode_conditions,
    free_motion_conditions,
    linear_stability,
    matched_pressure_gain,
)
from hapto_sim.control.stability import STATE_SCALES, closed_loop_jacobian
from hapto_sim.rig.params import RigParams

P = RigParams()
A, C, K_H = P.piston_area, P.compliance, P.arm_stiffness
F_H = 0.4
K_S = 125e3


def _by_name(conds):
    return {c.name: c for c in conds}


# ---------------------------------------------------------------- conditions, thesis gains


def test_force_mode_conditions_hold_for_thesis_gains():
    cs = _by_name(force_mode_conditions(ForceModeGains(), P))
    assert all(c.holds for c in cs.values())
    assert cs["(5.38)"].bound == pytest.approx(2.0)  # 1/1 + (1/12500)(125e3/10)
    assert not _by_name(force_mode_conditions(ForceModeGains(), P, k_s=0.0))["k_s > 0"].holds
    assert not _by_name(force_mode_conditions(ForceModeGains(alpha=3.0), P))["(5.38)"].holds


def test_free_motion_conditions_for_thesis_gains():
    """(5.95) and (5.97) hold; (5.96) is VIOLATED by the thesis gains (by ~21 decades)."""
    g = FreeMotionGains()
    cs = _by_name(free_motion_conditions(g, P))
    assert all(cs[f"{n} > 0"].holds for n in ("K_p1", "K_p2", "K_p3", "K_p4"))
    left, right = cs["(5.95) left"], cs["(5.95) right"]
    assert (
        left.holds and left.bound == pytest.approx(3.2e-10) and left.value == pytest.approx(C / A)
    )
    assert right.holds
    c96 = cs["(5.96)"]
    expected = (
        K_H * C * (g.K_p2 * A - g.K_p1 * C) / (3 * g.K_p1 * C**2 + A * (g.K_p1 * A - g.K_p2 * C))
    )
    assert c96.bound == pytest.approx(expected)
    assert c96.bound == pytest.approx(1.278e-20, rel=1e-3)
    assert c96.value == 50.0
    assert not c96.holds  # the thesis claims (Section 5.3.3.1) that its gains satisfy (5.96)
    c97 = cs["(5.97)"]
    assert c97.holds and c97.bound == pytest.approx(1.57978e-8, rel=1e-5)
    assert "rtol" in c97.detail


def test_combined_conditions_for_thesis_gains():
    """(5.136) and (5.138) hold; (5.137) is VIOLATED: K_p3 = 60 vs bound 0.765 N/m."""
    g = CombinedGains()
    cs = _by_name(combined_conditions(g, P))
    c136 = cs["(5.136)"]
    assert c136.holds
    assert c136.value == pytest.approx(9 * C / (7 * A)) and c136.bound == pytest.approx(4.2e-10)
    c137 = cs["(5.137)"]
    expected = K_H * (g.K_p2 * A - g.K_p1 * C) / (7 * g.K_p2 * A - 5 * g.K_p1 * C)
    assert c137.bound == pytest.approx(expected)
    assert c137.bound == pytest.approx(0.7649, rel=1e-3)
    assert not c137.holds  # the thesis claims (Section 5.4.3.1) that its gains satisfy (5.137)
    assert cs["(5.138)"].holds


def test_gains_that_satisfy_all_combined_conditions():
    g = CombinedGains(K_p3=0.5, K_p4=matched_pressure_gain(0.5, A, C))
    assert all(c.holds for c in combined_conditions(g, P))


def test_equality_condition_uses_stated_tolerance():
    g = FreeMotionGains(K_p4=1.01 * matched_pressure_gain(50.0, A, C))
    c97 = _by_name(free_motion_conditions(g, P))["(5.97)"]
    assert not c97.holds and "0.01" in c97.detail
    assert _by_name(free_motion_conditions(g, P, rtol=0.02))["(5.97)"].holds


def test_conditions_dispatch():
    assert {c.name for c in conditions(CombinedController())} >= {"(5.136)", "(5.137)", "(5.138)"}
    assert {c.name for c in conditions(FreeMotionController())} >= {"(5.96)", "(5.97)"}
    assert "(5.38)" in {c.name for c in conditions(ForceModeController())}


# ---------------------------------------------------------------- linearisation


def _analytic_displacement_jacobian(ctrl, F_h, k_s, side):
    """Jacobian of (5.102) at its equilibrium (x_sp = 0, law bracket = 0), by hand."""
    g, p = ctrl.gains, ctrl.params
    x = equilibrium_vector(ctrl.equilibrium(F_h, k_s))
    r = math.sqrt(p.supply_pressure - side * x[2])
    kv, tau, ms, mm = p.orifice_gain, p.valve_time_constant, p.piston_mass, p.master_mass
    b = p.spool_gain * r / tau
    return np.array(
        [
            [0, 1, 0, 0, 0, 0],
            [-k_s / ms, -p.viscous_damping / ms, A / ms, 0, 0, 0],
            [0, -A / C, 0, kv * r / C, 0, 0],
            [-b * g.K_p1, 0, -b * g.K_p2, -1 / tau, b * g.K_p1, 0],
            [0, 0, 0, 0, 0, 1],
            [g.K_p3 / mm, 0, g.K_p4 / mm, 0, -(g.K_p3 + K_H) / mm, -p.master_damping / mm],
        ]
    )


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_finite_difference_jacobian_matches_analytic(side):
    ctrl = CombinedController()
    x0 = equilibrium_vector(ctrl.equilibrium(F_H, K_S))
    J = closed_loop_jacobian(ctrl, x0, F_H, K_S, side)
    Ja = _analytic_displacement_jacobian(ctrl, F_H, K_S, side)
    s = np.asarray(STATE_SCALES)
    # compare in balanced units
    np.testing.assert_allclose(J * s[None, :] / s[:, None], Ja * s[None, :] / s[:, None],
                               rtol=1e-6, atol=1e-6)  # fmt: skip


def test_force_mode_linear_stability():
    ls = linear_stability(ForceModeController(), F_H, K_S)
    assert ls.stable
    # the slowest pole is the master error loop of (5.5): s² + (K_ps/τ) s + k_h/m_m = 0
    b, w2 = 1.0 / P.valve_time_constant, K_H / P.master_mass
    slow = (-b + math.sqrt(b * b - 4 * w2)) / 2
    assert ls.max_real_eigenvalue == pytest.approx(slow, rel=1e-6)  # ≈ -0.560 1/s
    assert any(abs(z - slow) < 1e-6 for z in ls.eigenvalues_pos)
    assert any(abs(z - slow) < 1e-6 for z in ls.eigenvalues_neg)
    # P_L,eq = 3.95 MPa: the two sides of x_sp = 0 have different hydraulic poles
    assert not np.allclose(sorted(ls.eigenvalues_pos, key=abs), sorted(ls.eigenvalues_neg, key=abs))


def test_free_mode_linear_stability_same_both_sides():
    ls = linear_stability(FreeMotionController(), F_H)
    assert ls.stable
    assert ls.max_real_eigenvalue == pytest.approx(-2.916, abs=2e-3)
    # P_L,eq = 0, so sqrt(P_s - P_L) = sqrt(P_s + P_L) and both Jacobians coincide
    np.testing.assert_allclose(ls.eigenvalues_pos, ls.eigenvalues_neg, rtol=1e-6)


@pytest.mark.parametrize(("k_s", "max_re"), [(0.0, -2.077), (K_S, -1.471)])
def test_combined_mode_linear_stability(k_s, max_re):
    ls = linear_stability(CombinedController(), F_H, k_s)
    assert ls.stable
    assert ls.max_real_eigenvalue == pytest.approx(max_re, abs=2e-3)
    assert len(ls.eigenvalues_pos) == len(ls.eigenvalues_neg) == 6


def test_linear_stability_detects_an_unstable_gain_set():
    # K_p4 633x the matched value K_p3 C/A: the pressure feedback to the master destabilises
    g = FreeMotionGains(K_p4=1e-5)
    ls = linear_stability(FreeMotionController(g), F_H)
    assert not ls.stable
    assert ls.max_real_eigenvalue > 0.5


def test_free_controller_in_contact_is_linearised_at_its_real_equilibrium():
    # outside Section 5.3: the rest point is (5.113)-(5.115) with the free gains
    ls = linear_stability(FreeMotionController(), F_H, K_S)
    assert ls.equilibrium[2] > 1e6  # P_L carries the spring force
    assert ls.stable


def test_contact_point_is_linearised_at_the_real_rest_point():
    """`rig --contact-at 0.02 --ks 180e3`: the spring engages at 20 mm, so the rest point is
    P_L = 4.385 MPa (λ_max = -1.881 /s), not the spring-from-zero point (8.77 MPa, -1.233 /s)."""
    from hapto_sim.rig.experiment import contact_stability, static_equilibrium
    from hapto_sim.rig.params import RigParams
    from hapto_sim.rig.sim import RigConfig

    config = RigConfig(params=RigParams(env_stiffness=180e3), contact_at=0.02)
    ctrl = CombinedController(params=config.params)
    ls = contact_stability(ctrl, F_H, config)
    eq = static_equilibrium(ctrl, F_H, config)
    assert ls.equilibrium[2] == pytest.approx(eq["PL"]) == pytest.approx(4.385e6, rel=1e-3)
    assert ls.max_real_eigenvalue == pytest.approx(-1.881, rel=1e-3)
    spring_from_zero = linear_stability(ctrl, F_H, 180e3)
    assert spring_from_zero.equilibrium[2] == pytest.approx(8.77e6, rel=1e-3)
    # Before the contact the linearisation is the free-motion one.
    far = RigConfig(params=config.params, contact_at=0.09)
    assert contact_stability(ctrl, F_H, far).equilibrium[2] == pytest.approx(0.0, abs=1.0)
