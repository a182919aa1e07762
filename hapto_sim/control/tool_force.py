"""Tool-tip contact force estimated from the chamber pressures (thesis Section 6.2).

The thesis asks for the interaction force to be estimated from pressures instead of a force
sensor. For the arm, the generalised force of the environment on the arm's joints is

    τ_ext = M(q)·q̈ + C(q, q̇)·q̇ + g(q) + D·q̇ − Mᵀ_act·(f_hyd − f_fr),

with M, C, g from Pinocchio (built from the same MJCF as MuJoCo, ``models/arm/arm.xml``, plus
the inertia of the tool head the scene mounts on the stick), D the joints' viscous damping,
f_hyd = A1·P1 − A2·P2 each actuator's hydraulic force from its two chamber pressures, Mᵀ_act its
force-to-torque map (MuJoCo's actuator moments) and f_fr the friction. The friction is the
project's stick–slip model (:mod:`hapto_sim.hydraulics.friction`) run by the estimator on the
*measured* actuator velocities (a model-based friction compensation: on a real machine its
parameters would have to be identified). q̈ is the finite difference of the measured q̇ over the
step, and M, C, g, the moments and the Jacobian are all taken at the state the step started from,
where MuJoCo applied the forces (``actearly``: the new pressures act in the same step); with one
physics step per call this reproduces the step's dynamics exactly, so all the smoothing belongs on
the output (the benchmark low-passes the estimate and the truth alike). τ_ext = Jᵀ·w maps the
6-D wrench w at the tool tip through the site Jacobian J; :meth:`ToolForceEstimator.update`
returns its force part.

:func:`tool_contact_force` gives MuJoCo's true contact force on the tool head, for comparison
(``benchmarks/force_estimation.py``).

**Friction adaptation.** Identified seal friction is known to perhaps 10 %, and on this arm's
1–1.5 kN cylinders that error alone is 40–45 N at the tip. While the tool is known to be free
(``update(data, free=True)``: the caller says so, e.g. in a task's approach phase, as one tares a
force sensor in free air) the estimator refines the friction level of each actuator on line:
with no environment force, the actuator forces the model's dynamics need leave the friction,
y = f_hyd − M_act⁻ᵀ·τ_model, and where the actuator slides faster than its Stribeck velocity
(3.9) gives y ≈ θ·F_fr,id(ẋ), F_fr,id the identified Tustin friction. θ (:attr:`friction_scale`,
one per actuator, scaling F_C and F_S) is the least-squares fit Σ y·F_fr,id / Σ F_fr,id², used
once Σ F_fr,id² > :data:`ADAPT_MIN_EXCITATION`·F_C² (about a hundred sliding steps). A step
whose residual y − F̂_fr is beyond what friction and the transducers can explain on any
actuator (> :data:`ADAPT_NOISE_SIGMAS` σ of the pressure noise through the piston areas plus
:data:`ADAPT_FRICTION_BOUND`·F_S) is taken for a contact and left out: the socket seating on the
nut in a_loosen_nut's approach. The model's structure, Tustin's law, is assumed right; only its
level is adapted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
import pinocchio as pin

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics.adapter import HydraulicActuators
from hapto_sim.hydraulics.friction import bristle_step, stribeck_curve
from hapto_sim.hydraulics.params import FrictionParams
from hapto_sim.kinematics.arm_model import ARM_JOINTS, load_pinocchio_model

FloatArray = np.ndarray

#: A free step is left out of the friction adaptation (a contact) when any actuator's residual
#: exceeds this many σ of its pressure noise through the piston areas ...
ADAPT_NOISE_SIGMAS = 4.0
#: ... plus this fraction of its identified F_S (the identification's error bound) [-].
ADAPT_FRICTION_BOUND = 0.2
#: θ is used once Σ F_fr,id² exceeds this many F_C² [-] (about a hundred sliding steps).
ADAPT_MIN_EXCITATION = 100.0


def tool_bodies(model: mujoco.MjModel, stick_body: str = "hotstick_link") -> tuple[int, ...]:
    """Ids of the bodies mounted on the stick (the tool head), excluding the stick itself."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, stick_body)
    if root < 0:
        raise InvalidInput(f"model has no body {stick_body!r}")
    out = []
    for b in range(model.nbody):
        p = b
        while p > 0 and p != root:
            p = int(model.body_parentid[p])
        if p == root and b != root:
            out.append(b)
    return tuple(out)


def tool_contact_force(
    model: mujoco.MjModel, data: mujoco.MjData, bodies: Sequence[int]
) -> FloatArray:
    """MuJoCo's contact force on the given bodies from everything else, world frame [N]."""
    members = set(bodies)
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        b1 = int(model.geom_bodyid[c.geom1])
        b2 = int(model.geom_bodyid[c.geom2])
        in1, in2 = b1 in members, b2 in members
        if in1 == in2:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        world = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
        total += world if in2 else -world
    return total


class ToolForceEstimator:
    """Estimate the environment's force on the tool tip from pressures (module docstring).

    Args:
        model: The compiled scene (the arm with a tool head).
        hydraulics: Its hydraulic actuators (one per arm joint, in :data:`ARM_JOINTS` order).
        tip_site: The tool-tip site the wrench is expressed at.
        friction: The friction model the estimator subtracts, per actuator (identified
            parameters; default: the plant's own, ``hydraulics.params[k].friction``).
        pressures: Measured chamber pressures (P1, P2) per actuator [Pa] from ``data``
            (a sensor model); default: the simulated pressures themselves.
        pressure_noise: σ of each pressure measurement [Pa] (the transducers' data sheet), for
            the friction adaptation's contact test (module docstring).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        hydraulics: HydraulicActuators,
        tip_site: str,
        friction: Sequence[FrictionParams] | None = None,
        pressures: Callable[[mujoco.MjData], FloatArray] | None = None,
        pressure_noise: float = 0.0,
    ) -> None:
        self.model = model
        self.hydraulics = hydraulics
        self._tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tip_site)
        if self._tip < 0:
            raise InvalidInput(f"model has no site {tip_site!r}")
        self._qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in ARM_JOINTS])
        self._dadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in ARM_JOINTS])
        self._damping = model.dof_damping[self._dadr].copy()
        self.pin_model = self._pinocchio_with_tool(model)
        self.pin_data = self.pin_model.createData()
        self._act = list(hydraulics.actuator_ids)
        self._friction = (
            [p.friction for p in hydraulics.params] if friction is None else list(friction)
        )
        if len(self._friction) != len(self._act):
            raise InvalidInput(f"friction: {len(self._act)} actuators, got {len(self._friction)}")
        self._pressures = pressures
        self._area_a = np.array([p.area_a for p in hydraulics.params])
        self._area_b = np.array([p.area_b for p in hydraulics.params])
        self._bristle = [0.0] * len(self._act)
        self._f_fr = np.zeros(len(self._act))
        self._t_friction: float | None = None
        self._vel = np.zeros(len(self._act))
        self.friction_scale = np.ones(len(self._act))
        """θ, the adapted level of each actuator's friction over the given one [-]."""
        self._fit = np.zeros((2, len(self._act)))  # Σ y·F_fr,id and Σ F_fr,id²
        self._contact_bound = ADAPT_NOISE_SIGMAS * float(pressure_noise) * np.hypot(
            self._area_a, self._area_b
        ) + ADAPT_FRICTION_BOUND * np.array([f.static for f in self._friction])
        self.free_steps = [0, 0]
        """Free steps [used, left out as contacts] by the friction adaptation."""
        self._len_prev = np.zeros(len(self._act))
        self._dt = float(model.opt.timestep)
        self._q_prev: FloatArray | None = None
        self._v_prev = np.zeros(6)
        self._t_prev = 0.0
        self._moment = np.zeros((model.nu, model.nv))
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._jac_com = np.zeros((3, model.nv))
        self.arm_root = int(model.jnt_bodyid[model.joint(ARM_JOINTS[0]).id])
        """The arm's first moving body: its kinematic subtree is the arm with the tool head."""
        self._subtree_mass = float(model.body_subtreemass[self.arm_root])
        self._gravity = model.opt.gravity.tolist()
        self.external_torque = np.zeros(6)
        """τ_ext of the last update [N·m] (arm joint order)."""
        self.wrench = np.zeros(6)
        """Last estimated wrench at the tip: force [N] then moment [N·m], world frame."""

    @staticmethod
    def _pinocchio_with_tool(model: mujoco.MjModel) -> pin.Model:
        """Pinocchio's arm (``arm.xml``) with the scene's tool-head inertia on the last joint."""
        pm = load_pinocchio_model()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        roll = model.body("tool_roll_link").id
        x_roll = pin.SE3(data.xmat[roll].reshape(3, 3).copy(), data.xpos[roll].copy())
        jid = pm.getJointId("tool_roll_joint")
        for b in tool_bodies(model):
            mass = float(model.body_mass[b])
            if mass <= 0.0:
                continue
            rot = data.ximat[b].reshape(3, 3)  # inertial frame in world
            local = x_roll.actInv(pin.SE3(rot.copy(), data.xipos[b].copy()))
            inertia = pin.Inertia(mass, np.zeros(3), np.diag(model.body_inertia[b]))
            pm.appendBodyToJoint(jid, inertia, local)
        return pm

    def reset(self) -> None:
        """Forget the velocity history and the friction state."""
        self._q_prev = None
        self._bristle = [0.0] * len(self._act)
        self._f_fr = np.zeros(len(self._act))
        self._t_friction = None

    def update(self, data: mujoco.MjData, free: bool = False) -> FloatArray:
        """Estimate after a physics step; returns the force on the tool at the tip [N], world.

        Call once per control period, after the hydraulics stepped (``data`` then holds the new
        pressures and the actuator velocities the step used). ``free``: the tool is known to
        touch nothing; the step then refines the friction level (module docstring).
        """
        q = data.qpos[self._qadr]
        v = data.qvel[self._dadr]
        t = float(data.time)
        q0, v0 = self._q_prev, self._v_prev
        dt = t - self._t_prev if q0 is not None else self._dt
        self._q_prev, self._v_prev, self._t_prev = q.copy(), v.copy(), t
        # Actuator forces from the chamber pressures, minus the modelled friction.
        forces = self.hydraulic_forces(data) - self.friction(data)
        if q0 is None or not dt > 0.0:
            return np.zeros(3)  # needs one step of history
        acc = (v - v0) / dt
        # At the step's start state; the joint damping acts on the end velocity (implicitfast).
        tau_model = pin.rnea(self.pin_model, self.pin_data, q0, v0, acc) + self._damping * v
        moments = self.actuator_moments(data)
        if free:
            self._adapt(forces + self._f_fr, moments, tau_model)
        tau_ext = tau_model - moments.T @ forces
        self.external_torque = tau_ext
        wrench = self._tip_wrench(data, tau_ext)
        self.wrench = wrench
        return wrench[:3].copy()

    def _adapt(self, f_hyd: FloatArray, moments: FloatArray, tau_model: FloatArray) -> None:
        """One free step of the friction adaptation (module docstring)."""
        try:
            left = f_hyd - np.linalg.solve(moments.T, tau_model)  # y: friction, if free
        except np.linalg.LinAlgError:
            return
        if np.any(np.abs(left - self._f_fr) > self._contact_bound):
            self.free_steps[1] += 1  # not friction and noise: a contact
            return
        self.free_steps[0] += 1
        fit, theta = self._fit, self.friction_scale
        for k, fr in enumerate(self._friction):
            v = float(self._vel[k])
            if fr.static == 0.0 or abs(v) <= fr.stribeck_velocity:
                continue
            g = stribeck_curve(v, fr)
            z = self._bristle[k]
            if abs(z) < (1.0 - 1e-9) * theta[k] * g / fr.stick_stiffness:  # type: ignore[operator]
                continue  # sticking: the friction is not the Tustin law's
            # Sliding: the bristle at its limit, F_fr,id = g(ẋ) against it (3.9); its side, not
            # ẋ's, right after a reversal where the Stribeck curve shrinks the limit under it.
            phi = math.copysign(g, z)
            fit[0, k] += float(left[k]) * phi
            fit[1, k] += phi * phi
            if fit[1, k] > ADAPT_MIN_EXCITATION * fr.coulomb**2:
                theta[k] = fit[0, k] / fit[1, k]

    def hydraulic_forces(self, data: mujoco.MjData) -> FloatArray:
        """A1·P1 − A2·P2 per actuator [N] or [N·m] from the (measured) chamber pressures."""
        if self._pressures is None:
            return self.hydraulics.hydraulic_forces(data)
        p = self._pressures(data)
        return self._area_a * p[:, 0] - self._area_b * p[:, 1]

    def friction(self, data: mujoco.MjData) -> FloatArray:
        """The modelled friction F_fr of each actuator at ``data``'s time [N] or [N·m]: the
        stick–slip bristles stepped on the measured actuator motion, once per time however
        often it is called. Called every physics step (as :meth:`update` does) it steps them
        on the measured actuator velocities; called less often (a gain schedule's rate), on
        the actuator displacement since the last call, z ← z + Δx, which is what the bristle
        integrates, with the mean velocity Δx/Δt for the Stribeck curve and the damping.
        """
        t = float(data.time)
        if t == self._t_friction:
            return self._f_fr
        lengths = data.actuator_length[self._act]
        if self._t_friction is None or abs(t - self._t_friction - self._dt) < 1e-12:
            dt = self._dt
            vel = data.actuator_velocity[self._act].tolist()
        else:
            dt = t - self._t_friction
            vel = ((lengths - self._len_prev) / dt).tolist()
        self._t_friction = t
        self._len_prev = lengths.copy()
        self._vel[:] = vel
        theta = self.friction_scale.tolist()
        for k, fr in enumerate(self._friction):
            self._bristle[k], self._f_fr[k] = bristle_step(
                self._bristle[k], vel[k], dt, fr, theta[k]
            )
        return self._f_fr

    def actuator_moments(self, data: mujoco.MjData) -> FloatArray:
        """The arm's actuator moments (6×6, actuator × joint): each joint torque per unit
        actuator force [m] (cylinders) or [-] (rotary), MuJoCo's, at ``data``'s state."""
        mujoco.mju_sparse2dense(
            self._moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
            data.moment_colind,
        )  # fmt: skip
        return self._moment[self._act][:, self._dadr]

    def tip_jacobian(self, data: mujoco.MjData) -> FloatArray:
        """The tool tip's translational Jacobian over the arm joints (3×6) [m/rad]."""
        mujoco.mj_jacSite(self.model, data, self._jacp, self._jacr, self._tip)
        return self._jacp[:, self._dadr].copy()

    def _tip_wrench(self, data: mujoco.MjData, tau_ext: FloatArray) -> FloatArray:
        """w with Jᵀ·w = τ_ext (least squares) at the tip [N, N·m]."""
        mujoco.mj_jacSite(self.model, data, self._jacp, self._jacr, self._tip)
        jac = np.vstack([self._jacp[:, self._dadr], self._jacr[:, self._dadr]])
        wrench, *_ = np.linalg.lstsq(jac.T, tau_ext, rcond=1e-6)
        return wrench

    def gravity_torque(self, data: mujoco.MjData) -> list[float]:
        """g(q) of the arm joints [N·m] (arm joint order) at ``data``'s kinematics: the arm's
        subtree mass M times −g·J_com, J_com the Jacobian of the subtree's centre of mass
        (MuJoCo's), so g_j = −M·(g_x·J_x,j + g_y·J_y,j + g_z·J_z,j). The same as Pinocchio's
        generalised gravity of the arm with its tool head, to rounding."""
        mujoco.mj_jacSubtreeCom(self.model, data, self._jac_com, self.arm_root)
        gx, gy, gz = self._gravity
        mass = self._subtree_mass
        jx, jy, jz = self._jac_com[:, self._dadr].tolist()
        return [-(mass * (gx * a + gy * b + gz * c)) for a, b, c in zip(jx, jy, jz, strict=True)]

    def static_force(
        self,
        data: mujoco.MjData,
        moments: FloatArray | None = None,
        jacobian: FloatArray | None = None,
    ) -> FloatArray:
        """Quasi-static estimate of the force on the tool at the tip [N], world: τ_ext =
        g(q) − Mᵀ_act·(f_hyd − f_fr), without the inertia, Coriolis and damping terms, solved
        for a force alone (no moment: a load hanging at the tool) by least squares through the
        tip Jacobian J, F = (J·Jᵀ)⁻¹·J·τ_ext (Cramer's rule on the 3×3). Cheap (any call
        rate: the friction model follows at that rate) and disturbed by the arm's
        accelerations; for a payload that changes slowly, low-passed, e.g. a gain schedule's
        (:mod:`hapto_sim.control.gain_schedule`). Everything is MuJoCo's at ``data``'s
        kinematics (:meth:`gravity_torque`), in plain float arithmetic in a fixed order: the
        compiled teleoperation step repeats it bitwise (``hapto_sim/teleop/_fast_step.c``).
        ``moments`` (:meth:`actuator_moments`) and ``jacobian`` (:meth:`tip_jacobian`) may be
        passed if already computed at ``data``'s state."""
        tau_g = self.gravity_torque(data)
        forces = (self.hydraulic_forces(data) - self.friction(data)).tolist()
        if moments is None:
            moments = self.actuator_moments(data)
        jac = (self.tip_jacobian(data) if jacobian is None else jacobian).tolist()
        mt = moments.tolist()
        n = len(tau_g)
        tau = []
        for j in range(n):
            s = 0.0
            for i in range(n):
                s += mt[i][j] * forces[i]
            tau.append(tau_g[j] - s)
        a = [[0.0] * 3 for _ in range(3)]
        b = [0.0] * 3
        for r in range(3):
            jr = jac[r]
            for c in range(3):
                jc, s = jac[c], 0.0
                for j in range(n):
                    s += jr[j] * jc[j]
                a[r][c] = s
            s = 0.0
            for j in range(n):
                s += jr[j] * tau[j]
            b[r] = s
        return np.array(_solve3(a, b))


def _solve3(a: list[list[float]], b: list[float]) -> list[float]:
    """x with a·x = b for a 3×3 ``a`` by Cramer's rule (the operation order of the compiled
    step's ``solve3_z`` for x[2])."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    b0, b1, b2 = b
    m0, m1, m2 = a11 * a22 - a12 * a21, a10 * a22 - a12 * a20, a10 * a21 - a11 * a20
    det = a00 * m0 - a01 * m1 + a02 * m2
    x = b0 * m0 - a01 * (b1 * a22 - a12 * b2) + a02 * (b1 * a21 - a11 * b2)
    y = a00 * (b1 * a22 - a12 * b2) - b0 * m1 + a02 * (a10 * b2 - b1 * a20)
    z = a00 * (a11 * b2 - b1 * a21) - a01 * (a10 * b2 - b1 * a20) + b0 * m2
    return [x / det, y / det, z / det]
