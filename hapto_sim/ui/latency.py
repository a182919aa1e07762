"""Drag-to-command latency: from a gizmo ``on_update`` event to the physics loop using it.

The app stamps every hand input with :func:`time.perf_counter` and a sequence number
(:class:`HandInput`). The physics thread reports when it consumes a newer sequence number
(*drag → physics*), and the UI thread when it sends the first pose computed after that
(*drag → pose*). :class:`LatencyMeter` keeps the recent samples of each.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class HandInput:
    """The operator's latest hand input (written by GUI callbacks, read by the physics thread).

    Attributes:
        hand: Hand target [m], master coordinates.
        seq: Incremented on every new hand target.
        stamp: :func:`time.perf_counter` of the event that set ``hand``.
        clutch: Clutch pressed.
        button_until: The stylus button is held until this :func:`time.perf_counter` time.
    """

    hand: FloatArray = field(default_factory=lambda: np.zeros(3))
    seq: int = 0
    stamp: float = 0.0
    clutch: bool = False
    button_until: float = 0.0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def set_hand(self, hand: FloatArray, stamp: float | None = None) -> int:
        """Set a new hand target; returns its sequence number."""
        with self._lock:
            self.hand = np.array(hand, dtype=float)
            self.seq += 1
            self.stamp = time.perf_counter() if stamp is None else stamp
            return self.seq

    def snapshot(self) -> tuple[FloatArray, int, float, bool, bool]:
        """(hand, seq, stamp, button, clutch) as of now."""
        with self._lock:
            button = time.perf_counter() < self.button_until
            return self.hand, self.seq, self.stamp, button, self.clutch

    def press_button(self, hold: float = 0.1) -> None:
        """Hold the stylus button for ``hold`` [s] (one press: a rising edge captures a point)."""
        with self._lock:
            self.button_until = time.perf_counter() + hold


class LatencyMeter:
    """Recent latency samples [s] of one kind; thread-safe appends."""

    def __init__(self, maxlen: int = 200) -> None:
        self._samples: deque[float] = deque(maxlen=maxlen)
        self.count = 0

    def add(self, seconds: float) -> None:
        """One sample [s]."""
        self._samples.append(float(seconds))
        self.count += 1

    @property
    def last(self) -> float | None:
        """The newest sample [s], or None."""
        return self._samples[-1] if self._samples else None

    def median(self) -> float | None:
        """Median of the recent samples [s], or None."""
        return float(np.median(list(self._samples))) if self._samples else None

    def max(self) -> float | None:
        """Largest recent sample [s], or None."""
        return max(self._samples) if self._samples else None

    def text(self) -> str:
        """ "median / max ms" or "–"."""
        med, top = self.median(), self.max()
        if med is None or top is None:
            return "–"
        return f"{1e3 * med:.1f} ms (max {1e3 * top:.1f} ms, n = {self.count})"
