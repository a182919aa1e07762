"""Cost of one MuJoCo step of the 6-DOF hydraulic arm against the same scene with plain motors,
measured in one run on one core.

    python benchmarks/arm_step.py [--json] [--steps 20000]

Prints {hydraulic_us_per_step, motor_us_per_step, ratio, realtime_factor, backend}.
Targets: realtime_factor >= 20 on one core, ratio <= 3. Both models use the scene's integrator
(implicitfast at 1 ms); the hydraulic valves and the motors get seeded random commands held for
0.1 s, so both arms move through their range.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
from _common import best_of, emit, pin_to_one_core

from hapto_sim.hydraulics import callbacks, compile_model, installed
from hapto_sim.kinematics import ARM_SCENE_XML
from hapto_sim.kinematics.arm_model import motor_arm_spec
from hapto_sim.scenes import load_scene


def _drive(model: mujoco.MjModel, data: mujoco.MjData, steps: int, scale: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    hold = int(round(0.1 / model.opt.timestep))
    for k in range(steps):
        if k % hold == 0:
            data.ctrl[:] = scale * rng.uniform(-1.0, 1.0, model.nu)
        mujoco.mj_step(model, data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args()
    core = pin_to_one_core()

    scene = load_scene(ARM_SCENE_XML)
    volts = np.full(scene.model.nu, 10.0)

    def hydraulic() -> None:
        scene.reset()
        _drive(scene.model, scene.data, args.steps, volts)

    with installed():
        backend = callbacks.active_backend()
        hyd = best_of(hydraulic)
    scene.close()

    motor_model = compile_model(motor_arm_spec(ARM_SCENE_XML))
    motor_data = mujoco.MjData(motor_model)
    torques = np.array([motor_model.actuator_ctrlrange[i, 1] for i in range(motor_model.nu)])

    def motor() -> None:
        mujoco.mj_resetDataKeyframe(motor_model, motor_data, 0)
        _drive(motor_model, motor_data, args.steps, torques)

    mot = best_of(motor)
    dt = scene.model.opt.timestep
    emit(
        {
            "hydraulic_us_per_step": 1e6 * hyd / args.steps,
            "motor_us_per_step": 1e6 * mot / args.steps,
            "ratio": hyd / mot,
            "realtime_factor": args.steps * dt / hyd,
            "backend": backend,
            "core": core,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
