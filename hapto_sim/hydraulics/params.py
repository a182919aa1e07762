"""Frozen, validated parameters of a valve-controlled hydraulic actuator.

Symbols follow the thesis, Chapter 3 (SPEC.md §1). Pressures are gauge pressures [Pa].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from hapto_sim import table_3_1 as t31
from hapto_sim.exceptions import InvalidParameter

#: ω·dt of the stick resonance sqrt(σ0/m) when σ0 is chosen automatically [-]
#: (:meth:`FrictionParams.resolved`): well inside the explicit step's stability limit of 2.
STICK_OMEGA_DT = 0.4
#: Damping ratio of the stick resonance when σ1 is chosen automatically [-].
STICK_DAMPING_RATIO = 0.7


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

    supply_pressure: float = t31.SUPPLY_PRESSURE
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

    discharge_coefficient: float = t31.DISCHARGE_COEFFICIENT
    """c_d [-], Table 3.1."""
    fluid_density: float = t31.FLUID_DENSITY
    """ρ [kg/m³], Table 3.1."""
    area_gradient: float = t31.AREA_GRADIENT
    """w, orifice area gradient [m²/m], Table 3.1."""
    spool_gain: float = t31.SPOOL_GAIN
    """k_sp [m/V], Table 3.1."""
    time_constant: float = t31.VALVE_TIME_CONSTANT
    """τ [s], Table 3.1."""
    max_voltage: float = 10.0
    """Valve input saturation |u| ≤ max_voltage [V]."""
    max_spool_travel: float | None = None
    """Spool travel limit [m]. Default k_sp·max_voltage (the steady spool at full input)."""
    overlap: float = 0.0
    """Spool overlap (flow dead-band) [m]: no flow while |x_sp| ≤ overlap; 0 = critically
    centred."""
    natural_frequency: float | None = None
    """ω_v of a second-order spool (thesis Section 6.2) [rad/s]:
    ẍ_sp = ω_v²·(k_sp·u − x_sp) − 2ζ_v·ω_v·ẋ_sp. None (default): the first-order lag (3.11)."""
    damping_ratio: float = 0.7
    """ζ_v of the second-order spool [-], in (0, 1); unused by the first-order lag."""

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
        if self.natural_frequency is not None:
            _check(self, "natural_frequency", positive=True)
        if not 0.0 < self.damping_ratio < 1.0:
            raise InvalidParameter(
                f"ValveParams.damping_ratio must be in (0, 1), got {self.damping_ratio!r}"
            )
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
    """Tustin friction (3.9) on the piston (or vane): F_C, F_S, ẋ_sv, and the stiffness and
    damping of the stick state that holds the piston below F_S (:mod:`~.friction`).

    The default is frictionless, as in the thesis' control design ((3.13) drops F_fr). The rig's
    measured values (Section 5.4.3.2) are F_S ≈ 1000 N, F_C ≈ 500 N.
    """

    coulomb: float = 0.0
    """F_C [N] (or [N·m] for a rotary actuator)."""
    static: float = 0.0
    """F_S, breakaway force [N] (or [N·m]); F_S ≥ F_C."""
    stribeck_velocity: float = 0.01
    """ẋ_sv [m/s] (or [rad/s])."""
    stick_stiffness: float | None = None
    """σ0, stiffness of the stick state [N/m] (or [N·m/rad]). None: chosen by the MuJoCo
    adapter from the actuator's effective mass (:meth:`resolved`)."""
    stick_damping: float | None = None
    """σ1, damping of the stick state [N·s/m] (or [N·m·s/rad]). None: chosen with σ0."""

    def __post_init__(self) -> None:
        _check_all_finite(self)
        _check(self, "coulomb", nonnegative=True)
        _check(self, "static", nonnegative=True)
        _check(self, "stribeck_velocity", positive=True)
        if self.stick_stiffness is not None:
            _check(self, "stick_stiffness", positive=True)
        if self.stick_damping is not None:
            _check(self, "stick_damping", nonnegative=True)
        if self.static < self.coulomb:
            raise InvalidParameter(
                f"FrictionParams.static ({self.static}) must be >= coulomb ({self.coulomb})"
            )

    @property
    def is_resolved(self) -> bool:
        """Frictionless, or σ0 and σ1 are both set (what the step functions need)."""
        return self.static == 0.0 or (
            self.stick_stiffness is not None and self.stick_damping is not None
        )

    def resolved(self, mass: float, dt: float) -> FrictionParams:
        """These parameters with σ0 and σ1 filled in where None, for an actuator of effective
        mass ``mass`` [kg] (or inertia [kg·m²]) stepped at ``dt`` [s]: σ0 = m·(ω_s)² with
        ω_s·dt = :data:`STICK_OMEGA_DT`, σ1 = 2·:data:`STICK_DAMPING_RATIO`·sqrt(σ0·m)."""
        if self.static == 0.0 or self.is_resolved:
            return self
        if not (math.isfinite(mass) and mass > 0.0 and dt > 0.0):
            raise InvalidParameter(f"FrictionParams.resolved: bad mass {mass!r} or dt {dt!r}")
        k = self.stick_stiffness
        if k is None:
            k = mass * (STICK_OMEGA_DT / dt) ** 2
        c = self.stick_damping
        if c is None:
            c = 2.0 * STICK_DAMPING_RATIO * math.sqrt(k * mass)
        return replace(self, stick_stiffness=k, stick_damping=c)


@dataclass(frozen=True)
class ActuatorParams:
    """A double-acting actuator: cylinder (linear, areas in [m²]) or rotary (vane or motor,
    displacements in [m³/rad]). Chamber 1 (area_a) extends the actuator when pressurised.

    For a linear cylinder the piston position y runs from 0 (fully retracted, chamber 1 at its
    smallest) to ``stroke``; y = actuator_length − ``origin``, where actuator_length is MuJoCo's
    transmission length (a joint coordinate, or a pin-to-pin tendon length).
    """

    area_a: float = t31.PISTON_AREA
    """A (chamber 1, cap side) [m²] or displacement [m³/rad], Table 3.1."""
    area_b: float = t31.PISTON_AREA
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


RIG_FRICTION = FrictionParams(coulomb=500.0, static=1000.0, stribeck_velocity=0.005)
"""The rig's measured friction, Section 5.4.3.2 (F_S ≈ 1000 N, F_C ≈ 500 N); ẋ_sv is not given
in the thesis and is our choice."""


def rig_cylinder(
    *,
    area: float = t31.PISTON_AREA,
    compliance: float = t31.COMPLIANCE,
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
