"""Tests of the hot-stick tool heads in models/tools/: structure, mass, attachment, stepping."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

MODELS = Path(__file__).resolve().parents[1] / "models"
TOOLS = ("hook", "u_tool", "socket_wrench")
SCENE = MODELS / "liveline" / "scene.xml"


def _tool_path(name: str) -> Path:
    return MODELS / "tools" / f"{name}.xml"


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number
    }


@pytest.mark.parametrize("name", TOOLS)
def test_tool_structure(name: str) -> None:
    """First body is the tool head, with `mount` at its origin and `tool_tip` beyond it on +x."""
    spec = mujoco.MjSpec.from_file(str(_tool_path(name)))
    head = spec.worldbody.first_body()
    assert head.name == name
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mount = data.site("mount").xpos
    tip = data.site("tool_tip").xpos
    np.testing.assert_allclose(mount, data.body(name).xpos, atol=1e-12)
    assert tip[0] - mount[0] > 0.05, "the tool head must extend beyond the stick end along +x"
    assert model.nbody == 2, "one tool head body"
    assert 0.2 <= model.body(name).mass[0] <= 1.0


@pytest.mark.parametrize("name", TOOLS)
def test_visual_and_collision_geoms_are_separate(name: str) -> None:
    """Visual geoms: group 2, no contacts, massless; collision geoms: group 3 and colliding."""
    model = mujoco.MjModel.from_xml_path(str(_tool_path(name)))
    groups = set(model.geom_group.tolist())
    assert groups == {2, 3}
    for g in range(model.ngeom):
        if model.geom_group[g] == 2:
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
        else:
            assert model.geom_contype[g] != 0 and model.geom_conaffinity[g] != 0
    n_visual = int(np.sum(model.geom_group == 2))
    assert 0 < n_visual < model.ngeom


def test_all_tools_attach_to_one_scene() -> None:
    """The three heads attach (MjSpec.attach with a site and with a frame) side by side."""
    spec = mujoco.MjSpec.from_file(str(SCENE))
    stick = spec.worldbody.add_body(name="stick", pos=[1.0, 0.5, 1.0], mocap=True)
    stick.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[-1.2, 0, 0, 0, 0, 0], size=[0.02])
    stick_end = stick.add_site(name="stick_end", pos=[0, 0, 0])
    hook = mujoco.MjSpec.from_file(str(_tool_path("hook")))
    spec.attach(hook, prefix="hook/", site=stick_end)
    for i, name in enumerate(("u_tool", "socket_wrench")):
        frame = spec.worldbody.add_frame(pos=[1.0, -0.5 * i, 1.0])
        tool = mujoco.MjSpec.from_file(str(_tool_path(name)))
        spec.attach(tool, prefix=f"{name}/", frame=frame)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site("hook/mount").xpos, data.site("stick_end").xpos)
    # Attached under the mocap stick, the hook moves with it.
    data.mocap_pos[0] += [0.1, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site("hook/mount").xpos, [1.1, 0.5, 1.0], atol=1e-12)
    names = {model.site(i).name for i in range(model.nsite)}
    for name in TOOLS:
        assert f"{name}/tool_tip" in names


@pytest.mark.parametrize("name", TOOLS)
def test_tool_steps_5s_with_random_mocap_motion(name: str) -> None:
    """A tool welded to a randomly moving mocap body steps 5 s with no warning and no NaN."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 1e-3
    target = spec.worldbody.add_body(name="target", mocap=True, pos=[0, 0, 1])
    frame = spec.worldbody.add_frame(pos=[0, 0, 1])
    tool = mujoco.MjSpec.from_file(str(_tool_path(name)))
    head = frame.attach_body(tool.worldbody.first_body(), "t/", "")
    head.add_freejoint()
    eq = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD,
        name1=target.name,
        name2=head.name,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        solref=[0.02, 1.0],
    )
    eq.data[:] = [0.0] * 10 + [1.0, 0.0]  # anchor 0, relpose from qpos0, torquescale 1
    model = spec.compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    goal = np.array([0.0, 0.0, 1.0])
    for step in range(5000):
        if step % 250 == 0:
            goal = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.2, 0.2, 3)
        data.mocap_pos[0] += 0.002 * (goal - data.mocap_pos[0])
        mujoco.mj_step(model, data)
    assert not _warnings(data)
    assert np.all(np.isfinite(data.qpos))
    np.testing.assert_allclose(data.body(head.name).xpos, data.mocap_pos[0], atol=0.01)


def test_socket_wrench_cup_is_round_and_open_downward() -> None:
    """The crank cup: seen from `tool_tip`, collision walls 12 mm away all round (12.0–12.43 mm,
    a 12-sided bore for the 12 mm handle pin), the roof 19 mm above, and nothing below."""
    model = mujoco.MjModel.from_xml_path(str(_tool_path("socket_wrench")))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    tip = data.site("tool_tip").xpos.copy()
    groups = np.array([0, 0, 0, 1, 0, 0], np.uint8)  # collision geoms only
    geomid = np.zeros(1, np.int32)

    def ray(direction: np.ndarray) -> float:
        return mujoco.mj_ray(model, data, tip, direction, groups, 1, -1, geomid)

    for angle in np.radians(np.arange(0.0, 360.0, 5.0)):
        assert 0.01199 <= ray(np.array([np.cos(angle), np.sin(angle), 0.0])) <= 0.01243
    assert ray(np.array([0.0, 0.0, 1.0])) == pytest.approx(0.019)
    assert ray(np.array([0.0, 0.0, -1.0])) == -1.0, "open downward"
