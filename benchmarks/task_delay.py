"""Task success against the master–slave link's delay: ``hapto-sim check --link`` over the tasks.

    python benchmarks/task_delay.py [--json] [--delays 0,0.05,0.1,0.25,0.5] [--loss 0.05]
        [--burst 2] [--jitter 0] [--seeds 0] [--operator average] [--tasks DIR_OR_FILES]
    python benchmarks/task_delay.py --thesis [--json]

Each task (default: every ``tasks/*.toml``) runs headless with its scripted operator, as
``hapto-sim check --link delay=D,jitter=J,loss=L,burst=B,seed=S`` does (the same
:func:`~hapto_sim.session.run_task` with the parsed link), at every one-way delay D [s] and
every seed. ``--operator`` replays the scripts as a preset operator of
:mod:`hapto_sim.tasks.operator_models` (its tremor, drift, pace and reaction time). Prints, per
delay, the tasks passed (completed and at or above the pass mark), the success rate, the mean
score and the mean task time, and per task and delay the score and the failure reason.

``--thesis`` compares every task without a link and under the thesis' link (Section 3.1:
0.5 ms ± 0.03 ms one way, 5 % loss in bursts of 2): completion, score, duration, path deviation
and haptic force, and their differences.

Scripted operators are open-loop: they do not wait to see the slave arrive (the presets of
``operator_models`` only retime the script), so delay only shifts the slave's motion behind the
hand; a task then fails only when the late slave misses a phase's window or the settle time
after the last waypoint. ``--wait-for-slave`` closes the loop the way an operator under delay
does (move and wait, :class:`~hapto_sim.session.inputs.MoveAndWaitInputs`): at each move he
waits to see the tool arrive across the link, then reacts, so every wait costs at least a round
trip and the task's time, its time score and, past its time-out, its success fall with delay.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _common import add_common_args, emit, pin_core

from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import TaskResult, run_task
from hapto_sim.session.variation import Variation
from hapto_sim.tasks import load_tasks
from hapto_sim.tasks.operator_models import PRESETS
from hapto_sim.teleop.link import THESIS_LINK, LinkParams, parse_link


def _passed(r: TaskResult) -> bool:
    return r.completed and r.score is not None and r.score.passed


def _entry(r: TaskResult) -> dict[str, object]:
    return {
        "completed": r.completed,
        "passed": _passed(r),
        "score": None if r.score is None else r.score.total,
        "duration": r.duration,
        "max_path_deviation": r.max_path_deviation,
        "max_haptic_force": r.max_haptic_force,
        "failure_reason": r.failure_reason,
    }


def _run(task, link: LinkParams | None, seed: int | None, variation: Variation | None, wait=False):
    return run_task(task, seed=seed, link=link, variation=variation, wait_for_slave=wait)


def curve(args: argparse.Namespace, tasks: list) -> dict[str, object]:
    delays = [float(d) for d in args.delays.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else [None]
    variation = None if args.operator is None else Variation({}, PRESETS[args.operator])
    rows: list[dict[str, object]] = []
    table = []
    for d in delays:
        results = []
        for seed in seeds:
            for task in tasks:
                spec = f"delay={d},jitter={args.jitter},loss={args.loss},burst={args.burst}"
                link = parse_link(spec + f",seed={seed or 0}")
                t0 = time.perf_counter()
                r = _run(task, link, seed, variation, args.wait_for_slave)
                results.append(r)
                rows.append({"delay": d, "seed": seed, "task": task.name, **_entry(r)})
                print(
                    f"delay {1e3 * d:6.1f} ms seed {seed} {task.name:24s} "
                    f"{'pass' if _passed(r) else 'FAIL'} score "
                    f"{r.score.total if r.score else float('nan'):5.1f} "
                    f"({time.perf_counter() - t0:.0f} s wall)",
                    file=sys.stderr,
                    flush=True,
                )
        n = len(results)
        ok = sum(_passed(r) for r in results)
        table.append(
            {
                "delay": d,
                "round_trip": 2 * d,
                "runs": n,
                "passed": ok,
                "success_rate": ok / n,
                "mean_score": sum(r.score.total for r in results if r.score) / n,
                "mean_duration": sum(r.duration for r in results) / n,
            }
        )
    return {
        "link": {"jitter": args.jitter, "loss": args.loss, "burst": args.burst},
        "operator": args.operator or "scripted",
        "wait_for_slave": args.wait_for_slave,
        "curve": table,
        "runs": rows,
    }


def thesis(tasks: list) -> dict[str, object]:
    rows = []
    for task in tasks:
        a, b = _run(task, None, None, None), _run(task, THESIS_LINK, None, None)
        ea, eb = _entry(a), _entry(b)

        def delta(key: str, ea=ea, eb=eb) -> float | None:
            x, y = ea[key], eb[key]
            return None if x is None or y is None else float(y) - float(x)  # type: ignore[arg-type]

        rows.append(
            {
                "task": task.name,
                "no_link": ea,
                "thesis_link": eb,
                "delta": {
                    k: delta(k)
                    for k in ("score", "duration", "max_path_deviation", "max_haptic_force")
                },
                "lost_master_to_slave": b.link["master_to_slave"]["lost"],  # type: ignore[index]
            }
        )
        print(f"{task.name}: {rows[-1]['delta']}", file=sys.stderr, flush=True)
    same = all(r["no_link"]["passed"] == r["thesis_link"]["passed"] for r in rows)
    return {"link": THESIS_LINK.as_dict(), "same_verdicts": same, "tasks": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--delays", default="0,0.05,0.1,0.25,0.5", help="one-way delays [s]")
    parser.add_argument("--jitter", type=float, default=0.0, help="jitter [s]")
    parser.add_argument("--loss", type=float, default=0.05, help="mean loss [-]")
    parser.add_argument("--burst", type=float, default=2.0, help="mean burst [packets]")
    parser.add_argument("--seeds", default="", help="seeds (default: each task's)")
    parser.add_argument("--operator", choices=sorted(PRESETS), default=None)
    parser.add_argument("--tasks", nargs="*", default=[str(TASKS_DIR)])
    parser.add_argument("--thesis", action="store_true", help="no link against the thesis link")
    parser.add_argument(
        "--wait-for-slave",
        action="store_true",
        help="closed-loop operator: move and wait to see the slave arrive (MoveAndWaitInputs)",
    )
    args = parser.parse_args()
    pin_core(args.core)
    tasks = load_tasks([Path(p) for p in args.tasks])
    t0 = time.perf_counter()
    out = thesis(tasks) if args.thesis else curve(args, tasks)
    out["wall_s"] = time.perf_counter() - t0
    emit(out, args.json)


if __name__ == "__main__":
    main()
