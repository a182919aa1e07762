"""``hapto-sim replay``: re-simulate a session log from its recorded inputs."""

from __future__ import annotations

import argparse

from hapto_sim.cli.options import PLOT_SUFFIXES, progress_printer
from hapto_sim.validation import check_number, output_file, regular_file, write_error

DESCRIPTION = """\
Re-simulate a session log (.mcap, from `hapto-sim check --out DIR`, a sweep or a browser
session) through the session engine from its recorded inputs: the hand target, stylus button and
clutch of every control step, the phase sequence and the way the run ended. The task, seed,
fixture setting and a sweep's variation come from the log's metadata; the task file is the one
the log carries when the file on disk has changed or is gone (replay says so). The log is read
chunk by chunk (memory stays bounded). On the same machine the replayed state equals every
recorded key frame (the full MuJoCo state, every second, and as the run ended) bit for bit, and
the outcome (completed, failure reason, score) is the recorded one. An old .hslog is converted
to MCAP first; a log cut off by a crash replays up to its last complete chunk.

--from T resumes at the last key frame at or before T seconds (the run's full state restored
there, as an instructor seeks) and replays from there on.

--json prints {"tasks": [entry], "identical", "reproduced", "max_state_difference", "steps",
"keyframes", "from", ...} with the same per-task entry as `hapto-sim check --json` (strict
JSON).

--plot writes the session in the style of the thesis' Figs. 4.5 and 4.6, with the phases
marked: desired tool position, its error and the haptic forces; desired joint angles, joint
errors and valve signals.

--salvage reads a corrupted log and replays the steps that can be read from the start up to
the first damaged record (a torn tail is always tolerated).

exit codes: 0 replay identical and outcome reproduced (or none recorded), 1 it differs, 2 bad
input (not a session log, a malformed header or input channel, task file gone).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="re-simulate a session log deterministically; plot it",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="session log (.mcap, or an old .hslog)")
    p.add_argument("--from", dest="start", default=None, metavar="T",
                   help="resume at the last key frame at or before T [s]")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the replayed entry and the match")
    p.add_argument("--plot", default=None, metavar="out.png",
                   help="write a Fig. 4.5/4.6 plot (.png, .pdf or .svg)")  # fmt: skip
    p.add_argument("--salvage", action="store_true",
                   help="replay what can be read of a corrupted log")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hapto_sim.session import dumps, replay_log

    plot = output_file(args.plot, PLOT_SUFFIXES, "--plot figure") if args.plot else None
    start = None if args.start is None else check_number("--from", args.start, 0.0, 1e7, "s")
    regular_file(args.log, "session log")
    progress = progress_printer("replaying", not args.json)
    result = replay_log(args.log, progress=progress, salvage=args.salvage, start=start)
    if progress is not None:
        progress(1.0)
    if plot is not None:
        from hapto_sim.logs.export import read_any_log
        from hapto_sim.tasks.plot import plot_session

        log = read_any_log(args.log, salvage=args.salvage)
        try:
            plot_session(log, plot)
        except OSError as exc:
            raise write_error(plot, "--plot figure", exc) from None
    ok = result.identical and result.reproduced is not False
    summary = {
        "tasks": [result.result.as_dict()],
        "identical": result.identical,
        "reproduced": result.reproduced,
        "max_state_difference": result.max_state_difference,
        "steps": result.steps,
        "keyframes": result.keyframes,
        "from": result.start,
        "task": result.meta.get("task"),
        "truncated": result.truncated,
        "damage": result.damage,
        "skipped_records": result.skipped_records,
        "task_note": result.task_note,
        "converted_from": result.converted_from,
    }
    if args.json:
        print(dumps(summary))
    else:
        score = result.result.score
        if result.converted_from:
            print(f"converted   {result.converted_from} (.hslog) to MCAP for the replay")
        if result.task_note:
            print(f"note        {result.task_note}")
        print(f"task        {summary['task']}")
        if start is not None:
            print(f"from        t = {result.start:.3f} s (last key frame at or before {start:g})")
        print(f"steps       {result.steps}" + (" (log truncated)" if result.truncated else ""))
        if result.damage:
            print(f"read        {result.damage}")
        print(f"identical   {'yes' if result.identical else 'NO'} ({result.keyframes} key frames)")
        print(f"max |Δstate| {result.max_state_difference:.3g}")
        print(f"completed   {'yes' if result.result.completed else 'no'}")
        if result.result.failure_reason:
            print(f"failure     {result.result.failure_reason}")
        if score is not None:
            print(f"score       {score.total:.1f} / {score.max:.0f}")
        shown = {True: "reproduced", False: "DIFFERS from the log", None: "none recorded"}
        print(f"outcome     {shown[result.reproduced]}")
        if plot is not None:
            print(f"wrote plot to {plot}")
    return 0 if ok else 1
