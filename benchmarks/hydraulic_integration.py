"""Accuracy and cost of the hydraulic time integration, measured in one run.

    python benchmarks/hydraulic_integration.py [--json]

The rig (Table 3.1 cylinder, spring in contact) under a proportional valve law that drives the
piston to 40 mm and back for 3 s, integrated by
  - the project's scheme (semi-implicit, activations advanced once per step; implicitfast
    mechanics) at dt = 1, 0.5 and 0.25 ms, and
  - MuJoCo's RK4 over the same activations (true derivatives from the callbacks) at 1 ms,
each compared with an independent Radau integration of the same equations (rtol 1e-9). Prints
per variant the RMS error of x_s relative to its RMS, the worst P_L error [Pa] and the cost
[µs per simulated ms].
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import HydraulicActuators, compile_model, installed, kernel
from hapto_sim.rig.reference import simulate_reference
from hapto_sim.rig.sim import RIG_DIR, RigConfig

DURATION = 3.0


def law(t: float, state: tuple[float, ...], *_: float) -> tuple[float, float]:
    target = 0.04 if t < 1.5 else 0.0
    return 3.0 * (target - state[0]) / 0.04, 0.0


def run_variant(dt: float, rk4: bool, backend: str) -> tuple[np.ndarray, float]:
    config = RigConfig()

    def edit(spec: mujoco.MjSpec) -> None:
        spec.option.timestep = dt
        if rk4:
            spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
            spec.actuator("valve").actearly = False

    model = compile_model(RIG_DIR / "scene.xml", edit=edit)
    data = mujoco.MjData(model)
    ha = HydraulicActuators(model, {"valve": config.cylinder()})
    ha.reset(data)
    per_ms = int(round(1e-3 / dt))
    rows = []
    with installed(backend):
        t0 = time.perf_counter()
        for k in range(int(DURATION * 1000) + 1):
            pl = data.act[1] - data.act[2]
            rows.append((data.qpos[0], pl))
            u, _ = law(k * 1e-3, (data.qpos[0],))
            data.ctrl[0] = u
            for _ in range(per_ms):
                mujoco.mj_step(model, data)
        wall = time.perf_counter() - t0
    ha.close()
    return np.array(rows), 1e6 * wall / (DURATION * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    args = parser.parse_args()
    pin_core(args.core)
    t, ref = simulate_reference(RigConfig(), law, lambda t: 0.0, (0.0,) * 6, DURATION)
    xs_ref, pl_ref = ref[:, 0], ref[:, 2]
    result: dict[str, object] = {}
    backend = "c" if kernel.available() else "python"
    for label, dt, rk4 in (
        ("semi_implicit_1ms", 1e-3, False),
        ("semi_implicit_0.5ms", 5e-4, False),
        ("semi_implicit_0.25ms", 2.5e-4, False),
        ("rk4_1ms", 1e-3, True),
    ):
        rows, cost = run_variant(dt, rk4, backend)
        err = rows[:, 0] - xs_ref
        result[f"{label}_xs_rel_rms"] = math.sqrt(np.mean(err**2) / np.mean(xs_ref**2))
        result[f"{label}_PL_max_err_Pa"] = float(np.max(np.abs(rows[:, 1] - pl_ref)))
        result[f"{label}_us_per_ms"] = cost
    result["backend"] = backend
    emit(result, args.json)


if __name__ == "__main__":
    main()
