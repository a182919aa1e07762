"""The generated live-line work scenes (arm + hot stick + tool head + live-line structures)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hapto_sim.assets.work_scene import READY_POSE, TOOLS, scene_xml
from hapto_sim.paths import MODELS_DIR
from hapto_sim.scenes import load_scene


@pytest.mark.parametrize("tool", TOOLS)
def test_committed_scene_matches_the_generator(tool: str) -> None:
    path = MODELS_DIR / "liveline" / f"scene_{tool}.xml"
    assert path.read_text() == scene_xml(tool), (
        f"{path} is stale: run `python -m hapto_sim.assets.work_scene`"
    )


@pytest.mark.parametrize("tool", TOOLS)
def test_work_scene_starts_clear_of_the_hardware(tool: str) -> None:
    scene = load_scene(MODELS_DIR / "liveline" / f"scene_{tool}.xml")
    try:
        m, d = scene.model, scene.data
        assert scene.hydraulics is not None and len(scene.hydraulics.names) == 6
        assert list(d.qpos[:6]) == pytest.approx(READY_POSE)
        assert d.ncon == 0
        site = scene.tool_tip_site
        assert m.site(site).name == f"{tool}_tool_tip"
        # In front of the string (x = 2.6 m), at work height.
        assert 2.1 < d.site_xpos[site][0] < 2.5
        assert 1.2 < d.site_xpos[site][2] < 1.8
        for name in ("upper_pin_axis", "lower_socket_target", "nut_center"):
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) >= 0
    finally:
        scene.close()


ARM_LINKS = (
    "base_link",
    "turret_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_pitch_link",
    "wrist_yaw_link",
)


def _collides(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    """MuJoCo's contype/conaffinity test."""
    t1, a1, t2, a2 = (
        m.geom_contype[g1],
        m.geom_conaffinity[g1],
        m.geom_contype[g2],
        m.geom_conaffinity[g2],
    )
    return bool((t1 & a2) or (t2 & a1))


def test_collision_bits_spare_only_pairs_that_cannot_touch() -> None:
    """The stick and the tool collide with the hardware and the floor; the arm links collide
    with each other and the stick but not with the hardware or the floor, and sampled over the
    joint ranges (corners included, the hardware's slides anywhere) those pairs never come near:
    the filter drops no contact."""
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "liveline" / "scene_hook.xml"))
    d = mujoco.MjData(m)
    body = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
    solid = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    floor = m.geom("floor").id
    arm = [g for g in solid if body[g] in ARM_LINKS]
    tool = [g for g in solid if body[g] in ("hotstick_link", "hook_hook")]
    hardware = [g for g in solid if g != floor and g not in arm and g not in tool]
    assert arm and tool and hardware
    assert all(_collides(m, t, h) for t in tool for h in hardware + [floor])
    assert all(_collides(m, a, t) for a in arm for t in tool)
    assert _collides(m, m.geom(arm[1]).id, arm[-1])  # turret vs wrist: the folded arm
    assert not any(_collides(m, a, h) for a in arm for h in hardware + [floor])
    assert not any(_collides(m, h, floor) for h in hardware)
    moving_arm = [g for g in arm if body[g] != "base_link"]
    moving_hw = [g for g in hardware if body[g] != "liveline"]
    rng = np.random.default_rng(7)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    nearest = {"arm-hardware": np.inf, "arm-floor": np.inf, "hardware-floor": np.inf}
    for k in range(300):
        u = rng.random(m.njnt)
        if k % 2:
            u = np.round(u)  # the corners of the joint box
        d.qpos[m.jnt_qposadr] = lo + (hi - lo) * u
        mujoco.mj_kinematics(m, d)
        for key, group_a, group_b in (
            ("arm-hardware", arm, hardware),
            ("arm-floor", moving_arm, [floor]),
            ("hardware-floor", moving_hw, [floor]),
        ):
            for a in group_a:
                for b in group_b:
                    dist = mujoco.mj_geomDistance(m, d, a, b, 2.0, None)
                    nearest[key] = min(nearest[key], dist)
    assert nearest["arm-hardware"] > 0.3
    assert nearest["arm-floor"] > 0.1
    assert nearest["hardware-floor"] > 0.5
