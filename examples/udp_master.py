"""A small UDP master for ``hapto-sim slave``: the haptic side of the thesis' rig (Fig. 3.5),
or the operator's hand on the arm's live-line task.

Run the slave, then this master::

    hapto-sim slave --listen 127.0.0.1:47000 --rig
    python examples/udp_master.py --connect 127.0.0.1:47000 --duration 5

    hapto-sim slave --listen 127.0.0.1:47000 --task tasks/c_pull_upper_pin.toml --out logs/
    python examples/udp_master.py --connect 127.0.0.1:47000 --task tasks/c_pull_upper_pin.toml

**The rig** (``--rig``, the default):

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

**The arm** (``--task FILE``): :class:`ScriptedHand` plays the task's ``[operator]`` script (its
hand target in master space, stylus button, clutch and phase tags, as ``hapto-sim check`` does)
and sends it as the position; the slave runs the task's session on it and answers with the tool
tip in master space, the haptic force to render and the task's status (running, passed). For a
real device, :meth:`ScriptedHand.read` returns the stylus position [m] (in the device frame the
task's ``[mapping]`` expects: x right, y away from the operator, z up) and the buttons, and
:meth:`ScriptedHand.command_force` renders the force [N] (OpenHaptics ``HD_CURRENT_FORCE``,
``dhdSetForce``, Haply ``end_effector_force``); a "next phase" key increments the phase count.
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
from hapto_sim.teleop.protocol import (
    BUTTON_CLUTCH,
    BUTTON_STYLUS,
    KIND_BYE,
    KIND_MASTER,
    STATUS_DONE,
    MasterMessage,
    SlaveMessage,
)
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


class ScriptedHand:
    """The operator's hand on the arm's task: the task's ``[operator]`` script, in master space.

    Replace :meth:`read` and :meth:`command_force` for a real device (module docstring).
    """

    def __init__(self, task_file: str) -> None:
        from hapto_sim.session import ScriptedInputs, TaskRun
        from hapto_sim.tasks import load_task

        task = load_task(task_file)
        if task.is_composite:
            raise HaptoSimError(f"{task_file}: a composite task: drive its steps one at a time")
        run = TaskRun(task)  # the task's mapping and sites, to place the script
        try:
            self.script = ScriptedInputs(run)
            self._run = run
            self.phases = [p.name for p in task.phases]
            self.end_time = self.script.end_time
        except HaptoSimError:
            run.close()
            raise
        self.force = (0.0, 0.0, 0.0)
        self._last: tuple[float, ...] | None = None

    def read(self, dt: float) -> tuple[tuple[float, ...], tuple[float, ...], int, int] | None:
        """Position [m], velocity [m/s], buttons and phase count of this period (None: the
        script has ended). A device: its stylus position, velocity and buttons."""
        got = self.script(self._run)
        if got is None:
            return None
        x = tuple(float(v) for v in got.hand)
        last = self._last or x
        v = tuple((a - b) / dt for a, b in zip(x, last, strict=True))
        self._last = x
        buttons = (BUTTON_STYLUS if got.button else 0) | (
            BUTTON_CLUTCH if got.clutch_pressed else 0
        )
        phase = self.phases.index(got.phase) if got.phase in self.phases else 0
        return x, v, buttons, phase

    def command_force(self, force: tuple[float, ...]) -> None:
        """Render the force [N, master frame] (a device: its SDK's set-force call)."""
        self.force = force

    def close(self) -> None:
        self._run.close()


def drive_task(args: argparse.Namespace, peer: UdpPeer) -> int:
    """The arm's task: the scripted hand sent every period until the script or the task ends."""
    hand = ScriptedHand(args.task)
    pacer = Pacer(PERIOD)
    periods, status, tip = 0, 0, (0.0, 0.0, 0.0)
    limit = min(args.duration, hand.end_time) if args.duration_given else hand.end_time
    try:
        wall0 = time.monotonic()
        for _ in range(int(round(limit / PERIOD))):
            got = hand.read(PERIOD)
            if got is None:
                break
            x, v, buttons, phase = got
            peer.send(MasterMessage(x, v, (0.0, 0.0, 0.0), buttons, phase=phase))  # type: ignore[arg-type]
            periods += 1
            message, _ = peer.receive()
            if isinstance(message, SlaveMessage):
                hand.command_force(message.render_force)
                status, tip = message.status, message.position
            if peer.bye:  # the task has ended on the slave
                break
            pacer.wait()
        if not peer.bye:
            peer.send(None, kind=KIND_BYE)
            end = time.monotonic() + 2.0  # the slave's last status and goodbye
            while not peer.bye and time.monotonic() < end:
                message, _ = peer.receive()
                if isinstance(message, SlaveMessage):
                    status, tip = message.status, message.position
                time.sleep(0.001)
        else:
            message, _ = peer.receive()
            if isinstance(message, SlaveMessage):
                status, tip = message.status, message.position
        wall = time.monotonic() - wall0
    finally:
        hand.close()
    inc = peer.received.as_dict()
    done = bool(status & STATUS_DONE)
    print(
        f"master: {periods} periods in {wall:.2f} s; sent {peer.sent.sent}, received "
        f"{inc['received']}, lost {inc['lost']}, out of order {inc['out_of_order']}; "
        f"one-way delay mean {1e3 * inc['delay_mean']:.3f} ms, p95 "
        f"{1e3 * inc['delay_p95']:.3f} ms; round trip {1e3 * peer.round_trip:.3f} ms; "
        f"tool tip at {[round(1e3 * c, 1) for c in tip]} mm (master); task "
        f"{'passed' if done else 'not passed'}"
    )
    if inc["received"] == 0:
        return 1
    return 0 if done or args.duration_given else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--connect", required=True, metavar="HOST:PORT", help="the slave")
    parser.add_argument("--duration", type=float, default=None,
                        help="session length [s] (5; --task: the script's)")  # fmt: skip
    parser.add_argument("--task", default=None, metavar="FILE",
                        help="drive the arm's task by its script (slave --task)")  # fmt: skip
    parser.add_argument("--controller", default="combined", choices=("force", "free", "combined"))
    parser.add_argument("--passivity", default="none", choices=("none", "tdpa", "wave"))
    parser.add_argument("--hand", default="step", choices=("step", "sine"), help="hand force")
    parser.add_argument("--fh", type=float, default=0.4, help="hand force amplitude [N]")
    parser.add_argument("--freq", type=float, default=0.13, help="sine frequency [Hz]")
    args = parser.parse_args(argv)
    args.duration_given = args.duration is not None
    if args.duration is None:
        args.duration = 5.0
    if not (0.0 < args.duration <= 3600.0):
        print("udp_master: --duration must be in (0, 3600] s", file=sys.stderr)
        return 2
    if args.task is not None:
        try:
            with UdpPeer(KIND_MASTER, peer=parse_address(args.connect)) as peer:
                return drive_task(args, peer)
        except HaptoSimError as exc:
            print(f"udp_master: error: {exc}", file=sys.stderr)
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
