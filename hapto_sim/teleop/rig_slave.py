"""The rig's slave half as a UDP server (``hapto-sim slave --rig``).

The slave PC of the thesis' rig (Fig. 3.5): the hydraulic cylinder and its spring in MuJoCo,
driven at 1 kHz in real time by the slave half of a Chapter 5 controller
(:class:`~hapto_sim.teleop.bilateral_link.SlaveHalf`), commanded by master packets over UDP
(:mod:`hapto_sim.teleop.protocol`) and answering each period with the feedback force, x_s, F_l
and P_L. The rig's own stylus body is not used: the master is remote.

The run waits for the first master packet, then lasts until the master says goodbye, goes
quiet for ``idle_timeout`` seconds, or ``duration`` has passed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hapto_sim.control import BilateralController, RigMeasurement
from hapto_sim.hydraulics import installed
from hapto_sim.rig.sim import RigConfig, RigSim
from hapto_sim.teleop.bilateral_link import MasterPacket, SlaveHalf
from hapto_sim.teleop.passivity import PassivityParams
from hapto_sim.teleop.protocol import KIND_BYE, MasterMessage, SlaveMessage
from hapto_sim.teleop.udp import Pacer, ServedRun, UdpPeer

CONTROL_PERIOD = 1e-3


@dataclass
class SlaveRun(ServedRun):
    """What one served rig session did (``ended_by``: ``bye``, ``idle``, ``duration`` or
    ``no master``)."""

    final_state: tuple[float, ...]
    """Plant state (3.12) at the end."""

    def as_dict(self) -> dict[str, object]:
        return {**super().as_dict(), "final_state": list(self.final_state)}


def serve_rig(
    peer: UdpPeer,
    controller: BilateralController,
    config: RigConfig,
    passivity: PassivityParams | None = None,
    *,
    duration: float = 3600.0,
    wait: float = 30.0,
    idle_timeout: float = 2.0,
    progress: Callable[[str], None] | None = None,
) -> SlaveRun:
    """Serve one master session on ``peer`` (see the module docstring)."""
    sim = RigSim(config)
    slave = SlaveHalf(controller, passivity or PassivityParams(), CONTROL_PERIOD, 0.0)
    k_s = config.params.env_stiffness
    exact = controller.name == "force"
    periods = 0
    ended_by = "no master"
    try:
        if not peer.wait_for_peer(wait):
            return SlaveRun(0, 0, ended_by, peer.stats(), sim.state())
        if progress is not None:
            progress(f"master at {peer.peer[0]}:{peer.peer[1]}")
        n = int(math.ceil(duration / CONTROL_PERIOD))
        pacer = Pacer(CONTROL_PERIOD)
        ended_by = "duration"
        with installed():
            for k in range(n):
                t = k * CONTROL_PERIOD
                message, fresh = peer.receive()
                if (reason := peer.end_reason(idle_timeout)) is not None:
                    ended_by = reason
                    break
                got = None
                if isinstance(message, MasterMessage):
                    got = MasterPacket(
                        t, message.position[0], message.velocity[0], message.force[0],
                        message.wave, message.energy_in,
                    )  # fmt: skip
                xs, xs_dot, pl, xsp, _, _ = sim.state()
                f_l = sim.load_force()
                m = RigMeasurement(
                    t, xs, xs_dot, sim.slave_acceleration(), pl, xsp, 0.0, 0.0, 0.0, f_l, k_s
                )
                u, back = slave.step(
                    t, got, fresh, m, sim.slave_acceleration_with if exact else None
                )
                slave.energy.end_sample()
                peer.send(
                    SlaveMessage(
                        (xs, 0.0, 0.0),
                        (back.feedback, 0.0, 0.0),
                        (f_l, 0.0, 0.0),
                        pl,
                        wave=back.wave,
                        energy_in=back.energy_in,
                    )  # fmt: skip
                )
                sim.step(u, 0.0, 0.0)
                periods += 1
                pacer.wait()
        peer.send(None, kind=KIND_BYE)
        return SlaveRun(periods, pacer.late, ended_by, peer.stats(), sim.state())
    finally:
        sim.close()
