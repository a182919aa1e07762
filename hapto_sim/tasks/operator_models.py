"""Operator models for robustness campaigns: how a novice, an average operator and an expert
differ from a task's scripted operator.

A task's ``[operator]`` script gives the hand's waypoints; an :class:`OperatorModel` replays the
same script as a particular person would: with their tremor and drift (master coordinates, as
the script's own ``tremor_amplitude`` and ``drift_amplitude``), at their speed, and with their
reaction time before each move.

Timing (:func:`apply_operator`): waypoint i of the script, at time t_i, is reached at

    t'_i = t_0 + (t_i − t_0) / speed + i · reaction_time

so ``speed`` 0.5 takes twice as long between waypoints, and the reaction time is a pause the
operator takes before starting each move (button presses, clutch and phase tags stay with their
waypoints). The task's time-out is not changed: an operator too slow for it fails honestly.

The presets are a judgement from the teleoperation literature's ranges, not measurements: the
physiological tremor of a hand holding a stylus is 0.1–0.5 mm RMS at 8–12 Hz, larger under
fatigue and with inexperience; simple reaction times are 0.15–0.3 s, more for a choice.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator


class OperatorModel(BaseModel):
    """One operator: tremor, drift, speed and reaction time."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    tremor_amplitude: Annotated[float, Field(ge=0.0, le=0.02)] = 0.0
    """Tremor, RMS per axis [m, master]."""
    tremor_frequency: tuple[
        Annotated[float, Field(gt=0.0, le=50.0)], Annotated[float, Field(gt=0.0, le=50.0)]
    ] = (8.0, 12.0)
    """Tremor band [Hz]."""
    drift_amplitude: Annotated[float, Field(ge=0.0, le=0.05)] = 0.0
    """Slow drift (Ornstein–Uhlenbeck), stationary RMS per axis [m, master]."""
    drift_time_constant: Annotated[float, Field(gt=0.0, le=600.0)] = 2.0
    """Drift correlation time [s]."""
    speed: Annotated[float, Field(ge=0.1, le=10.0)] = 1.0
    """Pace relative to the script [-]."""
    reaction_time: Annotated[float, Field(ge=0.0, le=5.0)] = 0.0
    """Pause before each move [s]."""

    @model_validator(mode="after")
    def _band(self) -> OperatorModel:
        lo, hi = self.tremor_frequency
        if lo > hi:
            raise ValueError(f"tremor_frequency: expected lo <= hi, got [{lo}, {hi}]")
        return self


#: The built-in presets (``sweep.operators = ["novice", "average", "expert"]``).
PRESETS: dict[str, OperatorModel] = {
    "expert": OperatorModel(
        tremor_amplitude=0.1e-3,
        tremor_frequency=(9.0, 11.0),
        drift_amplitude=0.2e-3,
        drift_time_constant=3.0,
        speed=1.0,
        reaction_time=0.0,
    ),
    "average": OperatorModel(
        tremor_amplitude=0.3e-3,
        tremor_frequency=(8.0, 12.0),
        drift_amplitude=0.5e-3,
        drift_time_constant=2.0,
        speed=0.9,
        reaction_time=0.15,
    ),
    "novice": OperatorModel(
        tremor_amplitude=0.6e-3,
        tremor_frequency=(7.0, 12.0),
        drift_amplitude=1.0e-3,
        drift_time_constant=1.5,
        speed=0.75,
        reaction_time=0.3,
    ),
}


def _replace(obj: Any, **changes: Any) -> Any:
    """A copy of a frozen dataclass or pydantic model with ``changes``."""
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    return obj.model_copy(update=changes)


def apply_operator(operator: Any, model: OperatorModel) -> Any:
    """The task's operator script as ``model`` performs it (timing in the module docstring)."""
    wps = tuple(operator.waypoints)
    if not wps:
        return operator
    t0 = wps[0].t
    timed = tuple(
        _replace(w, t=t0 + (w.t - t0) / model.speed + i * model.reaction_time)
        for i, w in enumerate(wps)
    )
    return _replace(
        operator,
        waypoints=timed,
        tremor_amplitude=model.tremor_amplitude,
        tremor_frequency=tuple(model.tremor_frequency),
        drift_amplitude=model.drift_amplitude,
        drift_time_constant=model.drift_time_constant,
    )
