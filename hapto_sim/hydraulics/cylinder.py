"""Actuator chambers: continuity (3.5)/(3.6) and the piston force balance (3.7).

Works for the symmetric cylinder of the rig, single-rod cylinders (area_a ≠ area_b) and rotary
actuators (areas read as displacements [m³/rad], forces as torques). Pure float functions.
"""

from __future__ import annotations

from hapto_sim.hydraulics.params import ActuatorParams

#: Smallest chamber volume as a fraction of its line volume: keeps (3.5)/(3.6) finite when the
#: piston is driven past the end of its stroke (MuJoCo joint limits are soft).
_MIN_VOLUME_FRACTION = 0.05


def piston_position(actuator_length: float, act: ActuatorParams) -> float:
    """Piston position y = actuator_length − origin, clamped to [0, L] [m] or [rad]."""
    y = actuator_length - act.origin
    return 0.0 if y < 0.0 else (act.stroke if y > act.stroke else y)


def chamber_volumes(y: float, act: ActuatorParams) -> tuple[float, float]:
    """Chamber volumes of (3.5)/(3.6) [m³]: V1 = A1·y + V̄1 and V2 = A2·(L − y) + V̄2."""
    v1 = act.area_a * y + act.line_volume_a
    v2 = act.area_b * (act.stroke - y) + act.line_volume_b
    return (
        max(v1, _MIN_VOLUME_FRACTION * act.line_volume_a),
        max(v2, _MIN_VOLUME_FRACTION * act.line_volume_b),
    )


def pressure_derivatives(
    q1: float, q2: float, y: float, velocity: float, act: ActuatorParams
) -> tuple[float, float]:
    """Chamber continuity (3.5), (3.6) [Pa/s]:
    Ṗ1 = β/(A1·y + V̄1)·(Q1 − A1·ẏ) and Ṗ2 = β/(A2·(L − y) + V̄2)·(−Q2 + A2·ẏ)."""
    v1, v2 = chamber_volumes(y, act)
    beta = act.bulk_modulus
    return (
        beta / v1 * (q1 - act.area_a * velocity),
        beta / v2 * (-q2 + act.area_b * velocity),
    )


def piston_force(p1: float, p2: float, act: ActuatorParams) -> float:
    """Hydraulic force A1·P1 − A2·P2 [N] (or torque [N·m]); A·P_L, the left side of (3.7), for the
    symmetric cylinder."""
    return act.area_a * p1 - act.area_b * p2


def piston_acceleration(
    force: float, velocity: float, load_force: float, friction: float, mass: float, damping: float
) -> float:
    """Force balance (3.7) solved for ẍ_s [m/s²]: m_s·ẍ_s = A·P_L − d·ẋ_s − F_l − F_fr."""
    return (force - damping * velocity - load_force - friction) / mass


def holding_pressures(force: float, act: ActuatorParams) -> tuple[float, float]:
    """Chamber pressures (P1, P2) [Pa] that produce ``force`` with P1 + P2 = P_s + P_r.

    P1 + P2 = P_s + P_r is where a matched, symmetric valve at null leaves a symmetric cylinder;
    it is a natural choice of the one free pressure for any actuator locked by a closed valve.
    The result is clamped to the supply's pressure bounds.
    """
    s = act.supply
    total = s.supply_pressure + s.tank_pressure
    p1 = (force + act.area_b * total) / (act.area_a + act.area_b)
    p1 = min(max(p1, s.p_min), s.p_max)
    p2 = min(max(total - p1, s.p_min), s.p_max)
    return p1, p2
