"""A small UDP master for ``hapto-sim slave``: the haptic side of the thesis' rig (Fig. 3.5).

Run the slave, then this master::

    hapto-sim slave --listen 127.0.0.1:47000 --rig
    python examples/udp_master.py --connect 127.0.0.1:47000 --duration 5

Features:

- the master half of a Chapter 5 controller (:class:`hapto_sim.teleop.bilateral_link.MasterHalf`):
  it renders the slave's feedback force plus the law's master-side terms, at 1 kHz;
- a **simulated device**: the stylus and the operator's arm of (3.1),
  ``m_m ẍ_m + k_d ẋ_m + k_h x_m = F_h + F_m`` (Table 3.1), pushed by a scripted hand force
  (a step, or a back-and-forth sine, as the inputs of Figs. 5.1–5.3);
- the wire format of docs/protocol.md (:mod:`hapto_sim.teleop.protocol`), sequence numbers and
  time stamps, and the packet counts printed at the end.

**Adapting it to a real device.** Only :class:`SimulatedDevice` changes: replace its three
methods with your SDK's calls, keep the loop at 1 kHz (the SDK's servo callback is the natural
place for :func:`control_period`), and send x along the device axis you map onto the cylinder:

- OpenHaptics (3D Systems Touch / PHANTOM, as the thesis): in an ``hdScheduleAsynchronous``
  servo callback, ``hdGetDoublev(HD_CURRENT_POSITION, p)`` (mm: divide by 1000),
  ``hdGetDoublev(HD_CURRENT_VELOCITY, v)`` (mm/s) and ``hdSetDoublev(HD_CURRENT_FORCE, f)`` (N),
  between ``hdBeginFrame``/``hdEndFrame``;
- Force Dimension SDK (omega, sigma, delta): ``dhdGetPosition(&x, &y, &z)`` (m),
  ``dhdGetLinearVelocity(&vx, &vy, &vz)`` (m/s), ``dhdSetForce(fx, fy, fz)`` (N);
- Haply (Inverse3, ``HaplyHardwareAPI``): ``device.end_effector_force(forces)`` sends the force
  and returns the position and velocity (m, m/s) in one call.

A real device has no F_h sensor: the thesis estimates it as in (5.13); :meth:`hand_force` is
where that estimate (or a force sensor) goes. Render the force with the device's own limits.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from hapto_sim.control import make_controller
from hapto_sim.exceptions import HaptoSimError
from hapto_sim.rig.experiment import default_stiffness
from hapto_sim.rig.params import RigParams
from hapto_sim.teleop.bilateral_link import MasterHalf, SlavePacket
from hapto_sim.teleop.passivity import PassivityParams
from hapto_sim.teleop.protocol import KIND_BYE, KIND_MASTER, MasterMessage, SlaveMessage
from hapto_sim.teleop.udp import Pacer, UdpPeer, parse_address

PERIOD = 1e-3


class SimulatedDevice:
    """The stylus and the operator's arm of (3.1), 1-DOF, with a scripted hand force.

    Replace :meth:`read`, :meth:`command_force` and :meth:`hand_force` for a real device.
    """

    def __init__(self, hand: str, fh: float, freq: float, params: RigParams) -> None:
        self.p = params
        self.hand, self.fh, self.freq = hand, fh, freq
        self.x = 0.0
        self.v = 0.0
        self.f_m = 0.0

    def read(self) -> tuple[float, float]:
        """Stylus position [m] and velocity [m/s] (OpenHaptics: HD_CURRENT_POSITION/VELOCITY;
        Force Dimension: dhdGetPosition/dhdGetLinearVelocity; Haply: end_effector_force)."""
        return self.x, self.v

    def hand_force(self, t: float) -> float:
        """Operator force F_h [N]: scripted here; on a real device the estimate of (5.13)."""
        if self.hand == "step":
            return self.fh
        return 0.5 * self.fh * (1.0 - math.cos(2.0 * math.pi * self.freq * t))

    def command_force(self, f_m: float) -> None:
        """Render F_m [N] (OpenHaptics: HD_CURRENT_FORCE; Force Dimension: dhdSetForce)."""
        self.f_m = f_m

    def advance(self, t: float, dt: float) -> None:
        """Simulation only: integrate (3.1) over one period (semi-implicit Euler)."""
        p = self.p
        acc = (
            self.hand_force(t) + self.f_m - p.master_damping * self.v - p.arm_stiffness * self.x
        ) / p.master_mass
        self.v += acc * dt
        self.x += self.v * dt


def control_period(t: float, device: SimulatedDevice, master: MasterHalf, peer: UdpPeer) -> None:
    """One 1 kHz period of the master: sample, send, receive, render."""
    x, v = device.read()
    fh = device.hand_force(t)
    out = master.packet(t, x, v, fh)
    peer.send(
        MasterMessage((x, 0.0, 0.0), (v, 0.0, 0.0), (fh, 0.0, 0.0), 0, out.wave, out.energy_in)
    )
    message, fresh = peer.receive()
    back = None
    if isinstance(message, SlaveMessage):
        back = SlavePacket(
            t, message.position[0], message.pressure, message.environment_force[0],
            message.render_force[0], message.wave, message.energy_in,
        )  # fmt: skip
    device.command_force(master.force(back, fresh, x, v, fh))
    master.energy.end_sample()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--connect", required=True, metavar="HOST:PORT", help="the slave")
    parser.add_argument("--duration", type=float, default=5.0, help="session length [s] (5)")
    parser.add_argument("--controller", default="combined", choices=("force", "free", "combined"))
    parser.add_argument("--passivity", default="none", choices=("none", "tdpa", "wave"))
    parser.add_argument("--hand", default="step", choices=("step", "sine"), help="hand force")
    parser.add_argument("--fh", type=float, default=0.4, help="hand force amplitude [N]")
    parser.add_argument("--freq", type=float, default=0.13, help="sine frequency [Hz]")
    args = parser.parse_args(argv)
    if not (0.0 < args.duration <= 3600.0):
        print("udp_master: --duration must be in (0, 3600] s", file=sys.stderr)
        return 2
    try:
        address = parse_address(args.connect)
        ks = default_stiffness(args.controller)
        params = RigParams(env_stiffness=ks)
        controller = make_controller(args.controller, None, params)
        master = MasterHalf(controller, PassivityParams(args.passivity), PERIOD)
        peer = UdpPeer(KIND_MASTER, peer=address)
    except HaptoSimError as exc:
        print(f"udp_master: error: {exc}", file=sys.stderr)
        return 2
    device = SimulatedDevice(args.hand, args.fh, args.freq, params)
    pacer = Pacer(PERIOD)
    n = int(round(args.duration / PERIOD))
    wall0 = time.monotonic()
    with peer:
        for k in range(n):
            t = k * PERIOD
            control_period(t, device, master, peer)
            device.advance(t, PERIOD)
            pacer.wait()
        peer.send(None, kind=KIND_BYE)
        wall = time.monotonic() - wall0
        inc = peer.received.as_dict()
        print(
            f"master: {n} periods in {wall:.2f} s; sent {peer.sent.sent}, received "
            f"{inc['received']}, lost {inc['lost']}, out of order {inc['out_of_order']}; "
            f"one-way delay mean {1e3 * inc['delay_mean']:.3f} ms, p95 "
            f"{1e3 * inc['delay_p95']:.3f} ms; round trip {1e3 * peer.round_trip:.3f} ms; "
            f"stylus at {1e3 * device.x:.2f} mm"
        )
    return 0 if inc["received"] > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
