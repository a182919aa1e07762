"""The ``[bilateral]`` table of a task file: run the task in the arm's bilateral mode.

::

    [bilateral]
    enabled = true          # default true once the table is there
    force_scale = 0.005     # K_fs, master newtons per newton on the tool [-]
    passivity = true        # the energy-bounding passivity controller (on by default)
    energy_bound = 0.01     # E_max per master axis [J]
    cutoff = 10.0           # low-pass on the reflected force [Hz] (0: none)

The master then feels the environment force estimated from the chamber pressures, scaled by
``force_scale``, on top of the fixture force (:mod:`hapto_sim.teleop.force_feedback`).
``hapto-sim check --bilateral`` / ``serve --bilateral`` turn it on for tasks without the table
(with these defaults) and ``--no-bilateral`` off for tasks with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

from hapto_sim.tasks.fields import Flag, number
from hapto_sim.tasks.spec_model import SpecModel

if TYPE_CHECKING:  # loading a task file does not load the simulation (Pinocchio)
    from hapto_sim.teleop.force_feedback import BilateralArmParams


class BilateralSpec(SpecModel):
    """``[bilateral]``: the arm's bilateral mode for this task."""

    enabled: Flag = True
    """Run the task bilaterally (a table with ``enabled = false`` keeps its settings for
    ``--bilateral``)."""
    force_scale: Annotated[float, number(0.0, 1.0)] = 0.005
    """K_fs, master newtons per newton on the tool [-]."""
    passivity: Flag = True
    """The energy-bounding passivity controller at the master port."""
    energy_bound: Annotated[float, number(0.0, 10.0, unit="J")] = 0.01
    """E_max, energy the feedback port may deliver beyond what it absorbed, per axis [J].

    The defaults are :class:`~hapto_sim.teleop.force_feedback.BilateralArmParams`' (a test
    checks that they agree)."""
    cutoff: Annotated[float, number(0.0, 1000.0, unit="Hz")] = 10.0
    """Cut-off of the low-pass on the reflected force [Hz]; 0: no filter."""

    def params(self) -> BilateralArmParams:
        """The mode's parameters."""
        from hapto_sim.teleop.force_feedback import BilateralArmParams

        return BilateralArmParams(
            force_scale=self.force_scale,
            passivity=self.passivity,
            energy_bound=self.energy_bound,
            cutoff=self.cutoff,
        )
