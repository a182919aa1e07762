"""The MuJoCo adapter: callbacks, registry, per-model dispatch, integration modes."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hapto_sim.exceptions import InvalidInput, SimulationDiverged
from hapto_sim.hydraulics import (
    FrictionParams,
    HydraulicActuators,
    SupplyParams,
    callbacks,
    compile_model,
    installed,
    kernel,
    rig_cylinder,
)
from hapto_sim.hydraulics.stiction_probe import (
    PROBE_FRICTION,
    breakaway_force,
    creep_velocity,
)
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RIG_DIR, RigConfig, RigSim

ONE_CYLINDER = """
<mujoco>
  <option timestep="0.001" integrator="{integrator}"/>
  <worldbody>
    <body><joint name="x" type="slide" axis="1 0 0" damping="250" range="-0.1 0.1"/>
      <geom type="box" size="0.05 0.02 0.02" mass="12.3"/></body>
  </worldbody>
  <actuator>
    <general name="valve" joint="x" dyntype="user" actdim="6" gaintype="fixed" gainprm="1"
      biastype="none" ctrllimited="true" ctrlrange="-10 10" actearly="{actearly}"/>
  </actuator>
</mujoco>
"""


def _cylinder_model(integrator: str = "implicitfast", actearly: str = "true") -> mujoco.MjModel:
    return compile_model(ONE_CYLINDER.format(integrator=integrator, actearly=actearly))


def _run(model: mujoco.MjModel, n_ms: int, u: float = 2.0) -> np.ndarray:
    """Drive the valve with u·sin(10 t) held per millisecond; one row per millisecond."""
    data = mujoco.MjData(model)
    callbacks.handler_for(model).reset(data)  # type: ignore[union-attr]
    per_ms = int(round(1e-3 / model.opt.timestep))
    rows = []
    with installed():
        for k in range(n_ms):
            data.ctrl[0] = u * math.sin(0.01 * k)
            for _ in range(per_ms):
                mujoco.mj_step(model, data)
            rows.append(np.concatenate([data.qpos, data.qvel, data.act]))
    return np.array(rows)


def test_compiling_works_with_callbacks_installed() -> None:
    with installed():
        assert callbacks.is_installed()
        model = compile_model(RIG_DIR / "scene.xml")
        assert callbacks.is_installed()
    assert not callbacks.is_installed()
    assert model.nu == 3


def test_install_and_suspend_nest() -> None:
    with installed():
        with callbacks.suspended():
            assert not callbacks.is_installed()
            with installed():
                assert not callbacks.is_installed()
        assert callbacks.is_installed()
    assert mujoco.get_mjcb_act_dyn() is None


def test_valve_drives_the_piston() -> None:
    model = _cylinder_model()
    HydraulicActuators(model, {"valve": rig_cylinder()})
    data = mujoco.MjData(model)
    callbacks.handler_for(model).reset(data)  # type: ignore[union-attr]
    data.ctrl[0] = 1.0
    with installed():
        for _ in range(200):
            mujoco.mj_step(model, data)
    assert data.qvel[0] > 0.01
    # Force applied is A·P_L of the activation state.
    p1, p2 = data.act[1], data.act[2]
    assert data.actuator_force[0] == pytest.approx(6.33e-4 * (p1 - p2), rel=1e-9)


def test_unregistered_model_keeps_its_activations() -> None:
    model = _cylinder_model()
    data = mujoco.MjData(model)
    data.act[:] = [1e-5, 9e6, 8e6, 0.0, 0.0, 633.0]
    with installed():
        for _ in range(10):
            mujoco.mj_step(model, data)
    np.testing.assert_array_equal(data.act, [1e-5, 9e6, 8e6, 0.0, 0.0, 633.0])


def test_two_models_interleaved_match_each_alone() -> None:
    """Two rigs with different parameters in one process simulate as they do alone."""
    p_b = RigParams(supply_pressure=6.9e6, piston_mass=20.0, compliance=3e-13)
    a_alone = RigSim(RigConfig())
    b_alone = RigSim(RigConfig(params=p_b, contact_at=0.02))
    a, b = RigSim(RigConfig()), RigSim(RigConfig(params=p_b, contact_at=0.02))

    def drive(sim: RigSim, k: int) -> None:
        sim.step(3.0 * math.sin(0.004 * k), 0.1, 0.2)

    with installed():
        ref_a, ref_b = [], []
        for k in range(1500):
            drive(a_alone, k)
            ref_a.append(a_alone.state())
        for k in range(1500):
            drive(b_alone, k)
            ref_b.append(b_alone.state())
        got_a, got_b = [], []
        for k in range(1500):
            drive(a, k)
            drive(b, k)
            got_a.append(a.state())
            got_b.append(b.state())
    assert np.array_equal(ref_a, got_a)
    assert np.array_equal(ref_b, got_b)
    assert not np.allclose(ref_a, ref_b)


def test_rk4_derivative_mode_agrees_with_semi_implicit() -> None:
    semi = _cylinder_model()
    HydraulicActuators(semi, {"valve": rig_cylinder()})
    rk4 = _cylinder_model("RK4", "false")
    HydraulicActuators(rk4, {"valve": rig_cylinder()})
    fine = compile_model(
        ONE_CYLINDER.format(integrator="implicitfast", actearly="true"),
        edit=lambda s: setattr(s.option, "timestep", 1e-4),
    )
    HydraulicActuators(fine, {"valve": rig_cylinder()})
    x_semi = _run(semi, 1000)[:, 0]
    x_rk4 = _run(rk4, 1000)[:, 0]
    x_fine = _run(fine, 1000)[:, 0]
    scale = np.max(np.abs(x_fine))
    assert np.max(np.abs(x_rk4 - x_fine)) < 0.01 * scale
    assert np.max(np.abs(x_semi - x_fine)) < 0.01 * scale


def test_actearly_must_match_the_integrator() -> None:
    with pytest.raises(InvalidInput, match="actearly must be false"):
        HydraulicActuators(_cylinder_model("RK4", "true"), {"valve": rig_cylinder()})
    with pytest.raises(InvalidInput, match="actearly must be true"):
        HydraulicActuators(_cylinder_model("implicitfast", "false"), {"valve": rig_cylinder()})


def test_bad_declarations_are_named() -> None:
    model = _cylinder_model()
    with pytest.raises(InvalidInput, match="no actuator named 'nozzle'"):
        HydraulicActuators(model, {"nozzle": rig_cylinder()})
    motor = compile_model(
        "<mujoco><worldbody><body><joint name='x' type='slide'/><geom size='.1'/></body>"
        "</worldbody><actuator><motor name='m' joint='x'/></actuator></mujoco>"
    )
    with pytest.raises(InvalidInput, match="not declared hydraulic"):
        HydraulicActuators(motor, {"m": rig_cylinder()})
    with pytest.raises(InvalidInput, match="cannot compile"):
        compile_model("<mujoco><worldbody><body><joint type='bogus'/></body></worldbody></mujoco>")
    with pytest.raises(InvalidInput, match="not found"):
        compile_model(RIG_DIR / "missing.xml")


@pytest.mark.parametrize("ratio", [0.25, 0.5, 0.9])
def test_stiction_holds_without_creep(ratio: float) -> None:
    """(3.9): below F_S the piston stays put, creeping under 1 µm/s (a soft friction-loss
    constraint crept at 20–73 µm/s here)."""
    assert abs(creep_velocity(ratio)) <= 1e-6


def test_breakaway_is_at_the_static_force() -> None:
    """The piston breaks away within 2 % of F_S, and not before."""
    assert breakaway_force() / PROBE_FRICTION.static == pytest.approx(1.0, abs=0.02)
    # A slipping piston feels (3.9): with F_C = F_S, half the ramp rate gives the same point.
    flat = FrictionParams(coulomb=800.0, static=800.0, stribeck_velocity=0.005)
    assert breakaway_force(flat, rate=100.0) / 800.0 == pytest.approx(1.0, abs=0.02)


def test_stiction_holds_the_piston_until_breakaway() -> None:
    """Opening the valve a little against a rigid oil column: the piston starts to move only
    once the actuator force reaches F_S; the stick stiffness follows the effective mass."""
    friction = FrictionParams(coulomb=500.0, static=1000.0, stribeck_velocity=0.005)
    model = _cylinder_model()
    ha = HydraulicActuators(model, {"valve": rig_cylinder(friction=friction)})
    assert ha.effective_masses()[0] == pytest.approx(12.3)
    assert ha.params[0].friction.stick_stiffness == pytest.approx(12.3 * (0.4 / 1e-3) ** 2)
    assert model.dof_frictionloss[0] == 0.0
    data = mujoco.MjData(model)
    ha.reset(data)
    breakaway = None
    with installed():
        for k in range(2000):
            data.ctrl[0] = 0.02 if k < 1000 else 0.0  # a small opening against the oil spring
            mujoco.mj_step(model, data)
            if breakaway is None and abs(data.qvel[0]) > 1e-3:
                breakaway = ha.hydraulic_forces(data)[0]
    assert breakaway is not None
    assert breakaway == pytest.approx(1000.0, rel=0.05)
    # Friction is part of the applied force: hydraulic minus friction.
    np.testing.assert_allclose(
        ha.forces(data), ha.hydraulic_forces(data) - ha.friction_forces(data)
    )


def test_without_stiction_the_same_input_moves_at_once() -> None:
    model = _cylinder_model()
    ha = HydraulicActuators(model, {"valve": rig_cylinder()})
    data = mujoco.MjData(model)
    ha.reset(data)
    with installed():
        for _ in range(20):
            data.ctrl[0] = 0.02
            mujoco.mj_step(model, data)
    assert abs(data.actuator_force[0]) < 500.0
    assert data.qvel[0] > 1e-4


@pytest.mark.parametrize("backend", ["python", "c"])
def test_nan_state_raises_a_named_error(backend: str) -> None:
    if backend == "c" and not kernel.available():
        pytest.skip(f"compiled kernel unavailable: {kernel.load_error()}")
    model = _cylinder_model()
    ha = HydraulicActuators(model, {"valve": rig_cylinder(supply=SupplyParams())})
    data = mujoco.MjData(model)
    data.act[1] = float("nan")
    # The C callback cannot raise inside mj_step; ha.step checks right after it.
    with installed(backend=backend), pytest.raises(SimulationDiverged, match="'valve'"):
        ha.step(data)


def test_registered_models_are_freed_with_their_last_reference() -> None:
    import gc
    import weakref

    model = _cylinder_model()
    ha = HydraulicActuators(model, {"valve": rig_cylinder()})
    ref = weakref.ref(model)
    assert callbacks.handler_for(model) is ha
    del model, ha
    gc.collect()
    assert ref() is None
