"""Frozen, validated parameters of a valve-controlled hydraulic actuator.

Symbols follow the thesis, Chapter 3 (SPEC.md §1). Pressures are gauge pressures [Pa].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from hapto_sim.exceptions import InvalidParameter


def _check(owner: object, name: str, *, positive: bool = False, nonnegative: bool = False) -> None:
    value = getattr(owner, name)
    cls = type(owner).__name__
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise InvalidParameter(f"{cls}.{name} must be a finite number, got {value!r}")
    if positive and value <= 0.0:
        raise InvalidParameter(f"{cls}.{name} must be > 0, got {value!r}")
    if nonnegative and value < 0.0:
        raise InvalidParameter(f"{cls}.{name} must be >= 0, got {value!r}")


def _check_all_finite(owner: object) -> None:
    for f in fields(owner):  # type: ignore[arg-type]
        value = getattr(owner, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check(owner, f.name)


@dataclass(frozen=True)
class SupplyParams:
    """Hydraulic power supply: pump, relief valve and tank."""

    supply_pressure: float = 17.2e6
    """P_s [Pa], Table 3.1 (2500 psi)."""
    tank_pressure: float = 0.0
    """P_r [Pa]; 0 unless set (SPEC.md §1)."""
    max_pressure: float | None = None
    """Upper bound on any chamber pressure [Pa] (the relief setting). Default 1.2·P_s."""
    min_pressure: float | None = None
    """Lower bound on any chamber pressure [Pa] (cavitation). Default: the tank pressure."""

    def __post_init__(self) -> None:
        _check_all_finite(self)
        _check(self, "supply_pressure", positive=True)
        if self.tank_pressure >= self.supply_pressure:
            raise InvalidParameter(
                f"SupplyParams.tank_pressure ({self.tank_pressure}) must be below "
                f"supply_pressure ({self.supply_pressure})"
            )
        if self.max_pressure is not None:
            _check(self, "max_pressure")
            if self.max_pressure < self.supply_pressure:
                raise InvalidParameter("SupplyParams.max_pressure must be >= supply_pressure")
        if self.min_pressure is not None:
            _check(self, "min_pressure")
            if self.min_pressure > self.tank_pressure:
                raise InvalidParameter("SupplyParams.min_pressure must be <= tank_pressure")

    @property
    def p_max(self) -> float:
        """Upper pressure bound [Pa]."""
        return 1.2 * self.supply_pressure if self.max_pressure is None else self.max_pressure

    @property
    def p_min(self) -> float:
        """Lower pressure bound [Pa]."""
        return self.tank_pressure if self.min_pressure is None else self.min_pressure


@dataclass(frozen=True)
class ValveParams:
    """Critically centred, matched and symmetric servovalve, (3.2)–(3.4), (3.10), (3.11)."""

    discharge_coefficient: float = 0.6
    """c_d [-], Table 3.1."""
    fluid_density: float = 847.15
    """ρ [kg/m³], Table 3.1."""
    area_gradient: float = 0.02075
    """w, orifice area gradient [m²/m], Table 3.1."""
    spool_gain: float = 2.79e-5
    """k_sp [m/V], Table 3.1."""
    time_constant: float = 0.03
    """τ [s], Table 3.1."""
    max_voltage: float = 10.0
    """Valve input saturation |u| ≤ max_voltage [V]."""
    max_spool_travel: float | None = None
    """Spool travel limit [m]. Default k_sp·max_voltage (the steady spool at full input)."""
    overlap: float = 0.0
    """Spool overlap (flow dead-band) [m]: no flow while |x_sp| ≤ overlap; 0 = critically
    centred."""

    def __post_init__(self) -> None:
        _check_all_finite(self)
        for name in (
            "discharge_coefficient",
            "fluid_density",
            "area_gradient",
            "spool_gain",
            "time_constant",
            "max_voltage",
        ):
            _check(self, name, positive=True)
        _check(self, "overlap", nonnegative=True)
        if self.max_spool_travel is not None:
            _check(self, "max_spool_travel", positive=True)
        if self.overlap >= self.spool_travel_limit:
            raise InvalidParameter("ValveParams.overlap must be smaller than the spool travel")

    @property
    def flow_gain(self) -> float:
        """K_v of (3.2)/(3.3) [m^1.5/kg^0.5]: K_v = c_d·sqrt(2/ρ), so that (3.2)/(3.3) reduce to
        (3.10) for a symmetric cylinder with P1 + P2 = P_s + P_r."""
        return self.discharge_coefficient * math.sqrt(2.0 / self.fluid_density)

    @property
    def spool_travel_limit(self) -> float:
        """Largest |x_sp| [m]."""
        if self.max_spool_travel is None:
            return self.spool_gain * self.max_voltage
        return self.max_spool_travel


@dataclass(frozen=True)
class FrictionParams:
    """Tustin friction (3.9) on the piston (or vane): F_C, F_S, ẋ_sv.

    The default is frictionless, as in the thesis' control design ((3.13) drops F_fr). The rig's
    measured values (Section 5.4.3.2) are F_S ≈ 1000 N, F_C ≈ 500 N.
    """

    coulomb: float = 0.0
    """F_C [N] (or [N·m] for a rotary actuator)."""
    static: float = 0.0
    """F_S, breakaway force [N] (or [N·m]); F_S ≥ F_C."""
    stribeck_velocity: float = 0.01
    """ẋ_sv [m/s] (or [rad/s])."""

    def __post_init__(self) -> None:
        _check_all_finite(self)
        _check(self, "coulomb", nonnegative=True)
        _check(self, "static", nonnegative=True)
        _check(self, "stribeck_velocity", positive=True)
        if self.static < self.coulomb:
            raise InvalidParameter(
                f"FrictionParams.static ({self.static}) must be >= coulomb ({self.coulomb})"
            )


@dataclass(frozen=True)
class ActuatorParams:
    """A double-acting actuator: cylinder (linear, areas in [m²]) or rotary (vane or motor,
    displacements in [m³/rad]). Chamber 1 (area_a) extends the actuator when pressurised.

    For a linear cylinder the piston position y runs from 0 (fully retracted, chamber 1 at its
    smallest) to ``stroke``; y = actuator_length − ``origin``, where actuator_length is MuJoCo's
    transmission length (a joint coordinate, or a pin-to-pin tendon length).
    """

    area_a: float = 6.33e-4
    """A (chamber 1, cap side) [m²] or displacement [m³/rad], Table 3.1."""
    area_b: float = 6.33e-4
    """Annulus area (chamber 2, rod side) [m²] or displacement [m³/rad]. Equal to area_a for the
    symmetric rig cylinder."""
    stroke: float = 0.2
    """L [m] or [rad]."""
    line_volume_a: float = 2.123e-4
    """V̄1 [m³]: oil between the valve and chamber 1."""
    line_volume_b: float = 2.123e-4
    """V̄2 [m³]: oil between the valve and chamber 2."""
    bulk_modulus: float = 689e6
    """β_h, effective bulk modulus of oil and hoses [Pa]."""
    origin: float = -0.1
    """actuator_length at y = 0 [m] or [rad] (so y = length − origin)."""
    rotary: bool = False
    """True for a rotary actuator (areas are displacements, forces are torques)."""
    supply: SupplyParams = field(default_factory=SupplyParams)
    valve: ValveParams = field(default_factory=ValveParams)
    friction: FrictionParams = field(default_factory=FrictionParams)

    def __post_init__(self) -> None:
        _check_all_finite(self)
        for name in (
            "area_a",
            "area_b",
            "stroke",
            "line_volume_a",
            "line_volume_b",
            "bulk_modulus",
        ):
            _check(self, name, positive=True)
        for name, cls in (
            ("supply", SupplyParams),
            ("valve", ValveParams),
            ("friction", FrictionParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise InvalidParameter(f"ActuatorParams.{name} must be a {cls.__name__}")

    @property
    def total_volume(self) -> float:
        """V_t [m³]: both chambers at mid-stroke plus both lines."""
        return (
            0.5 * (self.area_a + self.area_b) * self.stroke
            + self.line_volume_a
            + self.line_volume_b
        )

    @property
    def compliance(self) -> float:
        """C ≈ V_t/(4β_h) [m⁵/N], the compliance of (3.10) with the actuator centred."""
        return self.total_volume / (4.0 * self.bulk_modulus)


def rig_cylinder(
    *,
    area: float = 6.33e-4,
    compliance: float = 2e-13,
    bulk_modulus: float = 689e6,
    stroke: float = 0.2,
    supply: SupplyParams | None = None,
    valve: ValveParams | None = None,
    friction: FrictionParams | None = None,
) -> ActuatorParams:
    """The symmetric cylinder of the thesis' test rig (Fig. 3.5), consistent with Table 3.1.

    Table 3.1 gives C but not β_h, L or the line volumes that (3.5)/(3.6) need. We take an
    effective bulk modulus of 689 MPa (oil with hoses; Merritt's design value) and a 200 mm
    stroke, and size the two equal line volumes so that C = V_t/(4β_h) holds exactly with the
    piston centred, as the thesis says C is defined. The rig's x_s = 0 is the mid-stroke, so
    origin = −L/2.
    """
    line_volume = (4.0 * bulk_modulus * compliance - area * stroke) / 2.0
    if line_volume <= 0.0:
        raise InvalidParameter(
            f"rig_cylinder: compliance {compliance} is too small for area {area} and stroke "
            f"{stroke} at bulk modulus {bulk_modulus} (line volumes would be negative)"
        )
    return ActuatorParams(
        area_a=area,
        area_b=area,
        stroke=stroke,
        line_volume_a=line_volume,
        line_volume_b=line_volume,
        bulk_modulus=bulk_modulus,
        origin=-stroke / 2.0,
        supply=supply or SupplyParams(),
        valve=valve or ValveParams(),
        friction=friction or FrictionParams(),
    )
