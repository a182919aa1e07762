"""The 1-DOF bilateral rig (Fig. 3.5) in MuJoCo, with the hydraulic actuator model installed.

The MJCF lives in ``models/rig/``: ``scene.xml`` keeps the environment spring in contact
throughout (F_l = k_s·x_s, (3.8)); ``scene_free.xml`` moves freely and makes contact at
x_s = 20 mm (a dead-band tendon spring). Parameters other than the file's Table 3.1 defaults are
written into the spec before compiling, so one file serves every ``RigParams``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.hydraulics import (
    RIG_FRICTION,  # noqa: F401  (the rig's friction, Section 5.4.3.2; re-exported)
    ActuatorParams,
    FrictionParams,
    HydraulicActuators,
    SupplyParams,
    ValveParams,
    compile_model,
    rig_cylinder,
)
from hapto_sim.paths import MODELS_DIR
from hapto_sim.rig.params import RigParams

RIG_DIR: Path = MODELS_DIR / "rig"

#: Names of the plant state (3.12), in order.
STATE_NAMES: tuple[str, ...] = ("xs", "xs_dot", "PL", "xsp", "xm", "xm_dot")


@dataclass(frozen=True)
class RigConfig:
    """How to build the rig."""

    params: RigParams = RigParams()
    """Plant parameters (Table 3.1 by default)."""
    contact_at: float | None = None
    """None: the spring is in contact throughout (F_l = k_s·x_s); otherwise free motion until
    x_s reaches this position [m], then F_l = k_s·(x_s − contact_at)."""
    friction: FrictionParams = FrictionParams()
    """Piston friction (3.9); frictionless by default, as in the control design."""
    timestep: float = 1e-3
    """Physics time step [s]."""
    integrator: Literal["semi-implicit", "rk4"] = "semi-implicit"
    """"semi-implicit": the project's hydraulic step with MuJoCo's implicitfast (the default,
    cheapest); "rk4": MuJoCo's RK4 over the true derivatives, about 1800× more accurate at 1 ms
    and 1.7× the cost (docs/hydraulics.md), for where accuracy matters."""

    def __post_init__(self) -> None:
        if not isinstance(self.params, RigParams):
            raise InvalidParameter("RigConfig.params must be a RigParams")
        if self.contact_at is not None and not (-0.1 < self.contact_at < 0.1):
            raise InvalidParameter(
                f"contact position {self.contact_at} m is outside the rig's stroke (±0.1 m)"
            )
        if self.integrator not in ("semi-implicit", "rk4"):
            raise InvalidParameter(
                f"integrator must be 'semi-implicit' or 'rk4', got {self.integrator!r}"
            )
        if not (0.0 < self.timestep <= 0.005):
            raise InvalidParameter(f"timestep must be in (0, 0.005] s, got {self.timestep}")

    def load_force(self, x_s: float) -> float:
        """F_l [N] of (3.8) at piston position ``x_s`` [m], with the contact position."""
        k = self.params.env_stiffness
        if self.contact_at is None:
            return k * x_s
        return k * (x_s - self.contact_at) if x_s > self.contact_at else 0.0

    def cylinder(self) -> ActuatorParams:
        """The hydraulic actuator parameters implied by :attr:`params`."""
        p = self.params
        return rig_cylinder(
            area=p.piston_area,
            compliance=p.compliance,
            supply=SupplyParams(supply_pressure=p.supply_pressure, tank_pressure=p.tank_pressure),
            valve=ValveParams(
                discharge_coefficient=p.discharge_coefficient,
                fluid_density=p.fluid_density,
                area_gradient=p.area_gradient,
                spool_gain=p.spool_gain,
                time_constant=p.valve_time_constant,
            ),
            friction=self.friction,
        )


class RigSim:
    """A MuJoCo rig with its hydraulic actuator registered.

    Step it inside :func:`hapto_sim.hydraulics.installed`.
    """

    def __init__(self, config: RigConfig = RigConfig()) -> None:
        self.config = config
        p = config.params
        scene = "scene.xml" if config.contact_at is None else "scene_free.xml"

        def edit(spec: mujoco.MjSpec) -> None:
            spec.option.timestep = config.timestep
            if config.integrator == "rk4":
                spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
                spec.actuator("valve").actearly = False
            slave = spec.joint("slave_joint")
            slave.damping[0] = p.viscous_damping
            spec.body("slave_piston").mass = p.piston_mass
            master = spec.joint("master_joint")
            master.damping[0] = p.master_damping
            master.stiffness[0] = p.arm_stiffness
            spec.body("master_stylus").mass = p.master_mass
            spring = spec.tendon("environment_spring")
            spring.stiffness[0] = p.env_stiffness
            if config.contact_at is not None:
                spring.springlength = [-1.0, config.contact_at]

        self.model = compile_model(RIG_DIR / scene, edit=edit)
        self.data = mujoco.MjData(self.model)
        self.hydraulics = HydraulicActuators(self.model, {"valve": config.cylinder()})
        self.hydraulics.reset(self.data)
        self._valve = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "valve")
        self._fm = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "master_force")
        self._fh = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "operator_force")
        self._adr = self.hydraulics.act_adrs[0]
        mujoco.mj_forward(self.model, self.data)

    @property
    def timestep(self) -> float:
        return self.model.opt.timestep

    def set_state(self, x: np.ndarray | list[float] | tuple[float, ...]) -> None:
        """Set the plant state (3.12) [x_s, ẋ_s, P_L, x_sp, x_m, ẋ_m] (SI units).

        The chamber pressures are P1 = (P_s + P_r + P_L)/2, P2 = (P_s + P_r − P_L)/2.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            raise InvalidParameter(f"rig state must be 6 finite numbers, got {x.tolist()}")
        d = self.data
        d.qpos[:] = [x[0], x[4]]
        d.qvel[:] = [x[1], x[5]]
        s = self.config.params
        mid = s.supply_pressure + s.tank_pressure
        self.hydraulics.set_state(
            d, "valve", spool=x[3], p1=0.5 * (mid + x[2]), p2=0.5 * (mid - x[2])
        )
        mujoco.mj_forward(self.model, d)

    def state(self) -> tuple[float, float, float, float, float, float]:
        """The plant state (3.12) [x_s, ẋ_s, P_L, x_sp, x_m, ẋ_m]."""
        d = self.data
        qpos, qvel, act = d.qpos, d.qvel, d.act
        a = self._adr
        return (
            float(qpos[0]),
            float(qvel[0]),
            float(act[a + 1] - act[a + 2]),
            float(act[a]),
            float(qpos[1]),
            float(qvel[1]),
        )

    def load_force(self) -> float:
        """F_l [N] at the current state: the environment spring's force on the rod (3.8), what
        the rod-end force sensor reads. Computed from x_s, since MuJoCo's ``qfrc_spring`` after
        a step still belongs to the state before it."""
        return self.config.load_force(float(self.data.qpos[0]))

    def slave_acceleration(self) -> float:
        """ẍ_s [m/s²] of the last step (the acceleration at the state before it)."""
        return float(self.data.qacc[0])

    def slave_acceleration_with(self, u: float) -> float:
        """ẍ_s [m/s²] at the current state if the valve is driven with ``u`` [V] this step.

        With ``actearly`` the piston already feels this step's pressure change, so the exact
        acceleration depends on u; it does not depend on F_m or F_h. Costs one ``mj_forward``.
        """
        self.data.ctrl[self._valve] = u
        mujoco.mj_forward(self.model, self.data)
        return float(self.data.qacc[0])

    def step(self, u: float, f_m: float, f_h: float) -> None:
        """Apply valve voltage u [V], master force F_m [N] and operator force F_h [N] for one
        physics step."""
        ctrl = self.data.ctrl
        ctrl[self._valve] = u
        ctrl[self._fm] = f_m
        ctrl[self._fh] = f_h
        self.hydraulics.step(self.data)

    def close(self) -> None:
        self.hydraulics.close()
