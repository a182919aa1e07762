"""Pinocchio model of the arm (hapto_sim.kinematics) against MuJoCo, both from arm.xml."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hapto_sim.exceptions import InvalidInput
from hapto_sim.kinematics import ARM_JOINTS, ARM_XML, ArmKinematics

REQUIRED_SITES = {
    "tool_flange",
    "hotstick_mount",
    "hotstick_tip",
    "tool_mount",
    "shoulder_cylinder_base",
    "shoulder_cylinder_rod",
    "elbow_cylinder_base",
    "elbow_cylinder_rod",
    "wrist_pitch_cylinder_base",
    "wrist_pitch_cylinder_rod",
}


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics()


@pytest.fixture(scope="module")
def mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(ARM_XML))
    return model, mujoco.MjData(model)


def _mj_sites(model: mujoco.MjModel) -> set[str]:
    return {model.site(i).name for i in range(model.nsite)}


def test_pinocchio_sees_the_whole_arm(kin: ArmKinematics, mj) -> None:
    model, _ = mj
    assert kin.joint_names == ARM_JOINTS
    assert set(kin.site_names) == _mj_sites(model)
    assert REQUIRED_SITES <= set(kin.site_names)
    lo = model.jnt_range[:, 0][kin.mujoco_qpos_indices(model)]
    hi = model.jnt_range[:, 1][kin.mujoco_qpos_indices(model)]
    np.testing.assert_allclose(kin.lower, lo)
    np.testing.assert_allclose(kin.upper, hi)
    # The importer must also have taken every moving body's mass (hot stick included).
    moving = model.body_subtreemass[model.body("turret_link").id]
    assert sum(kin.model.inertias[j].mass for j in range(1, kin.model.njoints)) == pytest.approx(
        moving
    )


def test_forward_kinematics_matches_mujoco_at_every_site(kin: ArmKinematics, mj) -> None:
    model, data = mj
    rng = np.random.default_rng(20261213)
    for _ in range(50):
        q = kin.random_configuration(rng)
        data.qpos[:] = kin.q_to_mujoco(model, q)
        mujoco.mj_kinematics(model, data)
        for site in kin.site_names:
            sid = model.site(site).id
            pose = kin.site_pose(q, site)
            np.testing.assert_allclose(pose.translation, data.site_xpos[sid], rtol=0, atol=1e-9)
            np.testing.assert_allclose(
                pose.rotation, data.site_xmat[sid].reshape(3, 3), rtol=0, atol=1e-9
            )
        np.testing.assert_allclose(
            kin.site_positions(q),
            data.site_xpos[[model.site(s).id for s in kin.site_names]],
            atol=1e-9,
        )


def test_site_jacobian_matches_mujoco_and_finite_differences(kin: ArmKinematics, mj) -> None:
    model, data = mj
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = kin.random_configuration(rng)
        data.qpos[:] = kin.q_to_mujoco(model, q)
        mujoco.mj_forward(model, data)
        for site in ("tool_mount", "tool_flange", "elbow_cylinder_rod"):
            jac = kin.site_jacobian(q, site)
            jacp = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jacp, None, model.site(site).id)
            np.testing.assert_allclose(jac, jacp, atol=1e-9)
            eps = 1e-6
            fd = np.stack(
                [
                    (kin.site_position(q + eps * e, site) - kin.site_position(q - eps * e, site))
                    / (2 * eps)
                    for e in np.eye(kin.nq)
                ],
                axis=1,
            )
            np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_mass_matrix_matches_mujoco(kin: ArmKinematics, mj) -> None:
    model, data = mj
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = kin.random_configuration(rng)
        data.qpos[:] = kin.q_to_mujoco(model, q)
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        mass = pin.crba(kin.model, kin.data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        if not np.allclose(np.diag(mass - full), 0.0, atol=1e-9):
            # Pinocchio versions differ on whether crba adds the rotor armature.
            mass = mass + np.diag(kin.model.armature)
        np.testing.assert_allclose(mass, full, atol=1e-9)


def test_hot_stick_is_horizontal_when_pitches_cancel(kin: ArmKinematics) -> None:
    """Section 3.1: θ4 computed from θ2, θ3 keeps the hot stick horizontal (with θ5 = 0)."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = kin.random_configuration(rng)
        q[4] = 0.0
        q[3] = -(q[1] + q[2])
        axis = kin.site_rotation(q, "tool_mount")[:, 0]
        assert abs(axis[2]) < 1e-12
        stick = kin.site_position(q, "tool_mount") - kin.site_position(q, "hotstick_mount")
        np.testing.assert_allclose(stick / np.linalg.norm(stick), axis, atol=1e-12)


def test_joint_mapping_follows_names_not_positions(kin: ArmKinematics, tmp_path: Path) -> None:
    """A free body ahead of the arm shifts MuJoCo's qpos; the mapping must follow by name."""
    scene = tmp_path / "shifted.xml"
    scene.write_text(
        f"""<mujoco>
  <worldbody>
    <body name="crate" pos="3 0 0.5"><freejoint/><geom type="box" size="0.1 0.1 0.1"/></body>
  </worldbody>
  <include file="{ARM_XML}"/>
</mujoco>"""
    )
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    idx = kin.mujoco_qpos_indices(model)
    np.testing.assert_array_equal(idx, np.arange(7, 13))
    q = kin.random_configuration(np.random.default_rng(5))
    data.qpos[:] = kin.q_to_mujoco(model, q)
    np.testing.assert_allclose(data.qpos[:7], model.qpos0[:7])
    np.testing.assert_allclose(kin.q_from_mujoco(model, data.qpos), q)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(
        kin.site_position(q, "tool_mount"), data.site_xpos[model.site("tool_mount").id], atol=1e-9
    )


def test_bad_inputs_raise(kin: ArmKinematics, tmp_path: Path) -> None:
    with pytest.raises(InvalidInput, match="no site named 'nope'"):
        kin.site_position(np.zeros(6), "nope")
    with pytest.raises(InvalidInput, match="shape"):
        kin.site_position(np.zeros(5), "tool_mount")
    with pytest.raises(InvalidInput, match="finite"):
        kin.site_jacobian(np.full(6, np.nan), "tool_mount")
    with pytest.raises(InvalidInput, match="no joint named"):
        kin.joint_index("knee_joint")
    with pytest.raises(InvalidInput, match="not found"):
        ArmKinematics(tmp_path / "missing.xml")
    other = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="j"/><geom size="0.1"/></body></worldbody></mujoco>'
    )
    with pytest.raises(InvalidInput, match="no joint 'base_joint'"):
        kin.mujoco_qpos_indices(other)


def test_work_area_is_reachable_with_the_stick_horizontal(kin: ArmKinematics) -> None:
    """The live-line work area (2.2-2.9 m ahead, +-0.4 m aside, 1.25-1.75 m up) is reachable,
    elbow up, stick horizontal, θ5 = θ6 = 0, within every joint limit (models/arm/README.md)."""
    upper_arm, forearm = 0.9, 0.8
    wrist_to_mount = 0.12 + 0.10 + 0.06 + 1.2
    shoulder = np.array([0.15, 1.0])  # radial offset and height of the shoulder axis [m]
    for x in np.linspace(2.2, 2.9, 5):
        for y in np.linspace(-0.4, 0.4, 3):
            for z in np.linspace(1.25, 1.75, 4):
                wrist = np.array([np.hypot(x, y) - wrist_to_mount, z]) - shoulder
                c = (wrist @ wrist - upper_arm**2 - forearm**2) / (2 * upper_arm * forearm)
                t3 = -np.arccos(c)
                t2 = np.arctan2(wrist[1], wrist[0]) - np.arctan2(
                    forearm * np.sin(t3), upper_arm + forearm * np.cos(t3)
                )
                q = np.array([np.arctan2(y, x), t2, t3, -(t2 + t3), 0.0, 0.0])
                assert np.all(q >= kin.lower) and np.all(q <= kin.upper), (x, y, z, q)
                np.testing.assert_allclose(kin.site_position(q, "tool_mount"), [x, y, z], atol=1e-9)
