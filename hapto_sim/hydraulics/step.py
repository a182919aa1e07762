"""Time integration of one hydraulic actuator: derivatives, and the semi-implicit step we use.

The state of one actuator is (x_sp, P1, P2, z, ẋ_sp): spool position (3.11), chamber pressures
(3.5)/(3.6), the friction bristle of :mod:`hapto_sim.hydraulics.friction`, and the spool velocity
of the optional second-order valve (0 with the first-order lag). The mechanics (piston position
and velocity) belong to MuJoCo.

Scheme (see docs/hydraulics.md for the measurements behind the choice). Over one time step of
length dt, with the valve input u and the piston velocity ẏ at the start of the step held:

1. the spool follows the exact solution of the linear lag (3.11) (or of the second-order spool),
   then is clamped to its travel;
2. each chamber pressure takes one linearly-implicit (Rosenbrock-Euler) step of (3.5)/(3.6),
   P' = P + dt·f(P)/(1 − dt·∂f/∂P), with the flow evaluated at the mid-step spool position.
   ∂f/∂P ≤ 0 always (more pressure, less inflow), so the step is never larger than an explicit
   Euler step, and it settles on the chamber's flow balance instead of overshooting it when the
   orifice is stiff;
3. the pressures are clamped to the supply's bounds [p_min, p_max];
4. the bristle takes its step (:func:`~hapto_sim.hydraulics.friction.bristle_step`), and the
   actuator force is A1·P1' − A2·P2' − F_fr'.

MuJoCo then applies the *new* force to the mechanics of the same step (``actearly``), which makes
the pressure–velocity and bristle–velocity couplings symplectic-Euler: stable for the hydraulic
and stick resonances whenever ω·dt < 2.
"""

from __future__ import annotations

from hapto_sim.hydraulics.cylinder import chamber_volumes, piston_force, pressure_derivatives
from hapto_sim.hydraulics.friction import bristle_rate, bristle_step
from hapto_sim.hydraulics.params import ActuatorParams
from hapto_sim.hydraulics.valve import (
    chamber_pressure_drops,
    orifice_root_slope,
    port_opening,
    spool_acceleration,
    spool_derivative,
    spool_step,
    spool_step_second_order,
    valve_flows,
)


def clamp_pressure(p: float, act: ActuatorParams) -> float:
    """Clamp a chamber pressure to [p_min, p_max] of the supply [Pa]; NaN maps to p_min."""
    lo, hi = act.supply.p_min, act.supply.p_max
    if not p >= lo:  # also catches NaN
        return lo
    return hi if p > hi else p


def actuator_derivatives(
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    act: ActuatorParams,
    z: float = 0.0,
    v_sp: float = 0.0,
) -> tuple[float, float, float, float, float]:
    """(ẋ_sp, Ṗ1, Ṗ2, ż, ẍ_sp) of (3.11) (or the second-order spool), (3.5), (3.6) with the
    flows (3.2), (3.3), and the bristle rate; ẍ_sp is 0 for the first-order lag."""
    q1, q2 = valve_flows(x_sp, p1, p2, act.supply, act.valve)
    dp1, dp2 = pressure_derivatives(q1, q2, y, velocity, act)
    dz = bristle_rate(z, velocity, act.friction)
    if act.valve.natural_frequency is None:
        return spool_derivative(x_sp, u, act.valve), dp1, dp2, dz, 0.0
    return v_sp, dp1, dp2, dz, spool_acceleration(x_sp, v_sp, u, act.valve)


def actuator_step(
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    dt: float,
    act: ActuatorParams,
    z: float = 0.0,
    v_sp: float = 0.0,
) -> tuple[float, float, float, float, float, float]:
    """Advance one actuator by ``dt`` [s]; returns (x_sp', P1', P2', force', z', ẋ_sp').

    Args:
        x_sp: Spool position [m].
        p1: Chamber 1 pressure [Pa].
        p2: Chamber 2 pressure [Pa].
        u: Valve voltage [V] (saturated here).
        y: Piston position [m] (or [rad]), 0 at full retraction.
        velocity: Piston velocity ẏ [m/s] (or [rad/s]).
        dt: Time step [s].
        act: Actuator parameters (friction resolved: :attr:`FrictionParams.is_resolved`).
        z: Friction bristle [m] (or [rad]).
        v_sp: Spool velocity [m/s] (second-order valve only).
    """
    if act.valve.natural_frequency is None:
        x_new = spool_step(x_sp, u, dt, act.valve)
        v_new = 0.0
    else:
        x_new, v_new = spool_step_second_order(x_sp, v_sp, u, dt, act.valve)
    x_mid = 0.5 * (x_sp + x_new)
    q1, q2 = valve_flows(x_mid, p1, p2, act.supply, act.valve)
    v1, v2 = chamber_volumes(y, act)
    beta = act.bulk_modulus
    f1 = beta / v1 * (q1 - act.area_a * velocity)
    f2 = beta / v2 * (-q2 + act.area_b * velocity)
    # ∂Q1/∂P1 and −∂Q2/∂P2, both ≤ 0: the orifice slope times K_v·w·|x|.
    x_open = port_opening(x_mid, act.valve)
    if x_open != 0.0:
        dp1, dp2 = chamber_pressure_drops(x_open, p1, p2, act.supply)
        kx = act.valve.flow_gain * act.valve.area_gradient * abs(x_open)
        j1 = -beta / v1 * kx * orifice_root_slope(dp1)
        j2 = -beta / v2 * kx * orifice_root_slope(dp2)
    else:
        j1 = j2 = 0.0
    p1_new = clamp_pressure(p1 + dt * f1 / (1.0 - dt * j1), act)
    p2_new = clamp_pressure(p2 + dt * f2 / (1.0 - dt * j2), act)
    z_new, friction = bristle_step(z, velocity, dt, act.friction)
    force = piston_force(p1_new, p2_new, act) - friction
    return x_new, p1_new, p2_new, force, z_new, v_new
