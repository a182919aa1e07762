"""The rig's plant parameters: :class:`~hapto_sim.control.rig_params.RigParams` (defined in
``control/``, where the Chapter 5 designs use them; re-exported here for the rig)."""

from hapto_sim.control.rig_params import RigParams

__all__ = ["RigParams"]
