"""Table 3.1 in one place (hapto_sim.table_3_1), checked against the compiled rig MJCF and the
parameter defaults that read it; and the package layering it relies on (no import circles)."""

from __future__ import annotations

import ast
from pathlib import Path

import mujoco
import pytest

from hapto_sim import table_3_1 as t31
from hapto_sim.control.rig_params import RigParams
from hapto_sim.hydraulics import SupplyParams, ValveParams, rig_cylinder
from hapto_sim.master import HapticDeviceParams
from hapto_sim.rig.sim import RIG_DIR, RigConfig, RigSim

PACKAGE = Path(__file__).resolve().parents[1] / "hapto_sim"


def test_the_compiled_rig_mjcf_has_table_3_1() -> None:
    for scene in ("scene.xml", "scene_free.xml"):
        model = mujoco.MjModel.from_xml_path(str(RIG_DIR / scene))
        slave = model.joint("slave_joint")
        master = model.joint("master_joint")
        assert model.body("slave_piston").mass[0] == pytest.approx(t31.PISTON_MASS)
        assert model.dof_damping[slave.dofadr[0]] == pytest.approx(t31.VISCOUS_DAMPING)
        assert model.body("master_stylus").mass[0] == pytest.approx(t31.MASTER_MASS)
        assert model.dof_damping[master.dofadr[0]] == pytest.approx(t31.MASTER_DAMPING)
        assert model.jnt_stiffness[master.id] == pytest.approx(t31.ARM_STIFFNESS)
        spring = model.tendon("environment_spring")
        assert model.tendon_stiffness[spring.id] == pytest.approx(t31.ENV_STIFFNESS)


def test_the_rig_built_from_the_defaults_is_the_file() -> None:
    """RigSim writes RigParams into the spec; with the defaults nothing changes."""
    sim = RigSim(RigConfig())
    try:
        plain = mujoco.MjModel.from_xml_path(str(RIG_DIR / "scene.xml"))
        assert sim.model.body_mass.tolist() == plain.body_mass.tolist()
        assert sim.model.dof_damping.tolist() == plain.dof_damping.tolist()
        assert sim.model.jnt_stiffness.tolist() == plain.jnt_stiffness.tolist()
        assert sim.model.tendon_stiffness.tolist() == plain.tendon_stiffness.tolist()
    finally:
        sim.close()


def test_every_default_reads_table_3_1() -> None:
    p = RigParams()
    assert (p.supply_pressure, p.piston_mass, p.viscous_damping, p.piston_area) == (
        t31.SUPPLY_PRESSURE,
        t31.PISTON_MASS,
        t31.VISCOUS_DAMPING,
        t31.PISTON_AREA,
    )
    assert (p.compliance, p.discharge_coefficient, p.fluid_density, p.area_gradient) == (
        t31.COMPLIANCE,
        t31.DISCHARGE_COEFFICIENT,
        t31.FLUID_DENSITY,
        t31.AREA_GRADIENT,
    )
    assert (p.spool_gain, p.valve_time_constant, p.env_stiffness) == (
        t31.SPOOL_GAIN,
        t31.VALVE_TIME_CONSTANT,
        t31.ENV_STIFFNESS,
    )
    assert (p.master_mass, p.master_damping, p.arm_stiffness) == (
        t31.MASTER_MASS,
        t31.MASTER_DAMPING,
        t31.ARM_STIFFNESS,
    )
    assert SupplyParams().supply_pressure == t31.SUPPLY_PRESSURE
    v = ValveParams()
    assert (v.discharge_coefficient, v.fluid_density, v.area_gradient) == (
        t31.DISCHARGE_COEFFICIENT,
        t31.FLUID_DENSITY,
        t31.AREA_GRADIENT,
    )
    assert (v.spool_gain, v.time_constant) == (t31.SPOOL_GAIN, t31.VALVE_TIME_CONSTANT)
    cyl = rig_cylinder()
    assert cyl.area_a == cyl.area_b == t31.PISTON_AREA
    assert cyl.compliance == pytest.approx(t31.COMPLIANCE, rel=1e-12)
    d = HapticDeviceParams()
    assert (d.mass, d.damping, d.stiffness) == (
        t31.MASTER_MASS,
        t31.MASTER_DAMPING,
        t31.ARM_STIFFNESS,
    )


def _imports(path: Path) -> set[str]:
    """Modules a file imports (including those under ``if TYPE_CHECKING``)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_control_does_not_import_the_rig() -> None:
    """control/ sits below rig/ (DESIGN.md): no import back up."""
    for path in (PACKAGE / "control").glob("*.py"):
        bad = {m for m in _imports(path) if m.startswith("hapto_sim.rig")}
        assert not bad, f"{path.name} imports {sorted(bad)}"


def test_hydraulics_kernel_and_callbacks_do_not_import_the_adapter() -> None:
    """adapter → callbacks → kernel, and nothing back: no circle."""
    for name in ("kernel.py", "callbacks.py"):
        mods = _imports(PACKAGE / "hydraulics" / name)
        assert not {m for m in mods if "adapter" in m}, name
    assert not {m for m in _imports(PACKAGE / "hydraulics" / "kernel.py") if "callbacks" in m}


def test_table_3_1_imports_nothing_of_the_project() -> None:
    assert not {m for m in _imports(PACKAGE / "table_3_1.py") if m.startswith("hapto_sim")}
