"""Load hydraulic actuator parameters from a TOML file (e.g. ``models/arm/hydraulics.toml``).

The file holds datasheet-style quantities (bore and rod diameters, a displacement, a valve's rated
flow at a rated pressure drop) and this module turns them into the :class:`ActuatorParams` the
adapter needs (areas, the orifice area gradient ``w``, ...). Layout::

    [supply]    supply_pressure, tank_pressure, max_pressure, min_pressure      defaults
    [fluid]     density, bulk_modulus                                            defaults
    [valve]     discharge_coefficient, spool_gain, time_constant, max_voltage,
                rated_pressure_drop, rated_flow_lpm, overlap, max_spool_travel   defaults
    [friction]  static, coulomb, stribeck_velocity                               defaults

    [actuator.<name>]   kind = "cylinder": bore, rod, stroke, closed_length,
                                            line_volume_a, line_volume_b
                        kind = "rotary":   displacement, stroke, origin,
                                            line_volume_a, line_volume_b
    [actuator.<name>.supply|fluid|valve|friction]   per-actuator overrides of the defaults

Every error is an :class:`~hapto_sim.exceptions.InvalidInput` that names the file, the table and
the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Set
from pathlib import Path
from typing import Any

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.hydraulics.params import ActuatorParams, FrictionParams, SupplyParams, ValveParams

#: One litre per minute in [m³/s].
LITRE_PER_MINUTE = 1e-3 / 60.0

_SUPPLY_KEYS = {
    "supply_pressure": "[Pa]",
    "tank_pressure": "[Pa]",
    "max_pressure": "[Pa]",
    "min_pressure": "[Pa]",
}
_FLUID_KEYS = {"density": "[kg/m³]", "bulk_modulus": "[Pa]"}
_VALVE_KEYS = {
    "discharge_coefficient": "[-]",
    "spool_gain": "[m/V]",
    "time_constant": "[s]",
    "max_voltage": "[V]",
    "rated_pressure_drop": "[Pa], total over both lands",
    "rated_flow_lpm": "[L/min]",
    "overlap": "[m]",
    "max_spool_travel": "[m]",
}
_FRICTION_KEYS = {
    "static": "[N] or [N·m]",
    "coulomb": "[N] or [N·m]",
    "stribeck_velocity": "[m/s] or [rad/s]",
}
_SECTIONS = {
    "supply": _SUPPLY_KEYS,
    "fluid": _FLUID_KEYS,
    "valve": _VALVE_KEYS,
    "friction": _FRICTION_KEYS,
}
_KIND_KEYS = {
    "cylinder": {
        "bore": "piston diameter [m]",
        "rod": "rod diameter [m]",
        "stroke": "[m]",
        "closed_length": "pin-to-pin length at full retraction [m]",
        "line_volume_a": "valve-to-chamber-1 oil volume [m³]",
        "line_volume_b": "valve-to-chamber-2 oil volume [m³]",
    },
    "rotary": {
        "displacement": "[m³/rad]",
        "stroke": "[rad]",
        "origin": "joint angle with the vane at its chamber-1 end [rad]",
        "line_volume_a": "valve-to-chamber-1 oil volume [m³]",
        "line_volume_b": "valve-to-chamber-2 oil volume [m³]",
    },
}


def valve_area_gradient(
    rated_flow: float,
    rated_pressure_drop: float,
    max_spool_travel: float,
    discharge_coefficient: float,
    fluid_density: float,
) -> float:
    """Orifice area gradient w [m²/m] of a valve from its rating.

    Solves ``Q_rated = c_d·w·x_max·sqrt(2·Δp_land/ρ)`` (the orifice law inside (3.2)/(3.10)) for w,
    with ``Δp_land = rated_pressure_drop/2``: datasheets rate a servovalve at a total drop over
    both metering lands (e.g. 70 bar), so each land sees half.

    Args:
        rated_flow: Q_rated [m³/s] at full spool travel.
        rated_pressure_drop: Total valve pressure drop of the rating [Pa].
        max_spool_travel: x_max, spool travel at full input [m].
        discharge_coefficient: c_d [-].
        fluid_density: ρ [kg/m³].
    """
    for name, value in (
        ("rated_flow", rated_flow),
        ("rated_pressure_drop", rated_pressure_drop),
        ("max_spool_travel", max_spool_travel),
        ("discharge_coefficient", discharge_coefficient),
        ("fluid_density", fluid_density),
    ):
        if not math.isfinite(value) or value <= 0.0:
            raise InvalidParameter(f"valve_area_gradient: {name} must be > 0, got {value!r}")
    land_drop = 0.5 * rated_pressure_drop
    return rated_flow / (
        discharge_coefficient * max_spool_travel * math.sqrt(2.0 * land_drop / fluid_density)
    )


def rated_flow(params: ActuatorParams, pressure_drop: float) -> float:
    """Flow [m³/s] of ``params``' valve at full spool travel and total valve drop
    ``pressure_drop`` [Pa] (the inverse of :func:`valve_area_gradient`)."""
    v = params.valve
    return (
        v.discharge_coefficient
        * v.area_gradient
        * v.spool_travel_limit
        * math.sqrt(pressure_drop / v.fluid_density)
    )


def cylinder_areas(bore: float, rod: float) -> tuple[float, float]:
    """Cap-side and annulus areas (A1, A2) [m²] of a single-rod cylinder, diameters in [m]."""
    cap = math.pi / 4.0 * bore**2
    return cap, cap - math.pi / 4.0 * rod**2


class _Reader:
    """Typed access to one TOML table, with errors naming file, table and key."""

    def __init__(self, path: Path, table: str, data: Any) -> None:
        self.path = path
        self.table = table
        if not isinstance(data, Mapping):
            raise self.error(f"must be a table, got {type(data).__name__}")
        self.data = data

    def error(self, message: str, key: str | None = None) -> InvalidInput:
        where = f"[{self.table}]" + (f" key {key!r}" if key is not None else "")
        return InvalidInput(f"{self.path}: {where}: {message}")

    def check_keys(self, allowed: Mapping[str, str], subtables: Set[str] = frozenset()) -> None:
        for key in self.data:
            if key not in allowed and key not in subtables:
                known = ", ".join(sorted([*allowed, *subtables]))
                raise self.error(f"unknown key (known: {known})", key)

    def number(self, key: str, unit: str) -> float:
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"expected a number {unit}, got {value!r}", key)
        if not math.isfinite(value):
            raise self.error(f"expected a finite number {unit}, got {value!r}", key)
        return float(value)

    def numbers(self, allowed: Mapping[str, str]) -> dict[str, float]:
        return {k: self.number(k, allowed[k]) for k in self.data if k in allowed}

    def require(self, key: str, what: str) -> float:
        if key not in self.data:
            raise self.error(f"missing ({what})", key)
        return self.number(key, what)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InvalidInput(f"{path}: hydraulic parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInput(f"{path}: not valid TOML: {exc}") from exc


def _section(path: Path, table: str, data: Any, allowed: Mapping[str, str]) -> dict[str, float]:
    reader = _Reader(path, table, data)
    reader.check_keys(allowed)
    return reader.numbers(allowed)


def _build(
    path: Path, name: str, table: Any, defaults: Mapping[str, dict[str, float]]
) -> ActuatorParams:
    where = f"actuator.{name}"
    reader = _Reader(path, where, table)
    if "kind" not in reader.data:
        raise reader.error('missing (expected "cylinder" or "rotary")', "kind")
    kind = reader.data["kind"]
    if kind not in _KIND_KEYS:
        raise reader.error(f'expected "cylinder" or "rotary", got {kind!r}', "kind")
    own = _KIND_KEYS[kind]
    reader.check_keys({"kind": "", **own}, subtables=set(_SECTIONS))
    geometry = {key: reader.require(key, what) for key, what in own.items()}

    merged: dict[str, dict[str, float]] = {}
    for section, allowed in _SECTIONS.items():
        merged[section] = dict(defaults[section])
        if section in reader.data:
            merged[section].update(
                _section(path, f"{where}.{section}", reader.data[section], allowed)
            )

    valve_cfg = merged["valve"]
    fluid = merged["fluid"]
    for key in ("rated_flow_lpm", "rated_pressure_drop"):
        if key not in valve_cfg:
            raise InvalidInput(
                f"{path}: [{where}.valve] key {key!r}: missing (set it there or in [valve])"
            )
    for key in ("bulk_modulus",):
        if key not in fluid:
            raise InvalidInput(
                f"{path}: [{where}.fluid] key {key!r}: missing (set it there or in [fluid])"
            )

    try:
        supply = SupplyParams(**merged["supply"])
        valve_kwargs = {
            k: v for k, v in valve_cfg.items() if k not in ("rated_flow_lpm", "rated_pressure_drop")
        }
        if "density" in fluid:
            valve_kwargs["fluid_density"] = fluid["density"]
        # Validate the valve without w first, then derive w from its rating.
        provisional = ValveParams(**valve_kwargs)
        w = valve_area_gradient(
            valve_cfg["rated_flow_lpm"] * LITRE_PER_MINUTE,
            valve_cfg["rated_pressure_drop"],
            provisional.spool_travel_limit,
            provisional.discharge_coefficient,
            provisional.fluid_density,
        )
        valve = ValveParams(**valve_kwargs, area_gradient=w)
        friction = FrictionParams(**merged["friction"])
        if kind == "cylinder":
            if not 0.0 < geometry["rod"] < geometry["bore"]:
                raise reader.error(
                    f"must be > 0 and smaller than bore ({geometry['bore']} m), got "
                    f"{geometry['rod']}",
                    "rod",
                )
            area_a, area_b = cylinder_areas(geometry["bore"], geometry["rod"])
            origin = geometry["closed_length"]
            if origin < geometry["stroke"]:
                raise reader.error(
                    f"closed length {origin} m is shorter than the stroke {geometry['stroke']} m",
                    "closed_length",
                )
        else:
            area_a = area_b = geometry["displacement"]
            origin = geometry["origin"]
        return ActuatorParams(
            area_a=area_a,
            area_b=area_b,
            stroke=geometry["stroke"],
            line_volume_a=geometry["line_volume_a"],
            line_volume_b=geometry["line_volume_b"],
            bulk_modulus=fluid["bulk_modulus"],
            origin=origin,
            rotary=kind == "rotary",
            supply=supply,
            valve=valve,
            friction=friction,
        )
    except (InvalidParameter, TypeError) as exc:
        raise InvalidInput(f"{path}: [{where}]: {exc}") from exc


def load_actuator_params(path: str | Path) -> dict[str, ActuatorParams]:
    """Read a hydraulic parameter file into ``{actuator name: ActuatorParams}`` (file order).

    Args:
        path: TOML file in the layout of this module's docstring.

    Raises:
        InvalidInput: the file is missing, is not TOML, has an unknown or malformed key, lacks a
            required key, or gives physically invalid values; the message names file, table and
            key.
    """
    path = Path(path)
    doc = _read_toml(path)
    top = _Reader(path, "<top level>", doc)
    top.check_keys({}, subtables={*_SECTIONS, "actuator"})
    defaults = {
        section: _section(path, section, doc.get(section, {}), allowed)
        for section, allowed in _SECTIONS.items()
    }
    actuators = doc.get("actuator")
    if not actuators:
        raise InvalidInput(f"{path}: [actuator]: no actuator tables ([actuator.<name>])")
    _Reader(path, "actuator", actuators)
    return {name: _build(path, name, table, defaults) for name, table in actuators.items()}
