"""The score rubric of a task: parts, points and thresholds (the ``[score]`` table of a task file).

A run's score (:mod:`hapto_sim.session.score`) is the sum of its parts. Every part but
``completion`` maps one measured quantity linearly onto its points: all points at ``full`` or
better, none at ``zero`` or worse (``full < zero`` for quantities where less is better,
``full > zero`` for the clearance). ``completion`` is all or nothing: its points are earned only
when the task completed, and they are more than the margin between the pass mark and the full
total, so a run that failed or timed out cannot pass. ``docs/scoring.md`` explains the parts to
trainees and instructors.

A task file may override any of it::

    [score]
    pass_mark = 75
    path_deviation = { full = 0.01, zero = 0.06 }   # [m]
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import model_validator

from hapto_sim.tasks.fields import fail, number
from hapto_sim.tasks.spec_model import SpecModel

Points = Annotated[float, number(0.0, 1000.0, unit="points")]
"""A number of points [-]."""
Threshold = Annotated[float, number(-1e6, 1e6)]
"""A threshold in the part's unit."""


class PartRubric(SpecModel):
    """One linear part: ``points`` at ``full`` or better, 0 at ``zero`` or worse."""

    points: Points
    """Points of the part [-]."""
    full: Threshold
    """Measured value that earns all the points (units of the part)."""
    zero: Threshold
    """Measured value that earns none."""

    @model_validator(mode="after")
    def _distinct(self) -> PartRubric:
        if self.full == self.zero:
            fail("expected 'full' and 'zero' to differ", "zero")
        return self

    def points_for(self, measured: float) -> float:
        """Points earned for ``measured`` (linear between ``zero`` and ``full``, clipped)."""
        f = (measured - self.zero) / (self.full - self.zero)
        return self.points * min(max(f, 0.0), 1.0)


#: The parts in the order they are shown, with what each measures.
PART_MEANINGS: dict[str, str] = {
    "completion": "the task completed: every success predicate held, no failure occurred",
    "time": "session time used, as a fraction of the task's timeout",
    "path_deviation": "largest distance of the tool tip from the active guidance path [m]",
    "force": "mean haptic force felt at the stylus [N]",
    "collisions": "control steps with a contact between the task's collision groups",
    "clearance": "smallest distance to energised parts [m]",
}


class ScoreRubric(SpecModel):
    """Parts, points and thresholds of a task's score (module docstring); the defaults are
    documented in ``docs/scoring.md``."""

    pass_mark: Points = 70.0
    """Total [points] a completed run needs to pass."""
    completion: Points = 40.0
    """Points for completing the task (all or nothing)."""
    time: PartRubric = PartRubric(points=15.0, full=0.5, zero=1.0)
    """Session time as a fraction of the timeout [-]."""
    path_deviation: PartRubric = PartRubric(points=15.0, full=0.01, zero=0.06)
    """Largest tool-tip distance from the active guidance path [m]."""
    force: PartRubric = PartRubric(points=10.0, full=0.5, zero=3.0)
    """Mean haptic force [N]."""
    collisions: PartRubric = PartRubric(points=10.0, full=0.0, zero=50.0)
    """Control steps in contact between collision groups [-]."""
    clearance: PartRubric = PartRubric(points=10.0, full=0.1, zero=0.0)
    """Smallest distance to energised parts [m]."""

    @model_validator(mode="before")
    @classmethod
    def _merge_parts(cls, data: Any) -> Any:
        """A part given in part (e.g. only its thresholds) keeps the default for the rest."""
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for name, value in data.items():
            field = cls.model_fields.get(name)
            if (
                isinstance(value, dict)
                and field is not None
                and isinstance(field.default, PartRubric)
            ):
                out[name] = {**field.default.model_dump(), **value}
        return out

    @model_validator(mode="after")
    def _gated(self) -> ScoreRubric:
        rest = self.total_points - self.completion
        if rest >= self.pass_mark:
            fail(
                f"completion ({self.completion:g} points) must gate the pass mark: the other "
                f"parts sum to {rest:g} >= pass_mark {self.pass_mark:g}, so a failed run could pass"
            )
        if self.pass_mark > self.total_points:
            fail(f"pass_mark {self.pass_mark:g} is above the total {self.total_points:g} points")
        return self

    @property
    def parts(self) -> dict[str, PartRubric]:
        """The linear parts by name, in display order."""
        return {n: getattr(self, n) for n in PART_MEANINGS if n != "completion"}

    @property
    def total_points(self) -> float:
        """Full marks [points]."""
        return self.completion + sum(p.points for p in self.parts.values())


#: The rubric of a task file without ``[score]``.
DEFAULT_RUBRIC = ScoreRubric()
