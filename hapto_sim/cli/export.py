"""``hapto-sim export``: a session log as an HDF5 data set or a CSV table; old ``.hslog`` → MCAP."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hapto_sim.exceptions import InvalidInput

DESCRIPTION = """\
Convert a session log (.mcap) for other tools:

  --format hdf5  a robomimic-style data set (data/demo_0: actions, states, obs/*, dones; attrs
                 with the task file, the model XML and the metadata), one sample per control
                 step: the log is replayed to get the full state of every step
  --format csv   one topic as a table (t, then one column per value), e.g. --topic slave
  --format mcap  an old .hslog (format 1) converted into today's MCAP log, so it replays

Logs are MCAP files: Foxglove and the `mcap` Python package open them directly (see
docs/session-log.md).

exit codes: 0 written, 1 the replay for --format hdf5 did not reproduce the log (written
anyway), 2 bad input (unreadable or damaged log, unknown topic, unwritable output).
"""

FORMATS = ("hdf5", "csv", "mcap")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a session log as HDF5 (robomimic) or CSV; convert an old .hslog to MCAP",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="session log (.mcap, or .hslog for --format mcap)")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("--out", required=True, metavar="FILE", help="output file")
    p.add_argument("--topic", default=None, help="topic for --format csv (e.g. inputs, slave)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if not out.parent.is_dir():
        raise InvalidInput(f"{out}: its directory does not exist")
    if args.format == "hdf5":
        from hapto_sim.cli.options import progress_printer
        from hapto_sim.session.dataset import export_hdf5

        progress = progress_printer("replaying", True)
        done = export_hdf5(args.log, out, progress=progress)
        if progress is not None:
            progress(1.0)
        print(f"wrote {done.samples} samples (control steps) to {out}")
        if not done.replay.identical:
            print("the replay differs from the log's key frames", file=sys.stderr)
            return 1
    elif args.format == "csv":
        from hapto_sim.logs.export import export_csv

        if not args.topic:
            raise InvalidInput("--format csv needs --topic (e.g. inputs, master, slave)")
        n = export_csv(args.log, args.topic, out)
        print(f"wrote {n} rows of /{args.topic} to {out}")
    else:
        from hapto_sim.logs.export import convert_hslog

        done = convert_hslog(args.log, out)
        print(f"wrote {done.steps} control steps to {out}")
    sys.stdout.flush()
    return 0
