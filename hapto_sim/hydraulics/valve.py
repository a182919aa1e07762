"""Servovalve: spool lag (3.11) and orifice flows (3.2)–(3.4), (3.10).

All functions are pure, take floats and return floats, and are bounded for every finite input:
the square roots only ever see a non-negative argument (flow through an orifice follows the sign
of the pressure drop across it, so a chamber above supply pressure pushes oil back into the
supply line instead of taking the square root of a negative number).
"""

from __future__ import annotations

import math

from hapto_sim.hydraulics.params import SupplyParams, ValveParams

#: Pressure drop below which the orifice flow is blended into a linear (laminar) law [Pa].
#: sign(Δp)·sqrt(|Δp|) has an infinite slope at Δp = 0, which would make the chamber pressure
#: equations infinitely stiff; Δp/(Δp² + δ²)^¼ equals it to 0.3 % once |Δp| > 10·δ.
LAMINAR_PRESSURE = 5.0e4


def sgn(x: float) -> float:
    """The sign function (3.4): +1, 0 or −1."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def saturate(value: float, limit: float) -> float:
    """Clamp ``value`` to [−limit, limit]; NaN maps to 0 (a valve with no valid command closes)."""
    if value != value:  # NaN
        return 0.0
    return limit if value > limit else (-limit if value < -limit else value)


def spool_derivative(x_sp: float, u: float, valve: ValveParams) -> float:
    """Spool lag (3.11): ẋ_sp = −x_sp/τ + (k_sp/τ)·u, with u saturated to ±max_voltage [m/s]."""
    u = saturate(u, valve.max_voltage)
    return (-x_sp + valve.spool_gain * u) / valve.time_constant


def spool_step(x_sp: float, u: float, dt: float, valve: ValveParams) -> float:
    """Spool position after ``dt`` [s] of (3.11) with ``u`` [V] held: the exact exponential
    solution, then clamped to the spool travel [m]."""
    target = valve.spool_gain * saturate(u, valve.max_voltage)
    x_new = target + (x_sp - target) * math.exp(-dt / valve.time_constant)
    return saturate(x_new, valve.spool_travel_limit)


def spool_step_second_order(
    x_sp: float, v_sp: float, u: float, dt: float, valve: ValveParams
) -> tuple[float, float]:
    """Spool position and velocity after ``dt`` [s] of the second-order spool
    ẍ_sp = ω_v²·(k_sp·u − x_sp) − 2ζ_v·ω_v·ẋ_sp with ``u`` [V] held (thesis Section 6.2): the
    exact underdamped solution, then clamped to the spool travel (the velocity is zeroed at the
    stop). Returns (x_sp' [m], ẋ_sp' [m/s])."""
    w = valve.natural_frequency
    zeta = valve.damping_ratio
    target = valve.spool_gain * saturate(u, valve.max_voltage)
    sigma = zeta * w  # type: ignore[operator]
    wd = w * math.sqrt(1.0 - zeta * zeta)  # type: ignore[operator]
    e0 = x_sp - target
    decay = math.exp(-sigma * dt)
    c = math.cos(wd * dt)
    s = math.sin(wd * dt)
    e = decay * (e0 * c + (v_sp + sigma * e0) / wd * s)
    v = decay * (v_sp * c - (w * w * e0 + sigma * v_sp) / wd * s)  # type: ignore[operator]
    x_new = target + e
    limit = valve.spool_travel_limit
    if x_new > limit or x_new < -limit:
        return saturate(x_new, limit), 0.0
    return x_new, v


def spool_acceleration(x_sp: float, v_sp: float, u: float, valve: ValveParams) -> float:
    """ẍ_sp of the second-order spool [m/s²]: ω_v²·(k_sp·u − x_sp) − 2ζ_v·ω_v·ẋ_sp."""
    w = valve.natural_frequency
    target = valve.spool_gain * saturate(u, valve.max_voltage)
    return w * w * (target - x_sp) - 2.0 * valve.damping_ratio * w * v_sp  # type: ignore[operator]


def port_opening(x_sp: float, valve: ValveParams) -> float:
    """Effective port opening [m]: the spool travel beyond the overlap (flow dead-band), signed."""
    x = saturate(x_sp, valve.spool_travel_limit)
    if valve.overlap == 0.0:
        return x
    excess = abs(x) - valve.overlap
    return math.copysign(excess, x) if excess > 0.0 else 0.0


def orifice_root(dp: float) -> float:
    """sign(Δp)·sqrt(|Δp|) [Pa^½], blended to linear below :data:`LAMINAR_PRESSURE`."""
    return dp / math.sqrt(math.sqrt(dp * dp + LAMINAR_PRESSURE * LAMINAR_PRESSURE))


def orifice_root_slope(dp: float) -> float:
    """d/dΔp of :func:`orifice_root` [Pa^-½]; finite everywhere, largest at Δp = 0."""
    s = dp * dp + LAMINAR_PRESSURE * LAMINAR_PRESSURE
    return (0.5 * dp * dp + LAMINAR_PRESSURE * LAMINAR_PRESSURE) / (s * math.sqrt(math.sqrt(s)))


def chamber_pressure_drops(
    x_open: float, p1: float, p2: float, supply: SupplyParams
) -> tuple[float, float]:
    """Pressure drops driving Q1 and Q2 in (3.2)/(3.3) [Pa].

    For x_sp > 0 chamber 1 is fed from supply (Δp1 = P_s − P1) and chamber 2 drains to tank
    (Δp2 = P2 − P_r); for x_sp < 0 the roles swap (Δp1 = P1 − P_r, Δp2 = P_s − P2). This is
    (3.2)/(3.3) written out: (P_s − P_r)/2 + sgn(x_sp)((P_s + P_r)/2 − P1) and likewise for P2.
    """
    ps, pr = supply.supply_pressure, supply.tank_pressure
    if x_open >= 0.0:
        return ps - p1, p2 - pr
    return p1 - pr, ps - p2


def valve_flows(
    x_sp: float, p1: float, p2: float, supply: SupplyParams, valve: ValveParams
) -> tuple[float, float]:
    """Valve flows (3.2), (3.3): Q1 into chamber 1 and Q2 out of chamber 2 [m³/s].

    Q_i = K_v·w·x_sp·sqrt(Δp_i) with K_v = c_d·sqrt(2/ρ) (:attr:`ValveParams.flow_gain`), where
    the root follows the sign of Δp_i (reverse flow when a chamber exceeds supply or falls below
    tank) and is blended to laminar flow near Δp = 0 (:func:`orifice_root`).
    """
    x = port_opening(x_sp, valve)
    if x == 0.0:
        return 0.0, 0.0
    dp1, dp2 = chamber_pressure_drops(x, p1, p2, supply)
    kx = valve.flow_gain * valve.area_gradient * abs(x)
    sign = 1.0 if x > 0.0 else -1.0
    return sign * kx * orifice_root(dp1), sign * kx * orifice_root(dp2)


def load_flow(x_sp: float, p_load: float, supply: SupplyParams, valve: ValveParams) -> float:
    """Load flow of the compact form (3.10): Q_L = (c_d/sqrt(ρ))·w·x_sp·sqrt(P_s − sgn(x_sp)·P_L)
    [m³/s], with the root argument clamped at 0 (no flow once |P_L| reaches P_s against the
    spool)."""
    x = port_opening(x_sp, valve)
    arg = supply.supply_pressure - supply.tank_pressure - sgn(x) * p_load
    gain = valve.discharge_coefficient * valve.area_gradient / math.sqrt(valve.fluid_density)
    return gain * x * math.sqrt(arg if arg > 0.0 else 0.0)
