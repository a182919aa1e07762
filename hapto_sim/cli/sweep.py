"""``hapto-sim sweep``: robustness campaigns over seeds, operators, links and parameters."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DESCRIPTION = """\
Expand a sweep file into runs (tasks × operators × fixtures × links × parameter points × seeds)
and run each as an ordinary headless task check, on Ray: a local Ray with --jobs workers by
default, or an existing cluster with --address. Rows go to DIR/results.parquet as runs finish;
re-running the same sweep into the same --out skips finished runs. DIR/report.html has the
success table and plots. Failed runs keep their session logs (DIR/logs/); --rerun RUN_ID re-runs
one row bit-exactly and writes its log. The sweep file is documented in docs/sweeps.md.

exit codes: 0 the sweep ran (failed runs are results, not errors); with --rerun: 0 the run
completed, 1 it failed; 2 bad input.
"""


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of workers, got {text!r}"
        ) from None
    if not 1 <= n <= 1024:
        raise argparse.ArgumentTypeError(f"expected 1 to 1024 workers, got {n}")
    return n


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="robustness campaigns: many task checks on Ray, with a report",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--jobs", type=_jobs, default=1, help="parallel workers (default 1)")
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="an existing Ray cluster: ray://HOST:PORT, or 'auto' for the one on this machine",
    )
    p.add_argument("--out", default="sweep-out", metavar="DIR", help="results folder")
    p.add_argument("--rerun", default=None, metavar="RUN_ID", help="re-run one row")
    p.add_argument("--dry-run", action="store_true", help="only count the runs")
    p.add_argument("--json", action="store_true", help="print a JSON summary (or the row)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hapto_sim.sweep import expand, load_sweep, rerun, run_sweep
    from hapto_sim.sweep.campaign import success_rows

    spec = load_sweep(args.sweep_file)
    if args.rerun is not None:
        row, result = rerun(spec, args.rerun, args.out)
        if args.json:
            entry = result.as_dict() if result is not None else row
            print(json.dumps({"tasks": [entry]}, allow_nan=False))
        else:
            print(f"{row['run_id']} {row['task']}: {'completed' if row['completed'] else 'FAILED'}")
            if not row["completed"]:
                print(f"    failed: {row['failure_reason']}")
            if row.get("log"):
                print(f"    log: {row['log']}")
        return 0 if row["completed"] else 1
    if args.dry_run:
        runs = expand(spec)
        print(json.dumps({"runs": len(runs)}) if args.json else f"{len(runs)} runs")
        return 0
    summary = run_sweep(spec, Path(args.out), jobs=args.jobs, address=args.address)
    if args.json:
        print(json.dumps(summary.as_dict(), allow_nan=False))
    else:
        import pyarrow.parquet as pq

        rows = pq.read_table(summary.results).to_pylist()
        table = success_rows(rows)
        widths = [max(len(str(r[i])) for r in table) for i in range(len(table[0]))]
        for r in table:
            print("  ".join(f"{str(c):<{w}}" for c, w in zip(r, widths, strict=True)))
        print(
            f"{summary.runs} runs ({summary.skipped} already done), {summary.failed} failed "
            f"this time, {summary.wall_s:.1f} s"
        )
        print(f"results: {summary.results}", file=sys.stderr)
        print(f"report: {summary.report}", file=sys.stderr)
    return 0
