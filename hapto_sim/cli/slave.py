"""``hapto-sim slave``: the slave PC over UDP, for a master in another process or on a real
haptic device (docs/protocol.md)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from hapto_sim.exceptions import InvalidInput

DESCRIPTION = """\
Run the slave side of the teleoperator as a UDP server, at 1 kHz in real time: the 1-DOF rig
(--rig) under the slave half of a Chapter 5 controller, or the arm on a live-line task (--task
FILE) through the session engine (phases, fixtures, predicates, score, log with --out). It waits
for a master's first packet on --listen, answers every control period (docs/protocol.md: the
rig's feedback force, slave position, environment force and load pressure; the arm's tool tip in
master space, the haptic force to render and the task's status), and stops when the master says
goodbye, goes quiet for --idle-timeout seconds, --duration has passed, or the task has ended.
Listening on an address other than 127.0.0.1 exposes the simulator to the network: do so on a
trusted LAN only.

exit codes: 0 served (with --task: and the task passed), 1 no master came (with --task: or the
task failed), 2 bad input.
"""

EPILOG = """\
examples:
  hapto-sim slave --listen 127.0.0.1:47000 --rig
  python examples/udp_master.py --connect 127.0.0.1:47000 --duration 5
  hapto-sim slave --listen 127.0.0.1:47000 --task tasks/c_pull_upper_pin.toml --out logs/
  python examples/udp_master.py --connect 127.0.0.1:47000 --task tasks/c_pull_upper_pin.toml
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "slave",
        help="serve the slave side over UDP to a master (simulated or a real device)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--listen", required=True, metavar="HOST:PORT",
        help="address to listen on (port 0: any free port, printed on stderr)",
    )  # fmt: skip
    p.add_argument("--rig", action="store_true", help="serve the 1-DOF rig (Fig. 3.5)")
    p.add_argument(
        "--task", default=None, metavar="FILE",
        help="serve the arm on a live-line task (its session: phases, fixtures, score)",
    )  # fmt: skip
    p.add_argument("--out", default=None, metavar="DIR",
                   help="--task: write the session log there (a writable directory)")  # fmt: skip
    p.add_argument(
        "--controller", default="combined", choices=("force", "free", "combined"),
        help="Chapter 5 controller of the rig (combined)",
    )  # fmt: skip
    p.add_argument("--passivity", default="none", choices=("none", "tdpa", "wave"))
    p.add_argument("--wave-impedance", type=float, default=5.0, metavar="B")
    p.add_argument("--duration", type=float, default=3600.0, help="longest session [s] (3600)")
    p.add_argument("--wait", type=float, default=30.0, help="wait for a master [s] (30)")
    p.add_argument(
        "--idle-timeout", type=float, default=2.0, help="end after this long without packets (2 s)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object at the end")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(f"slave: {msg}", file=sys.stderr, flush=True)


def _counts(result: Any) -> str:
    inc = result.link["incoming"]
    return (
        f"{result.periods} periods ({result.late_periods} late), ended by {result.ended_by}; "
        f"sent {result.link['sent']}, received {inc['received']}, lost {inc['lost']}, out of "
        f"order {inc['out_of_order']}, one-way delay mean {1e3 * inc['delay_mean']:.3f} ms / "
        f"p95 {1e3 * inc['delay_p95']:.3f} ms"
    )


def _rig(args: argparse.Namespace) -> tuple[str, Callable[..., Any], Callable[[Any], int]]:
    """The rig's server: (label, serve(peer, **timing), exit code of its result)."""
    from hapto_sim.control import make_controller
    from hapto_sim.exceptions import InvalidParameter
    from hapto_sim.rig.experiment import default_stiffness
    from hapto_sim.rig.params import RigParams
    from hapto_sim.rig.sim import RigConfig
    from hapto_sim.teleop.passivity import PassivityParams
    from hapto_sim.teleop.rig_slave import serve_rig

    try:
        passivity = PassivityParams(args.passivity, wave_impedance=args.wave_impedance)
    except InvalidParameter as exc:
        raise InvalidInput(str(exc)) from None
    params = RigParams(env_stiffness=default_stiffness(args.controller))
    controller = make_controller(args.controller, None, params)

    def serve(peer: Any, **timing: Any) -> Any:
        result = serve_rig(peer, controller, RigConfig(params=params), passivity, **timing)
        if not args.json:
            print(f"slave: {_counts(result)}")
        return result

    return f"rig, {args.controller}", serve, lambda r: 0 if r.periods > 0 else 1


def _task(args: argparse.Namespace) -> tuple[str, Callable[..., Any], Callable[[Any], int]]:
    """The arm's task server (as :func:`_rig`)."""
    from hapto_sim.session import Session
    from hapto_sim.session.remote import serve_task
    from hapto_sim.tasks import load_task
    from hapto_sim.validation import regular_file, writable_dir

    regular_file(args.task, "task file")
    if args.out is not None:
        writable_dir(args.out, "--out directory")
    task = load_task(args.task)

    def serve(peer: Any, **timing: Any) -> Any:
        session = Session(task, log_dir=args.out, meta={"source": "hapto-sim slave"})
        result = serve_task(peer, session, **timing)
        if not args.json:
            r = result.result
            verdict = "no master" if r is None else ("passed" if result.passed else "FAILED")
            why = "" if r is None or r.failure_reason is None else f" ({r.failure_reason})"
            print(f"slave: task {task.name} {verdict}{why}; {_counts(result)}")
        return result

    return f"task {task.name}", serve, lambda r: 0 if r.passed else 1


def run(args: argparse.Namespace) -> int:
    from hapto_sim.session.result import dumps
    from hapto_sim.teleop.protocol import KIND_SLAVE
    from hapto_sim.teleop.udp import UdpPeer, parse_address

    if args.rig == (args.task is not None):
        raise InvalidInput("give one of --rig (the 1-DOF rig) or --task FILE (the arm) to serve")
    for name in ("duration", "wait", "idle_timeout"):
        value = getattr(args, name)
        if not (0.0 < value <= 86400.0):
            raise InvalidInput(f"--{name.replace('_', '-')} must be in (0, 86400] s, got {value}")
    label, serve, code = (_task if args.task is not None else _rig)(args)
    address = parse_address(args.listen, any_port=True)
    with UdpPeer(KIND_SLAVE, bind=address) as peer:
        _say(f"listening on {address[0]}:{peer.address[1]} ({label})")
        result = serve(
            peer, duration=args.duration, wait=args.wait, idle_timeout=args.idle_timeout,
            progress=_say,
        )  # fmt: skip
    if args.json:
        print(dumps(result.as_dict()))
    return code(result)
