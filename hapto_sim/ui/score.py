"""The training score of a session: five parts, each worth 20 points, shown separately.

=========== ===================================================== ===========================
part        measured                                              full marks → zero
=========== ===================================================== ===========================
time        session time used, as a fraction of the task timeout  0 → the whole timeout
deviation   RMS distance of the tool tip from the active guidance  0 → ``deviation_zero`` m
            path (without guidance: RMS tool-tip tracking error)
force       mean haptic force felt at the stylus                   0 → ``force_zero`` N
collisions  contacts of the arm with anything but the floor        0 → ``collisions_zero``
            (counted when a contact begins)
clearance   smallest signed distance of the tool tip to an active  ≥ ``clearance_full`` m → 0
            forbidden region (no regions: full marks)              (inside a region)
=========== ===================================================== ===========================

Each part scores ``20 · clip(1 − measured / zero, 0, 1)`` (clearance: ``20 · clip(c / full, 0,
1)``); the total is their sum (0–100). The thresholds are training-style defaults, not thesis
values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Points per part.
PART_POINTS = 20.0


@dataclass(frozen=True)
class ScorePart:
    """One part of the score."""

    name: str
    """"time", "deviation", "force", "collisions" or "clearance"."""
    value: float
    """The measured quantity, in ``unit``."""
    unit: str
    points: float
    """Points earned, 0–:data:`PART_POINTS`."""
    detail: str
    """One human-readable line."""


def _linear(value: float, zero: float) -> float:
    if not math.isfinite(value) or zero <= 0.0:
        return 0.0
    return PART_POINTS * min(max(1.0 - value / zero, 0.0), 1.0)


class ScoreCard:
    """Accumulates the score parts over a session (module docstring).

    Args:
        timeout: The task timeout [s] (the time part's zero).
        deviation_zero: RMS deviation that scores 0 [m].
        force_zero: Mean haptic force that scores 0 [N].
        collisions_zero: Number of collisions that scores 0.
        clearance_full: Clearance that scores full marks [m].
    """

    def __init__(
        self,
        timeout: float,
        *,
        deviation_zero: float = 0.02,
        force_zero: float = 2.0,
        collisions_zero: int = 3,
        clearance_full: float = 0.05,
    ) -> None:
        self.timeout = float(timeout)
        self.deviation_zero = float(deviation_zero)
        self.force_zero = float(force_zero)
        self.collisions_zero = int(collisions_zero)
        self.clearance_full = float(clearance_full)
        self.elapsed = 0.0
        self._dev_sq = 0.0
        self._dev_n = 0
        self.max_deviation = 0.0
        self._force_sum = 0.0
        self._force_n = 0
        self.peak_force = 0.0
        self.collisions = 0
        self.min_clearance = math.inf

    def add_time(self, dt: float) -> None:
        """Count ``dt`` [s] of session time."""
        self.elapsed += dt

    def add_force(self, force: float) -> None:
        """One sample of the haptic force magnitude [N]."""
        self._force_sum += force
        self._force_n += 1
        self.peak_force = max(self.peak_force, force)

    def add_deviation(self, deviation: float) -> None:
        """One sample of the deviation [m]."""
        self._dev_sq += deviation * deviation
        self._dev_n += 1
        self.max_deviation = max(self.max_deviation, deviation)

    def add_clearance(self, clearance: float) -> None:
        """One sample of the clearance to the forbidden regions [m] (< 0 inside)."""
        self.min_clearance = min(self.min_clearance, clearance)

    def add_collision(self) -> None:
        """A contact began."""
        self.collisions += 1

    @property
    def rms_deviation(self) -> float:
        """RMS of the deviation samples [m] (0 without samples)."""
        return math.sqrt(self._dev_sq / self._dev_n) if self._dev_n else 0.0

    @property
    def mean_force(self) -> float:
        """Mean of the force samples [N] (0 without samples)."""
        return self._force_sum / self._force_n if self._force_n else 0.0

    def parts(self) -> list[ScorePart]:
        """The five parts, in the order of the module docstring."""
        clear = self.min_clearance
        clear_pts = (
            PART_POINTS
            if not math.isfinite(clear)
            else PART_POINTS * min(max(clear / self.clearance_full, 0.0), 1.0)
        )
        return [
            ScorePart(
                "time",
                self.elapsed,
                "s",
                _linear(self.elapsed, self.timeout),
                f"{self.elapsed:.1f} s of {self.timeout:.0f} s",
            ),
            ScorePart(
                "deviation",
                1e3 * self.rms_deviation,
                "mm",
                _linear(self.rms_deviation, self.deviation_zero),
                f"RMS {1e3 * self.rms_deviation:.1f} mm, max {1e3 * self.max_deviation:.1f} mm",
            ),
            ScorePart(
                "force",
                self.mean_force,
                "N",
                _linear(self.mean_force, self.force_zero),
                f"mean {self.mean_force:.2f} N, peak {self.peak_force:.2f} N",
            ),
            ScorePart(
                "collisions",
                float(self.collisions),
                "",
                _linear(float(self.collisions), float(self.collisions_zero)),
                f"{self.collisions} contact(s)",
            ),
            ScorePart(
                "clearance",
                1e3 * clear if math.isfinite(clear) else math.inf,
                "mm",
                clear_pts,
                "no forbidden region" if not math.isfinite(clear) else f"min {1e3 * clear:.0f} mm",
            ),
        ]

    @property
    def total(self) -> float:
        """Sum of the parts' points (0–100)."""
        return sum(p.points for p in self.parts())

    def markdown(self) -> str:
        """The score as a markdown table."""
        rows = [f"**Score {self.total:.0f} / 100**", "", "| part | points | measured |"]
        rows.append("|---|---:|---|")
        for p in self.parts():
            rows.append(f"| {p.name} | {p.points:.0f} / {PART_POINTS:.0f} | {p.detail} |")
        return "\n".join(rows)

    def as_dict(self) -> dict[str, object]:
        """JSON-serialisable summary (for the session log's footer)."""
        return {
            "total": round(self.total, 2),
            "parts": {
                p.name: {
                    "points": round(p.points, 2),
                    "value": p.value if math.isfinite(p.value) else None,
                    "unit": p.unit,
                }
                for p in self.parts()
            },
        }
