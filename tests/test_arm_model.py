"""The 6-DOF hydraulic arm model (models/arm): structure, cylinder geometry, stepping, the motor
variant, and hydraulic behaviour through the adapter (lock and valve-flow rate)."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from hapto_sim.hydraulics import (
    ACT_DIM,
    FrictionParams,
    HydraulicActuators,
    compile_model,
    installed,
)
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.kinematics import (
    ARM_ACTUATORS,
    ARM_CYLINDERS,
    ARM_HYDRAULICS_TOML,
    ARM_JOINTS,
    ARM_SCENE_XML,
    ARM_XML,
    MOTOR_TORQUE_LIMITS,
    motor_arm_spec,
)

REQUIRED_SITES = (
    "tool_flange",
    "hotstick_mount",
    "hotstick_tip",
    "tool_mount",
    *(f"{c}_{end}" for c in ARM_CYLINDERS.values() for end in ("base", "rod")),
)
ROTARY = ("base", "wrist_yaw", "tool_roll")


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return compile_model(ARM_XML)


@pytest.fixture(scope="module")
def params():
    return load_actuator_params(ARM_HYDRAULICS_TOML)


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(i).name: int(data.warning[i].number)
        for i in range(len(data.warning))
        if data.warning[i].number
    }


def _home(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


# --------------------------------------------------------------------------------- structure
def test_arm_and_scene_compile() -> None:
    for path in (ARM_XML, ARM_SCENE_XML):
        m = mujoco.MjModel.from_xml_path(str(path))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        assert not _warnings(d)
    scene = mujoco.MjModel.from_xml_path(str(ARM_SCENE_XML))
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    assert scene.nlight >= 1


def test_required_joints_sites_sensors_actuators(model: mujoco.MjModel) -> None:
    assert tuple(model.joint(i).name for i in range(model.njnt)) == ARM_JOINTS
    assert all(model.jnt_limited[i] for i in range(model.njnt))
    sites = {model.site(i).name for i in range(model.nsite)}
    assert set(REQUIRED_SITES) <= sites
    # A jointpos sensor on every joint.
    measured = {
        int(model.sensor_objid[i])
        for i in range(model.nsensor)
        if model.sensor_type[i] == mujoco.mjtSensor.mjSENS_JOINTPOS
    }
    assert measured == set(range(model.njnt))
    # One hydraulic actuator per joint, named after it, declared as the adapter expects.
    assert tuple(model.actuator(i).name for i in range(model.nu)) == ARM_ACTUATORS
    for i, name in enumerate(ARM_ACTUATORS):
        assert model.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_USER
        assert model.actuator_actnum[i] == ACT_DIM
        assert model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED
        assert model.actuator_gainprm[i, 0] == 1.0
        assert model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE
        assert model.actuator_actearly[i]
        np.testing.assert_array_equal(model.actuator_ctrlrange[i], [-10.0, 10.0])
        if name in ARM_CYLINDERS:
            assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON
            assert model.tendon(model.actuator_trnid[i, 0]).name == ARM_CYLINDERS[name]
        else:
            assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
            assert model.joint(model.actuator_trnid[i, 0]).name == f"{name}_joint"


def test_home_pose_holds_the_stick_horizontal_in_front(model: mujoco.MjModel) -> None:
    data = _home(model)
    q = data.qpos
    assert np.all(q >= model.jnt_range[:, 0]) and np.all(q <= model.jnt_range[:, 1])
    assert q[1] + q[2] + q[3] == pytest.approx(0.0, abs=1e-4)
    mount = data.site_xpos[model.site("tool_mount").id]
    frame = data.site_xmat[model.site("tool_mount").id].reshape(3, 3)
    assert 2.0 <= mount[0] <= 3.0 and 1.2 <= mount[2] <= 1.8
    np.testing.assert_allclose(frame[:, 0], [1.0, 0.0, 0.0], atol=1e-4)  # +x outward
    stick = mount - data.site_xpos[model.site("hotstick_mount").id]
    assert 1.0 <= np.linalg.norm(stick) <= 1.5
    stick_mass = model.body_subtreemass[model.body("hotstick_link").id]
    assert 2.0 <= stick_mass <= 4.0
    assert data.ncon == 0


def test_reach(model: mujoco.MjModel) -> None:
    """Shoulder axis to tool flange, arm stretched: 1.5-2 m."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    shoulder = data.xanchor[model.joint("shoulder_joint").id]
    flange = data.site_xpos[model.site("tool_flange").id]
    assert 1.5 <= np.linalg.norm(flange - shoulder) <= 2.0


# --------------------------------------------------------------------------------- cylinders
def _sweep(model: mujoco.MjModel, joint: str, tendon: str, n: int = 401, seed: int = 0):
    """Tendon length [m] over the joint's range, other joints random (they must not matter)."""
    data = mujoco.MjData(model)
    jid = model.joint(joint).id
    lo, hi = model.jnt_range[jid]
    angles = np.linspace(lo, hi, n)
    rng = np.random.default_rng(seed)
    lengths = np.empty(n)
    for k, angle in enumerate(angles):
        data.qpos[:] = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[model.jnt_qposadr[jid]] = angle
        mujoco.mj_fwdPosition(model, data)
        lengths[k] = data.ten_length[model.tendon(tendon).id]
    return angles, lengths


@pytest.mark.parametrize("actuator", list(ARM_CYLINDERS))
def test_cylinder_stays_within_its_stroke(model, params, actuator: str) -> None:
    p = params[actuator]
    angles, lengths = _sweep(model, f"{actuator}_joint", ARM_CYLINDERS[actuator])
    # Pin-to-pin length in [closed, closed + stroke] with end cushions over the whole range.
    assert lengths.min() >= p.origin + 0.003
    assert lengths.max() <= p.origin + p.stroke - 0.003
    # A real cylinder is longer closed than its stroke (dead length: cap, piston, gland).
    assert p.origin - p.stroke >= 0.15
    # Extension drives the joint positively everywhere, with a usable moment arm.
    arm = np.gradient(lengths, angles)
    assert arm.min() >= 0.05
    assert arm.max() <= 0.25


def test_cylinder_moment_arm_is_the_actuator_moment(model) -> None:
    data = _home(model)
    moment = np.zeros((model.nu, model.nv))
    mujoco.mju_sparse2dense(
        moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr, data.moment_colind
    )
    for name, tendon in ARM_CYLINDERS.items():
        jid = model.joint(f"{name}_joint").id
        angles, lengths = _sweep(model, f"{name}_joint", tendon, n=3)
        i = model.actuator(name).id
        # Only its own joint feels a cylinder (pins on adjacent links).
        assert np.count_nonzero(np.abs(moment[i]) > 1e-12) == 1
        h = 1e-6
        d2 = mujoco.MjData(model)
        d2.qpos[:] = data.qpos
        d2.qpos[jid] += h
        mujoco.mj_fwdPosition(model, d2)
        fd = (d2.ten_length[model.tendon(tendon).id] - data.ten_length[model.tendon(tendon).id]) / h
        assert moment[i, model.jnt_dofadr[jid]] == pytest.approx(fd, rel=1e-4)


def test_rotary_actuators_cover_their_joint_range(model, params) -> None:
    for name in ROTARY:
        p = params[name]
        lo, hi = model.jnt_range[model.joint(f"{name}_joint").id]
        assert p.rotary
        assert p.origin < lo and p.origin + p.stroke > hi


def test_parameter_file_covers_exactly_the_actuators(params) -> None:
    assert tuple(params) == ARM_ACTUATORS
    assert {n for n, p in params.items() if p.rotary} == set(ROTARY)
    for p in params.values():
        assert 17e6 <= p.supply.supply_pressure <= 21e6
        assert p.area_a >= p.area_b > 0.0


# --------------------------------------------------------------------------------- stepping
def test_steps_5s_with_random_ctrl_without_callbacks(model) -> None:
    """No hydraulic callback: act stays 0, so no actuator force; the arm falls onto its limits."""
    data = _home(model)
    rng = np.random.default_rng(1)
    for k in range(5000):
        if k % 100 == 0:
            data.ctrl[:] = rng.uniform(-10, 10, model.nu)
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert not _warnings(data)
    np.testing.assert_array_equal(data.act, 0.0)
    np.testing.assert_array_equal(data.actuator_force, 0.0)


def test_motor_variant_steps_and_holds_under_gravity_compensation() -> None:
    spec = motor_arm_spec()
    m = compile_model(spec)
    assert tuple(m.actuator(i).name for i in range(m.nu)) == ARM_ACTUATORS
    assert m.na == 0
    for i, name in enumerate(ARM_ACTUATORS):
        assert m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.joint(m.actuator_trnid[i, 0]).name == f"{name}_joint"
        assert m.actuator_ctrlrange[i, 1] == MOTOR_TORQUE_LIMITS[name]
    # Random torques for 5 s: no warnings, finite.
    d = _home(m)
    rng = np.random.default_rng(2)
    for k in range(5000):
        if k % 100 == 0:
            d.ctrl[:] = 0.3 * rng.uniform(-1, 1, m.nu) * m.actuator_ctrlrange[:, 1]
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and not _warnings(d)
    # Gravity compensation at home: the arm stays put.
    d = _home(m)
    q0 = d.qpos.copy()
    for _ in range(2000):
        d.ctrl[:] = d.qfrc_bias
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos, q0, atol=1e-3)
    # Positive shoulder torque raises the upper arm (the elbow axis goes up).
    d = _home(m)
    elbow = m.joint("elbow_joint").id
    z0 = d.xanchor[elbow, 2]
    for _ in range(200):
        d.ctrl[:] = d.qfrc_bias
        d.ctrl[m.actuator("shoulder").id] += 500.0
        mujoco.mj_step(m, d)
    assert d.xanchor[elbow, 2] > z0 + 0.01


# --------------------------------------------------------------------------------- hydraulics
def _hydraulic(params):
    m = compile_model(ARM_XML)
    return m, HydraulicActuators(m, params)


@pytest.mark.parametrize("frictionless", [False, True])
def test_hydraulic_lock_holds_the_tool_still(params, frictionless: bool) -> None:
    """Valves closed (ctrl = 0) from the holding pressures at home: tool_mount drifts < 1 mm in
    10 s. Also without seal friction, so that the oil columns alone hold the arm."""
    if frictionless:
        params = {n: dataclasses.replace(p, friction=FrictionParams()) for n, p in params.items()}
    m, act = _hydraulic(params)
    try:
        d = _home(m)
        act.hold_pose(d)
        site = m.site("tool_mount").id
        x0 = d.site_xpos[site].copy()
        drift = 0.0
        with installed():
            for _ in range(10_000):
                mujoco.mj_step(m, d)
                drift = max(drift, float(np.linalg.norm(d.site_xpos[site] - x0)))
        assert drift < 1e-3
        assert not _warnings(d)
    finally:
        act.close()


def test_hydraulic_stiffness_holds_a_mistuned_start(params) -> None:
    """Start at 90 % of the holding forces, no friction: the arm sags on the oil's compliance
    only, far less than 1 mm at the tool."""
    params = {n: dataclasses.replace(p, friction=FrictionParams()) for n, p in params.items()}
    m, act = _hydraulic(params)
    try:
        d = _home(m)
        forces = act.hold_pose(d)
        act.set_forces(d, {n: 0.9 * f for n, f in zip(act.names, forces, strict=True)})
        site = m.site("tool_mount").id
        x0 = d.site_xpos[site].copy()
        with installed():
            for _ in range(3000):
                mujoco.mj_step(m, d)
        assert 0.0 < np.linalg.norm(d.site_xpos[site] - x0) < 1e-3
    finally:
        act.close()


def _expected_piston_speed(p, u: float, load: float) -> float:
    """Steady piston speed [m/s] at valve input u [V] against ``load`` [N] (extension positive).

    Spool at k_sp·u (3.11). Extending: Q1 = A1·v into chamber 1 through the P→A land and
    Q2 = A2·v out through the B→T land, Q = K·sqrt(Δp) with K = c_d·w·x_sp·sqrt(2/ρ)
    ((3.2), (3.3)); with A1·P1 − A2·P2 = load: v² = K²·(A1·P_s − load)/(A1³ + A2³).
    Retracting mirrors it: v² = K²·(A2·P_s + load)/(A1³ + A2³) (tank at 0).
    """
    v = p.valve
    k = v.discharge_coefficient * v.area_gradient * v.spool_gain * abs(u)
    k *= math.sqrt(2.0 / v.fluid_density)
    a1, a2, ps = p.area_a, p.area_b, p.supply.supply_pressure
    if u > 0:
        return k * math.sqrt((a1 * ps - load) / (a1**3 + a2**3))
    return -k * math.sqrt((a2 * ps + load) / (a1**3 + a2**3))


@pytest.mark.parametrize("u", [3.0, -3.0])
def test_open_shoulder_valve_moves_at_the_valve_flow_rate(params, u: float) -> None:
    """+-3 V on the shoulder valve from holding at home, other valves closed: after the spool and
    pressure transient the joint rate matches flow/area/moment arm within 3 %."""
    m, act = _hydraulic(params)
    try:
        d = _home(m)
        act.hold_pose(d)
        i = m.actuator("shoulder").id
        dof = m.jnt_dofadr[m.joint("shoulder_joint").id]
        d.ctrl[i] = u
        times, angles, lengths = [], [], []
        with installed():
            for _ in range(600):
                mujoco.mj_step(m, d)
                times.append(d.time)
                angles.append(d.qpos[dof])
                lengths.append(d.actuator_length[i])
        window = slice(300, 600)  # 0.3-0.6 s: spool settled (tau = 30 ms)
        rate = np.polyfit(times[window], angles[window], 1)[0]
        speed = np.polyfit(times[window], lengths[window], 1)[0]
        # Load at mid-window: the force holding that pose, plus Coulomb friction against motion.
        probe = mujoco.MjData(m)
        probe.qpos[:] = d.qpos
        probe.qpos[dof] = angles[450]
        hold = act.hold_pose(probe)[act.index("shoulder")]
        p = params["shoulder"]
        load = hold + math.copysign(p.friction.coulomb, u)
        expected_speed = _expected_piston_speed(p, u, load)
        moment = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(
            moment,
            probe.actuator_moment,
            probe.moment_rownnz,
            probe.moment_rowadr,
            probe.moment_colind,
        )
        expected_rate = expected_speed / moment[i, dof]
        assert speed == pytest.approx(expected_speed, rel=0.03)
        assert rate == pytest.approx(expected_rate, rel=0.03)
        assert math.copysign(1.0, rate) == math.copysign(1.0, u)
    finally:
        act.close()


def test_steps_5s_with_random_valve_voltages_through_the_adapter(params) -> None:
    """Full hydraulics, random valve inputs over +-10 V for 5 s: finite, no MuJoCo warning,
    every chamber pressure within the supply's bounds."""
    m, act = _hydraulic(params)
    try:
        d = _home(m)
        act.hold_pose(d)
        rng = np.random.default_rng(4)
        p_max = max(p.supply.p_max for p in params.values())
        with installed():
            for k in range(5000):
                if k % 100 == 0:
                    d.ctrl[:] = rng.uniform(-10.0, 10.0, m.nu)
                mujoco.mj_step(m, d)
                if k % 50 == 0:
                    pressures = act.pressures(d)
                    assert np.all(pressures >= 0.0) and np.all(pressures <= p_max + 1.0)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.act))
        assert not _warnings(d)
        # The valves did move the arm.
        assert np.linalg.norm(d.qpos - m.key_qpos[m.key("home").id]) > 0.1
    finally:
        act.close()


def test_visual_meshes_are_the_generators_and_one_per_link_and_colour(tmp_path) -> None:
    """The committed arm meshes are arm_mesh's output (deterministic), closed, and each link
    shows at most one visual geom per colour."""
    from hapto_sim.assets import arm_mesh

    written = arm_mesh.generate(tmp_path)
    assert [p.name for p in written] == sorted(f"{k}.stl" for k in arm_mesh.ARM_VISUAL_PARTS)
    for path in written:
        committed = ARM_XML.parent / "assets" / path.name
        assert committed.read_bytes() == path.read_bytes(), f"regenerate {committed}"
    assert all(m.is_watertight for m in arm_mesh.visual_meshes().values())
    model = mujoco.MjModel.from_xml_path(str(ARM_XML))
    for b in range(model.nbody):
        colours = [
            tuple(model.geom_rgba[g])
            for g in range(model.ngeom)
            if model.geom_bodyid[g] == b and model.geom_group[g] == 2
        ]
        assert len(colours) == len(set(colours)), model.body(b).name
