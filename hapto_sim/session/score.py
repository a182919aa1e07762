"""The one score of a run: the task's rubric applied to the run's measures.

:func:`score_result` is the only scoring implementation: the browser's score table, the end
report, ``hapto-sim check --json`` and ``hapto-sim replay --json`` all call it on the same
measures (:class:`~hapto_sim.session.result.TaskResult`), so they show the same numbers. The
rubric (parts, points, thresholds) comes from the task file's ``[score]`` table
(:class:`~hapto_sim.tasks.rubric.ScoreRubric`, defaults in ``docs/scoring.md``).

* A run that has not started has no score (:data:`NO_SCORE`, shown as "–").
* ``completion`` earns its points only for a completed run; the other parts cannot reach the pass
  mark on their own, so a run that failed or timed out cannot pass.
* Each part says what was measured and why points were lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hapto_sim.tasks.rubric import PART_MEANINGS, PartRubric, ScoreRubric

if TYPE_CHECKING:
    from hapto_sim.session.result import TaskResult

#: The score of a run that has not started (shown as "–").
NO_SCORE = None


@dataclass(frozen=True)
class PartScore:
    """One part of a score."""

    name: str
    points: float
    """Points earned [-], rounded to 0.01."""
    max: float
    """Points available [-]."""
    measured: float | bool | None
    """The measured quantity (units in :data:`~hapto_sim.tasks.rubric.PART_MEANINGS`); None if
    the task does not measure it (then the part earns its points)."""
    why: str
    """One line: what was measured and why points were lost."""

    def as_dict(self) -> dict[str, object]:
        return {"points": self.points, "max": self.max, "measured": self.measured, "why": self.why}


@dataclass(frozen=True)
class Score:
    """A run's score: the parts, their total and the verdict."""

    parts: tuple[PartScore, ...]
    pass_mark: float

    @property
    def total(self) -> float:
        """Sum of the parts' points [-]."""
        return round(sum(p.points for p in self.parts), 2)

    @property
    def max(self) -> float:
        return round(sum(p.max for p in self.parts), 2)

    @property
    def passed(self) -> bool:
        """Completed and at or above the pass mark."""
        done = next(p for p in self.parts if p.name == "completion")
        return bool(done.measured) and self.total >= self.pass_mark

    def part(self, name: str) -> PartScore:
        return next(p for p in self.parts if p.name == name)

    def as_dict(self) -> dict[str, object]:
        """``{"total", "max", "pass_mark", "passed", "parts": {name: {points, max, measured,
        why}}}`` (strict JSON)."""
        return {
            "total": self.total,
            "max": self.max,
            "pass_mark": self.pass_mark,
            "passed": self.passed,
            "parts": {p.name: p.as_dict() for p in self.parts},
        }

    def markdown(self) -> str:
        """The score as a markdown table (the page and the report)."""
        verdict = "passed" if self.passed else "below the pass mark"
        rows = [
            f"**Score {self.total:.0f} / {self.max:.0f}** (pass mark {self.pass_mark:.0f}: "
            f"{verdict})",
            "",
            "| part | points | why |",
            "|---|---:|---|",
        ]
        for p in self.parts:
            rows.append(f"| {p.name} | {p.points:.1f} / {p.max:.0f} | {p.why} |")
        return "\n".join(rows)


def _linear(
    name: str, rubric: PartRubric, measured: float | None, text: str, unit_scale: float, unit: str
) -> PartScore:
    if measured is None or not math.isfinite(measured):
        return PartScore(name, rubric.points, rubric.points, None, f"{text}: not measured")
    pts = round(rubric.points_for(measured), 2)
    lost = rubric.points - pts
    shown = f"{measured * unit_scale:.3g}{unit}"
    full = f"{rubric.full * unit_scale:.3g}{unit}"
    zero = f"{rubric.zero * unit_scale:.3g}{unit}"
    if lost <= 0.005:
        why = f"{text} {shown} (full marks at {full})"
    else:
        why = f"{text} {shown}: lost {lost:.1f} (full marks at {full}, none at {zero})"
    return PartScore(name, pts, rubric.points, float(measured), why)


def score_result(result: TaskResult, rubric: ScoreRubric, timeout: float) -> Score:
    """Score a run's measures with ``rubric``.

    Args:
        result: The run's measures (a finished or a running run).
        rubric: The task's rubric.
        timeout: The task's timeout [s] (the time part is a fraction of it).
    """
    done = bool(result.completed)
    if done:
        why = "completed"
    else:
        why = f"not completed ({result.failure_reason or 'running'}): lost {rubric.completion:g}"
    completion = PartScore("completion", rubric.completion if done else 0.0, rubric.completion,
                           done, why)  # fmt: skip
    meaning = PART_MEANINGS
    parts = [
        completion,
        _linear(
            "time", rubric.time, result.duration / timeout, "time used", 100.0, " % of timeout"
        ),
        _linear(
            "path_deviation",
            rubric.path_deviation,
            result.max_path_deviation,
            "max path deviation",
            1e3,
            " mm",
        ),  # fmt: skip
        _linear("force", rubric.force, result.mean_haptic_force, "mean haptic force", 1.0, " N"),
        _linear(
            "collisions", rubric.collisions, float(result.collisions), "contact steps", 1.0, ""
        ),  # fmt: skip
        _linear("clearance", rubric.clearance, result.min_clearance, "min clearance", 1e3, " mm"),
    ]
    assert [p.name for p in parts] == list(meaning)
    return Score(tuple(parts), rubric.pass_mark)
