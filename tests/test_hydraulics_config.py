"""hapto_sim.hydraulics.config: TOML → ActuatorParams, and its error messages."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import ActuatorParams, ValveParams
from hapto_sim.hydraulics.config import (
    LITRE_PER_MINUTE,
    cylinder_areas,
    load_actuator_params,
    rated_flow,
    valve_area_gradient,
)
from hapto_sim.kinematics import ARM_HYDRAULICS_TOML

MINIMAL = """
[supply]
supply_pressure = 20e6
[fluid]
density = 850.0
bulk_modulus = 700e6
[valve]
spool_gain = 2e-5
rated_pressure_drop = 7e6
rated_flow_lpm = 30.0
[actuator.lift]
kind = "cylinder"
bore = 0.1
rod = 0.05
stroke = 0.3
closed_length = 0.55
line_volume_a = 1e-4
line_volume_b = 2e-4
[actuator.lift.friction]
static = 800.0
coulomb = 400.0
[actuator.swing]
kind = "rotary"
displacement = 5e-5
stroke = 3.0
origin = -1.5
line_volume_a = 5e-5
line_volume_b = 5e-5
[actuator.swing.valve]
rated_flow_lpm = 5.0
[actuator.swing.supply]
supply_pressure = 17e6
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "hyd.toml"
    path.write_text(text)
    return path


def test_minimal_file_builds_params(tmp_path: Path) -> None:
    params = load_actuator_params(_write(tmp_path, MINIMAL))
    assert list(params) == ["lift", "swing"]
    lift, swing = params["lift"], params["swing"]
    assert isinstance(lift, ActuatorParams)
    assert lift.area_a == pytest.approx(math.pi / 4 * 0.1**2)
    assert lift.area_b == pytest.approx(math.pi / 4 * (0.1**2 - 0.05**2))
    assert lift.origin == 0.55 and lift.stroke == 0.3 and not lift.rotary
    assert lift.line_volume_b == 2e-4 and lift.bulk_modulus == 700e6
    assert lift.friction.static == 800.0 and lift.friction.coulomb == 400.0
    assert lift.supply.supply_pressure == 20e6
    assert lift.valve.fluid_density == 850.0 and lift.valve.spool_gain == 2e-5
    # The rating is reproduced at the rated drop, per actuator (override for swing).
    assert rated_flow(lift, 7e6) == pytest.approx(30.0 * LITRE_PER_MINUTE)
    assert rated_flow(swing, 7e6) == pytest.approx(5.0 * LITRE_PER_MINUTE)
    assert swing.rotary and swing.area_a == swing.area_b == 5e-5 and swing.origin == -1.5
    assert swing.supply.supply_pressure == 17e6


def test_table_3_1_valve_is_a_19_litre_per_minute_valve() -> None:
    """Table 3.1: w = 0.02075 m²/m, k_sp = 2.79e-5 m/V, c_d = 0.6, ρ = 847.15 kg/m³."""
    x_max = 2.79e-5 * 10.0
    w = valve_area_gradient(18.95 * LITRE_PER_MINUTE, 7e6, x_max, 0.6, 847.15)
    assert w == pytest.approx(0.02075, rel=1e-3)
    flow = rated_flow(ActuatorParams(valve=ValveParams()), 7e6)
    assert flow / LITRE_PER_MINUTE == pytest.approx(18.95, rel=1e-3)


@given(
    q=st.floats(1e-6, 1e-2),
    dp=st.floats(1e5, 3e7),
    x=st.floats(1e-5, 1e-3),
    cd=st.floats(0.3, 1.0),
    rho=st.floats(700, 1000),
)
def test_area_gradient_reproduces_the_rated_flow(q, dp, x, cd, rho) -> None:
    w = valve_area_gradient(q, dp, x, cd, rho)
    # Orifice law per land, Δp_land = Δp/2.
    assert cd * w * x * math.sqrt(2 * (dp / 2) / rho) == pytest.approx(q, rel=1e-12)


def test_cylinder_areas() -> None:
    cap, annulus = cylinder_areas(0.08, 0.045)
    assert cap == pytest.approx(5.0265e-3, rel=1e-4)
    assert annulus == pytest.approx(3.4361e-3, rel=1e-4)


def test_arm_file_loads() -> None:
    params = load_actuator_params(ARM_HYDRAULICS_TOML)
    assert set(params) == {"base", "shoulder", "elbow", "wrist_pitch", "wrist_yaw", "tool_roll"}
    assert rated_flow(params["shoulder"], 7e6) == pytest.approx(20.0 * LITRE_PER_MINUTE)


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ("bore = 0.1", 'bore = "wide"', r"\[actuator\.lift\] key 'bore': expected a number"),
        ("bore = 0.1\n", "", r"\[actuator\.lift\] key 'bore': missing"),
        ("bore = 0.1", "bore = 0.1\nbroe = 0.1", r"\[actuator\.lift\] key 'broe': unknown key"),
        ("rod = 0.05", "rod = 0.2", r"\[actuator\.lift\] key 'rod': must be > 0 and smaller"),
        ('kind = "rotary"', 'kind = "piston"', r"\[actuator\.swing\] key 'kind': expected"),
        ("stroke = 0.3", "stroke = -0.3", r"\[actuator\.lift\]: ActuatorParams\.stroke"),
        ("static = 800.0", "static = 100.0", r"\[actuator\.lift\]: FrictionParams\.static"),
        ("[supply]", "[suply]", r"\[<top level>\] key 'suply': unknown key"),
        ("density = 850.0", "density = true", r"\[fluid\] key 'density': expected a number"),
        ("rated_flow_lpm = 30.0\n", "", r"\[actuator\.lift\.valve\] key 'rated_flow_lpm': miss"),
        ("coulomb = 400.0", "colomb = 400.0", r"\[actuator\.lift\.friction\] key 'colomb'"),
    ],
)
def test_errors_name_file_table_and_key(tmp_path: Path, old: str, new: str, pattern: str) -> None:
    assert old in MINIMAL
    path = _write(tmp_path, MINIMAL.replace(old, new, 1))
    with pytest.raises(InvalidInput, match=pattern) as info:
        load_actuator_params(path)
    assert str(path) in str(info.value)


def test_file_level_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidInput, match="not found"):
        load_actuator_params(tmp_path / "nope.toml")
    with pytest.raises(InvalidInput, match="not valid TOML"):
        load_actuator_params(_write(tmp_path, "[actuator.x\nkind = 1"))
    with pytest.raises(InvalidInput, match="no actuator tables"):
        load_actuator_params(_write(tmp_path, "[supply]\nsupply_pressure = 2e7\n"))
