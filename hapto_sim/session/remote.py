"""A task session driven by a remote master over UDP (``hapto-sim slave --task``).

The slave PC runs the arm on a live-line task: the session engine
(:class:`~hapto_sim.session.engine.Session`) with its phases, fixtures, predicates, score and
log, stepped in real time at the task's control rate (1 kHz). Its input source is the newest
master packet (:mod:`hapto_sim.teleop.protocol`), held until a newer one arrives:

- the packet's position [m, master frame] is the operator's **hand target**, as a browser's
  gizmo is (the session simulates the stylus of (3.1) on it, with the fixture force);
- buttons bit 0 is the stylus button, bit 1 the clutch (pressed);
- the ``phase`` byte is the number of phases the operator has ended (a level, so a lost packet
  loses nothing): the session moves forward to it, as a replayed log's phase channel does (0:
  the task's own phase ends only).

Every control period the slave answers with the tool tip in master space (through the run's
clutched mapping), the haptic force the session applied to the stylus [N, master] as the force
to render, and the status: bit 0 while the session runs, bit 1 once it has passed. When the
session ends the slave sends its last status and a goodbye; a master's goodbye, silence for
``idle_timeout`` or ``duration`` end the session as it stands (``finish``).

**Where the fixtures are.** Over UDP the fixtures are evaluated on the slave PC, since the
phases that switch them depend on the slave's state: a master renders their force one round
trip late. The in-process link (``check --link``) keeps them on the master side, as the thesis
computes them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hapto_sim.session.engine import ENDED, Session, SessionState
from hapto_sim.session.inputs import Inputs
from hapto_sim.session.result import TaskResult
from hapto_sim.teleop.protocol import (
    BUTTON_CLUTCH,
    BUTTON_STYLUS,
    KIND_BYE,
    STATUS_DONE,
    STATUS_RUNNING,
    MasterMessage,
    SlaveMessage,
)
from hapto_sim.teleop.udp import Pacer, ServedRun, UdpPeer

_ZERO3 = (0.0, 0.0, 0.0)


@dataclass
class RemoteRun(ServedRun):
    """What one served task session did (``ended_by``: ``session`` when the task ended, else
    ``bye``, ``idle``, ``duration`` or ``no master``)."""

    result: TaskResult | None
    """The session's result (None: no master came)."""

    def as_dict(self) -> dict[str, object]:
        task = None if self.result is None else self.result.as_dict()
        return {**super().as_dict(), "task": task, "passed": self.passed}

    @property
    def passed(self) -> bool:
        r = self.result
        return r is not None and r.completed and r.score is not None and r.score.passed


def _inputs(message: MasterMessage) -> Inputs:
    return Inputs(
        np.array(message.position, dtype=float),
        bool(message.buttons & BUTTON_STYLUS),
        bool(message.buttons & BUTTON_CLUTCH),
        phase_index=message.phase or None,
    )


def _reply(session: Session) -> SlaveMessage:
    run = session.run
    rec = run.last
    running = session.state is SessionState.RUNNING
    status = (STATUS_RUNNING if running else 0) | (
        STATUS_DONE if session.state is SessionState.PASSED else 0
    )
    if rec is None:
        return SlaveMessage(_ZERO3, _ZERO3, _ZERO3, 0.0, status)
    tip = run.loop.clutched_mapping.mapping.to_master(rec.tip)
    force = tuple(float(v) for v in rec.force) if running else _ZERO3
    return SlaveMessage(tuple(float(v) for v in tip), force, _ZERO3, 0.0, status)  # type: ignore[arg-type]


def serve_task(
    peer: UdpPeer,
    session: Session,
    *,
    duration: float = 3600.0,
    wait: float = 30.0,
    idle_timeout: float = 2.0,
    progress: Callable[[str], None] | None = None,
) -> RemoteRun:
    """Serve one master session of ``session``'s task on ``peer`` (module docstring)."""
    period = session.run.loop.config.control_period
    if not peer.wait_for_peer(wait):
        session.close("no master")
        return RemoteRun(0, 0, "no master", peer.stats(), None)
    message, _ = peer.receive()
    if progress is not None:
        progress(f"master at {peer.peer[0]}:{peer.peer[1]}")
    periods, ended_by = 0, "duration"
    pacer = Pacer(period)
    try:
        session.start()
        with Session.physics_context():
            for _ in range(int(math.ceil(duration / period))):
                got, _ = peer.receive()
                if isinstance(got, MasterMessage):
                    message = got
                if (reason := peer.end_reason(idle_timeout)) is not None:
                    ended_by = reason
                    break
                if not isinstance(message, MasterMessage):  # not a master's packet yet
                    pacer.wait()
                    continue
                session.step(_inputs(message))
                periods += 1
                peer.send(_reply(session))
                if session.state in ENDED:
                    ended_by = "session"
                    break
                pacer.wait()
            if session.state not in ENDED:
                session.finish()
        peer.send(_reply(session))
        peer.send(None, kind=KIND_BYE)
        if progress is not None:
            progress(f"session {session.state}: {session.reason}")
        return RemoteRun(periods, pacer.late, ended_by, peer.stats(), session.result)
    finally:
        session.close("closed")
