"""Valve-controlled hydraulic actuators: pure physics (Chapter 3) and the MuJoCo adapter."""

from hapto_sim.hydraulics.adapter import ACT_DIM, HydraulicActuators
from hapto_sim.hydraulics.callbacks import compile_model, installed, suspended
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.hydraulics.params import (
    RIG_FRICTION,
    ActuatorParams,
    FrictionParams,
    SupplyParams,
    ValveParams,
    rig_cylinder,
)

__all__ = [
    "ACT_DIM",
    "ActuatorParams",
    "FrictionParams",
    "HydraulicActuators",
    "RIG_FRICTION",
    "SupplyParams",
    "ValveParams",
    "compile_model",
    "installed",
    "load_actuator_params",
    "rig_cylinder",
    "suspended",
]
