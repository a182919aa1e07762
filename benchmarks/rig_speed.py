"""Real-time factor of the 1-DOF bilateral rig on one core, and the cost of its hydraulic
actuator against the same model with a plain motor, measured in one run (thread CPU time).

    python benchmarks/rig_speed.py [--json] [--core N] [--duration 10]

Prints {realtime_factor_<controller>..., realtime_factor (the slowest), call_realtime_factor_
<controller>..., call_realtime_factor, hydraulic_us_per_step, motor_us_per_step, ratio,
backend}. ``realtime_factor`` is the simulation loop's (as ``run_rig`` reports it, wall time);
``call_realtime_factor`` is simulated time over the thread CPU time of the whole ``run_rig``
call (stability checks, equilibrium and the Lyapunov post-pass included). Targets:
realtime_factor >= 50, call_realtime_factor >= 100 on one core. The motor rig (like for like)
carries the hydraulic rig's damping, stiffness, masses and seal friction and is driven by the
force the hydraulic actuator produced at each step, so both pass through the same states.
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np
from _common import add_common_args, best_of, emit, pin_core

from hapto_sim.control import make_controller
from hapto_sim.hydraulics import callbacks, compile_model, installed
from hapto_sim.rig.experiment import run_rig
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RIG_DIR, RigConfig, RigSim

STEPS = 20_000


def _motor_rig(like: mujoco.MjModel) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The rig with a plain force actuator as ``valve``, with the plant parameters (damping,
    stiffness, masses, seal friction, spring rest length) of the hydraulic rig ``like``."""

    def to_motor(spec: mujoco.MjSpec) -> None:
        valve = spec.actuator("valve")
        valve.dyntype = mujoco.mjtDyn.mjDYN_NONE
        valve.actdim = 0
        valve.actearly = False
        valve.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        valve.gainprm[0] = 1.0
        valve.biastype = mujoco.mjtBias.mjBIAS_NONE
        valve.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    model = compile_model(RIG_DIR / "scene.xml", edit=to_motor)
    model.opt.timestep = like.opt.timestep
    for name in (
        "dof_damping", "dof_frictionloss", "jnt_stiffness", "tendon_stiffness",
        "tendon_lengthspring", "tendon_frictionloss", "body_mass", "body_inertia",
    ):  # fmt: skip
        getattr(model, name)[:] = getattr(like, name)
    return model, mujoco.MjData(model)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--duration", type=float, default=10.0)
    args = parser.parse_args()
    core = pin_core(args.core)

    result: dict[str, object] = {"core": core}
    factors, calls = [], []
    for name, ks in (("force", 125e3), ("free", 0.0), ("combined", 125e3)):
        params = RigParams(env_stiffness=ks)
        rf, call = 0.0, math.inf
        for _ in range(3):
            c0 = time.thread_time()
            res = run_rig(
                make_controller(name, None, params),
                RigConfig(params=params),
                OperatorInput("step"),
                duration=args.duration,
            )
            call = min(call, time.thread_time() - c0)
            rf = max(rf, res.realtime_factor)
        result[f"realtime_factor_{name}"] = rf
        result[f"call_realtime_factor_{name}"] = args.duration / call
        factors.append(rf)
        calls.append(args.duration / call)
    result["realtime_factor"] = min(factors)
    result["call_realtime_factor"] = min(calls)

    sim = RigSim(RigConfig())
    start = mujoco.MjData(sim.model)
    mujoco.mj_copyData(start, sim.model, sim.data)
    valve = sim.model.actuator("valve").id
    forces = np.empty(STEPS)
    with installed():
        result["backend"] = callbacks.active_backend() or "python"
        for k in range(STEPS):
            sim.step(1.0, 0.0, 0.0)
            forces[k] = sim.data.actuator_force[valve]

        def hydraulic() -> None:
            mujoco.mj_copyData(sim.data, sim.model, start)
            for _ in range(STEPS):
                sim.step(1.0, 0.0, 0.0)

        hyd = best_of(hydraulic)
    final = sim.data.qpos.copy()
    model, data = _motor_rig(sim.model)
    sim.close()
    motor_valve = model.actuator("valve").id
    ctrl = data.ctrl

    def motor() -> None:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = start.qpos
        data.qvel[:] = start.qvel
        for k in range(STEPS):
            ctrl[motor_valve] = forces[k]
            mujoco.mj_step(model, data)

    motor_time = best_of(motor)
    motor = motor_time
    result["motor_replay_qpos_drift"] = float(np.max(np.abs(data.qpos - final)))
    result["hydraulic_us_per_step"] = 1e6 * hyd / STEPS
    result["motor_us_per_step"] = 1e6 * motor / STEPS
    result["ratio"] = hyd / motor
    emit(result, args.json)


if __name__ == "__main__":
    main()
