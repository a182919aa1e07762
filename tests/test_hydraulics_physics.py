"""Pure hydraulic functions: (3.2)–(3.11), bounded for every input."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.hydraulics import ActuatorParams, FrictionParams, SupplyParams, ValveParams
from hapto_sim.hydraulics.cylinder import (
    chamber_volumes,
    holding_pressures,
    piston_force,
    pressure_derivatives,
)
from hapto_sim.hydraulics.friction import (
    bristle_rate,
    bristle_step,
    sliding_friction,
    stribeck_curve,
    tustin_friction,
)
from hapto_sim.hydraulics.params import rig_cylinder
from hapto_sim.hydraulics.step import actuator_derivatives, actuator_step
from hapto_sim.hydraulics.valve import (
    LAMINAR_PRESSURE,
    load_flow,
    orifice_root,
    orifice_root_slope,
    port_opening,
    spool_step,
    spool_step_second_order,
    valve_flows,
)

RIG = rig_cylinder()
SINGLE_ROD = ActuatorParams(
    area_a=math.pi * 0.04**2,
    area_b=math.pi * (0.04**2 - 0.0225**2),
    stroke=0.4,
    line_volume_a=1e-4,
    line_volume_b=1e-4,
    bulk_modulus=1.0e9,
    origin=0.6,
    supply=SupplyParams(supply_pressure=21e6),
)
ANY = st.floats(allow_nan=True, allow_infinity=False, width=64)
PRESSURE = st.floats(-5e7, 5e7)


def test_rig_cylinder_matches_table_3_1_compliance() -> None:
    assert RIG.compliance == pytest.approx(2e-13, rel=1e-12)
    v1, v2 = chamber_volumes(RIG.stroke / 2, RIG)
    # (3.10): C = V_t/(4β) with the actuator centred, i.e. 1/C = β(1/V1 + 1/V2).
    assert 1.0 / (RIG.bulk_modulus * (1 / v1 + 1 / v2)) == pytest.approx(2e-13, rel=1e-12)


@pytest.mark.parametrize(
    ("cls", "kwargs"),
    [
        (SupplyParams, {"supply_pressure": -1.0}),
        (SupplyParams, {"supply_pressure": float("nan")}),
        (SupplyParams, {"tank_pressure": 20e6}),
        (ValveParams, {"time_constant": 0.0}),
        (ValveParams, {"spool_gain": float("inf")}),
        (FrictionParams, {"static": 100.0, "coulomb": 200.0}),
        (ActuatorParams, {"area_a": -1e-4}),
        (ActuatorParams, {"bulk_modulus": 0.0}),
    ],
)
def test_invalid_parameters_are_rejected(cls: type, kwargs: dict[str, float]) -> None:
    with pytest.raises(InvalidParameter, match=next(iter(kwargs))):
        cls(**kwargs)


def test_compliance_too_small_for_stroke_is_rejected() -> None:
    with pytest.raises(InvalidParameter, match="line volumes"):
        rig_cylinder(compliance=1e-15)


def test_valve_flows_reduce_to_load_flow_for_symmetric_pressures() -> None:
    """(3.2)/(3.3) with P1 + P2 = P_s give Q1 = Q2 = Q_L of (3.10)."""
    ps = RIG.supply.supply_pressure
    for x_sp in (2e-5, -1.3e-4):
        for p_load in (-6e6, 0.0, 3.95e6, 9e6):
            p1, p2 = 0.5 * (ps + p_load), 0.5 * (ps - p_load)
            q1, q2 = valve_flows(x_sp, p1, p2, RIG.supply, RIG.valve)
            ql = load_flow(x_sp, p_load, RIG.supply, RIG.valve)
            assert q1 == pytest.approx(q2, rel=1e-12)
            drop = ps - math.copysign(1.0, x_sp) * p_load
            # Away from the laminar blend the two forms agree.
            assert q1 == pytest.approx(ql, rel=1e-3 if drop > 20 * LAMINAR_PRESSURE else 0.1)


def test_flow_direction_follows_spool_and_pressure_drop() -> None:
    s, v = RIG.supply, RIG.valve
    q1, q2 = valve_flows(1e-4, 5e6, 5e6, s, v)
    assert q1 > 0 and q2 > 0  # supply → chamber 1, chamber 2 → tank
    q1, q2 = valve_flows(-1e-4, 5e6, 5e6, s, v)
    assert q1 < 0 and q2 < 0
    # A chamber above supply pressure pushes oil back into the supply (no sqrt of a negative).
    q1, _ = valve_flows(1e-4, 25e6, 5e6, s, v)
    assert q1 < 0
    assert valve_flows(0.0, 3e6, 9e6, s, v) == (0.0, 0.0)


def test_orifice_root_and_slope() -> None:
    for dp in (-1e7, -2e5, 0.0, 3e3, 1e6):
        h = max(abs(dp) * 1e-6, 1.0)
        fd = (orifice_root(dp + h) - orifice_root(dp - h)) / (2 * h)
        assert orifice_root_slope(dp) == pytest.approx(fd, rel=1e-5)
        assert orifice_root_slope(dp) > 0
    assert orifice_root(1e7) == pytest.approx(math.sqrt(1e7), rel=1e-4)


def test_overlap_is_a_dead_band() -> None:
    v = ValveParams(overlap=2e-5)
    assert port_opening(1.5e-5, v) == 0.0
    assert port_opening(-1.5e-5, v) == 0.0
    assert port_opening(5e-5, v) == pytest.approx(3e-5)
    assert valve_flows(1.9e-5, 5e6, 5e6, RIG.supply, v) == (0.0, 0.0)


@given(x_sp=ANY, u=ANY, dt=st.floats(1e-5, 0.1))
def test_spool_step_is_saturated_and_exact(x_sp: float, u: float, dt: float) -> None:
    v = RIG.valve
    x = spool_step(x_sp if math.isfinite(x_sp) else 0.0, u, dt, v)
    assert math.isfinite(x)
    assert abs(x) <= v.spool_travel_limit
    if math.isfinite(u) and abs(u) <= 10 and abs(x_sp) <= v.spool_travel_limit:
        target = v.spool_gain * u
        assert x == pytest.approx(target + (x_sp - target) * math.exp(-dt / v.time_constant))


@settings(max_examples=300)
@given(
    x_sp=st.floats(-1e-3, 1e-3),
    p1=PRESSURE,
    p2=PRESSURE,
    u=ANY,
    y=st.floats(-1.0, 1.0),
    vel=st.floats(-5.0, 5.0),
    dt=st.floats(1e-5, 5e-3),
    single_rod=st.booleans(),
)
def test_actuator_step_is_bounded(
    x_sp: float, p1: float, p2: float, u: float, y: float, vel: float, dt: float, single_rod: bool
) -> None:
    act = SINGLE_ROD if single_rod else RIG
    x_n, p1_n, p2_n, f, z_n, vs_n = actuator_step(x_sp, p1, p2, u, y, vel, dt, act)
    assert z_n == vs_n == 0.0  # frictionless, first-order valve
    for value in (x_n, p1_n, p2_n, f):
        assert math.isfinite(value)
    assert abs(x_n) <= act.valve.spool_travel_limit
    for p in (p1_n, p2_n):
        assert act.supply.p_min <= p <= act.supply.p_max
    assert f == pytest.approx(piston_force(p1_n, p2_n, act))


def test_actuator_step_converges_to_the_derivatives() -> None:
    """For small dt the step is a first-order integrator of (3.11), (3.5), (3.6)."""
    state = (5e-5, 9e6, 6e6)
    d = actuator_derivatives(*state, 4.0, 0.1, 0.02, SINGLE_ROD)
    for dt in (1e-6, 1e-7):
        new = actuator_step(*state, 4.0, 0.1, 0.02, dt, SINGLE_ROD)
        for k in range(3):
            assert (new[k] - state[k]) / dt == pytest.approx(d[k], rel=2e-2)


def test_closed_valve_traps_oil() -> None:
    """x_sp = 0, piston at rest: pressures do not change (hydraulic lock)."""
    x, p1, p2, *_ = actuator_step(0.0, 12e6, 3e6, 0.0, 0.1, 0.0, 1e-3, SINGLE_ROD)
    assert (x, p1, p2) == (0.0, 12e6, 3e6)
    # Pushing the piston in compresses chamber 1 and expands chamber 2.
    dp1, dp2 = pressure_derivatives(0.0, 0.0, 0.1, -0.01, SINGLE_ROD)
    assert dp1 > 0 > dp2


def test_holding_pressures_produce_the_force() -> None:
    for force in (-2e4, 0.0, 1.5e4):
        p1, p2 = holding_pressures(force, SINGLE_ROD)
        assert piston_force(p1, p2, SINGLE_ROD) == pytest.approx(force, rel=1e-9, abs=1e-6)
        assert p1 + p2 == pytest.approx(SINGLE_ROD.supply.supply_pressure)


FRICTION = FrictionParams(coulomb=500.0, static=1000.0, stribeck_velocity=0.005)


def test_tustin_friction_3_9() -> None:
    # At rest: opposes the net force up to the breakaway force F_S.
    assert tustin_friction(0.0, 300.0, FRICTION) == 300.0
    assert tustin_friction(0.0, -5000.0, FRICTION) == -1000.0
    # Sliding: F_S just after breakaway, falling to F_C.
    assert tustin_friction(1e-5, 0.0, FRICTION) == pytest.approx(1000.0, rel=1e-5)
    assert tustin_friction(-0.1, 0.0, FRICTION) == pytest.approx(-500.0)
    assert sliding_friction(0.005, FRICTION) == pytest.approx(500 + 500 / math.e)


STUCK = FRICTION.resolved(mass=12.3, dt=1e-3)


def test_resolved_stick_parameters() -> None:
    """σ0 = m·(0.4/dt)², σ1 = 2·0.7·sqrt(σ0·m); explicit values are kept; frictionless stays."""
    assert STUCK.stick_stiffness == pytest.approx(12.3 * 400.0**2)
    assert STUCK.stick_damping == pytest.approx(1.4 * math.sqrt(STUCK.stick_stiffness * 12.3))
    assert FrictionParams().resolved(1.0, 1e-3) == FrictionParams()
    fixed = FrictionParams(static=10.0, stick_stiffness=5.0, stick_damping=1.0)
    assert fixed.resolved(1.0, 1e-3) is fixed
    with pytest.raises(InvalidParameter):
        FrictionParams(static=10.0, stick_stiffness=-1.0)


@given(v=st.floats(-1.0, 1.0), z=st.floats(-1e-3, 1e-3))
def test_bristle_is_bounded_by_the_stribeck_curve(v: float, z: float) -> None:
    """The bristle never exceeds g(ẋ)/σ0, and sliding steadily it gives (3.9) exactly."""
    z_new, force = bristle_step(z, v, 1e-3, STUCK)
    z_max = stribeck_curve(v, STUCK) / STUCK.stick_stiffness
    assert abs(z_new) <= z_max * (1 + 1e-12)
    clamped = abs(z_new) == z_max
    if clamped:
        assert abs(force) == pytest.approx(stribeck_curve(v, STUCK))
    else:
        assert force == pytest.approx(STUCK.stick_stiffness * z_new + STUCK.stick_damping * v)
    if v != 0.0:
        z_steady = math.copysign(z_max, v)
        assert bristle_step(z_steady, v, 1e-3, STUCK)[1] == pytest.approx(
            sliding_friction(v, STUCK), rel=1e-12
        )
        assert bristle_rate(z_steady, v, STUCK) == pytest.approx(0.0, abs=1e-15)


def test_bristle_sticks_then_slips() -> None:
    """Stick: z follows the displacement (F = σ0·z + σ1·ẋ); past F_S/σ0 it slips."""
    z, f = bristle_step(0.0, 1e-4, 1e-3, STUCK)
    assert z == pytest.approx(1e-7)
    assert f == pytest.approx(STUCK.stick_stiffness * 1e-7 + STUCK.stick_damping * 1e-4)
    at_breakaway = STUCK.static / STUCK.stick_stiffness
    z, f = bristle_step(at_breakaway, 1e-4, 1e-3, STUCK)
    assert z < at_breakaway and f == pytest.approx(STUCK.stick_stiffness * z)
    assert bristle_step(0.0, 0.3, 1e-3, FrictionParams()) == (0.0, 0.0)


def test_second_order_spool_is_exact_and_settles() -> None:
    """The second-order spool matches a fine RK4 of ẍ = ω²(k_sp·u − x) − 2ζω·ẋ and settles at
    k_sp·u; the first-order default is unchanged."""
    valve = ValveParams(natural_frequency=2 * math.pi * 80.0, damping_ratio=0.6)
    x, v = 0.0, 0.0
    for _ in range(5):
        x, v = spool_step_second_order(x, v, 3.0, 1e-3, valve)
    # Fine RK4 reference.
    w, zeta, target = valve.natural_frequency, 0.6, valve.spool_gain * 3.0
    xr, vr, h = 0.0, 0.0, 1e-6

    def f(a: float, b: float) -> tuple[float, float]:
        return b, w * w * (target - a) - 2 * zeta * w * b

    for _ in range(5000):
        k1 = f(xr, vr)
        k2 = f(xr + h / 2 * k1[0], vr + h / 2 * k1[1])
        k3 = f(xr + h / 2 * k2[0], vr + h / 2 * k2[1])
        k4 = f(xr + h * k3[0], vr + h * k3[1])
        xr += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        vr += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    assert x == pytest.approx(xr, rel=1e-8)
    assert v == pytest.approx(vr, rel=1e-6)
    for _ in range(200):
        x, v = spool_step_second_order(x, v, 3.0, 1e-3, valve)
    assert x == pytest.approx(target, rel=1e-9)
    # Driven to the stop, it stays within its travel with zero velocity there.
    for _ in range(50):
        x, v = spool_step_second_order(x, v, 1e3, 1e-3, valve)
    assert abs(x) <= valve.spool_travel_limit
    with pytest.raises(InvalidParameter):
        ValveParams(natural_frequency=100.0, damping_ratio=1.2)
    act = rig_cylinder(valve=valve)
    d = actuator_derivatives(1e-5, 9e6, 8e6, 3.0, 0.1, 0.0, act, 0.0, 2e-3)
    assert d[0] == 2e-3  # ẋ_sp is the spool velocity state
