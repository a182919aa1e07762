"""Payload-aware joint control: the NPI gains scheduled on the estimated payload and the moment
arms (thesis Section 6.2: friction and load in the control design).

A valve-controlled joint is, below the valve's bandwidth, an integrator with velocity gain K_v
[rad/(s·V)] closed by the proportional gain K_p [V/rad] and coupled to the hydraulic resonance
of the oil columns and the load, ω_h [rad/s]. For a cylinder on a joint with moment arm r [m],
piston area A [m²], flow gain K_q and joint-side inertia J [kg·m²] (Merritt's load-flow form
of (3.2)–(3.7)):

    K_v = K_q / (A·r),        ω_h = r·√(k_oil / J),  k_oil = 4·β·A² / V_t   [N/m]

and the loop keeps its damping (Merritt: K_v·K_p < 2·ζ_h·ω_h) as long as

    K_p·K_v / ω_h  ∝  K_p·√J / r²

stays what it was where the gains were tuned. So the gains are scheduled, per joint j, by

    s_j = clip( min(r_j / r_j,ref, 1)² · (J_j,ref / J_j)^n,  s_min, 1 ),   n = 1/2

applied to K_pS, K_pL, K_iS and K_iL alike (the integral zero stays where it is;
:meth:`~hapto_sim.control.npi.NPIController.set_scale`; :func:`payload_scale`), with

* J_j = M_jj(q) + m̂·|∂p_tip/∂q_j|²: the arm's own joint-space inertia (MuJoCo's mass matrix,
  the tool head and the joints' armature included) plus the payload m̂ as a point mass at the
  tool tip;
* r_j the actuator's moment arm (MuJoCo's actuator moment; 1 for the rotary actuators);
* "ref" the same at the reference pose, unloaded: where the first (unhalved) gains were tuned
  (the tool tip at :data:`REFERENCE_TIP`, the teleoperation tests' line);
* s ≤ 1: the schedule only lowers the tuned gains (they are also limited by the spool lag). A
  moment arm longer than at the reference pose does not raise them either: the lower
  ball-and-socket poses have 23 % longer shoulder arms and oscillated *more* readily with the
  yoke, so the r² credit is not taken (measured: with it the shoulder kept its first gains
  there and the yoke lift rang at 4–4.5 Hz, 5 mm);
* s_min = 0.35: the inertia law alone gives 0.28–0.38 for the pitch joints with the string
  and 0.17 for the wrist, which made the wrist sluggish (60 mm of sag lifting the yoke); the
  halved gains (0.5) were stable with the string, so 0.35 keeps a margin.

An exponent n = 1/4 (the limit if the hydraulic damping grew as √J) was tried and is not enough:
the string then rang at 3.5 Hz with 22 mm (``GainScheduleParams.inertia_exponent``).

The payload m̂ [kg] is the vertical part of the quasi-static tool force estimated from the
chamber pressures (:meth:`~hapto_sim.control.tool_force.ToolForceEstimator.static_force`:
g(q) − Mᵀ_act·(f_hyd − f_fr) through the tip Jacobian, f_fr the estimator's own friction model
on the measured velocities), m̂_raw = max(0, −F_z/g − ``noise_floor``), clipped to
``max_payload``, then filtered with a fast attack (50 ms) and a slower release (0.3 s): a load
that is picked up lowers the gains before a 3–4 Hz oscillation can grow, and a load that is set
down (or a contact transient) restores them over the set-down's own transient, while a load
still carried is re-estimated and lowers them again within the attack time. (A 1 s release
kept the loaded gains through the withdrawal after a set-down: the unloaded arm then tracked
the fast return moves at 0.35 of its gains, 27 mm behind, which was most of the 2–6 Hz error
left on d_disconnect_upper.) A downward contact force (the tool
pressing up against a constraint) counts as payload too, which lowers the gains against a
stiffer environment, the safe side. The estimate (its friction model included) and the
gains are updated every ``period_steps`` periods.

Every quantity is MuJoCo's at the state the period's last physics step started from (mass
matrix, actuator moments, tip and subtree centre-of-mass Jacobians), and the arithmetic is plain
floats in a fixed order, so the compiled teleoperation step (``hapto_sim/teleop/_fast_step.c``)
runs the same update bitwise inside its block of periods (about 1 µs per update there; about
100 µs in Python).

Which joints: the pitch joints and the wrist yaw, the joints whose first gains oscillated
with the string (3.3 Hz) and the yoke (4 Hz) and had been halved (the wrist yaw cut to 0.4).
The base's and the tool roll's gains were never changed and are not scheduled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from hapto_sim.control.npi import NPIController
from hapto_sim.control.tool_force import ToolForceEstimator
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.kinematics.arm_model import ARM_ACTUATORS

FloatArray = np.ndarray

#: The tool tip [m, world] of the pose the first gains were tuned at (TeleopConfig's default
#: start, the teleoperation tests' line).
REFERENCE_TIP: tuple[float, float, float] = (2.2, 0.0, 1.35)

GRAVITY = 9.81
"""[m/s²]"""


@dataclass(frozen=True)
class GainScheduleParams:
    """Settings of :class:`PayloadGainSchedule` (module docstring)."""

    joints: tuple[str, ...] = ("shoulder", "elbow", "wrist_pitch", "wrist_yaw")
    """Actuators whose gains are scheduled (:data:`ARM_ACTUATORS` names)."""
    inertia_exponent: float = 0.5
    """n in (J_ref/J)^n [-] (module docstring): 1/2 keeps K_p·K_v/ω_h."""
    min_scale: float = 0.35
    """s_min, the smallest gain factor [-] (module docstring)."""
    max_payload: float = 150.0
    """m̂ is clipped to this [kg] (the arm's rated load and then some)."""
    noise_floor: float = 3.0
    """Estimates below this are taken as no payload, and it is subtracted from larger ones
    [kg]: the unloaded estimate's scatter (±20 N while the arm moves)."""
    attack_time: float = 0.05
    """Time constant [s] of m̂ following a rising estimate."""
    release_time: float = 0.3
    """Time constant [s] of m̂ following a falling estimate."""
    period_steps: int = 10
    """Control periods between schedule updates [-]."""

    def __post_init__(self) -> None:
        unknown = [j for j in self.joints if j not in ARM_ACTUATORS]
        if unknown:
            raise InvalidParameter(f"GainScheduleParams.joints: unknown actuators {unknown}")
        names = ("min_scale", "max_payload", "noise_floor", "attack_time", "release_time")
        for name in (*names, "inertia_exponent"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InvalidParameter(f"GainScheduleParams.{name} must be a finite number")
            if v <= 0.0:
                raise InvalidParameter(f"GainScheduleParams.{name} must be > 0, got {v!r}")
        if self.min_scale > 1.0:
            raise InvalidParameter("GainScheduleParams.min_scale must be <= 1")
        if not isinstance(self.period_steps, int) or self.period_steps < 1:
            raise InvalidParameter("GainScheduleParams.period_steps must be an integer >= 1")


def gain_factor(
    reference_inertia: float, inertia: float, arm_ratio: float, exponent: float, min_scale: float
) -> float:
    """s = clip(min(r/r_ref, 1)² · (J_ref/J)^n, s_min, 1) [-] for one joint (module
    docstring), in the operation order of the compiled step's schedule."""
    a = arm_ratio if arm_ratio < 1.0 else 1.0
    v = a * a * (reference_inertia / inertia) ** exponent
    return min_scale if v < min_scale else (1.0 if v > 1.0 else v)


def payload_scale(
    reference_inertia: FloatArray | float,
    inertia: FloatArray | float,
    arm_ratio: FloatArray | float = 1.0,
    params: GainScheduleParams | None = None,
) -> FloatArray:
    """:func:`gain_factor` elementwise, for joint inertias J_ref, J [kg·m²] and moment-arm
    ratios r/r_ref."""
    p = params or GainScheduleParams()
    factor = np.vectorize(gain_factor, otypes=[np.float64])
    return factor(reference_inertia, inertia, arm_ratio, p.inertia_exponent, p.min_scale)


class PayloadGainSchedule:
    """Scales the NPI controllers' gains on the estimated payload and the moment arms.

    Args:
        estimator: The arm's tool-force estimator (its Pinocchio model and actuator maps).
        controllers: The six NPI controllers, :data:`ARM_ACTUATORS` order.
        reference: The arm's joint angles at the reference pose (:data:`REFERENCE_TIP`).
        dt: Control period [s].
        params: Settings.
    """

    def __init__(
        self,
        estimator: ToolForceEstimator,
        controllers: Sequence[NPIController],
        reference: FloatArray,
        dt: float,
        params: GainScheduleParams | None = None,
    ) -> None:
        self.params = p = params or GainScheduleParams()
        self.estimator = estimator
        self._controllers = [controllers[ARM_ACTUATORS.index(j)] for j in p.joints]
        self._idx = np.array([ARM_ACTUATORS.index(j) for j in p.joints])
        self._period = p.period_steps * dt
        self._attack = 1.0 - math.exp(-self._period / p.attack_time)
        """Filter gain of m̂ towards a rising estimate, per update [-]."""
        self._release = 1.0 - math.exp(-self._period / p.release_time)
        """... towards a falling one [-]."""
        self._count = 0
        self.payload = 0.0
        """m̂, the filtered payload estimate [kg]."""
        self.max_payload_seen = 0.0
        """Largest m̂ so far [kg]."""
        self.scales = np.ones(len(p.joints))
        """The gain factors s_j in force (``params.joints`` order)."""
        self.min_scales = np.ones(len(p.joints))
        """Per scheduled joint, the smallest factor so far."""
        model = estimator.model
        dofs = estimator._dadr[self._idx].tolist()
        self.mass_matrix_index = [_diagonal_index(model, dof) for dof in dofs]
        """Per scheduled joint, the address of M_jj in MuJoCo's sparse ``MjData.M``."""
        probe = mujoco.MjData(model)
        probe.qpos[estimator._qadr] = reference
        mujoco.mj_forward(model, probe)
        moments, jac = estimator.actuator_moments(probe), estimator.tip_jacobian(probe)
        self.reference_inertia = self._inertias(probe, 0.0, jac.tolist())
        """J_j,ref [kg·m²] (module docstring)."""
        self.reference_arm = [abs(moments[j, j]) for j in self._idx.tolist()]
        """r_j,ref [m] or [-] (module docstring)."""

    def _inertias(self, data: mujoco.MjData, payload: float, jac: list[list[float]]) -> list[float]:
        """J_j = M_jj + m̂·|J_tip,j|² [kg·m²] of the scheduled joints."""
        mass = data.M
        out = []
        for j, adr in zip(self._idx.tolist(), self.mass_matrix_index, strict=True):
            jx, jy, jz = jac[0][j], jac[1][j], jac[2][j]
            out.append(float(mass[adr]) + payload * (jx * jx + jy * jy + jz * jz))
        return out

    def scales_for(
        self,
        data: mujoco.MjData,
        payload: float,
        moments: FloatArray | None = None,
        jacobian: FloatArray | None = None,
    ) -> FloatArray:
        """s_j at ``data``'s pose with a payload of ``payload`` [kg] (module docstring)."""
        est, p = self.estimator, self.params
        moments = est.actuator_moments(data) if moments is None else moments
        jac = (est.tip_jacobian(data) if jacobian is None else jacobian).tolist()
        inertia = self._inertias(data, payload, jac)
        out = []
        for k, j in enumerate(self._idx.tolist()):
            arm = abs(float(moments[j, j])) / self.reference_arm[k]
            out.append(
                gain_factor(
                    self.reference_inertia[k], inertia[k], arm, p.inertia_exponent, p.min_scale
                )
            )
        return np.array(out)

    def observe(self, data: mujoco.MjData) -> bool:
        """After a control period's physics step: every ``period_steps`` calls, update m̂ and
        the controllers' gains. Returns True if it updated them."""
        self._count += 1
        if self._count < self.params.period_steps:
            return False
        self._count = 0
        p, est = self.params, self.estimator
        moments, jac = est.actuator_moments(data), est.tip_jacobian(data)
        force_z = float(est.static_force(data, moments, jac)[2])
        raw = -force_z / GRAVITY - p.noise_floor
        raw = 0.0 if raw < 0.0 else raw
        raw = p.max_payload if p.max_payload < raw else raw
        alpha = self._attack if raw > self.payload else self._release
        self.payload = self.payload + alpha * (raw - self.payload)
        if self.payload > self.max_payload_seen:
            self.max_payload_seen = self.payload
        self.apply(data, moments, jac)
        return True

    def apply(
        self,
        data: mujoco.MjData,
        moments: FloatArray | None = None,
        jacobian: FloatArray | None = None,
    ) -> None:
        """Set the controllers' gains for ``data``'s pose and the current m̂."""
        s = self.scales_for(data, self.payload, moments, jacobian)
        self.scales = s
        self.min_scales = np.minimum(self.min_scales, s)
        for c, k in zip(self._controllers, s.tolist(), strict=True):
            c.set_scale(k)

    def summary(self) -> dict[str, object]:
        """The schedule's report (strict JSON): largest payload estimate [kg] and each
        scheduled joint's smallest gain factor."""
        return {
            "max_payload_kg": float(self.max_payload_seen),
            "min_scale": {
                j: float(s) for j, s in zip(self.params.joints, self.min_scales, strict=True)
            },
        }


def _diagonal_index(model: mujoco.MjModel, dof: int) -> int:
    """Address of M[dof, dof] in MuJoCo's sparse mass matrix (``MjData.M``, rows of the lower
    triangle in ``M_rowadr``/``M_rownnz``/``M_colind``)."""
    start, count = int(model.M_rowadr[dof]), int(model.M_rownnz[dof])
    cols = model.M_colind[start : start + count].tolist()
    if dof not in cols:
        raise InvalidParameter(f"MuJoCo's mass matrix has no diagonal entry for dof {dof}")
    return start + cols.index(dof)
