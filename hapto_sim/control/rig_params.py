"""Parameters of the thesis' 1-DOF bilateral test rig (Fig. 3.5), Table 3.1 by default.

They belong to ``control/`` because the Chapter 5 designs are made on them (and the compact
model (3.13)); ``rig/`` builds its MuJoCo rig from them. ``hapto_sim.rig.params`` re-exports
:class:`RigParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hapto_sim import table_3_1 as t31
from hapto_sim.exceptions import InvalidParameter


@dataclass(frozen=True)
class RigParams:
    """Plant parameters of (3.1)–(3.13). Defaults are Table 3.1 (SPEC.md §1)."""

    supply_pressure: float = t31.SUPPLY_PRESSURE
    """P_s [Pa]."""
    tank_pressure: float = 0.0
    """P_r [Pa]."""
    piston_mass: float = t31.PISTON_MASS
    """m_s, piston and rod [kg]."""
    viscous_damping: float = t31.VISCOUS_DAMPING
    """d [N·s/m]."""
    piston_area: float = t31.PISTON_AREA
    """A [m²]."""
    compliance: float = t31.COMPLIANCE
    """C [m⁵/N]."""
    discharge_coefficient: float = t31.DISCHARGE_COEFFICIENT
    """c_d [-]."""
    fluid_density: float = t31.FLUID_DENSITY
    """ρ [kg/m³]."""
    area_gradient: float = t31.AREA_GRADIENT
    """w [m²/m]."""
    spool_gain: float = t31.SPOOL_GAIN
    """k_sp [m/V]."""
    valve_time_constant: float = t31.VALVE_TIME_CONSTANT
    """τ [s]."""
    env_stiffness: float = t31.ENV_STIFFNESS
    """k_s [N/m]; 0 for free motion."""
    master_mass: float = t31.MASTER_MASS
    """m_m, haptic device plus operator's arm [kg]."""
    master_damping: float = t31.MASTER_DAMPING
    """k_d [N·s/m]."""
    arm_stiffness: float = t31.ARM_STIFFNESS
    """k_h [N/m]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise InvalidParameter(f"RigParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise InvalidParameter(f"RigParams.{f.name} must be finite, got {value!r}")
            nonneg = f.name in (
                "tank_pressure",
                "env_stiffness",
                "viscous_damping",
                "master_damping",
            )
            if (value < 0.0) if nonneg else (value <= 0.0):
                bound = ">= 0" if nonneg else "> 0"
                raise InvalidParameter(f"RigParams.{f.name} must be {bound}, got {value!r}")
        if self.tank_pressure >= self.supply_pressure:
            raise InvalidParameter("RigParams.tank_pressure must be below supply_pressure")

    @property
    def orifice_gain(self) -> float:
        """c_d·w/sqrt(ρ) of (3.10) [m²/(kg/m³)^0.5]."""
        return self.discharge_coefficient * self.area_gradient / math.sqrt(self.fluid_density)
