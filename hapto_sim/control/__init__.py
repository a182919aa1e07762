"""Bilateral control of the 1-DOF rig (thesis Chapter 5): laws, gains, stability, Lyapunov.

The names below are imported from their modules on first use (PEP 562), so that importing one
light module of the package (e.g. :mod:`hapto_sim.control.npi` for the teleoperation loop, or
the gains for the CLI's parser) does not load the rig model and MuJoCo.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

#: Exported name → the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    "BilateralController": "bilateral",
    "CONTROLLERS": "bilateral",
    "CombinedController": "bilateral",
    "FORCE_MODE_INITIAL_STATE_5_40": "bilateral",
    "ForceModeController": "bilateral",
    "FreeMotionController": "bilateral",
    "RigMeasurement": "bilateral",
    "STATE_KEYS": "bilateral",
    "ZERO_INITIAL_STATE": "bilateral",
    "closed_loop_dynamics": "bilateral",
    "equilibrium_vector": "bilateral",
    "force_state_to_plant": "bilateral",
    "make_controller": "bilateral",
    "plant_to_force_state": "bilateral",
    "CombinedGains": "bilateral_gains",
    "ForceModeGains": "bilateral_gains",
    "FreeMotionGains": "bilateral_gains",
    "GAINS_BY_MODE": "bilateral_gains",
    "alpha_from_force_scaling": "bilateral_gains",
    "gains_from_overrides": "bilateral_gains",
    "gains_with_overrides": "bilateral_gains",
    "matched_pressure_gain": "bilateral_gains",
    "OperatorForceEstimator": "estimators",
    "RegressionDifferentiator": "estimators",
    "StiffnessEstimator": "estimators",
    "Definiteness": "lyapunov",
    "LyapunovIncrease": "lyapunov",
    "combined_lyapunov": "lyapunov",
    "definiteness": "lyapunov",
    "force_mode_lyapunov": "lyapunov",
    "free_motion_lyapunov": "lyapunov",
    "largest_increase": "lyapunov",
    "lyapunov": "lyapunov",
    "lyapunov_along": "lyapunov",
    "lyapunov_definiteness": "lyapunov",
    "lyapunov_matrix": "lyapunov",
    "lyapunov_rate": "lyapunov",
    "thesis_lyapunov_rate": "lyapunov",
    "Condition": "stability",
    "LinearStability": "stability",
    "combined_conditions": "stability",
    "conditions": "stability",
    "force_mode_conditions": "stability",
    "free_motion_conditions": "stability",
    "gain_positivity": "stability",
    "linear_stability": "stability",
}

if TYPE_CHECKING:
    from hapto_sim.control.bilateral import (
        CONTROLLERS,
        FORCE_MODE_INITIAL_STATE_5_40,
        STATE_KEYS,
        ZERO_INITIAL_STATE,
        BilateralController,
        CombinedController,
        ForceModeController,
        FreeMotionController,
        RigMeasurement,
        closed_loop_dynamics,
        equilibrium_vector,
        force_state_to_plant,
        make_controller,
        plant_to_force_state,
    )
    from hapto_sim.control.bilateral_gains import (
        GAINS_BY_MODE,
        CombinedGains,
        ForceModeGains,
        FreeMotionGains,
        alpha_from_force_scaling,
        gains_from_overrides,
        gains_with_overrides,
        matched_pressure_gain,
    )
    from hapto_sim.control.estimators import (
        OperatorForceEstimator,
        RegressionDifferentiator,
        StiffnessEstimator,
    )
    from hapto_sim.control.lyapunov import (
        Definiteness,
        LyapunovIncrease,
        combined_lyapunov,
        definiteness,
        force_mode_lyapunov,
        free_motion_lyapunov,
        largest_increase,
        lyapunov,
        lyapunov_along,
        lyapunov_definiteness,
        lyapunov_matrix,
        lyapunov_rate,
        thesis_lyapunov_rate,
    )
    from hapto_sim.control.stability import (
        Condition,
        LinearStability,
        combined_conditions,
        conditions,
        force_mode_conditions,
        free_motion_conditions,
        gain_positivity,
        linear_stability,
    )


class _Package(types.ModuleType):
    """Keeps the function :func:`~hapto_sim.control.lyapunov.lyapunov` under its exported name
    when the import system binds the submodule of the same name onto the package (as the eager
    ``from … import lyapunov`` used to)."""

    def __setattr__(self, name: str, value: object) -> None:
        if isinstance(value, types.ModuleType) and _EXPORTS.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


__all__ = [
    "CONTROLLERS",
    "FORCE_MODE_INITIAL_STATE_5_40",
    "GAINS_BY_MODE",
    "STATE_KEYS",
    "ZERO_INITIAL_STATE",
    "BilateralController",
    "CombinedController",
    "CombinedGains",
    "Condition",
    "Definiteness",
    "ForceModeController",
    "ForceModeGains",
    "FreeMotionController",
    "FreeMotionGains",
    "LinearStability",
    "LyapunovIncrease",
    "OperatorForceEstimator",
    "RegressionDifferentiator",
    "RigMeasurement",
    "StiffnessEstimator",
    "alpha_from_force_scaling",
    "closed_loop_dynamics",
    "combined_conditions",
    "combined_lyapunov",
    "conditions",
    "definiteness",
    "equilibrium_vector",
    "force_mode_conditions",
    "force_mode_lyapunov",
    "force_state_to_plant",
    "free_motion_conditions",
    "free_motion_lyapunov",
    "gain_positivity",
    "gains_from_overrides",
    "gains_with_overrides",
    "largest_increase",
    "linear_stability",
    "lyapunov",
    "lyapunov_along",
    "lyapunov_definiteness",
    "lyapunov_matrix",
    "lyapunov_rate",
    "make_controller",
    "matched_pressure_gain",
    "plant_to_force_state",
    "thesis_lyapunov_rate",
]
