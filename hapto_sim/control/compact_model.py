"""Compact state-space model (3.13) of the 1-DOF rig, without friction, as a pure function.

This is the plant the thesis uses for the Lyapunov designs of Chapter 5 ((5.4), (5.44), (5.102)
are all (3.13) with F_fr = 0). It is used for linearisation and by the controller tests; the
MuJoCo rig is the full-order plant.

State (3.12): ``x = [x_s, ẋ_s, P_L, x_sp, x_m, ẋ_m]`` in [m, m/s, Pa, m, m, m/s].

The load-flow square root uses ``P_s - P_r``: for a matched, symmetric, critically centred valve
(3.2)–(3.3) with ``Q_1 = Q_2`` this is the exact form of (3.10); with the thesis' ``P_r = 0``
(Table 3.1 default) it is (3.13) verbatim.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hapto_sim.control.rig_params import RigParams
from hapto_sim.hydraulics.valve import sgn


def valve_sqrt(x_sp: float, p_load: float, params: RigParams, side: float | None = None) -> float:
    """Square-root factor ``sqrt(P_s - sgn(x_sp) P_L)`` of (3.10)/(3.13), guarded at zero.

    Args:
        x_sp: Spool position [m]; only its sign is used.
        p_load: Load pressure P_L [Pa].
        params: Plant parameters (P_s - P_r is used as the supply pressure).
        side: Override of ``sgn(x_sp)`` (+1 or -1), for evaluating one side of the switching
            surface x_sp = 0 as in the Filippov limits (5.9)/(5.10). ``None`` uses sgn(x_sp).

    Returns:
        ``sqrt(max(P_s - P_r - s·P_L, 0))`` [Pa^0.5].
    """
    s = sgn(x_sp) if side is None else side
    arg = params.supply_pressure - params.tank_pressure - s * p_load
    return math.sqrt(arg) if arg > 0.0 else 0.0


def compact_dynamics(
    x: Sequence[float],
    u: float,
    F_m: float,
    F_h: float,
    params: RigParams,
    k_s: float,
    side: float | None = None,
) -> list[float]:
    """Right-hand side of (3.13) with F_fr = 0.

    Equations (3.13)::

        ẋ1 = x2
        ẋ2 = (A x3 - d x2 - k_s x1) / m_s
        ẋ3 = (-A x2 + (c_d/sqrt(ρ)) w x4 sqrt(P_s - sgn(x4) x3)) / C
        ẋ4 = -x4/τ + (k_sp/τ) u
        ẋ5 = x6
        ẋ6 = (F_h + F_m - k_d x6 - k_h x5) / m_m

    Args:
        x: Plant state (3.12) ``[x_s, ẋ_s, P_L, x_sp, x_m, ẋ_m]`` [m, m/s, Pa, m, m, m/s].
        u: Servovalve voltage [V].
        F_m: Force of the haptic device on the operator's hand [N].
        F_h: Operator force [N].
        params: Plant parameters (Table 3.1); ``params.env_stiffness`` is NOT used.
        k_s: Environment stiffness of the plant (3.8) [N/m]; 0 for free motion.
        side: Force ``sgn(x_sp)`` to +1 or -1 in the square root (one side of the switching
            surface); ``None`` uses the actual sign.

    Returns:
        The time derivative of the state, a list of 6 floats.
    """
    x1, x2, x3, x4, x5, x6 = x
    p = params
    root = valve_sqrt(x4, x3, p, side)
    return [
        x2,
        (p.piston_area * x3 - p.viscous_damping * x2 - k_s * x1) / p.piston_mass,
        (-p.piston_area * x2 + p.orifice_gain * x4 * root) / p.compliance,
        (-x4 + p.spool_gain * u) / p.valve_time_constant,
        x6,
        (F_h + F_m - p.master_damping * x6 - p.arm_stiffness * x5) / p.master_mass,
    ]


def piston_acceleration(x: Sequence[float], params: RigParams, k_s: float) -> float:
    """ẍ_s from the second line of (3.13) with F_fr = 0 [m/s²].

    Args:
        x: Plant state (3.12).
        params: Plant parameters.
        k_s: Environment stiffness of the plant [N/m].

    Returns:
        ``(A P_L - d ẋ_s - k_s x_s) / m_s`` [m/s²].
    """
    return (
        params.piston_area * x[2] - params.viscous_damping * x[1] - k_s * x[0]
    ) / params.piston_mass
