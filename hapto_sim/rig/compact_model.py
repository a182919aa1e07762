"""The compact model (3.13) of the rig, defined in :mod:`hapto_sim.control.compact_model` (the
plant of the Chapter 5 designs); re-exported here for the rig."""

from hapto_sim.control.compact_model import compact_dynamics, piston_acceleration, valve_sqrt

__all__ = ["compact_dynamics", "piston_acceleration", "valve_sqrt"]
