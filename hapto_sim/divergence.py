"""Catching a diverged simulation: MuJoCo's instability warnings and a state sanity bound.

MuJoCo flags a blow-up in ``data.warning`` (``mjWARN_BADQPOS``, ``BADQVEL``, ``BADQACC``,
``BADCTRL``: a NaN, an infinity or a value above 1e10) and, for a bad acceleration, silently
*resets* the state to the model's defaults and carries on. A state can also be finite and still
absurd: a ±0.1 m rig cylinder reporting x_s = 50 m and 5·10⁴ m/s. :class:`DivergenceGuard` checks
both after every control period (:meth:`HydraulicActuators.step
<hapto_sim.hydraulics.adapter.HydraulicActuators.step>` calls it) and raises
:class:`~hapto_sim.exceptions.SimulationDiverged` naming the joint or actuator and the time, so
that no command reports a diverged run as a result.

Sanity bounds per hydraulic actuator (documented in docs/security.md):

- stroke: the transmission length stays within the stroke [origin, origin + L], widened by
  :data:`STROKE_MARGIN` of L on each side;
- speed: |ẏ| ≤ :data:`SPEED_FACTOR` × the valve-limited no-load speed
  Q_max/min(A1, A2), with Q_max = K_v·w·x_sp,max·sqrt(p_max − p_min) of (3.2)/(3.3) [m/s or rad/s];
- pressure: both chamber pressures within the supply's [p_min, p_max], widened by
  :data:`PRESSURE_MARGIN` of the span for rounding (NaN fails every test).

Cost: the warning counters and the bounds are read through memoryviews, a few tens of
nanoseconds per value, so a check costs well under a microsecond per actuator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco

from hapto_sim.exceptions import SimulationDiverged

if TYPE_CHECKING:
    from hapto_sim.hydraulics.params import ActuatorParams

#: MuJoCo warnings that mean the state blew up (the rest are capacity warnings).
DIVERGENCE_WARNINGS: tuple[mujoco.mjtWarning, ...] = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)

#: Allowed excursion beyond either end of an actuator's stroke, as a fraction of the stroke [-].
STROKE_MARGIN: float = 0.1

#: Allowed speed as a multiple of the valve-limited no-load speed [-].
SPEED_FACTOR: float = 10.0

#: Allowed excursion of a chamber pressure beyond [p_min, p_max], as a fraction of the span [-]
#: (the explicit update act += dt·act_dot lands on the clamped pressure only to rounding).
PRESSURE_MARGIN: float = 0.01

_WHAT = {
    mujoco.mjtWarning.mjWARN_BADQPOS: "position",
    mujoco.mjtWarning.mjWARN_BADQVEL: "velocity",
    mujoco.mjtWarning.mjWARN_BADQACC: "acceleration",
    mujoco.mjtWarning.mjWARN_BADCTRL: "control",
}


def no_load_speed(p: ActuatorParams) -> float:
    """Valve-limited no-load speed Q_max/min(A1, A2) of an actuator [m/s] or [rad/s], with
    Q_max = K_v·w·x_sp,max·sqrt(p_max − p_min), the largest flow of (3.2)/(3.3)."""
    v = p.valve
    q_max = (
        v.flow_gain
        * v.area_gradient
        * v.spool_travel_limit
        * math.sqrt(p.supply.p_max - p.supply.p_min)
    )
    return q_max / min(p.area_a, p.area_b)


class DivergenceGuard:
    """Checks one ``MjData`` for divergence; call :meth:`check` after every control period.

    Args:
        model: The model.
        data: The data to watch (the guard keeps views into it).
        actuators: (actuator id, activation address, parameters) of each hydraulic actuator
            whose stroke, speed and pressures are bounded; empty for warnings only.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        actuators: Sequence[tuple[int, int, ActuatorParams]] = (),
    ) -> None:
        self.model = model
        self.data = data
        self._warnings = memoryview(data.warning.number)
        self._codes = tuple(int(w) for w in DIVERGENCE_WARNINGS)
        self._length = memoryview(data.actuator_length)
        self._velocity = memoryview(data.actuator_velocity)
        self._act = memoryview(data.act)
        bounds = []
        for i, a, p in actuators:
            margin = STROKE_MARGIN * p.stroke
            vmax = SPEED_FACTOR * no_load_speed(p)
            lo_p, hi_p = p.supply.p_min, p.supply.p_max
            slack = PRESSURE_MARGIN * (hi_p - lo_p)
            bounds.append(
                (
                    int(i),
                    int(a),
                    p.origin - margin,
                    p.origin + p.stroke + margin,
                    vmax,
                    lo_p - slack,
                    hi_p + slack,
                )
            )
        self._bounds = tuple(bounds)

    @property
    def warning_codes(self) -> tuple[int, ...]:
        """The MuJoCo warnings that count as divergence (:data:`DIVERGENCE_WARNINGS`)."""
        return self._codes

    @property
    def bounds(self) -> tuple[tuple[float, ...], ...]:
        """Per hydraulic actuator: (id, activation address, length low, length high, speed
        limit, pressure low, pressure high) [m or rad, m/s or rad/s, Pa]."""
        return self._bounds

    def check(self) -> None:
        """Raise :class:`SimulationDiverged` if MuJoCo flagged an instability or a hydraulic
        actuator left its sanity bounds."""
        w = self._warnings
        for c in self._codes:
            if w[c]:
                self._raise_warning(c)
        length, velocity, act = self._length, self._velocity, self._act
        for i, a, lo, hi, vmax, pmin, pmax in self._bounds:
            if not (
                lo <= length[i] <= hi
                and -vmax <= velocity[i] <= vmax
                and pmin <= act[a + 1] <= pmax
                and pmin <= act[a + 2] <= pmax
            ):
                self._raise_bound(i, a, lo, hi, vmax, pmin, pmax)

    # -- messages ---------------------------------------------------------------------------
    def _name(self, obj: mujoco.mjtObj, i: int, kind: str) -> str:
        name = mujoco.mj_id2name(self.model, obj, i) if i >= 0 else None
        return f"{kind} {name!r}" if name else f"{kind} #{i}"

    def _raise_warning(self, code: int) -> None:
        m, d = self.model, self.data
        info = int(d.warning[code].lastinfo)
        if code == int(mujoco.mjtWarning.mjWARN_BADCTRL):
            where = self._name(mujoco.mjtObj.mjOBJ_ACTUATOR, info, "actuator")
        elif code == int(mujoco.mjtWarning.mjWARN_BADQPOS):
            joint = _joint_of_qpos(m, info)
            where = self._name(mujoco.mjtObj.mjOBJ_JOINT, joint, "joint")
        else:
            joint = int(m.dof_jntid[info]) if 0 <= info < m.nv else -1
            where = self._name(mujoco.mjtObj.mjOBJ_JOINT, joint, "joint")
        what = _WHAT[mujoco.mjtWarning(code)]
        raise SimulationDiverged(
            f"simulation diverged: MuJoCo flagged a NaN, infinite or huge {what} at {where} "
            f"by t = {d.time:.6g} s"
        )

    def _raise_bound(
        self, i: int, a: int, lo: float, hi: float, vmax: float, pmin: float, pmax: float
    ) -> None:
        d = self.data
        where = self._name(mujoco.mjtObj.mjOBJ_ACTUATOR, i, "hydraulic actuator")
        x, v = float(d.actuator_length[i]), float(d.actuator_velocity[i])
        p1, p2 = float(d.act[a + 1]), float(d.act[a + 2])
        if not lo <= x <= hi:
            detail = f"length {x:.6g} outside its stroke [{lo:.6g}, {hi:.6g}]"
        elif not -vmax <= v <= vmax:
            detail = f"speed {abs(v):.6g} above the bound {vmax:.6g}"
        else:
            detail = f"chamber pressures {p1:.6g}, {p2:.6g} Pa outside [{pmin:.6g}, {pmax:.6g}]"
        raise SimulationDiverged(f"simulation diverged: {where} {detail} at t = {d.time:.6g} s")


def _joint_of_qpos(model: mujoco.MjModel, qadr: int) -> int:
    """The joint whose qpos block holds address ``qadr`` (-1 if none)."""
    best = -1
    for j in range(model.njnt):
        if model.jnt_qposadr[j] <= qadr:
            best = j
    return best
