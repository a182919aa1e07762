"""Accuracy and cost of the hydraulic time integration against a reference with the same hold.

    python benchmarks/hydraulic_integration.py [--json]

The rig (Table 3.1 cylinder, spring in contact) under a proportional valve law that drives the
piston to 40 mm and back over 3 s. The law is evaluated once per physics step and held over it
(the zero-order hold of a digital controller). Each variant is compared with an independent
integration of the same equations (scipy DOP853, rtol 1e-11, restarted every step with the law
held as the simulation holds it: :func:`hapto_sim.rig.reference.simulate_reference` with
``hold=dt``), so the difference is integration error alone:

- the project's scheme (semi-implicit hydraulics once per step; implicitfast mechanics) at
  dt = 1, 0.5, 0.25 and 0.125 ms;
- MuJoCo's RK4 over the true derivatives (``RigConfig(integrator="rk4")``) at 1 ms.

Prints per variant the RMS error of x_s relative to its RMS [%], the worst P_L error [Pa] and
the CPU cost per simulated ms [µs] (``time.thread_time``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import installed, kernel
from hapto_sim.rig.reference import simulate_reference
from hapto_sim.rig.sim import RigConfig, RigSim

DURATION = 3.0


def law(t: float, state: tuple[float, ...], *_: float) -> tuple[float, float]:
    target = 0.04 if t < 1.5 else 0.0
    return 3.0 * (target - state[0]) / 0.04, 0.0


def run_variant(config: RigConfig, backend: str) -> tuple[np.ndarray, float]:
    """One row (x_s, P_L) per millisecond; cost in µs of CPU per simulated ms."""
    sim = RigSim(config)
    per_ms = int(round(1e-3 / config.timestep))
    rows = []
    try:
        with installed(backend):
            t0 = time.thread_time()
            for k in range(int(DURATION * 1000) * per_ms + 1):
                state = sim.state()
                if k % per_ms == 0:
                    rows.append((state[0], state[2]))
                u, _ = law(k * config.timestep, state)
                sim.step(u, 0.0, 0.0)
            cost = time.thread_time() - t0
    finally:
        sim.close()
    return np.array(rows[: int(DURATION * 1000) + 1]), 1e6 * cost / (DURATION * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    args = parser.parse_args()
    pin_core(args.core)
    backend = "c" if kernel.available() else "python"
    samples = np.arange(0.0, DURATION + 5e-4, 1e-3)
    result: dict[str, object] = {"backend": backend}
    for label, dt, integrator in (
        ("semi_implicit_1ms", 1e-3, "semi-implicit"),
        ("semi_implicit_0.5ms", 5e-4, "semi-implicit"),
        ("semi_implicit_0.25ms", 2.5e-4, "semi-implicit"),
        ("semi_implicit_0.125ms", 1.25e-4, "semi-implicit"),
        ("rk4_1ms", 1e-3, "rk4"),
    ):
        if not args.json:
            print(f"  {label} ...", file=sys.stderr)
        config = RigConfig(timestep=dt, integrator=integrator)  # type: ignore[arg-type]
        _, ref = simulate_reference(
            config, law, lambda t: 0.0, (0.0,) * 6, DURATION, sample_times=samples,
            method="DOP853", rtol=1e-11, hold=dt,
        )  # fmt: skip
        rows, cost = run_variant(config, backend)
        xs_ref, pl_ref = ref[:, 0], ref[:, 2]
        err = rows[:, 0] - xs_ref
        result[f"{label}_xs_rel_rms_pct"] = 100.0 * math.sqrt(np.mean(err**2) / np.mean(xs_ref**2))
        result[f"{label}_PL_max_err_Pa"] = float(np.max(np.abs(rows[:, 1] - pl_ref)))
        result[f"{label}_cpu_us_per_ms"] = cost
    emit(result, args.json)


if __name__ == "__main__":
    main()
