"""Tool-tip force estimated from chamber pressures against MuJoCo's true contact force, per task.

    python benchmarks/force_estimation.py [--json] [TASK ...]

Every task of ``tasks/`` (composite tasks step by step) runs headless with its scripted operator
and fixtures; after each control period :class:`hapto_sim.control.tool_force.ToolForceEstimator`
estimates the force of the environment on the tool from the six chamber-pressure pairs, and
:func:`~hapto_sim.control.tool_force.tool_contact_force` sums MuJoCo's contact forces on the tool
head. Both are low-passed at 10 Hz (what a haptic master can render). Per task:

- ``working_load_n``: the 95th percentile of the true force's magnitude (the load the task works
  against: pulling the key, lifting the string, turning the nut);
- ``rms_error_n``: RMS of |estimate − true| over the whole run, with measured pressures and an
  identified friction model (below) whose level the estimator adapts on line while the tool is
  free, in each task's ``approach`` phase
  (:class:`~hapto_sim.control.tool_force.ToolForceEstimator`, ``update(data, free=True)``;
  steps its contact test takes for a contact are left out);
- ``relative``: their ratio (target < 0.10);
- ``fixed_friction_rms_error_n`` / ``fixed_friction_relative``: the same sensing with the
  identified friction used as it is (no adaptation);
- ``friction_scale``: the adapted level θ per actuator at the end of the run (the plant's over
  the identified: 1/1.10 = 0.909 where it was excited);
- ``ideal_rms_error_n`` / ``ideal_relative``: the same with the simulator's own pressures and
  friction parameters.

The ideal estimate agrees with MuJoCo's contact force to round-off (1e-11 N): the estimator
never reads a contact force, but its model *is* the plant's (Pinocchio from the same MJCF, the
same stick–slip friction on the same velocities, exact pressures, one physics step per period),
so it inverts the step exactly. That shows the chain is complete, not how well a real machine
would do. The headline figure therefore feeds the estimator what a machine has
(:data:`SENSING`): each chamber pressure through a transducer with white noise of
:data:`PRESSURE_NOISE_PA` (0.1 % of a 250 bar full scale; a steady offset would add a constant
bias on top), and a friction model whose F_C and F_S are :data:`FRICTION_ERROR` times the
plant's (a 10 % identification error); joint angles and velocities stay exact (encoders). The
three estimators run on the same trajectory, the two with measured pressures on the same noise.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from _common import emit

from hapto_sim.control.tool_force import ToolForceEstimator, tool_bodies, tool_contact_force
from hapto_sim.hydraulics import installed
from hapto_sim.session import ScriptedInputs, TaskRun
from hapto_sim.tasks import load_tasks

TASKS = Path(__file__).resolve().parents[1] / "tasks"
CUTOFF_HZ = 10.0
#: σ of each chamber-pressure measurement [Pa] (0.1 % of a 250 bar transducer).
PRESSURE_NOISE_PA = 25e3
#: The estimator's F_C and F_S over the plant's [-] (a 10 % identification error).
FRICTION_ERROR = 1.10
#: Seed of the pressure noise.
SEED = 0
SENSING = {
    "pressure_noise_pa": PRESSURE_NOISE_PA,
    "friction_error": FRICTION_ERROR,
    "cutoff_hz": CUTOFF_HZ,
}


def _lowpass(x: np.ndarray, dt: float) -> np.ndarray:
    alpha = dt / (dt + 1.0 / (2.0 * math.pi * CUTOFF_HZ))
    out = np.empty_like(x)
    acc = np.zeros(x.shape[1])
    for k in range(len(x)):
        acc = acc + alpha * (x[k] - acc)
        out[k] = acc
    return out


def _measured(hydraulics, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    """Chamber pressures (P1, P2) per actuator [Pa] as transducers with white noise read them."""

    def read(data) -> np.ndarray:  # type: ignore[no-untyped-def]
        p = hydraulics.pressures(data).reshape(-1, 2)
        return p + rng.normal(0.0, PRESSURE_NOISE_PA, p.shape)

    return read


#: The phase in which the tool is known to be free (the friction adaptation runs).
FREE_PHASE = "approach"


def run(task):  # type: ignore[no-untyped-def]
    """(estimates with measured pressures and adapted friction, the same with the identified
    friction as it is, ideal estimates, truths, dt, last adapted friction levels) over every
    step of ``task`` (composite: all its steps)."""
    est_rows, fixed_rows, ideal_rows, true_rows = [], [], [], []
    scale: list[float] = []
    objects = None
    dt = 1.0 / task.control_rate
    rng = np.random.default_rng(SEED)
    for step in task.steps or (task,):
        run = TaskRun(step, initial_objects=objects)
        try:
            loop = run.loop
            hyd = loop.hydraulics
            ideal = ToolForceEstimator(loop.model, hyd, loop.tool_tip_site)
            identified = [
                replace(p.friction, coulomb=FRICTION_ERROR * p.friction.coulomb,
                        static=FRICTION_ERROR * p.friction.static)
                for p in hyd.params
            ]  # fmt: skip
            measured = _Shared(_measured(hyd, rng))
            estimator = ToolForceEstimator(
                loop.model, hyd, loop.tool_tip_site, friction=identified,
                pressures=measured.first, pressure_noise=PRESSURE_NOISE_PA,
            )  # fmt: skip
            fixed = ToolForceEstimator(
                loop.model, hyd, loop.tool_tip_site, friction=identified,
                pressures=measured.again,
            )  # fmt: skip
            bodies = tool_bodies(loop.model)
            source = ScriptedInputs(run)  # the script, then SETTLE_TIME
            with installed():
                while (inputs := source(run)) is not None and run.failure is None:
                    run.advance_to(inputs.phase)
                    run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                    free = run.phase == FREE_PHASE
                    est_rows.append(estimator.update(loop.data, free=free))
                    fixed_rows.append(fixed.update(loop.data))
                    ideal_rows.append(ideal.update(loop.data))
                    true_rows.append(tool_contact_force(loop.model, loop.data, bodies))
            objects = run.object_positions()
            scale = estimator.friction_scale.tolist()
        finally:
            run.close()
    arrays = (np.array(r) for r in (est_rows, fixed_rows, ideal_rows, true_rows))
    return (*arrays, dt, scale)


class _Shared:
    """One noisy reading per step for two estimators: ``first`` reads, ``again`` repeats it."""

    def __init__(self, read) -> None:  # type: ignore[no-untyped-def]
        self._read = read
        self._last: np.ndarray | None = None

    def first(self, data) -> np.ndarray:  # type: ignore[no-untyped-def]
        self._last = self._read(data)
        return self._last

    def again(self, data) -> np.ndarray:  # type: ignore[no-untyped-def]
        assert self._last is not None
        return self._last


def _rms(est: np.ndarray, true_f: np.ndarray, dt: float) -> float:
    err = np.linalg.norm(_lowpass(est, dt) - true_f, axis=1)
    return float(np.sqrt(np.mean(err**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line")
    parser.add_argument("tasks", nargs="*", help="task names (default: all)")
    args = parser.parse_args()
    tasks = load_tasks(TASKS)
    result: dict[str, dict[str, float | None]] = {}
    for task in tasks:
        if args.tasks and task.name not in args.tasks:
            continue
        if not args.json:
            print(f"  {task.name} ...", file=sys.stderr)
        est, fixed, ideal, true, dt, scale = run(task)
        true_f = _lowpass(true, dt)
        load = float(np.percentile(np.linalg.norm(true_f, axis=1), 95))
        rms, ideal_rms = _rms(est, true_f, dt), _rms(ideal, true_f, dt)
        fixed_rms = _rms(fixed, true_f, dt)
        result[task.name] = {
            "rms_error_n": rms,
            "working_load_n": load,
            "relative": rms / load if load > 0.0 else None,
            "fixed_friction_rms_error_n": fixed_rms,
            "fixed_friction_relative": fixed_rms / load if load > 0.0 else None,
            "friction_scale": scale,
            "ideal_rms_error_n": ideal_rms,
            "ideal_relative": ideal_rms / load if load > 0.0 else None,
        }
    if args.json:
        import json

        print(json.dumps({"sensing": SENSING, "tasks": result}, allow_nan=False))
    else:
        emit({k: f"{v['rms_error_n']:.2f} N / {v['working_load_n']:.1f} N = {v['relative']} "
              f"(friction not adapted {v['fixed_friction_rms_error_n']:.2f} N, "
              f"ideal sensing {v['ideal_rms_error_n']:.2g} N)" for k, v in result.items()},
             False)  # fmt: skip


if __name__ == "__main__":
    main()
