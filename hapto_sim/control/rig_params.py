"""Parameters of the thesis' 1-DOF bilateral test rig (Fig. 3.5), Table 3.1 by default."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hapto_sim.exceptions import InvalidParameter


@dataclass(frozen=True)
class RigParams:
    """Plant parameters of (3.1)–(3.13). Defaults are Table 3.1 (SPEC.md §1)."""

    supply_pressure: float = 17.2e6
    """P_s [Pa]."""
    tank_pressure: float = 0.0
    """P_r [Pa]."""
    piston_mass: float = 12.3
    """m_s, piston and rod [kg]."""
    viscous_damping: float = 250.0
    """d [N·s/m]."""
    piston_area: float = 6.33e-4
    """A [m²]."""
    compliance: float = 2e-13
    """C [m⁵/N]."""
    discharge_coefficient: float = 0.6
    """c_d [-]."""
    fluid_density: float = 847.15
    """ρ [kg/m³]."""
    area_gradient: float = 0.02075
    """w [m²/m]."""
    spool_gain: float = 2.79e-5
    """k_sp [m/V]."""
    valve_time_constant: float = 0.03
    """τ [s]."""
    env_stiffness: float = 125e3
    """k_s [N/m]; 0 for free motion."""
    master_mass: float = 0.545
    """m_m, haptic device plus operator's arm [kg]."""
    master_damping: float = 2.0
    """k_d [N·s/m]."""
    arm_stiffness: float = 10.0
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
