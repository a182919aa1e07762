"""Master side: the haptic stylus + operator-arm model (3.1) and the master ↔ slave mapping."""

from hapto_sim.master.device import ButtonPress, HapticDevice, HapticDeviceParams
from hapto_sim.master.mapping import (
    ClutchedMapping,
    WorkspaceMapping,
    as_rotation_matrix,
    quaternion_to_matrix,
)

__all__ = [
    "ButtonPress",
    "ClutchedMapping",
    "HapticDevice",
    "HapticDeviceParams",
    "WorkspaceMapping",
    "as_rotation_matrix",
    "quaternion_to_matrix",
]
