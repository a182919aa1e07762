"""Wall time of `hapto-sim check tasks/` (every task with its scripted operator), in one run.

    python benchmarks/check_tasks.py [--json] [--no-fixtures]

Prints {wall_s, simulated_s, realtime_factor, tasks, completed}. Target: all tasks together in
under 2 minutes on this machine (the CI runs them twice: with and without fixtures).
"""

from __future__ import annotations

import argparse
import time

from _common import add_common_args, emit, pin_core

from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import run_task
from hapto_sim.tasks import load_tasks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--no-fixtures", action="store_true")
    args = parser.parse_args()
    pin_core(args.core)
    tasks = load_tasks([TASKS_DIR])
    t0 = time.perf_counter()
    results = [run_task(t, fixtures=not args.no_fixtures) for t in tasks]
    wall = time.perf_counter() - t0
    simulated = sum(r.duration for r in results)
    emit(
        {
            "wall_s": wall,
            "simulated_s": simulated,
            "realtime_factor": simulated / wall,
            "tasks": len(results),
            "completed": sum(r.completed for r in results),
            "target_wall_s": 120.0,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
