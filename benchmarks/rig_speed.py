"""Real-time factor of the 1-DOF bilateral rig on one core, and the cost of its hydraulic
actuator against the same model with a plain motor, measured in one run.

    python benchmarks/rig_speed.py [--json] [--duration 10]

Prints {realtime_factor_<controller>..., realtime_factor (the slowest), hydraulic_us_per_step,
motor_us_per_step, ratio, backend}. Target: realtime_factor >= 50 on one core.
"""

from __future__ import annotations

import argparse

import mujoco
from _common import add_common_args, best_of, emit, pin_core

from hapto_sim.control import make_controller
from hapto_sim.hydraulics import callbacks, compile_model, installed
from hapto_sim.rig.experiment import run_rig
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RIG_DIR, RigConfig, RigSim

STEPS = 20_000


def _motor_rig() -> tuple[mujoco.MjModel, mujoco.MjData]:
    def to_motor(spec: mujoco.MjSpec) -> None:
        valve = spec.actuator("valve")
        valve.dyntype = mujoco.mjtDyn.mjDYN_NONE
        valve.actdim = 0
        valve.actearly = False
        valve.ctrlrange = [-1e4, 1e4]

    model = compile_model(RIG_DIR / "scene.xml", edit=to_motor)
    return model, mujoco.MjData(model)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--duration", type=float, default=10.0)
    args = parser.parse_args()
    core = pin_core(args.core)

    result: dict[str, object] = {"core": core}
    factors = []
    for name, ks in (("force", 125e3), ("free", 0.0), ("combined", 125e3)):
        params = RigParams(env_stiffness=ks)
        rf = max(
            run_rig(
                make_controller(name, None, params),
                RigConfig(params=params),
                OperatorInput("step"),
                duration=args.duration,
            ).realtime_factor
            for _ in range(3)
        )
        result[f"realtime_factor_{name}"] = rf
        factors.append(rf)
    result["realtime_factor"] = min(factors)

    sim = RigSim(RigConfig())
    with installed():
        result["backend"] = callbacks.active_backend() or "python"
        hyd = best_of(lambda: [sim.step(1.0, 0.0, 0.0) for _ in range(STEPS)])
    sim.close()
    model, data = _motor_rig()
    data.ctrl[0] = 100.0
    motor = best_of(lambda: [mujoco.mj_step(model, data) for _ in range(STEPS)])
    result["hydraulic_us_per_step"] = 1e6 * hyd / STEPS
    result["motor_us_per_step"] = 1e6 * motor / STEPS
    result["ratio"] = hyd / motor
    emit(result, args.json)


if __name__ == "__main__":
    main()
