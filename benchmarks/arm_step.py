"""Cost of one MuJoCo step of the 6-DOF hydraulic arm against the same scene with plain motors,
measured in one run on one core, in thread CPU time.

    python benchmarks/arm_step.py [--json] [--core N] [--steps 20000]

Prints {hydraulic_us_per_step, motor_us_per_step, ratio, realtime_factor, backend, ...}.
Targets: realtime_factor >= 20 on one core, ratio <= 3. Both models use the scene's integrator
(implicitfast at 1 ms). The hydraulic valves get seeded random commands held for 0.1 s, so the
arm moves through its range; the motor arm (like for like) is driven by the joint torques the
hydraulic actuators produced at each step, so it passes through the same states and joint-limit
contacts (``motor_replay_qpos_drift`` says how close it stays).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
from _common import add_common_args, best_of, emit, pin_core

from hapto_sim.hydraulics import callbacks, compile_model, installed
from hapto_sim.kinematics import ARM_SCENE_XML
from hapto_sim.kinematics.arm_model import motor_arm_spec
from hapto_sim.scenes import load_scene


def _valves(model: mujoco.MjModel, steps: int) -> np.ndarray:
    """Seeded random valve voltages (steps, nu) [V], held for 0.1 s."""
    rng = np.random.default_rng(0)
    hold = int(round(0.1 / model.opt.timestep))
    levels = 10.0 * rng.uniform(-1.0, 1.0, ((steps + hold - 1) // hold, model.nu))
    return np.repeat(levels, hold, axis=0)[:steps]


def _drive(model: mujoco.MjModel, data: mujoco.MjData, rows: np.ndarray) -> None:
    ctrl = data.ctrl
    step = mujoco.mj_step
    for row in rows:
        ctrl[:] = row
        step(model, data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args()
    core = pin_core(args.core)

    scene = load_scene(ARM_SCENE_XML)
    m = scene.model
    volts = _valves(m, args.steps)
    motor_spec = motor_arm_spec(ARM_SCENE_XML)
    for act in motor_spec.actuators:
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    motor_model = compile_model(motor_spec)
    # The hydraulic actuators' seal friction is part of their force (the stick-slip bristle of
    # hapto_sim.hydraulics.friction), not a constraint: the motor arm solves the same (none).
    motor_data = mujoco.MjData(motor_model)
    joints = [motor_model.joint(int(j)).name for j in motor_model.actuator_trnid[:, 0]]
    dofs = [int(m.jnt_dofadr[m.joint(name).id]) for name in joints]
    # Record the hydraulic arm's joint torques along its run (the motors' commands).
    torques = np.empty((args.steps, motor_model.nu))
    with installed():
        backend = callbacks.active_backend()
        scene.reset()
        for k in range(args.steps):
            scene.data.ctrl[:] = volts[k]
            mujoco.mj_step(m, scene.data)
            torques[k] = scene.data.qfrc_actuator[dofs]

        def hydraulic() -> None:
            scene.reset()
            _drive(m, scene.data, volts)

        hyd = best_of(hydraulic)
    final_hyd = scene.data.qpos[: motor_model.nq].copy()
    scene.close()

    home = mujoco.mj_name2id(motor_model, mujoco.mjtObj.mjOBJ_KEY, "home")

    def motor() -> None:
        mujoco.mj_resetData(motor_model, motor_data)
        if home >= 0:
            mujoco.mj_resetDataKeyframe(motor_model, motor_data, home)
        _drive(motor_model, motor_data, torques)

    mot = best_of(motor)
    dt = m.opt.timestep
    emit(
        {
            "hydraulic_us_per_step": 1e6 * hyd / args.steps,
            "motor_us_per_step": 1e6 * mot / args.steps,
            "ratio": hyd / mot,
            "realtime_factor": args.steps * dt / hyd,
            "motor_replay_qpos_drift": float(np.max(np.abs(motor_data.qpos - final_hyd))),
            "backend": backend,
            "core": core,
            "clock": "thread_time",
        },
        args.json,
    )


if __name__ == "__main__":
    main()
