"""The communication link between the master PC and the slave PC (Section 3.1, Fig. 3.5).

The thesis runs master and slave on two PCs linked by UDP on a LAN: one-way delay 0.2–5 ms, round
trip about 1 ms (σ ≈ 0.03 ms), packet loss under 5 %. Its future work (Section 6.2) asks for the
effect of delay and loss. A :class:`Link` is the two directions of such a link, each a
:class:`Channel`:

- ``forward``: master → slave (x_m, ẋ_m, F_h, ...);
- ``backward``: slave → master (x_s, F_e, the feedback and fixture forces, ...).

A channel is a seeded, deterministic model of one UDP direction:

- **constant delay** ``delay`` [s] plus **jitter** drawn per packet from a distribution
  (``normal`` with standard deviation ``jitter``, ``uniform`` on ±``jitter``·√3 — the same
  standard deviation — or ``exponential`` with mean ``jitter``); a packet's delay is never
  negative;
- **Gilbert–Elliott bursty loss**: a two-state Markov chain, every packet sent in the *bad*
  state is lost, none in the *good* one. With mean loss L and mean burst length b [packets] the
  transition probabilities are ``r = P(bad → good) = 1/b`` and ``p = P(good → bad) =
  L·r/(1 − L)``, so the stationary loss is ``p/(p + r) = L`` and bursts are geometric with mean
  ``1/r = b`` (b = 1: isolated losses);
- **reordering**: with jitter larger than the send interval a later packet may arrive first
  (UDP does not queue); ``fifo=True`` makes the channel keep order instead (arrival times
  non-decreasing, as a single queue would);
- **sample-and-hold** at the receiver: :meth:`Channel.receive` returns the newest packet (by
  sequence number) that has arrived by then, and keeps returning it until a newer one arrives. A
  packet arriving after a newer one is counted *out of order* and discarded.

Statistics per direction (:class:`ChannelStats`): packets sent, received (arrived, out of order
ones included), lost, out of order, and the delay of every received packet (mean, p95, max);
sent = received + lost + still in flight. The p95 comes from a
fixed log-spaced histogram (1 µs to 100 s, 0.5 % bins), so memory does not grow with the run.

With no impairment configured (:attr:`LinkParams.is_identity`) a channel is a single slot: the
packet sent is the packet received, at the cost of one attribute store and load; statistics
are still counted.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from hapto_sim.exceptions import InvalidInput, InvalidParameter

JitterDistribution = Literal["normal", "uniform", "exponential"]
JITTER_DISTRIBUTIONS: tuple[str, ...] = ("normal", "uniform", "exponential")

#: Slack on arrival times [s], so that a delay of a whole number of periods is that many steps
#: despite rounding (k·dt + d vs (k + d/dt)·dt).
_TIME_TOLERANCE = 1e-9

#: Limits of the histogram the delay p95 is read from [s]; delays outside are clipped into the
#: first or last bin (mean and max stay exact).
_HIST_MIN, _HIST_MAX, _HIST_BINS = 1e-6, 100.0, 3700
_HIST_LOG_MIN = math.log(_HIST_MIN)
_HIST_SCALE = _HIST_BINS / (math.log(_HIST_MAX) - _HIST_LOG_MIN)


@dataclass(frozen=True)
class LinkParams:
    """One direction's impairments (both directions of a :class:`Link` use the same ones)."""

    delay: float = 0.0
    """Constant one-way delay [s]."""
    jitter: float = 0.0
    """Jitter [s]: standard deviation (normal, uniform) or mean (exponential) of the extra delay."""
    jitter_distribution: JitterDistribution = "normal"
    """Distribution of the jitter."""
    loss: float = 0.0
    """Mean packet loss fraction [-] in [0, 1)."""
    burst: float = 1.0
    """Mean loss-burst length [packets] (≥ 1), Gilbert–Elliott."""
    fifo: bool = False
    """Keep packet order (no reordering by jitter)."""
    seed: int = 0
    """Seed of the channel's random streams; the same seed gives the same run."""

    def __post_init__(self) -> None:
        for name in ("delay", "jitter"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 10.0):
                raise InvalidParameter(f"link {name} must be in [0, 10] s, got {v}")
        if self.jitter_distribution not in JITTER_DISTRIBUTIONS:
            raise InvalidParameter(
                f"unknown jitter distribution {self.jitter_distribution!r}; "
                f"expected one of {', '.join(JITTER_DISTRIBUTIONS)}"
            )
        if not (math.isfinite(self.loss) and 0.0 <= self.loss < 1.0):
            raise InvalidParameter(f"link loss must be in [0, 1), got {self.loss}")
        if not (math.isfinite(self.burst) and 1.0 <= self.burst <= 1e6):
            raise InvalidParameter(f"link burst must be in [1, 1e6] packets, got {self.burst}")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**32)
        ):
            raise InvalidParameter(f"link seed must be an integer in [0, 2^32), got {self.seed!r}")
        if self.loss > 0.0 and self.good_to_bad > 1.0:
            raise InvalidParameter(
                f"loss {self.loss} with mean burst {self.burst} packets is impossible "
                f"(needs loss ≤ burst/(1 + burst) = {self.burst / (1 + self.burst):.3g})"
            )

    @property
    def bad_to_good(self) -> float:
        """Gilbert–Elliott r = P(bad → good) = 1/b."""
        return 1.0 / self.burst

    @property
    def good_to_bad(self) -> float:
        """Gilbert–Elliott p = P(good → bad) = L·r/(1 − L)."""
        return self.loss * self.bad_to_good / (1.0 - self.loss)

    @property
    def is_identity(self) -> bool:
        """No delay, no jitter, no loss: the channel passes every packet through at once."""
        return self.delay == 0.0 and self.jitter == 0.0 and self.loss == 0.0

    @classmethod
    def from_dict(cls, value: object) -> LinkParams:
        """The parameters from :meth:`as_dict` (a log's header), checked.

        Raises:
            InvalidParameter: not a mapping of :meth:`as_dict`'s keys to valid values.
        """
        if not isinstance(value, dict):
            raise InvalidParameter(f"link parameters must be a table, got {value!r}")
        names = {"delay", "jitter", "jitter_distribution", "loss", "burst", "fifo", "seed"}
        unknown = sorted(set(value) - names)
        if unknown:
            raise InvalidParameter(f"unknown link parameter {unknown[0]!r}")
        for k, v in value.items():
            kind = {"jitter_distribution": str, "fifo": bool, "seed": int}.get(k, float)
            ok = isinstance(v, kind) if kind is not float else isinstance(v, (int, float))
            if not ok or (kind is not bool and isinstance(v, bool)):
                raise InvalidParameter(f"link {k} must be {kind.__name__}, got {v!r}")
        return cls(**value)

    def as_dict(self) -> dict[str, object]:
        return {
            "delay": self.delay,
            "jitter": self.jitter,
            "jitter_distribution": self.jitter_distribution,
            "loss": self.loss,
            "burst": self.burst,
            "fifo": self.fifo,
            "seed": self.seed,
        }


#: The thesis' LAN (Section 3.1): round trip ≈ 1 ms with σ ≈ 0.03 ms, i.e. 0.5 ms one way with
#: σ = 0.03/√2 ms per direction, and loss under 5 % (we take the bound, in bursts of 2).
THESIS_LINK = LinkParams(delay=0.5e-3, jitter=0.03e-3 / math.sqrt(2.0), loss=0.05, burst=2.0)


def parse_link(text: str, *, seed: int = 0) -> LinkParams:
    """Parse ``--link`` text: ``thesis`` or comma-separated ``key=value`` with keys ``delay``,
    ``jitter`` [s], ``loss`` [-], ``burst`` [packets], ``dist`` (normal, uniform, exponential),
    ``fifo`` (0/1) and ``seed``; a time may carry ``ms`` or ``s``, e.g.
    ``delay=250ms,jitter=5ms,loss=0.05,burst=3``.

    Raises:
        InvalidInput: an unknown key or an unparsable value.
    """
    text = text.strip()
    if text == "thesis":
        return THESIS_LINK
    fields: dict[str, Any] = {"seed": seed}
    keys = {"delay", "jitter", "loss", "burst", "dist", "fifo", "seed"}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in keys:
            raise InvalidInput(
                f"--link: cannot read {part!r}; expected key=value with keys "
                f"{', '.join(sorted(keys))} (or the word 'thesis')"
            )
        try:
            if key in ("delay", "jitter"):
                scale = 1e-3 if value.endswith("ms") else 1.0
                fields[key] = float(value.removesuffix("ms").removesuffix("s")) * scale
            elif key in ("loss", "burst"):
                fields[key] = float(value)
            elif key == "dist":
                fields["jitter_distribution"] = value
            elif key == "fifo":
                fields["fifo"] = {"0": False, "1": True, "false": False, "true": True}[value]
            else:
                fields["seed"] = int(value)
        except (ValueError, KeyError):
            raise InvalidInput(f"--link: cannot parse {key}={value!r}") from None
    try:
        return LinkParams(**fields)
    except InvalidParameter as exc:
        raise InvalidInput(f"--link: {exc}") from None


class ChannelStats:
    """Running statistics of one link direction (memory bounded)."""

    __slots__ = ("sent", "received", "lost", "out_of_order", "_n", "_sum", "_max", "_hist")

    def __init__(self) -> None:
        self.sent = 0
        self.received = 0
        self.lost = 0
        self.out_of_order = 0
        self._n = 0
        self._sum = 0.0
        self._max = 0.0
        self._hist = [0] * _HIST_BINS

    def merge(self, other: ChannelStats) -> None:
        """Add ``other``'s counts and delays to these (the steps of a composite task)."""
        self.sent += other.sent
        self.received += other.received
        self.lost += other.lost
        self.out_of_order += other.out_of_order
        self._n += other._n
        self._sum += other._sum
        self._max = max(self._max, other._max)
        self._hist = [a + b for a, b in zip(self._hist, other._hist, strict=True)]

    def record_delay(self, delay: float) -> None:
        """Count one received packet's delay [s]."""
        self._n += 1
        self._sum += delay
        if delay > self._max:
            self._max = delay
        i = int((math.log(max(delay, _HIST_MIN)) - _HIST_LOG_MIN) * _HIST_SCALE)
        self._hist[min(max(i, 0), _HIST_BINS - 1)] += 1

    def count_instant(self) -> None:
        """Count one packet sent and received with zero delay (the identity channel)."""
        self.received += 1
        self._n += 1
        self._hist[0] += 1

    @property
    def delay_mean(self) -> float:
        return self._sum / self._n if self._n else 0.0

    @property
    def delay_max(self) -> float:
        return self._max

    def delay_quantile(self, q: float) -> float:
        """Delay quantile [s] (upper edge of the histogram bin holding it, ≤ the max)."""
        if not self._n:
            return 0.0
        need, acc = q * self._n, 0
        for i, c in enumerate(self._hist):
            acc += c
            if acc >= need and c:
                return min(math.exp(_HIST_LOG_MIN + (i + 1) / _HIST_SCALE), self._max)
        return self._max

    def as_dict(self) -> dict[str, float | int]:
        """The JSON form: counts and delay mean/p95/max [s]."""
        return {
            "sent": self.sent,
            "received": self.received,
            "lost": self.lost,
            "out_of_order": self.out_of_order,
            "delay_mean": self.delay_mean,
            "delay_p95": self.delay_quantile(0.95),
            "delay_max": self.delay_max,
        }


class Channel:
    """One direction of a link: :meth:`send` packets, :meth:`receive` the newest arrived.

    Packets are any Python objects; the channel stamps each with a sequence number. Times are
    the caller's clock [s]; :meth:`receive` must be called with non-decreasing times.
    """

    def __init__(self, params: LinkParams = LinkParams(), stream: int = 0) -> None:
        self.params = params
        self.stats = ChannelStats()
        self._identity = params.is_identity
        self._seq = 0
        self._latest: Any = None
        self._latest_seq = -1
        self._pending = False
        self._last_fresh = False
        self._in_flight: list[tuple[float, int, float, Any]] = []
        self._last_arrival = -math.inf
        self._bad = False
        self._rng_loss = random.Random(f"{params.seed}:{stream}:loss")
        self._rng_jitter = random.Random(f"{params.seed}:{stream}:jitter")
        self._p = params.good_to_bad
        self._r = params.bad_to_good

    @property
    def in_flight(self) -> int:
        """Packets sent and not yet arrived (bounded by the delay over the send interval)."""
        return len(self._in_flight)

    def _jitter(self) -> float:
        j, d = self.params.jitter, self.params.jitter_distribution
        if j == 0.0:
            return 0.0
        rng = self._rng_jitter
        if d == "normal":
            return rng.gauss(0.0, j)
        if d == "uniform":
            return rng.uniform(-j * math.sqrt(3.0), j * math.sqrt(3.0))
        return rng.expovariate(1.0 / j)

    def _lost(self) -> bool:
        """Advance the Gilbert–Elliott chain one packet; True if this packet is lost."""
        if self.params.loss == 0.0:
            return False
        u = self._rng_loss.random()
        self._bad = (u >= self._r) if self._bad else (u < self._p)
        return self._bad

    def send(self, t: float, packet: Any) -> None:
        """Send ``packet`` at time ``t`` [s]."""
        self.stats.sent += 1
        seq = self._seq
        self._seq = seq + 1
        if self._identity:
            self._latest, self._latest_seq, self._pending = packet, seq, True
            self.stats.count_instant()
            return
        if self._lost():
            self.stats.lost += 1
            return
        arrival = t + max(0.0, self.params.delay + self._jitter())
        if self.params.fifo:
            arrival = max(arrival, self._last_arrival)
            self._last_arrival = arrival
        heapq.heappush(self._in_flight, (arrival, seq, t, packet))

    def receive(self, t: float) -> Any:
        """The newest packet arrived by time ``t`` [s] (held until a newer one arrives), or
        ``None`` before the first one. :attr:`fresh` tells whether it arrived since the last
        call."""
        if self._identity:
            self._last_fresh, self._pending = self._pending, False
            return self._latest
        fresh = False
        flight, stats = self._in_flight, self.stats
        horizon = t + _TIME_TOLERANCE
        while flight and flight[0][0] <= horizon:
            arrival, seq, sent_at, packet = heapq.heappop(flight)
            stats.received += 1
            stats.record_delay(arrival - sent_at)
            if seq < self._latest_seq:
                stats.out_of_order += 1
                continue
            self._latest, self._latest_seq, fresh = packet, seq, True
        self._last_fresh = fresh
        return self._latest

    @property
    def fresh(self) -> bool:
        """Whether the last :meth:`receive` returned a packet that had not been returned before."""
        return self._last_fresh

    def flush(self) -> None:
        """Count what is still in flight at the end of a run as neither received nor lost."""
        self._in_flight.clear()


class Link:
    """Master ↔ slave link: :attr:`forward` (master → slave) and :attr:`backward` (slave →
    master), two independent channels with the same :class:`LinkParams`."""

    def __init__(self, params: LinkParams = LinkParams()) -> None:
        self.params = params
        self.forward = Channel(params, stream=0)
        self.backward = Channel(params, stream=1)

    @property
    def round_trip_delay(self) -> float:
        """Nominal round trip [s]: twice the constant one-way delay."""
        return 2.0 * self.params.delay

    def stats(self) -> dict[str, object]:
        """The ``link`` JSON object: parameters and both directions' statistics."""
        return {
            "params": self.params.as_dict(),
            "master_to_slave": self.forward.stats.as_dict(),
            "slave_to_master": self.backward.stats.as_dict(),
        }


def merged_stats(links: Sequence[Link]) -> dict[str, object] | None:
    """The ``link`` object of several links in a row with the same parameters (the steps of a
    composite task, each in its own scene): counts summed, delays pooled; None for none."""
    if not links:
        return None
    forward, backward = ChannelStats(), ChannelStats()
    for link in links:
        forward.merge(link.forward.stats)
        backward.merge(link.backward.stats)
    return {
        "params": links[0].params.as_dict(),
        "master_to_slave": forward.as_dict(),
        "slave_to_master": backward.as_dict(),
    }
