"""Operator force inputs F_h(t) for rig runs (the inputs of Figs. 5.2, 5.3 and 5.5)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hapto_sim.exceptions import InvalidInput, InvalidParameter

INPUT_KINDS: tuple[str, ...] = ("step", "ramp", "sine")

#: Rise time of the ``ramp`` input [s].
RAMP_TIME = 2.0


@dataclass(frozen=True)
class OperatorInput:
    """F_h(t) [N].

    ``step`` holds F_h = fh from t = 0; ``ramp`` rises linearly to fh over 2 s, then holds;
    ``sine`` is F_h(t) = fh·(1 − cos 2πft)/2 (back-and-forth between 0 and fh).
    """

    kind: str = "step"
    fh: float = 0.4
    """Amplitude [N]."""
    freq: float = 0.13
    """Frequency of ``sine`` [Hz]."""

    def __post_init__(self) -> None:
        if self.kind not in INPUT_KINDS:
            raise InvalidInput(f"unknown input {self.kind!r}; expected one of {INPUT_KINDS}")
        if not math.isfinite(self.fh):
            raise InvalidParameter(f"fh must be finite, got {self.fh}")
        if not (math.isfinite(self.freq) and self.freq > 0.0):
            raise InvalidParameter(f"freq must be > 0 Hz, got {self.freq}")

    @property
    def constant(self) -> bool:
        """True when F_h is constant after a finite time (step, ramp)."""
        return self.kind != "sine"

    def function(self) -> Callable[[float], float]:
        """F_h as a function of time [s] → [N]."""
        fh, w = self.fh, 2.0 * math.pi * self.freq
        if self.kind == "step":
            return lambda t: fh
        if self.kind == "ramp":
            return lambda t: fh * min(max(t / RAMP_TIME, 0.0), 1.0)
        return lambda t: 0.5 * fh * (1.0 - math.cos(w * t))
