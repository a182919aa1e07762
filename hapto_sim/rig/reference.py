"""An independent high-accuracy integration of the rig, for checking the MuJoCo simulation.

The plant is the chamber-level model (3.1)–(3.8), (3.11) with the valve flows (3.2)/(3.3), the
same equations and parameters the MuJoCo rig uses, but with the mechanics written out by hand
and integrated by scipy (Radau, implicit, order 5, by default; DOP853 or LSODA on request) at tight
tolerances. The control law is evaluated continuously, or, with ``hold``, once per control
period and held over it (the zero-order hold the simulation applies), so that a comparison
measures integration error alone. Frictionless: (3.9)'s stick state is not part of this model.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hapto_sim.hydraulics.cylinder import piston_acceleration, piston_position
from hapto_sim.hydraulics.step import actuator_derivatives
from hapto_sim.rig.sim import RigConfig

#: A control law: (t, plant state (3.12), ẍ_s, F_l) → (u [V], F_m [N]).
ControlLaw = Callable[[float, tuple[float, ...], float, float], tuple[float, float]]


def simulate_reference(
    config: RigConfig,
    law: ControlLaw,
    operator_force: Callable[[float], float],
    x0: tuple[float, ...],
    duration: float,
    *,
    sample_times: np.ndarray | None = None,
    rtol: float = 1e-9,
    atol: float | None = None,
    method: str = "Radau",
    hold: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the closed loop; returns (t, states) with states of shape (len(t), 6) in the
    layout of (3.12).

    Args:
        config: Rig parameters (friction is ignored).
        law: The controller.
        operator_force: F_h(t) [N].
        x0: Initial plant state (3.12).
        duration: Simulated time [s].
        sample_times: Output times [s]; default every 1 ms.
        rtol: Relative tolerance of the solver.
        atol: Absolute tolerances; default scaled per state.
        method: A ``scipy.integrate.solve_ivp`` method ("Radau", "DOP853", "LSODA", ...).
        hold: Control period [s]: evaluate ``law`` at t = k·hold on the state there and hold
            (u, F_m) until the next period, as the simulation does. None: continuous.
    """
    from scipy.integrate import solve_ivp

    p = config.params
    act = config.cylinder()
    mid = p.supply_pressure + p.tank_pressure

    held: list[tuple[float, float] | None] = [None]

    def control(t: float, z: list[float]) -> tuple[float, float, float]:
        xs, xs_dot, p1, p2, xsp, xm, xm_dot = z
        fl = config.load_force(xs)
        force = act.area_a * p1 - act.area_b * p2
        xs_ddot = piston_acceleration(force, xs_dot, fl, 0.0, p.piston_mass, p.viscous_damping)
        if held[0] is not None:
            return (*held[0], xs_ddot)
        state = (xs, xs_dot, p1 - p2, xsp, xm, xm_dot)
        u, f_m = law(t, state, xs_ddot, fl)
        return u, f_m, xs_ddot

    def rhs(t: float, z: np.ndarray) -> list[float]:
        xs, xs_dot, p1, p2, xsp, xm, xm_dot = values = z.tolist()
        u, f_m, xs_ddot = control(t, values)
        y = piston_position(xs, act)
        dxsp, dp1, dp2, *_ = actuator_derivatives(xsp, p1, p2, u, y, xs_dot, act)
        f_h = operator_force(t)
        xm_ddot = (f_h + f_m - p.master_damping * xm_dot - p.arm_stiffness * xm) / p.master_mass
        return [xs_dot, xs_ddot, dp1, dp2, dxsp, xm_dot, xm_ddot]

    xs, xs_dot, pl, xsp, xm, xm_dot = (float(v) for v in x0)
    z0 = [xs, xs_dot, 0.5 * (mid + pl), 0.5 * (mid - pl), xsp, xm, xm_dot]
    if sample_times is None:
        sample_times = np.arange(0.0, duration + 5e-4, 1e-3)
    if atol is None:
        atol_arr = np.array([1e-9, 1e-8, 1.0, 1e-11, 1e-9, 1e-8, 1e-3])
    else:
        atol_arr = np.full(7, atol)
    end = float(sample_times[-1])
    if hold is None:
        sol = solve_ivp(
            rhs, (0.0, end), z0, method=method, t_eval=sample_times, rtol=rtol, atol=atol_arr
        )
        if not sol.success:
            raise RuntimeError(f"reference integration failed: {sol.message}")
        z = sol.y.T
        t_out = sol.t
    else:
        z, t_out = _held(rhs, control, held, z0, sample_times, hold, method, rtol, atol_arr)
    states = np.column_stack([z[:, 0], z[:, 1], z[:, 2] - z[:, 3], z[:, 4], z[:, 5], z[:, 6]])
    return t_out, states


def _held(rhs, control, held, z0, sample_times, hold, method, rtol, atol):  # type: ignore[no-untyped-def]
    """Integrate period by period with the law held (see :func:`simulate_reference`)."""
    from scipy.integrate import solve_ivp

    end = float(sample_times[-1])
    n = int(round(end / hold))
    z = np.asarray(z0, dtype=float)
    out = np.empty((len(sample_times), len(z0)))
    filled = 0
    while filled < len(sample_times) and sample_times[filled] <= 0.0:
        out[filled] = z
        filled += 1
    for k in range(n):
        t0, t1 = k * hold, (k + 1) * hold
        held[0] = None
        u, f_m, _ = control(t0, z.tolist())
        held[0] = (u, f_m)
        inside = sample_times[filled:]
        inside = inside[inside <= t1 + 1e-12]
        sol = solve_ivp(
            rhs, (t0, t1), z, method=method, rtol=rtol, atol=atol, dense_output=len(inside) > 0
        )
        if not sol.success:
            raise RuntimeError(f"reference integration failed at t = {t0:.6g} s: {sol.message}")
        for t in inside:
            out[filled] = sol.sol(t)
            filled += 1
        z = sol.y[:, -1]
    held[0] = None
    return out[:filled], np.asarray(sample_times[:filled])
