"""``hapto-sim slave``: the slave PC over UDP, for a master in another process or on a real
haptic device (docs/protocol.md)."""

from __future__ import annotations

import argparse
import json
import sys

from hapto_sim.exceptions import InvalidInput

DESCRIPTION = """\
Run the slave side of the teleoperator as a UDP server: the 1-DOF rig (--rig) under the slave
half of a Chapter 5 controller, at 1 kHz in real time. It waits for a master's first packet on
--listen, answers every control period with the feedback force, the slave position, the
environment force and the load pressure (docs/protocol.md), and stops when the master says
goodbye, goes quiet for --idle-timeout seconds, or --duration has passed. Listening on an
address other than 127.0.0.1 exposes the simulator to the network: do so on a trusted LAN only.
"""

EPILOG = """\
examples:
  hapto-sim slave --listen 127.0.0.1:47000 --rig
  python examples/udp_master.py --connect 127.0.0.1:47000 --duration 5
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
        help="serve the arm on a live-line task (not available yet: use --rig)",
    )  # fmt: skip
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


def run(args: argparse.Namespace) -> int:
    from hapto_sim.control import make_controller
    from hapto_sim.exceptions import InvalidParameter
    from hapto_sim.rig.experiment import default_stiffness
    from hapto_sim.rig.params import RigParams
    from hapto_sim.rig.sim import RigConfig
    from hapto_sim.teleop.passivity import PassivityParams
    from hapto_sim.teleop.protocol import KIND_SLAVE
    from hapto_sim.teleop.rig_slave import serve_rig
    from hapto_sim.teleop.udp import UdpPeer, parse_address

    if args.task is not None:
        raise InvalidInput("--task: the arm is not served over UDP yet; use --rig")
    if not args.rig:
        raise InvalidInput("give --rig (the 1-DOF rig) to serve")
    for name in ("duration", "wait", "idle_timeout"):
        value = getattr(args, name)
        if not (0.0 < value <= 86400.0):
            raise InvalidInput(f"--{name.replace('_', '-')} must be in (0, 86400] s, got {value}")
    try:
        passivity = PassivityParams(args.passivity, wave_impedance=args.wave_impedance)
    except InvalidParameter as exc:
        raise InvalidInput(str(exc)) from None
    address = parse_address(args.listen, any_port=True)
    ks = default_stiffness(args.controller)
    params = RigParams(env_stiffness=ks)
    controller = make_controller(args.controller, None, params)

    def say(msg: str) -> None:
        print(f"slave: {msg}", file=sys.stderr, flush=True)

    with UdpPeer(KIND_SLAVE, bind=address) as peer:
        say(f"listening on {address[0]}:{peer.address[1]} (rig, {args.controller})")
        result = serve_rig(
            peer,
            controller,
            RigConfig(params=params),
            passivity,
            duration=args.duration,
            wait=args.wait,
            idle_timeout=args.idle_timeout,
            progress=say,
        )
    summary = result.as_dict()
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        inc = summary["link"]["incoming"]
        print(
            f"slave: {result.periods} periods ({result.late_periods} late), ended by "
            f"{result.ended_by}; sent {summary['link']['sent']}, received {inc['received']}, "
            f"lost {inc['lost']}, out of order {inc['out_of_order']}, one-way delay mean "
            f"{1e3 * inc['delay_mean']:.3f} ms / p95 {1e3 * inc['delay_p95']:.3f} ms"
        )
    return 0 if result.periods > 0 else 1
