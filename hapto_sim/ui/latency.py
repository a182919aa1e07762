"""Drag-to-command latency: from a gizmo ``on_update`` event to the physics loop using it.

The app stamps every hand input from the gizmo with :func:`time.perf_counter` and a sequence
number (:class:`HandInput`; a target set by code, e.g. on reset, has stamp 0 and is not a drag).
The physics thread reports when it consumes a newer sequence number (*drag → physics*), and the
UI thread when it sends the first pose computed after that (*drag → pose*).
:class:`LatencyMeter` keeps the last 100 samples of each and shows their median and 95th
percentile.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


#: Control steps the stylus button is held per press, and released after it (so that two
#: presses are two rising edges however late the physics thread runs).
PRESS_STEPS = 50
RELEASE_STEPS = 10
#: Drags whose stamps are kept until the physics takes them (a paused session takes none).
PENDING_DRAGS = 256


@dataclass
class HandInput:
    """The operator's latest hand input (written by GUI callbacks, read by the physics thread).

    Attributes:
        hand: Hand target [m], master coordinates.
        seq: Incremented on every new hand target.
        stamp: :func:`time.perf_counter` of the event that set ``hand``.
        clutch_pressed: Clutch pressed (the slave target is held).
        pending_presses: Stylus-button presses not yet given to the physics.
    """

    hand: FloatArray = field(default_factory=lambda: np.zeros(3))
    seq: int = 0
    stamp: float = 0.0
    clutch_pressed: bool = False
    pending_presses: int = 0
    _held: int = 0
    _released: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    # (seq, stamp) of the drags the physics has not taken yet (the newest PENDING_DRAGS)
    _pending: deque[tuple[int, float]] = field(
        default_factory=lambda: deque(maxlen=PENDING_DRAGS), repr=False
    )

    def set_hand(self, hand: FloatArray, stamp: float | None = None) -> int:
        """Set a new hand target; returns its sequence number. A target set by code (stamp 0)
        is not a drag, and replaces those not taken yet."""
        with self._lock:
            self.hand = np.array(hand, dtype=float)
            self.seq += 1
            self.stamp = time.perf_counter() if stamp is None else stamp
            if self.stamp > 0.0:
                self._pending.append((self.seq, self.stamp))
            else:
                self._pending.clear()
            return self.seq

    def taken(self, seq: int) -> list[float]:
        """The stamps of the drags up to ``seq`` not taken before: those the physics has just
        used (an input that waited for the physics thread, and a newer one that arrived in
        the meantime, are two drags with their own latencies)."""
        with self._lock:
            pending = self._pending
            stamps = []
            while pending and pending[0][0] <= seq:
                stamps.append(pending.popleft()[1])
            return stamps

    def snapshot(self, periods: int = 1) -> tuple[FloatArray, int, float, bool, bool]:
        """(hand, seq, stamp, button, clutch_pressed) for the next ``periods`` control steps
        (call once per step, or once per block of steps held at these inputs: a press holds
        the button for :data:`PRESS_STEPS` steps, then releases it for
        :data:`RELEASE_STEPS`; the session runs a press's first step alone)."""
        n = max(1, int(periods))
        with self._lock:
            if self._held > 0:
                self._held = max(0, self._held - n)
                button = True
                if self._held == 0:
                    self._released = RELEASE_STEPS
            elif self._released > 0:
                self._released = max(0, self._released - n)
                button = False
            elif self.pending_presses > 0:
                self.pending_presses -= 1
                self._held = max(1, PRESS_STEPS - n)
                button = True
            else:
                button = False
            return self.hand, self.seq, self.stamp, button, self.clutch_pressed

    def press_button(self) -> None:
        """One press of the stylus button (a rising edge captures a point)."""
        with self._lock:
            self.pending_presses += 1


class LatencyMeter:
    """Drag latency [s] of one kind over the last ``window`` drags; thread-safe appends.

    A *drag* is one gizmo ``on_update`` event (a new hand target). The readout is the median
    and the 95th percentile over the last ``window`` samples, or "–" before the first one.
    """

    def __init__(self, window: int = 100) -> None:
        self._samples: deque[float] = deque(maxlen=int(window))
        self.count = 0
        """Samples since the last :meth:`reset`."""

    def add(self, seconds: float) -> None:
        """One drag's latency [s]."""
        self._samples.append(float(seconds))
        self.count += 1

    def reset(self) -> None:
        """Forget every sample (a new session)."""
        self._samples.clear()
        self.count = 0

    @property
    def last(self) -> float | None:
        """The newest sample [s], or None."""
        return self._samples[-1] if self._samples else None

    def median(self) -> float | None:
        """Median of the recent samples [s], or None."""
        return float(np.median(list(self._samples))) if self._samples else None

    def mean(self) -> float | None:
        """Mean of the recent samples [s], or None."""
        return float(np.mean(list(self._samples))) if self._samples else None

    def p95(self) -> float | None:
        """95th percentile of the recent samples [s], or None."""
        return float(np.percentile(list(self._samples), 95.0)) if self._samples else None

    def text(self) -> str:
        """ "median … ms, p95 … ms (last n drags)" or "–"."""
        med, top = self.median(), self.p95()
        if med is None or top is None:
            return "–"
        n = len(self._samples)
        return f"median {1e3 * med:.1f} ms, p95 {1e3 * top:.1f} ms (last {n} drags)"
