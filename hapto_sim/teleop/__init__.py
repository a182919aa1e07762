"""Unilateral teleoperation with virtual fixtures (Chapter 4): the 1 kHz loop of Fig. 4.1."""

from hapto_sim.teleop.loop import (
    ARM_NPI_GAINS,
    OPERATOR_BEHIND_ARM,
    WORK_SCENE_DIR,
    StepRecord,
    TeleopConfig,
    TeleopLoop,
    TeleopRecording,
    compile_work_scene,
    replay,
    work_scene_path,
)

__all__ = [
    "ARM_NPI_GAINS",
    "OPERATOR_BEHIND_ARM",
    "WORK_SCENE_DIR",
    "StepRecord",
    "TeleopConfig",
    "TeleopLoop",
    "TeleopRecording",
    "compile_work_scene",
    "replay",
    "work_scene_path",
]
