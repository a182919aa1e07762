"""What a run measured and how it ended: :class:`TaskResult`, and strict JSON.

A :class:`TaskResult` holds the measures of a run (duration, path deviation, forces, contacts,
clearance, valve saturation), the verdict of every predicate and the real reason of a failure;
:meth:`TaskResult.as_dict` is the entry of ``hapto-sim check --json`` and ``hapto-sim replay
--json``: ``task``, ``completed``, ``failure_reason``, ``duration``, ``max_path_deviation``,
``score`` (``{"total", "parts": {name: {"points", "max", "measured"}}}``), ``events`` and the
rest of the measures. Everything in it is strict JSON (:func:`dumps`): a predicate whose phase
never ran reports ``null`` and "not reached", never NaN.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from hapto_sim.session.score import Score


def finite_or_none(value: float | None) -> float | None:
    """``value`` if it is a finite number, else None (strict JSON has no NaN or Infinity)."""
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def dumps(obj: object, **kwargs: Any) -> str:
    """``json.dumps`` that refuses NaN and Infinity (every JSON the project writes)."""
    return json.dumps(obj, allow_nan=False, **kwargs)


@dataclass
class TaskResult:
    """The outcome and measures of one task run (module docstring)."""

    task: str
    completed: bool
    failure_reason: str | None
    """The real reason: ``"time-out in phase 'task' after 60.0 s"``, ``"arm_hits_energised:
    contact between 'arm' and 'energised': ..."``, ``"pin_out: not reached (phase 'task' never
    ran)"``, ... (None when completed)."""
    duration: float
    """Simulated time [s]."""
    phase_times: dict[str, float]
    """Time spent in each phase [s]."""
    max_path_deviation: float | None
    """Largest distance of the slave tool tip from the active guidance path [m], from
    ``DEVIATION_SETTLE`` after the phase starts (None if no guidance path was active)."""
    max_master_deviation: float | None
    """Largest distance of the stylus from that path mapped into master space [m]."""
    max_haptic_force: float
    """Largest haptic force applied to the operator's hand [N]."""
    mean_haptic_force: float
    """Mean haptic force over the run's control steps [N]."""
    collisions: int
    """Control steps with a contact between the groups of the task's collision predicates."""
    min_clearance: float | None
    """Smallest distance to energised parts [m] (from the clearance predicates)."""
    valve_saturation_fraction: float
    """Fraction of control steps with any valve at its ±10 V limit."""
    fixtures: bool
    seed: int
    predicates: list[dict[str, object]] = field(default_factory=list)
    events: list[dict[str, object]] = field(default_factory=list)
    """The run's events: ``{"t", "kind", "data"}`` (phase changes, captures, pause, end)."""
    log: str | None = None
    wall_time: float = 0.0
    """Wall-clock time of the run [s]."""
    steps: list[TaskResult] = field(default_factory=list)
    """Per-step results of a composite task."""
    score: Score | None = None
    """The score (None: the run has not started)."""
    link: dict[str, object] | None = None
    """The master–slave link's parameters and statistics per direction (``params``,
    ``master_to_slave``, ``slave_to_master``: sent, received, lost, out_of_order, delay_mean,
    delay_p95, delay_max [s]); None without a link."""
    bilateral: dict[str, object] | None = None
    """The bilateral mode's report (None: unilateral): settings, master port energies per axis
    [J], ``max_energy_delivered_j`` (what the force feedback gave the operator beyond what it
    absorbed, bounded by ``energy_bound_j``) and ``max_felt_force_n``
    (:meth:`~hapto_sim.session.run.TaskRun.result`)."""
    gain_schedule: dict[str, object] | None = None
    """The payload gain schedule's report (None: fixed gains): ``max_payload_kg`` and each
    scheduled joint's ``min_scale``."""

    def as_dict(self) -> dict[str, object]:
        """Strict-JSON-ready dict (the ``check --json`` / ``replay --json`` entry)."""
        out = asdict(self)
        out["steps"] = [s.as_dict() for s in self.steps]
        out["score"] = None if self.score is None else self.score.as_dict()
        for key in ("max_path_deviation", "max_master_deviation", "min_clearance"):
            out[key] = finite_or_none(out[key])
        return out

    def outcome(self) -> dict[str, object]:
        """What a replay must reproduce exactly: completed, failure_reason and score."""
        return {
            "completed": self.completed,
            "failure_reason": self.failure_reason,
            "score": None if self.score is None else self.score.as_dict(),
        }
