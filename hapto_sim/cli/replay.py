"""``hapto-sim replay``: re-simulate a session log from its recorded inputs."""

from __future__ import annotations

import argparse
import json
import sys

DESCRIPTION = """\
Re-simulate a session log (from `hapto-sim check --out DIR` or a browser session) from its
recorded inputs: the hand target, stylus button and clutch of every control step, and the
phase sequence. The task file, seed and fixture setting come from the log's header. On the same
machine the replayed states are identical to the recorded ones.

--plot writes the session in the style of the thesis' Figs. 4.5 and 4.6, with the phases
marked: desired tool position, its error and the haptic forces; desired joint angles, joint
errors and valve signals.

exit codes: 0 replay identical, 1 it differs, 2 bad input (not a session log, task file gone).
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
    p.add_argument("--plot", default=None, metavar="out.png", help="write a Fig. 4.5/4.6 plot")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hapto_sim.tasks.runner import replay_log

    tty = sys.stderr.isatty() and not args.json

    def progress(f: float) -> None:
        print(f"\rreplaying {100 * f:5.1f} %", end="", file=sys.stderr)

    result = replay_log(args.log, progress=progress if tty else None)
    if tty:
        print("\r" + " " * 30 + "\r", end="", file=sys.stderr)
    if args.plot:
        from hapto_sim.tasks.plot import plot_session

        plot_session(result.log, args.plot)
    summary = {
        "identical": result.identical,
        "max_state_difference": result.max_state_difference,
        "steps": result.steps,
        "task": result.log.meta.get("task"),
        "truncated": result.log.truncated,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"task        {summary['task']}")
        print(f"steps       {result.steps}" + (" (log truncated)" if result.log.truncated else ""))
        print(f"identical   {'yes' if result.identical else 'NO'}")
        print(f"max |Δstate| {result.max_state_difference:.3g}")
        if args.plot:
            print(f"wrote plot to {args.plot}")
    return 0 if result.identical else 1
