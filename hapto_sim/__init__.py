"""hapto_sim: haptic teleoperation of hydraulic manipulators, simulated in MuJoCo."""

from hapto_sim.exceptions import (
    HaptoSimError,
    InvalidInput,
    InvalidParameter,
    SimulationDiverged,
    UnstableGains,
)

__version__ = "0.1.0"

__all__ = [
    "HaptoSimError",
    "InvalidInput",
    "InvalidParameter",
    "SimulationDiverged",
    "UnstableGains",
    "__version__",
]
