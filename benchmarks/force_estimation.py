"""Tool-tip force estimated from chamber pressures against MuJoCo's true contact force, per task.

    python benchmarks/force_estimation.py [--json] [TASK ...]

Every task of ``tasks/`` (composite tasks step by step) runs headless with its scripted operator
and fixtures; after each control period :class:`hapto_sim.control.tool_force.ToolForceEstimator`
estimates the force of the environment on the tool from the six chamber-pressure pairs, and
:func:`~hapto_sim.control.tool_force.tool_contact_force` sums MuJoCo's contact forces on the tool
head. Both are low-passed at 10 Hz (what a haptic master can render). Per task:

- ``working_load_n``: the 95th percentile of the true force's magnitude (the load the task works
  against: pulling the key, lifting the string, turning the nut);
- ``rms_error_n``: RMS of |estimate − true| over the whole run;
- ``relative``: their ratio (target < 0.10).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from _common import emit

from hapto_sim.control.tool_force import ToolForceEstimator, tool_bodies, tool_contact_force
from hapto_sim.hydraulics import installed
from hapto_sim.session import ScriptedInputs, TaskRun
from hapto_sim.tasks import load_tasks

TASKS = Path(__file__).resolve().parents[1] / "tasks"
CUTOFF_HZ = 10.0


def _lowpass(x: np.ndarray, dt: float) -> np.ndarray:
    alpha = dt / (dt + 1.0 / (2.0 * math.pi * CUTOFF_HZ))
    out = np.empty_like(x)
    acc = np.zeros(x.shape[1])
    for k in range(len(x)):
        acc = acc + alpha * (x[k] - acc)
        out[k] = acc
    return out


def run(task) -> tuple[np.ndarray, np.ndarray, float]:  # type: ignore[no-untyped-def]
    """(estimates, truths, dt) over every step of ``task`` (composite: all its steps)."""
    est_rows, true_rows = [], []
    objects = None
    dt = 1.0 / task.control_rate
    for step in task.steps or (task,):
        run = TaskRun(step, initial_objects=objects)
        try:
            loop = run.loop
            estimator = ToolForceEstimator(loop.model, loop.hydraulics, loop.tool_tip_site)
            bodies = tool_bodies(loop.model)
            source = ScriptedInputs(run)  # the script, then SETTLE_TIME
            with installed():
                while (inputs := source(run)) is not None and run.failure is None:
                    run.advance_to(inputs.phase)
                    run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                    est_rows.append(estimator.update(loop.data))
                    true_rows.append(tool_contact_force(loop.model, loop.data, bodies))
            objects = run.object_positions()
        finally:
            run.close()
    return np.array(est_rows), np.array(true_rows), dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line")
    parser.add_argument("tasks", nargs="*", help="task names (default: all)")
    args = parser.parse_args()
    tasks = load_tasks(TASKS)
    result: dict[str, dict[str, float]] = {}
    for task in tasks:
        if args.tasks and task.name not in args.tasks:
            continue
        if not args.json:
            print(f"  {task.name} ...", file=sys.stderr)
        est, true, dt = run(task)
        est_f, true_f = _lowpass(est, dt), _lowpass(true, dt)
        err = np.linalg.norm(est_f - true_f, axis=1)
        load = float(np.percentile(np.linalg.norm(true_f, axis=1), 95))
        rms = float(np.sqrt(np.mean(err**2)))
        result[task.name] = {
            "rms_error_n": rms,
            "working_load_n": load,
            "relative": rms / load if load > 0.0 else float("inf"),
        }
    if args.json:
        import json

        print(json.dumps({"tasks": result}, allow_nan=False))
    else:
        emit({k: f"{v['rms_error_n']:.2f} N / {v['working_load_n']:.1f} N = "
              f"{v['relative']:.3f}" for k, v in result.items()}, False)  # fmt: skip


if __name__ == "__main__":
    main()
