"""Kinematics of the hydraulic arm with Pinocchio, built from the same MJCF as the simulation."""

from hapto_sim.kinematics.arm_model import (
    ARM_ACTUATORS,
    ARM_CYLINDERS,
    ARM_HYDRAULICS_TOML,
    ARM_JOINTS,
    ARM_SCENE_XML,
    ARM_XML,
    MOTOR_TORQUE_LIMITS,
    ArmKinematics,
    load_pinocchio_model,
    motor_arm_spec,
)
from hapto_sim.kinematics.ik import IKParams, IKResult, StickIK

__all__ = [
    "ARM_ACTUATORS",
    "ARM_CYLINDERS",
    "ARM_HYDRAULICS_TOML",
    "ARM_JOINTS",
    "ARM_SCENE_XML",
    "ARM_XML",
    "MOTOR_TORQUE_LIMITS",
    "ArmKinematics",
    "IKParams",
    "IKResult",
    "StickIK",
    "load_pinocchio_model",
    "motor_arm_spec",
]
