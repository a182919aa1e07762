"""Robustness campaigns: many ordinary task checks over seeds, operators, links and uncertain
parameters, on Ray (``hapto-sim sweep``)."""

from hapto_sim.session.variation import TARGETS, Variation
from hapto_sim.sweep.campaign import SweepSummary, find_run, rerun, run_sweep
from hapto_sim.sweep.expand import Run, expand
from hapto_sim.sweep.spec import SweepSpec, load_sweep
from hapto_sim.tasks.operator_models import PRESETS, OperatorModel

__all__ = [
    "PRESETS",
    "TARGETS",
    "OperatorModel",
    "Run",
    "SweepSpec",
    "SweepSummary",
    "Variation",
    "expand",
    "find_run",
    "load_sweep",
    "rerun",
    "run_sweep",
]
