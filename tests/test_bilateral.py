"""Tests of the bilateral gains and control laws (thesis Chapter 5), hapto_sim.control.bilateral."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hapto_sim.control import (
    FORCE_MODE_INITIAL_STATE_5_40,
    ZERO_INITIAL_STATE,
    CombinedController,
    CombinedGains,
    ForceModeController,
    ForceModeGains,
    FreeMotionController,
    FreeMotionGains,
    RigMeasurement,
    closed_loop_dynamics,
    equilibrium_vector,
    force_state_to_plant,
    gains_from_overrides,
    gains_with_overrides,
    make_controller,
    plant_to_force_state,
)
from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.rig.compact_model import compact_dynamics, valve_sqrt
from hapto_sim.rig.params import RigParams

P = RigParams()
F_H = 0.4
K_S = 125e3
SCALES = np.array([1e-2, 1e-1, 1e6, 1e-4, 1e-2, 1e-1])
KP = ("K_p1", "K_p2", "K_p3", "K_p4")


# ---------------------------------------------------------------- gains


@pytest.mark.parametrize("cls", [ForceModeGains, FreeMotionGains, CombinedGains])
@pytest.mark.parametrize("bad", [-1.0, 0.0, math.nan, math.inf, "1", True])
def test_gains_reject_non_positive_or_non_finite(cls, bad):
    name = next(iter(cls.__dataclass_fields__))
    with pytest.raises(InvalidParameter, match=name):
        cls(**{name: bad})


def test_thesis_default_gains():
    assert ForceModeGains() == ForceModeGains(k_p=9.2e-11, K_ps=1.0, alpha=2.0, K_fs=8e-5)
    assert FreeMotionGains() == FreeMotionGains(0.125, 4.0e-11, 50.0, 1.5798e-8)
    assert CombinedGains() == CombinedGains(0.05, 2.1e-11, 60.0, 1.8957e-8)


def test_overrides_parse_strings_and_mappings():
    g = gains_from_overrides("free", ["K_p3=40", " K_p4 = 1.2e-8 "])
    assert g == FreeMotionGains(K_p3=40.0, K_p4=1.2e-8)
    g2 = gains_with_overrides(CombinedGains(), {"K_p1": "0.1", "K_p2": 3e-11})
    assert (g2.K_p1, g2.K_p2, g2.K_p3) == (0.1, 3e-11, 60.0)
    assert gains_from_overrides("force", "alpha=3").alpha == 3.0


@pytest.mark.parametrize(
    ("mode", "items", "match"),
    [
        ("free", ["K_p9=1"], "unknown gain 'K_p9'"),
        ("free", ["k_p1=1"], "unknown gain"),  # names are case-sensitive
        ("force", ["k_p=abc"], "cannot parse"),
        ("force", ["k_p"], "NAME=VALUE"),
        ("force", ["=3"], "empty NAME"),
        ("bogus", [], "unknown controller"),
    ],
)
def test_override_errors_are_invalid_input(mode, items, match):
    with pytest.raises(InvalidInput, match=match):
        gains_from_overrides(mode, items)


def test_override_to_invalid_value_is_invalid_parameter():
    with pytest.raises(InvalidParameter, match="K_p3"):
        gains_from_overrides("combined", ["K_p3=-5"])
    with pytest.raises(InvalidParameter):
        gains_from_overrides("combined", ["K_p3=nan"])


def test_make_controller():
    assert make_controller("free").name == "free"
    assert isinstance(make_controller("combined"), CombinedController)
    assert make_controller("force", ForceModeGains(k_p=1e-10)).gains.k_p == 1e-10
    with pytest.raises(InvalidInput):
        make_controller("force", FreeMotionGains())
    with pytest.raises(InvalidInput):
        make_controller("position")


# ---------------------------------------------------------------- state conversions


def test_force_state_conversion_roundtrip():
    x = [0.01, 0.2, 3e6, 1e-5, 0.03, -0.1]
    z = plant_to_force_state(x, 2.0)
    assert z[4] == pytest.approx(2.0 * 0.03 - 0.01)
    assert z[5] == pytest.approx(2.0 * -0.1 - 0.2)
    assert force_state_to_plant(z, 2.0) == pytest.approx(x)
    # (5.40) in plant states: master at rest at the origin
    x0 = force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, 1.0)
    assert x0 == pytest.approx([5e-3, 0.0, 98.7e4, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("ctrl", "k_s"),
    [(ForceModeController(), K_S), (FreeMotionController(), 0.0), (CombinedController(), K_S)],
)
def test_error_state_roundtrip_and_zero_at_equilibrium(ctrl, k_s):
    eq = equilibrium_vector(ctrl.equilibrium(F_H, k_s))
    assert ctrl.error_state(eq, F_H, k_s) == pytest.approx([0.0] * 6, abs=1e-12)
    x = [0.011, -0.02, 1.5e6, 2e-5, 0.007, 0.3]
    assert ctrl.plant_state(ctrl.error_state(x, F_H, k_s), F_H, k_s) == pytest.approx(x)


# ---------------------------------------------------------------- equilibria


def test_force_mode_equilibrium_5_13():
    eq = ForceModeController().equilibrium(F_H, K_S)
    assert eq["xs"] == pytest.approx(0.020)  # (5.41): 20 mm
    assert eq["PL"] == pytest.approx(K_S * F_H / (2.0 * P.piston_area * 10.0))
    assert eq["PL"] == pytest.approx(3.95e6, rel=1e-3)  # (5.41): 39.5e5 Pa
    assert eq["xm"] == pytest.approx(0.020)
    assert eq["xs_dot"] == eq["xsp"] == eq["xm_dot"] == 0.0
    with pytest.raises(InvalidInput, match="k_s > 0"):
        ForceModeController().equilibrium(F_H, 0.0)


def test_free_equilibrium_5_52():
    eq = FreeMotionController().equilibrium(F_H)
    assert equilibrium_vector(eq) == pytest.approx([0.04, 0, 0, 0, 0.04, 0])  # (5.99)
    # in contact (outside Section 5.3) the same laws give (5.113)-(5.115) with the free gains
    f = FreeMotionController()
    as_combined = CombinedController(CombinedGains(*(getattr(f.gains, n) for n in KP)))
    assert f.equilibrium(F_H, K_S) == pytest.approx(as_combined.equilibrium(F_H, K_S))
    assert f.equilibrium(F_H, K_S)["PL"] > 1e6


def test_combined_equilibrium_free_and_contact():
    c = CombinedController()
    assert equilibrium_vector(c.equilibrium(F_H, 0.0)) == pytest.approx(
        [0.04, 0, 0, 0, 0.04, 0]
    )  # (5.141)
    eq = c.equilibrium(F_H, K_S)
    g, a, k_h = c.gains, P.piston_area, P.arm_stiffness
    den = g.K_p2 * g.K_p3 * K_S - g.K_p1 * g.K_p4 * K_S + g.K_p1 * k_h * a + g.K_p2 * k_h * K_S
    assert eq["xs"] == pytest.approx(F_H * g.K_p1 * a / den)  # (5.113)
    assert eq["PL"] == pytest.approx(F_H * g.K_p1 * K_S / den)  # (5.114)
    assert eq["xm"] == pytest.approx((F_H * g.K_p1 * a + F_H * g.K_p2 * K_S) / den)  # (5.115)
    # hand-evaluated numbers
    assert eq["xs"] == pytest.approx(33.161e-3, rel=1e-4)
    assert eq["PL"] == pytest.approx(6.5485e6, rel=1e-4)
    assert eq["xm"] == pytest.approx(35.912e-3, rel=1e-4)
    # Remark 1: x_m - x_s = (K_p2/K_p1)(k_s/A) x_s, < 3 mm as the thesis says
    assert eq["xm"] - eq["xs"] == pytest.approx(g.K_p2 / g.K_p1 * K_S / a * eq["xs"])
    assert eq["xm"] - eq["xs"] < 3e-3
    # DOCUMENTED DISAGREEMENT: the thesis prints (5.142) = [36.0 mm, 0, 7.1 MPa, 0, 39.0 mm, 0]
    # for these gains, which its own (5.113)-(5.115) do not give (33.2 mm, 6.55 MPa, 35.9 mm).
    assert abs(eq["xs"] - 36.0e-3) > 2.5e-3
    assert abs(eq["PL"] - 7.1e6) > 0.5e6


@pytest.mark.parametrize(
    ("ctrl", "k_s"),
    [
        (ForceModeController(), K_S),
        (FreeMotionController(), 0.0),
        (CombinedController(), 0.0),
        (CombinedController(), K_S),
    ],
)
def test_equilibrium_is_a_rest_point_of_the_closed_loop(ctrl, k_s):
    x = equilibrium_vector(ctrl.equilibrium(F_H, k_s))
    for side in (1.0, -1.0):
        f = np.asarray(closed_loop_dynamics(ctrl, x, F_H, k_s, side=side))
        assert np.all(np.abs(f / SCALES) < 1e-9)


# ---------------------------------------------------------------- laws


def _meas(**kw) -> RigMeasurement:
    base = dict(
        t=0.0, xs=0.01, xs_dot=0.0, xs_ddot=0.0, PL=2e6, xsp=1e-5, xm=0.02, xm_dot=0.0, Fh=0.4,
        Fl=1250.0, k_s=K_S,
    )  # fmt: skip
    base.update(kw)
    return RigMeasurement(**base)


def test_displacement_law_values_and_sqrt_side():
    c = FreeMotionController()
    g = c.gains
    m = _meas()
    u, f_m = c.control(m)
    bracket = -g.K_p1 * (0.01 - 0.02) - g.K_p2 * 2e6
    assert u == pytest.approx(bracket * math.sqrt(P.supply_pressure - 2e6))  # (5.42), x_sp > 0
    assert f_m == pytest.approx(g.K_p3 * (0.01 - 0.02) + g.K_p4 * 2e6)  # (5.43)
    u_neg, _ = c.control(_meas(xsp=-1e-5))
    assert u_neg == pytest.approx(bracket * math.sqrt(P.supply_pressure + 2e6))
    u_zero, _ = c.control(_meas(xsp=0.0))  # sgn(0) = 0
    assert u_zero == pytest.approx(bracket * math.sqrt(P.supply_pressure))
    # the root is guarded: P_L above P_s on the loaded side gives u = 0, not a NaN
    assert c.control(_meas(PL=2e7))[0] == 0.0


def test_force_mode_law_values():
    c = ForceModeController()
    g = c.gains
    m = _meas(xs_dot=0.01, xs_ddot=0.5, xm_dot=0.02)
    u, f_m = c.control(m)
    ref_p = K_S * 0.4 / (g.alpha * P.piston_area * P.arm_stiffness)
    assert u == pytest.approx(-g.k_p * (2e6 - ref_p) * math.sqrt(P.supply_pressure - 2e6))
    mm, tau, kd = P.master_mass, P.valve_time_constant, P.master_damping
    expected = (
        P.arm_stiffness * 1250.0 / (g.K_ps * K_S)
        - (g.K_ps * mm / tau - kd) * 0.02
        + mm / tau * 0.01
        + mm / g.K_ps * 0.5
        - 0.4
    )
    assert f_m == pytest.approx(expected)  # (5.2)
    # no stiffness estimate yet: the F_l/k_s term is dropped instead of dividing by zero
    _, f_m0 = c.control(_meas(k_s=0.0, Fl=0.0))
    assert math.isfinite(f_m0)


def test_force_mode_equilibrium_forces():
    """At (5.13): u = 0 and F_m = -K_fs F_l (5.35)-(5.39)."""
    c = ForceModeController()
    x = equilibrium_vector(c.equilibrium(F_H, K_S))
    u, f_m = c.control_from_state(x, F_H, K_S)
    assert u == pytest.approx(0.0, abs=1e-12)
    assert f_m == pytest.approx(-c.gains.K_fs * K_S * x[0])


def test_force_mode_closed_loop_is_5_5():
    """With (5.1)/(5.2), the master-slave errors obey ė6 = -(K_ps/τ) e6 - (k_h/m_m) e5 (5.5)."""
    g = ForceModeGains(K_ps=1.5)
    c = ForceModeController(g)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = list(rng.normal(size=6) * SCALES)
        xd = closed_loop_dynamics(c, x, F_H, K_S)
        z = plant_to_force_state(x, g.K_ps)
        e6_dot = g.K_ps * xd[5] - xd[1]
        expected = -g.K_ps / P.valve_time_constant * z[5] - P.arm_stiffness / P.master_mass * z[4]
        assert e6_dot == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_compact_dynamics_3_13():
    x = [0.01, 0.1, 2e6, 1e-5, 0.02, -0.05]
    d = compact_dynamics(x, 0.3, -0.1, 0.4, P, K_S)
    a = P.piston_area
    assert d[0] == 0.1
    assert d[1] == pytest.approx((a * 2e6 - P.viscous_damping * 0.1 - K_S * 0.01) / P.piston_mass)
    q = P.orifice_gain * 1e-5 * math.sqrt(P.supply_pressure - 2e6)
    assert d[2] == pytest.approx((-a * 0.1 + q) / P.compliance)
    assert d[3] == pytest.approx((-1e-5 + P.spool_gain * 0.3) / P.valve_time_constant)
    assert d[5] == pytest.approx((0.4 - 0.1 - 2.0 * -0.05 - 10.0 * 0.02) / P.master_mass)
    assert valve_sqrt(-1e-5, 2e6, P) == pytest.approx(math.sqrt(P.supply_pressure + 2e6))
    assert valve_sqrt(1e-5, 3e7, P) == 0.0  # guarded


# ---------------------------------------------------------------- closed-loop runs


def _run(ctrl, x0, k_s, t_end=10.0):
    sol = solve_ivp(
        lambda t, x: closed_loop_dynamics(ctrl, x, F_H, k_s),
        (0.0, t_end),
        list(x0),
        method="Radau",
        rtol=1e-9,
        atol=1e-11 * SCALES,
    )
    assert sol.success, sol.message
    return sol.y[:, -1]


def _assert_at_equilibrium(x, eq):
    # nonzero states within 0.5 %; zero states within 0.5 % of a tenth of their typical scale
    # (5e-5 m/s, 500 Pa, 5e-8 m): the force mode's slow master pole (-0.56 1/s) leaves
    # x_m_dot ~ 1e-5 m/s after 10 s
    for i, (xi, ei) in enumerate(zip(x, eq, strict=True)):
        ref = abs(ei) if ei != 0.0 else 0.1 * SCALES[i]
        assert abs(xi - ei) <= 5e-3 * ref, (i, xi, ei)


def test_force_mode_reaches_5_41_from_5_40():
    c = ForceModeController()
    x0 = force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, c.gains.K_ps)
    _assert_at_equilibrium(_run(c, x0, K_S), equilibrium_vector(c.equilibrium(F_H, K_S)))


def test_free_mode_reaches_5_99_from_zero():
    c = FreeMotionController()
    _assert_at_equilibrium(_run(c, ZERO_INITIAL_STATE, 0.0), [0.04, 0, 0, 0, 0.04, 0])


@pytest.mark.parametrize("k_s", [0.0, K_S])
def test_combined_mode_reaches_5_112_from_zero(k_s):
    c = CombinedController()
    eq = equilibrium_vector(c.equilibrium(F_H, k_s))
    _assert_at_equilibrium(_run(c, ZERO_INITIAL_STATE, k_s), eq)
