"""``hapto-sim serve``: browser operator training (viser)."""

from __future__ import annotations

import argparse
import sys
import time

from hapto_sim.cli.options import add_bilateral, add_link, integer, number, parsed_link
from hapto_sim.paths import TASKS_DIR, default_log_dir
from hapto_sim.validation import check_bindable, regular_file, writable_dir

#: Longest --duration of a server [s] (30 days).
MAX_SERVE_DURATION = 30 * 86400.0

DESCRIPTION = f"""\
Serve operator training in the browser: the live-line scene with the hydraulic arm, simulated
at its 1 kHz control rate in real time, a transform gizmo as the operator's hand, the simulated
haptic device and its force, the task's virtual fixtures, a task panel (Start, Pause, Reset,
instructions, status, timer, score, live plots), session logs and their replay.

The page is served on 127.0.0.1 only unless --host names another interface; bind beyond
loopback on trusted networks only (docs/security.md). The first browser tab to connect controls
the session; other tabs are read-only. Closing the controlling tab holds the arm (valves closed)
and keeps the log. Tasks: {TASKS_DIR}/*.toml (and --task). A browser picks tasks and logs by
name from lists the server builds at start-up; it cannot name a path.

Checked at start-up (exit 2 with one line): the --host address exists on this machine and the
port is free (a taken port is an error that names it; --port 0 picks a free port and prints it),
--log-dir is writable, --task is a regular task file. Session logs go to the per-user data
directory ($XDG_DATA_HOME/hapto_sim/sessions, by default ~/.local/share/hapto_sim/sessions)
unless --log-dir says otherwise. The page switches to a light rendering by itself when the
browser draws WebGL in software; --light starts in it and keeps it. Stop with Ctrl-C.

A session whose simulation diverges fails (its page says why, valves closed, log kept) and the
server prints one line naming the actuator or joint and the time; it keeps serving.

exit codes: 0 stopped, 1 a session's simulation diverged (or the physics thread failed), 2 bad
input (start-up checks).

--link puts a seeded model of the master-slave network (delay, jitter, bursty loss) between the
browser's master side and the arm, as `hapto-sim check --link` does; each session's log and
report hold its statistics.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="browser operator training (viser)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--task", metavar="FILE", help="task file to open first (default: free practice)"
    )
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to bind (127.0.0.1; others only when given)")  # fmt: skip
    p.add_argument("--port", type=integer(0, 65535), default=8080,
                   help="TCP port (default 8080; 0 picks a free one)")  # fmt: skip
    p.add_argument("--log-dir", default=None,
                   help="directory of the session logs (default: the per-user data directory, "
                        "~/.local/share/hapto_sim/sessions)")  # fmt: skip
    p.add_argument("--no-record", action="store_true", help="do not write session logs")
    p.add_argument("--light", action="store_true",
                   help="light rendering from the start, whatever the browser: simple lighting, "
                        "no shadows, fewer triangles, a resolution that adapts to hold 30 "
                        "frames/s (the page picks it by itself for software WebGL)")  # fmt: skip
    add_bilateral(p)
    p.add_argument("--duration", type=number(0.0, MAX_SERVE_DURATION, "s", lo_open=True),
                   default=None,
                   help="stop after this many seconds of wall time (default: until Ctrl-C; "
                   f"at most {MAX_SERVE_DURATION:g})")  # fmt: skip
    add_link(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hapto_sim.exceptions import InvalidInput
    from hapto_sim.ui.app import ServeApp

    link = parsed_link(args)
    check_bindable(args.host, args.port)
    if args.log_dir is None:
        args.log_dir = str(default_log_dir())
    if not args.no_record:
        writable_dir(args.log_dir, "--log-dir")
    if args.task is not None:
        regular_file(args.task, "task file")
    app = ServeApp(
        args.task,
        host=args.host,
        port=args.port,
        log_dir=args.log_dir,
        record=not args.no_record,
        light_graphics=args.light,
        link=link,  # type: ignore[arg-type]
        bilateral=args.bilateral,
    )
    try:
        app.start()
    except OSError as exc:
        raise InvalidInput(f"cannot listen on {args.host}:{args.port}: {exc}") from None
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"hapto-sim serve: listening on {args.host}, reachable from other machines",
              file=sys.stderr)  # fmt: skip
    print(f"hapto-sim serve: open {app.url}  (logs in {app.log_dir}/, Ctrl-C to stop)")
    reported = 0
    try:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
            for line in app.diverged[reported:]:
                print(f"hapto-sim serve: session failed: {line}", file=sys.stderr)
            reported = len(app.diverged)
            if app.pacer is not None and app.pacer.error is not None:
                print(f"hapto-sim serve: physics stopped: {app.pacer.error}", file=sys.stderr)
                return 1
    finally:
        app.stop()
    return 1 if app.diverged else 0
