"""The UDP wire format between a master (haptic device) and a slave (docs/protocol.md).

Every datagram is one packet: a 28-byte header and a fixed payload, all in network byte order
(big-endian), IEEE-754 doubles, SI units. Two kinds:

- **master → slave** (:data:`KIND_MASTER`, 92-byte payload): stylus position [m], velocity
  [m/s] and operator force [N] as 3-vectors in the master's frame, buttons, the phases the
  operator has ended (the arm's task), the master's wave and its cumulative channel input
  energy [J];
- **slave → master** (:data:`KIND_SLAVE`, 100-byte payload): slave position [m] (the rig's
  piston, or the arm's tool tip mapped into master space), the force the master should render
  [N], the environment force [N], the load pressure [Pa], status bits, the slave's wave and its
  cumulative channel input energy [J].

A 1-DOF master (the rig) uses the x components and leaves y, z at 0. Sequence numbers count
each sender's packets from 0 (uint32, wrapping); time stamps are the sender's
``time.monotonic()`` [s]; ``echo`` is the time stamp of the newest packet the sender has
received from its peer (0 before any), so either side measures the round trip without shared
clocks. A ``KIND_BYE`` packet (header only) ends a session.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from hapto_sim.exceptions import InvalidInput

MAGIC = b"HSIM"
VERSION = 1
KIND_MASTER, KIND_SLAVE, KIND_BYE = 1, 2, 3

HEADER = struct.Struct("!4sBBHIdd")
"""magic, version, kind, reserved (0), sequence, time stamp [s], echo [s]."""
MASTER_PAYLOAD = struct.Struct("!3d3d3dBB2xdd")
"""position[3] [m], velocity[3] [m/s], operator force[3] [N], buttons (bit 0 stylus button,
bit 1 clutch), phase (phases the operator has ended, 0–255; 0: none asked for), 2 pad bytes,
wave [√W], energy in [J]."""
SLAVE_PAYLOAD = struct.Struct("!3d3d3ddB3xdd")
"""position[3] [m], render force[3] [N], environment force[3] [N], load pressure [Pa], status
(bit 0 running, bit 1 task complete), 3 pad bytes, wave [√W], energy in [J]."""

BUTTON_STYLUS, BUTTON_CLUTCH = 1, 2
STATUS_RUNNING, STATUS_DONE = 1, 2

Vec3 = tuple[float, float, float]


class Header(NamedTuple):
    kind: int
    seq: int
    stamp: float
    echo: float


class MasterMessage(NamedTuple):
    position: Vec3
    velocity: Vec3
    force: Vec3
    buttons: int = 0
    wave: float = 0.0
    energy_in: float = 0.0
    phase: int = 0
    """Phases the operator has ended (the arm's task; a level, so a lost packet loses no
    "next phase"); 0: none asked for."""


class SlaveMessage(NamedTuple):
    position: Vec3
    render_force: Vec3
    environment_force: Vec3
    pressure: float = 0.0
    status: int = STATUS_RUNNING
    wave: float = 0.0
    energy_in: float = 0.0


def encode(header: Header, message: MasterMessage | SlaveMessage | None = None) -> bytes:
    """One datagram."""
    head = HEADER.pack(
        MAGIC, VERSION, header.kind, 0, header.seq & 0xFFFFFFFF, header.stamp, header.echo
    )
    if message is None:
        return head
    if isinstance(message, MasterMessage):
        m = message
        return head + MASTER_PAYLOAD.pack(
            *m.position, *m.velocity, *m.force, m.buttons, min(max(m.phase, 0), 255), m.wave,
            m.energy_in,
        )  # fmt: skip
    s = message
    return head + SLAVE_PAYLOAD.pack(
        *s.position, *s.render_force, *s.environment_force, s.pressure, s.status, s.wave,
        s.energy_in,
    )  # fmt: skip


def decode(data: bytes) -> tuple[Header, MasterMessage | SlaveMessage | None]:
    """Parse one datagram.

    Raises:
        InvalidInput: not a packet of this protocol (magic, version, kind or length).
    """
    if len(data) < HEADER.size:
        raise InvalidInput(f"packet of {len(data)} bytes is shorter than the header")
    magic, version, kind, _, seq, stamp, echo = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise InvalidInput(f"not a hapto_sim v{VERSION} packet (magic {magic!r}, v{version})")
    header = Header(kind, seq, stamp, echo)
    body = data[HEADER.size :]
    if kind == KIND_BYE:
        return header, None
    if kind == KIND_MASTER and len(body) == MASTER_PAYLOAD.size:
        v = MASTER_PAYLOAD.unpack(body)
        return header, MasterMessage(v[0:3], v[3:6], v[6:9], v[9], v[11], v[12], v[10])
    if kind == KIND_SLAVE and len(body) == SLAVE_PAYLOAD.size:
        v = SLAVE_PAYLOAD.unpack(body)
        return header, SlaveMessage(v[0:3], v[3:6], v[6:9], v[9], v[10], v[11], v[12])
    raise InvalidInput(f"packet kind {kind} with a {len(body)}-byte payload is not valid")
