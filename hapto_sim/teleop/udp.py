"""A UDP peer speaking :mod:`hapto_sim.teleop.protocol`, with the link's statistics.

:class:`UdpPeer` wraps one non-blocking datagram socket. :meth:`send` stamps and numbers each
packet; :meth:`receive` drains the socket and returns the newest packet by sequence number
(sample-and-hold, as the link model's :class:`~hapto_sim.teleop.link.Channel`). Statistics
(:class:`~hapto_sim.teleop.link.ChannelStats`) for each direction as this peer sees it:

- ``sent``: packets this peer sent;
- ``received``, ``out_of_order``: packets from the peer, and those older than one already
  received; ``lost``: gaps in the peer's sequence numbers (a late packet fills its gap);
- delay: one way from the peer's time stamp, valid when both run on one host (the stamps are
  ``time.monotonic()``, one clock per host); :attr:`round_trip` from the echoed stamps works
  across hosts.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

from hapto_sim.exceptions import InvalidInput
from hapto_sim.teleop.link import ChannelStats
from hapto_sim.teleop.protocol import (
    KIND_BYE,
    Header,
    MasterMessage,
    SlaveMessage,
    decode,
    encode,
)

#: Largest datagram we read [bytes].
MAX_DATAGRAM = 512

#: Receive buffer asked for [bytes].
RECEIVE_BUFFER = 1 << 20


def parse_address(text: str, *, any_port: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` → (host, port); with ``any_port`` port 0 (any free port) is allowed.

    Raises:
        InvalidInput: not of that form, or the port is outside 1–65535.
    """
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise InvalidInput(f"address {text!r} is not HOST:PORT")
    try:
        number = int(port)
    except ValueError:
        raise InvalidInput(f"port {port!r} in {text!r} is not a number") from None
    if not (0 if any_port else 1) <= number < 65536:
        raise InvalidInput(f"port {number} is outside 1-65535")
    return host, number


class UdpPeer:
    """One end of a master–slave UDP link.

    Args:
        kind: The kind of packet this peer sends (``KIND_MASTER`` or ``KIND_SLAVE``).
        bind: Local address to bind (a slave listens here); ``None``: any free port.
        peer: Remote address to send to (a master connects here); a listening peer learns it
            from the first packet it receives.
    """

    def __init__(
        self,
        kind: int,
        bind: tuple[str, int] | None = None,
        peer: tuple[str, int] | None = None,
    ) -> None:
        self.kind = kind
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind or ("127.0.0.1" if peer is None else "0.0.0.0", 0))
        except OSError as exc:
            self.sock.close()
            raise InvalidInput(f"cannot listen on {bind}: {exc.strerror}") from None
        try:  # room for a stalled second of packets (the kernel may cap it at rmem_max)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        except OSError:
            pass
        self.sock.setblocking(False)
        self.peer = peer
        self.sent = ChannelStats()
        """This peer's outgoing direction (only ``sent`` counts here)."""
        self.received = ChannelStats()
        """The incoming direction: received, lost, out of order, delay."""
        self._seq = 0
        self._newest_seq = -1
        self._newest: tuple[Header, MasterMessage | SlaveMessage | None] | None = None
        self._echo = 0.0
        self.round_trip = 0.0
        """Last measured round trip [s] (from the echoed stamps; 0 before any)."""
        self.bye = False
        """The peer said goodbye."""
        self.last_heard = 0.0
        """time.monotonic() of the last packet received."""

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, message: MasterMessage | SlaveMessage | None, kind: int | None = None) -> None:
        """Send ``message`` (``None`` with ``kind=KIND_BYE``: goodbye) to the peer."""
        if self.peer is None:
            return
        header = Header(kind or self.kind, self._seq, time.monotonic(), self._echo)
        try:
            self.sock.sendto(encode(header, message), self.peer)
        except OSError:  # the peer went away (ICMP unreachable on loopback): count as lost
            pass
        self._seq += 1
        self.sent.sent += 1

    def receive(self) -> tuple[MasterMessage | SlaveMessage | None, bool]:
        """Drain the socket: ``(newest message or None before any, fresh)``."""
        fresh = False
        stats = self.received
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from an earlier send
                continue
            try:
                header, message = decode(data)
            except InvalidInput:
                continue
            if self.peer is None:
                self.peer = addr
            now = time.monotonic()
            self.last_heard = now
            if header.kind == KIND_BYE:
                self.bye = True
                continue
            stats.received += 1
            stats.record_delay(max(0.0, now - header.stamp))
            if header.echo > 0.0:
                self.round_trip = max(0.0, now - header.echo)
            if header.seq <= self._newest_seq:
                stats.out_of_order += 1
                stats.lost = max(0, stats.lost - 1)
                continue
            stats.lost += max(0, header.seq - self._newest_seq - 1)
            self._newest_seq = header.seq
            self._newest = (header, message)
            self._echo = header.stamp
            fresh = True
        return (None if self._newest is None else self._newest[1]), fresh

    def wait_for_peer(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the peer's first message (a listening slave); True
        if one came (then :meth:`receive` returns it)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            message, _ = self.receive()
            if message is not None:
                return True
            time.sleep(0.001)
        return False

    def end_reason(self, idle_timeout: float) -> str | None:
        """``"bye"`` once the peer said goodbye, ``"idle"`` after ``idle_timeout`` [s] without
        a packet from it, else None (a served session goes on)."""
        if self.bye:
            return "bye"
        if time.monotonic() - self.last_heard > idle_timeout:
            return "idle"
        return None

    def stats(self) -> dict[str, object]:
        """Both directions as this peer counts them."""
        return {
            "sent": self.sent.sent,
            "incoming": self.received.as_dict(),
            "round_trip": self.round_trip,
        }

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> UdpPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class ServedRun:
    """What one session served over UDP did (``hapto-sim slave``)."""

    periods: int
    """Control periods run."""
    late_periods: int
    """Periods that started after their real-time deadline."""
    ended_by: str
    """Why it ended: ``bye``, ``idle``, ``duration``, ``no master``, or the server's own."""
    link: dict[str, object]
    """The peer's packet statistics (:meth:`UdpPeer.stats`)."""

    def as_dict(self) -> dict[str, object]:
        return {
            "periods": self.periods,
            "late_periods": self.late_periods,
            "ended_by": self.ended_by,
            "link": self.link,
        }


class Pacer:
    """Keeps a loop at a fixed period in real time: :meth:`wait` sleeps until the next
    deadline; a loop that woke late runs the periods it owes back to back, so that on a busy
    machine (where a sleep can overrun by milliseconds) the rate holds on average. A loop more
    than ``slack`` periods behind drops that backlog instead of racing."""

    def __init__(self, period: float, slack: int = 500) -> None:
        self.period = period
        self.slack = slack
        self.next = time.monotonic() + period
        self.late = 0
        """Periods that started after their deadline."""

    def wait(self) -> None:
        now = time.monotonic()
        if now < self.next:
            time.sleep(self.next - now)
        else:
            self.late += 1
            if now - self.next > self.slack * self.period:
                self.next = now
        self.next += self.period
