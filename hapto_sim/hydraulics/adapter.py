"""Thin MuJoCo adapter: hydraulic actuator states in the actuators' activations.

An MJCF hydraulic actuator is declared with this default class (models use exactly it)::

    <default class="hydraulic">
      <general dyntype="user" actdim="6" gaintype="fixed" gainprm="1" biastype="none"
               ctrllimited="true" ctrlrange="-10 10" actearly="true"/>
    </default>

Its activation is ``[x_sp, P1, P2, F, z, ẋ_sp]`` (spool [m], chamber pressures [Pa], force [N]
or [N·m], friction bristle [m] or [rad], spool velocity [m/s] of the optional second-order
valve),
its ctrl the valve voltage u [V], and its transmission (a joint, or a pin-to-pin tendon for a
cylinder) gives the piston position and velocity. MuJoCo's actuator force is ``gain·act[3]``:
the force lives in the activation, so no bias callback (one Python call per actuator per step)
is needed.

On the *last* hydraulic actuator's ``mjcb_act_dyn`` call (MuJoCo zeroes each actuator's
``act_dot`` just before calling for it), :meth:`HydraulicActuators.act_dyn` advances every
actuator of the model at once and writes ``act_dot = (state' − state)/dt``, where ``state'`` is
one step of the scheme in :mod:`hapto_sim.hydraulics.step`. MuJoCo's explicit update
``act += dt·act_dot`` then lands exactly on ``state'``, and with ``actearly`` the mechanics of
the same step already feel the new force. This needs a single-stage integrator (``Euler``,
``implicit`` or ``implicitfast``). Under ``RK4`` the actuators are instead given their true
derivatives (3.11), (3.5), (3.6), and MuJoCo integrates them; the models must then set
``actearly="false"`` (checked).

Friction (3.9) is part of the actuator force: a stick–slip bristle that holds the piston still
below F_S without creep and follows (3.9) while sliding (:mod:`hapto_sim.hydraulics.friction`).
Its stiffness is chosen here from each actuator's smallest effective mass over sampled poses
(:meth:`FrictionParams.resolved <hapto_sim.hydraulics.params.FrictionParams.resolved>`).

Backends: :meth:`HydraulicActuators.act_dyn` is the Python reference; the compiled
:mod:`hapto_sim.hydraulics.kernel` does the same in C when :func:`callbacks.installed` selects it
(:meth:`HydraulicActuators.kernel_register`). The C callback cannot raise inside ``mj_step``: step
with :meth:`HydraulicActuators.step` (or call :meth:`HydraulicActuators.check` after
``mj_step``) so that a divergence raises :class:`SimulationDiverged` on both backends.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping
from dataclasses import replace

import mujoco
import numpy as np

from hapto_sim.divergence import DivergenceGuard
from hapto_sim.exceptions import InvalidInput, SimulationDiverged
from hapto_sim.hydraulics import callbacks, kernel
from hapto_sim.hydraulics.cylinder import holding_pressures, piston_force, piston_position
from hapto_sim.hydraulics.params import ActuatorParams
from hapto_sim.hydraulics.step import actuator_derivatives, actuator_step, clamp_pressure
from hapto_sim.island_sleep import SleepRecord

#: Activation layout of a hydraulic actuator.
ACT_SPOOL, ACT_P1, ACT_P2, ACT_BRISTLE, ACT_SPOOL_VELOCITY, ACT_FORCE = 0, 1, 2, 3, 4, 5
ACT_DIM = 6

_SINGLE_STAGE = {
    int(mujoco.mjtIntegrator.mjINT_EULER),
    int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
}


class HydraulicActuators:
    """The hydraulic actuators of one ``MjModel``; registers itself with the callback registry.

    Args:
        model: The compiled model. Its friction losses are set from the parameters.
        params: Actuator name → parameters, one entry for every hydraulic actuator to drive.
            Actuators of the model not named here are left alone.

    Raises:
        InvalidInput: a name is not an actuator, or the actuator is not declared as above.
    """

    def __init__(self, model: mujoco.MjModel, params: Mapping[str, ActuatorParams]) -> None:
        if not params:
            raise InvalidInput("HydraulicActuators needs at least one actuator")
        # Held weakly: the registry maps the model (weakly) to this object, so a strong reference
        # back would keep every registered model alive for the life of the process.
        self._model_ref = weakref.ref(model)
        self.names: tuple[str, ...] = tuple(params)
        given = tuple(params[n] for n in self.names)
        ids, adrs = [], []
        rk4 = model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        for name, p in zip(self.names, given, strict=True):
            if not isinstance(p, ActuatorParams):
                raise InvalidInput(f"actuator {name!r}: parameters must be ActuatorParams")
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if i < 0:
                raise InvalidInput(f"model has no actuator named {name!r}")
            if (
                model.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_USER
                or model.actuator_actnum[i] != ACT_DIM
                or model.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED
                or model.actuator_gainprm[i, 0] != 1.0
                or model.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE
            ):
                raise InvalidInput(
                    f"actuator {name!r} is not declared hydraulic (dyntype='user' actdim='6' "
                    "gaintype='fixed' gainprm='1' biastype='none')"
                )
            if bool(model.actuator_actearly[i]) == rk4:
                want = "false" if rk4 else "true"
                raise InvalidInput(
                    f"actuator {name!r}: actearly must be {want} with the "
                    f"{'RK4' if rk4 else 'single-stage'} integrator"
                )
            ids.append(i)
            adrs.append(int(model.actuator_actadr[i]))
        self.actuator_ids: tuple[int, ...] = tuple(ids)
        self.act_adrs: tuple[int, ...] = tuple(adrs)
        self._last_id = max(ids)
        self._pending = None
        self._guard: DivergenceGuard | None = None
        self.params: tuple[ActuatorParams, ...] = self._resolve_friction(given)
        self.sleep = SleepRecord(model)
        """The model's island sleep state after the last :meth:`step` (kept in a key frame's
        engine state, :mod:`hapto_sim.island_sleep`)."""
        callbacks.register(model, self)

    @property
    def model(self) -> mujoco.MjModel:
        """The model these actuators belong to."""
        model = self._model_ref()
        if model is None:
            raise InvalidInput("the model of these hydraulic actuators no longer exists")
        return model

    # ----------------------------------------------------------------------------- set-up
    def effective_masses(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Effective mass of each actuator along its transmission, 1/(J·M⁻¹·Jᵀ) [kg] or
        [kg·m²], at ``data``'s pose (default: the model's ``qpos0``)."""
        m = self.model
        if data is None:
            data = mujoco.MjData(m)
            mujoco.mj_forward(m, data)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment,
            data.actuator_moment,
            data.moment_rownnz,
            data.moment_rowadr,
            data.moment_colind,
        )
        out = []
        for i in self.actuator_ids:
            j = moment[i].copy()
            minv_j = np.zeros(m.nv)
            mujoco.mj_solveM(m, data, minv_j.reshape(1, -1), j.reshape(1, -1))
            out.append(1.0 / float(j @ minv_j) if j @ minv_j > 0.0 else math.inf)
        return np.array(out)

    def _sample_poses(self, count: int = 32) -> list[np.ndarray]:
        """``qpos0``, every keyframe, and ``count`` seeded random poses within the limited
        hinge and slide joints' ranges (other joints at ``qpos0``)."""
        m = self.model
        poses = [m.qpos0.copy()] + [m.key_qpos[k].copy() for k in range(m.nkey)]
        rng = np.random.default_rng(0)
        scalar = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for _ in range(count):
            q = m.qpos0.copy()
            for j in range(m.njnt):
                if int(m.jnt_type[j]) in scalar and m.jnt_limited[j]:
                    lo, hi = m.jnt_range[j]
                    q[m.jnt_qposadr[j]] = rng.uniform(lo, hi)
            poses.append(q)
        return poses

    def _resolve_friction(self, given: tuple[ActuatorParams, ...]) -> tuple[ActuatorParams, ...]:
        """Fill in each actuator's stick stiffness and damping from its smallest effective mass
        over :meth:`_sample_poses` (a transmission's moment arm, and so its effective mass,
        can change a hundredfold over the range; the stick state must be stable at the
        lightest)."""
        if all(p.friction.is_resolved for p in given):
            return given
        m = self.model
        data = mujoco.MjData(m)
        masses = np.full(len(given), math.inf)
        for q in self._sample_poses():
            data.qpos[:] = q
            mujoco.mj_forward(m, data)
            masses = np.minimum(masses, self.effective_masses(data))
        dt = m.opt.timestep
        out = []
        for name, p, mass in zip(self.names, given, masses, strict=True):
            if not p.friction.is_resolved:
                if not math.isfinite(mass):
                    raise InvalidInput(f"actuator {name!r}: friction needs a moving transmission")
                p = replace(p, friction=p.friction.resolved(float(mass), dt))
            out.append(p)
        return tuple(out)

    def index(self, name: str) -> int:
        """Position of actuator ``name`` in :attr:`names`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InvalidInput(f"no hydraulic actuator named {name!r}") from None

    def set_state(
        self,
        data: mujoco.MjData,
        name: str,
        *,
        spool: float = 0.0,
        p1: float,
        p2: float,
        bristle: float = 0.0,
    ) -> None:
        """Set one actuator's spool [m], chamber pressures [Pa] and friction bristle [m] (and
        its force to match; the spool at rest)."""
        k = self.index(name)
        p = self.params[k]
        a = self.act_adrs[k]
        data.act[a + ACT_SPOOL] = spool
        data.act[a + ACT_P1] = clamp_pressure(p1, p)
        data.act[a + ACT_P2] = clamp_pressure(p2, p)
        data.act[a + ACT_BRISTLE] = bristle
        data.act[a + ACT_SPOOL_VELOCITY] = 0.0
        stick = p.friction.stick_stiffness if p.friction.static > 0.0 else 0.0
        data.act[a + ACT_FORCE] = (
            piston_force(data.act[a + ACT_P1], data.act[a + ACT_P2], p) - stick * bristle
        )

    def set_forces(self, data: mujoco.MjData, forces: Mapping[str, float]) -> None:
        """Closed valves holding the given actuator forces [N]: spool at null and the chamber
        pressures of :func:`~hapto_sim.hydraulics.cylinder.holding_pressures`."""
        for name, force in forces.items():
            p1, p2 = holding_pressures(force, self.params[self.index(name)])
            self.set_state(data, name, spool=0.0, p1=p1, p2=p2)

    def hold_pose(self, data: mujoco.MjData) -> np.ndarray:
        """Set every actuator to the pressures that hold the current pose at rest (valves closed).

        Solves moment·f = gravity and passive generalised forces at zero velocity, in the least
        squares sense over the hydraulic actuators. Returns the forces [N or N·m].
        """
        m = self.model
        qvel = data.qvel.copy()
        data.qvel[:] = 0.0
        mujoco.mj_forward(m, data)
        need = data.qfrc_bias - data.qfrc_passive
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment,
            data.actuator_moment,
            data.moment_rownnz,
            data.moment_rowadr,
            data.moment_colind,
        )
        forces, *_ = np.linalg.lstsq(moment[list(self.actuator_ids)].T, need, rcond=None)
        self.set_forces(data, dict(zip(self.names, forces.tolist(), strict=True)))
        data.qvel[:] = qvel
        mujoco.mj_forward(m, data)
        return forces

    def reset(self, data: mujoco.MjData) -> None:
        """Closed valves and zero force: P1 and P2 at (P_s + P_r)/2 for a symmetric actuator."""
        self.set_forces(data, {name: 0.0 for name in self.names})

    # ----------------------------------------------------------------------------- readings
    def _column(self, data: mujoco.MjData, offset: int) -> np.ndarray:
        return np.array([data.act[a + offset] for a in self.act_adrs])

    def spool(self, data: mujoco.MjData) -> np.ndarray:
        """Spool positions x_sp [m], one per actuator in :attr:`names` order."""
        return self._column(data, ACT_SPOOL)

    def pressures(self, data: mujoco.MjData) -> np.ndarray:
        """Chamber pressures, shape (n, 2): P1, P2 [Pa] per actuator."""
        return np.stack([self._column(data, ACT_P1), self._column(data, ACT_P2)], axis=1)

    def load_pressures(self, data: mujoco.MjData) -> np.ndarray:
        """P_L = P1 − P2 [Pa] per actuator."""
        return self._column(data, ACT_P1) - self._column(data, ACT_P2)

    def forces(self, data: mujoco.MjData) -> np.ndarray:
        """Actuator forces [N] or torques [N·m] as MuJoCo applies them (hydraulic minus
        friction)."""
        return self._column(data, ACT_FORCE)

    def hydraulic_forces(self, data: mujoco.MjData) -> np.ndarray:
        """Hydraulic forces A1·P1 − A2·P2 [N] or [N·m] (before friction)."""
        return np.array(
            [
                piston_force(data.act[a + ACT_P1], data.act[a + ACT_P2], p)
                for a, p in zip(self.act_adrs, self.params, strict=True)
            ]
        )

    def friction_forces(self, data: mujoco.MjData) -> np.ndarray:
        """Friction each actuator applied in the last step, F_fr [N] or [N·m] (resisting
        motion: positive along positive velocity)."""
        return self.hydraulic_forces(data) - self.forces(data)

    def bristles(self, data: mujoco.MjData) -> np.ndarray:
        """Friction bristle deflections z [m] or [rad]."""
        return self._column(data, ACT_BRISTLE)

    def piston_positions(self, data: mujoco.MjData) -> np.ndarray:
        """Piston positions y in [0, stroke] [m] or [rad]."""
        return np.array(
            [
                piston_position(data.actuator_length[i], p)
                for i, p in zip(self.actuator_ids, self.params, strict=True)
            ]
        )

    # ----------------------------------------------------------------------------- callback
    def act_dyn(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None:
        """Registry entry point; does the work on the last hydraulic actuator's call."""
        if actuator_id != self._last_id:
            return
        act = data.act.tolist()
        ctrl = data.ctrl.tolist()
        length = data.actuator_length.tolist()
        velocity = data.actuator_velocity.tolist()
        act_dot = data.act_dot
        dt = model.opt.timestep
        single_stage = model.opt.integrator in _SINGLE_STAGE
        for i, a, p in zip(self.actuator_ids, self.act_adrs, self.params, strict=True):
            x_sp, p1, p2, z, v_sp, force = act[a : a + ACT_DIM]
            v = velocity[i]
            if not math.isfinite(length[i] + v + x_sp + p1 + p2 + z + v_sp):
                self._diverged(data, i, f"length={length[i]}, velocity={v}, act={act[a : a + 6]}")
            y = piston_position(length[i], p)
            if single_stage:
                x_n, p1_n, p2_n, f_n, z_n, vs_n = actuator_step(
                    x_sp, p1, p2, ctrl[i], y, v, dt, p, z, v_sp
                )
                d0 = (x_n - x_sp) / dt
                d1 = (p1_n - p1) / dt
                d2 = (p2_n - p2) / dt
                d3 = (f_n - force) / dt
                d4 = (z_n - z) / dt
                d5 = (vs_n - v_sp) / dt
            else:
                d0, d1, d2, d4, d5 = actuator_derivatives(x_sp, p1, p2, ctrl[i], y, v, p, z, v_sp)
                stick = p.friction.stick_stiffness if p.friction.static > 0.0 else 0.0
                d3 = p.area_a * d1 - p.area_b * d2 - stick * d4
            if not math.isfinite(d0 + d1 + d2 + d3 + d4 + d5):
                self._diverged(data, i, f"x_sp={x_sp}, P1={p1}, P2={p2}, velocity={v}")
            act_dot[a] = d0
            act_dot[a + 1] = d1
            act_dot[a + 2] = d2
            act_dot[a + 3] = d4
            act_dot[a + 4] = d5
            act_dot[a + 5] = d3

    def _diverged(self, data: mujoco.MjData, actuator_id: int, detail: str) -> None:
        name = self.names[self.actuator_ids.index(actuator_id)]
        raise SimulationDiverged(
            f"hydraulic actuator {name!r}: non-finite state at t = {data.time:.6g} s ({detail})"
        )

    def kernel_register(self) -> bool:
        """Register with the compiled kernel's registry (called by :func:`callbacks.register`);
        False if the kernel is unavailable."""
        if not kernel.available():
            return False
        kernel.register(self)
        self._pending = kernel.pending_flag()
        return True

    def check(self, data: mujoco.MjData) -> None:
        """Raise :class:`SimulationDiverged` naming the actuator if the compiled callback met a
        non-finite state or derivative since the last check (the Python callback raises inside
        ``mj_step`` instead; then this is a no-op)."""
        kernel.check(self.model, self.names)

    def guard(self, data: mujoco.MjData) -> DivergenceGuard:
        """The :class:`~hapto_sim.divergence.DivergenceGuard` of ``data`` with this model's
        hydraulic stroke, speed and pressure bounds (built once per ``data``)."""
        g = self._guard
        if g is None or g.data is not data:
            g = self._guard = DivergenceGuard(
                self.model,
                data,
                list(zip(self.actuator_ids, self.act_adrs, self.params, strict=True)),
            )
        return g

    def step(self, data: mujoco.MjData, nstep: int = 1) -> None:
        """``mj_step`` ``nstep`` times, then :meth:`check` (see :func:`callbacks.step`) and the
        divergence guard (MuJoCo's instability warnings, stroke, speed and pressure bounds).

        Raises:
            SimulationDiverged: naming the actuator or joint and the time.
        """
        model, sleep = self.model, self.sleep
        if sleep.enabled:
            sleep.resume(model, data)
            mujoco.mj_step(model, data, nstep)
            sleep.record(data)
        else:
            mujoco.mj_step(model, data, nstep)
        pending = self._pending
        if pending is not None and pending.value:
            self.check(data)
        g = self._guard
        if g is None or g.data is not data:
            g = self.guard(data)
        g.check()

    def close(self) -> None:
        """Unregister from the callback registry (a no-op once the model is gone)."""
        model = self._model_ref()
        if model is not None:
            callbacks.unregister(model)
