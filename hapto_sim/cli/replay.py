"""``hapto-sim replay``: re-simulate a session log from its recorded inputs."""

from __future__ import annotations

import argparse
import json

from hapto_sim.cli.options import PLOT_SUFFIXES, progress_printer
from hapto_sim.validation import output_file, regular_file, write_error

DESCRIPTION = """\
Re-simulate a session log (from `hapto-sim check --out DIR` or a browser session) from its
recorded inputs: the hand target, stylus button and clutch of every control step, and the
phase sequence. The task file, seed and fixture setting come from the log's header. On the same
machine the replayed states are identical to the recorded ones.

--plot writes the session in the style of the thesis' Figs. 4.5 and 4.6, with the phases
marked: desired tool position, its error and the haptic forces; desired joint angles, joint
errors and valve signals.

--salvage reads a corrupted log by skipping its damaged records and replays the rows that can
be read from the start up to the first lost one (a torn tail is always tolerated).

exit codes: 0 replay identical, 1 it differs or the replayed physics diverged, 2 bad input (not
a session log, a malformed header or input channel, task file gone).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="re-simulate a session log deterministically; plot it",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="session log (.hslog)")
    p.add_argument("--json", action="store_true", help="print {identical, max_state_difference}")
    p.add_argument("--plot", default=None, metavar="out.png",
                   help="write a Fig. 4.5/4.6 plot (.png, .pdf or .svg)")  # fmt: skip
    p.add_argument("--salvage", action="store_true",
                   help="replay what can be read of a corrupted log")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hapto_sim.tasks.runner import replay_log

    plot = output_file(args.plot, PLOT_SUFFIXES, "--plot figure") if args.plot else None
    regular_file(args.log, "session log")
    progress = progress_printer("replaying", not args.json)
    result = replay_log(args.log, progress=progress, salvage=args.salvage)
    if progress is not None:
        progress(1.0)
    if plot is not None:
        from hapto_sim.tasks.plot import plot_session

        try:
            plot_session(result.log, plot)
        except OSError as exc:
            raise write_error(plot, "--plot figure", exc) from None
    log = result.log
    summary = {
        "identical": result.identical,
        "max_state_difference": result.max_state_difference,
        "steps": result.steps,
        "task": log.meta.get("task"),
        "truncated": log.truncated,
        "rows_in_log": len(log),
        "skipped_records": len(log.corrupt),
    }
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(f"task        {summary['task']}")
        print(f"steps       {result.steps}" + (" (log truncated)" if log.truncated else ""))
        if log.corrupt:
            print(
                f"salvaged    {len(log.corrupt)} damaged record(s) skipped; replayed "
                f"{result.steps} of {len(log)} readable rows"
            )
        print(f"identical   {'yes' if result.identical else 'NO'}")
        print(f"max |Δstate| {result.max_state_difference:.3g}")
        if args.plot:
            print(f"wrote plot to {args.plot}")
    return 0 if result.identical else 1
