"""``hapto-sim check``: run live-line tasks headless with their scripted operators."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from hapto_sim.cli.options import add_bilateral, add_link, add_seed, parsed_link
from hapto_sim.validation import writable_dir

if TYPE_CHECKING:  # imported in run(): ``hapto-sim --help`` must not load the simulation
    from hapto_sim.session import TaskResult
    from hapto_sim.tasks.spec import TaskSpec

DESCRIPTION = """\
Run each task (a task file, or every *.toml in a directory) headless: the task's scripted
operator moves the simulated stylus, the virtual fixtures guide it, and the hydraulic arm does
the work in MuJoCo at the task's control rate (1 kHz). A task completes when every success
predicate holds and no failure predicate (collision with energised parts, forbidden-region
entry, valve saturation, time-out) has occurred.

With --link the slave's position commands cross a seeded model of the master-slave network
(delay, jitter, bursty loss, sample-and-hold; docs/teleoperation-link.md); the virtual fixtures
stay on the master side, as the thesis computes them. Each task's JSON entry then has "link":
its parameters and per-direction statistics (sent, received, lost, out of order, delay mean,
p95 and max), also written to the session log.
--bilateral runs every task in the arm's bilateral mode: the scripted operator's hand also
feels the environment force estimated from the chamber pressures, scaled (a task file's
[bilateral] table sets the scale and the passivity controller, and turns the mode on by
itself; --no-bilateral turns it off). The JSON then holds each task's "bilateral" report: the
master port energy per axis and the largest energy delivered to the operator beyond what the
feedback absorbed ("max_energy_delivered_j", bounded by "energy_bound_j").

A run whose physics diverges (MuJoCo's instability warnings, an actuator out of its stroke,
speed or pressure bounds) fails with one line naming the actuator or joint and the time.

exit codes: 0 all tasks completed, 1 a task failed or diverged, 2 bad input (e.g. a malformed
task file, an unwritable --out directory).
"""

_COLUMNS = (
    ("task", 28, "s"),
    ("done", 5, "s"),
    ("score", 5, ".0f"),
    ("time s", 7, ".1f"),
    ("dev mm", 7, ".2f"),
    ("mdev mm", 7, ".2f"),
    ("F N", 6, ".2f"),
    ("coll", 5, "d"),
    ("clear mm", 8, ".1f"),
    ("sat %", 6, ".1f"),
    ("wall s", 6, ".1f"),
)

#: Extra columns of a bilateral run: the largest felt force and the largest energy the force
#: feedback delivered to the operator beyond what it absorbed (bounded by E_max).
_BILATERAL_COLUMNS = (("felt N", 6, ".2f"), ("E_m mJ", 7, ".2f"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="run live-line tasks headless with their scripted operators",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="task files or directories")
    p.add_argument("--json", action="store_true", help='print {"tasks": [...]} to stdout')
    p.add_argument("--no-fixtures", action="store_true", help="run without the virtual fixtures")
    add_bilateral(p)
    add_seed(p, None, "seed of the scripted operators (default: each task's)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write one session log per task (a writable directory)")  # fmt: skip
    add_link(p)
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="run the tasks in parallel on N Ray workers (pip install -e '.[sweep]')",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="run on an existing Ray cluster (ray://HOST:PORT, or 'auto')",
    )
    p.add_argument(
        "--validate",
        action="store_true",
        help="only load and validate the task files (exit 0 if all are valid, 2 if not)",
    )
    p.set_defaults(func=run)


def _row(r: TaskResult) -> str:
    def mm(v: float | None) -> float | str:
        return "-" if v is None else 1e3 * v

    values = (
        r.task,
        "yes" if r.completed else "NO",
        r.score.total if r.score is not None else "-",
        r.duration,
        mm(r.max_path_deviation),
        mm(r.max_master_deviation),
        r.max_haptic_force,
        r.collisions,
        mm(r.min_clearance),
        100.0 * r.valve_saturation_fraction,
        r.wall_time,
    )
    cells = []
    for (_, width, fmt), v in zip(_COLUMNS, values, strict=True):
        cells.append(f"{v:>{width}}" if isinstance(v, str) else f"{v:>{width}{fmt}}")
    b = r.bilateral
    if b is not None:
        felt, energy = float(b["max_felt_force_n"]), 1e3 * float(b["max_energy_delivered_j"])  # type: ignore[arg-type]
        for (_, width, fmt), v in zip(_BILATERAL_COLUMNS, (felt, energy), strict=True):
            cells.append(f"{v:>{width}{fmt}}")
    return " ".join(cells)


def passed(r: TaskResult) -> bool:
    """Completed and scored at or above the pass mark."""
    return r.completed and r.score is not None and r.score.passed


def link_line(link: dict[str, object]) -> str:
    """The link statistics of a result in one line (both directions)."""
    parts = []
    for key, name in (("master_to_slave", "m->s"), ("slave_to_master", "s->m")):
        d = link[key]
        assert isinstance(d, dict)
        parts.append(
            f"{name} sent {d['sent']}, lost {d['lost']}, out of order {d['out_of_order']}, "
            f"delay mean/p95/max {1e3 * d['delay_mean']:.3g}/{1e3 * d['delay_p95']:.3g}/"
            f"{1e3 * d['delay_max']:.3g} ms"
        )
    return "; ".join(parts)


def _print(result: TaskResult) -> None:
    print(_row(result))
    if not result.completed:
        print(f"    failed: {result.failure_reason}")
    elif not passed(result):
        print(f"    score below the pass mark {result.score.pass_mark:.0f}")  # type: ignore[union-attr]
    if result.link is not None:
        print(f"    link: {link_line(result.link)}")
    if result.log:
        print(f"    log: {result.log}")
    for s in result.steps:
        if s.log:
            print(f"    log: {s.log}")


def _run_serial(tasks: list[TaskSpec], args: argparse.Namespace) -> list[TaskResult]:
    from hapto_sim.session import run_task

    tty = sys.stderr.isatty()
    results: list[TaskResult] = []
    for i, task in enumerate(tasks):
        label = f"[{i + 1}/{len(tasks)}] {task.name}"

        def progress(step: str, fraction: float, label: str = label) -> None:
            if tty:
                print(f"\r{label} {step} {100 * fraction:5.1f} %", end="", file=sys.stderr)

        if not tty and not args.json:
            print(f"{label} ...", file=sys.stderr)
        result = run_task(
            task,
            fixtures=not args.no_fixtures,
            seed=args.seed,
            out_dir=args.out,
            progress=progress,
            link=args.link_params,
            bilateral=args.bilateral,
        )
        if tty:
            print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
        results.append(result)
        if not args.json:
            _print(result)
    return results


def _run_parallel(tasks: list[TaskSpec], args: argparse.Namespace) -> list[TaskResult]:
    """The tasks on Ray (the sweep's machinery); rows printed in file order at the end."""
    from hapto_sim.sweep.execute import check_parallel

    def done(i: int, r: TaskResult) -> None:
        if not args.json:
            state = "completed" if r.completed else "FAILED"
            print(f"[{i + 1}/{len(tasks)}] {r.task}: {state}", file=sys.stderr)

    results = check_parallel(
        [t.path for t in tasks],
        jobs=args.jobs,
        address=args.address,
        fixtures=not args.no_fixtures,
        seed=args.seed,
        out_dir=args.out,
        on_result=done,
        link=args.link_params,
        bilateral=args.bilateral,
    )
    if not args.json:
        for result in results:
            _print(result)
    return results


def run(args: argparse.Namespace) -> int:
    from hapto_sim.exceptions import InvalidInput
    from hapto_sim.session import dumps
    from hapto_sim.tasks import load_tasks

    if args.seed is not None and args.seed < 0:
        raise InvalidInput(f"--seed must be an integer >= 0, got {args.seed}")
    args.link_params = parsed_link(args)
    if args.out is not None:
        writable_dir(args.out, "--out directory")
    tasks = load_tasks([Path(p) for p in args.paths])
    if not tasks:
        raise InvalidInput(f"no task files (*.toml) in {', '.join(args.paths)}")
    if args.validate:
        names = ", ".join(t.name for t in tasks)
        print(f"{len(tasks)} valid task file(s): {names}")
        return 0
    if not 1 <= args.jobs <= 1024:
        raise InvalidInput(f"--jobs must be 1 to 1024, got {args.jobs}")
    if not args.json:
        columns = _COLUMNS + (_BILATERAL_COLUMNS if args.bilateral else ())
        print(" ".join(f"{name:>{w}}" for name, w, _ in columns))
    parallel = args.jobs > 1 or args.address is not None
    results = (_run_parallel if parallel else _run_serial)(tasks, args)
    if args.json:
        entries = [{**r.as_dict(), "passed": passed(r)} for r in results]
        print(dumps({"tasks": entries}))
    else:
        ok = sum(passed(r) for r in results)
        print(f"{ok}/{len(results)} tasks passed")
    return 0 if all(passed(r) for r in results) else 1
