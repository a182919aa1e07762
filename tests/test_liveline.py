"""Tests of the live-line work station (models/liveline/) and its mesh generator.

The mechanism tests drive a tool head the way an arm would, but scripted: the head is fixed to a
6 kg, 1 kg m^2 carriage (standing in for the wrist) with a free joint, and the carriage is welded
(solref 0.02) to a mocap target that follows straight-line waypoints. That coupling is about
3e5 N/m and 5e4 N m/rad: stiff enough to lift the line load (~470 N) within 2 mm, but finite,
so a blocked tool stalls instead of being forced through a contact.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hapto_sim.assets import insulator_mesh
from hapto_sim.assets.work_scene import TOOLS

MODELS = Path(__file__).resolve().parents[1] / "models"
LIVELINE = MODELS / "liveline"
SCENE = LIVELINE / "scene.xml"

#: Sites the rest of the code relies on (README.md lists them).
SITES = (
    "crossarm_center",
    "upper_ball_center",
    "upper_socket_seat",
    "upper_socket_target",
    "upper_pin_axis",
    "upper_pin_eye",
    "lower_ball_center",
    "lower_socket_seat",
    "lower_socket_target",
    "lower_pin_axis",
    "lower_pin_eye",
    "conductor_axis",
    "bolt_axis",
    "nut_center",
    "nut_handle",
)
PIN_LENGTH = 0.08  # [m] cotter-key shank
PITCH = 0.002  # [m/turn]
LEVER = 0.06  # [m] nut crank: bolt axis to handle pin
BALL_RADIUS = 0.017  # [m]
TIMESTEP = float(os.environ.get("HAPTO_LIVELINE_DT", "1e-3"))  # [s]


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number
    }


def _quat_about_minus_x(angle: float) -> np.ndarray:
    """Quaternion of a rotation by `angle` [rad] about -x (a roll of the stick)."""
    return np.array([np.cos(angle / 2), -np.sin(angle / 2), 0.0, 0.0])


class ToolRig:
    """The live-line scene with one tool head on a compliant carriage welded to a mocap target.

    Args:
        tool: Tool file stem in models/tools/ (hook, u_tool, socket_wrench).
        timestep: Simulation step [s].
    """

    def __init__(self, tool: str, timestep: float = TIMESTEP) -> None:
        spec = mujoco.MjSpec.from_file(str(SCENE))
        spec.option.timestep = timestep
        park = [1.5, 0.0, 1.0]
        spec.worldbody.add_body(name="target", mocap=True, pos=park)
        carriage = spec.worldbody.add_body(
            name="carriage", pos=park, mass=6.0, inertia=[1.0, 1.0, 1.0], gravcomp=1.0
        )
        carriage.add_freejoint(name="carriage_free")
        head = mujoco.MjSpec.from_file(str(MODELS / "tools" / f"{tool}.xml"))
        carriage.add_frame().attach_body(head.worldbody.first_body(), "tool/", "")
        eq = spec.add_equality(
            type=mujoco.mjtEq.mjEQ_WELD,
            name1="target",
            name2="carriage",
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            solref=[0.02, 1.0],
            solimp=[0.9, 0.95, 0.001, 0.5, 2.0],
        )
        eq.data[:] = [0.0] * 10 + [1.0, 0.0]  # anchor 0, relpose from qpos0, torquescale 1
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.tip_offset = self.site("tool/tool_tip") - self.site("tool/mount")
        self.angle = 0.0

    def site(self, name: str) -> np.ndarray:
        """World position [m] of a site."""
        return self.data.site(name).xpos.copy()

    def q(self, joint: str) -> float:
        """Position of a 1-DOF joint [m or rad]."""
        return float(self.data.joint(joint).qpos[0])

    def set_q(self, joint: str, value: float) -> None:
        """Set a 1-DOF joint [m or rad] and recompute kinematics."""
        self.data.joint(joint).qpos[0] = value
        mujoco.mj_forward(self.model, self.data)

    def _aim(self, tip: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
        quat = _quat_about_minus_x(angle)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        pos = tip - rot.reshape(3, 3) @ self.tip_offset
        self.data.mocap_pos[0] = pos
        self.data.mocap_quat[0] = quat
        return pos, quat

    def teleport(self, tip: Sequence[float]) -> None:
        """Put target and carriage so that the tool tip is at `tip` [m], at rest."""
        pos, quat = self._aim(np.asarray(tip, float), self.angle)
        joint = self.model.joint("carriage_free")
        self.data.qpos[joint.qposadr[0] : joint.qposadr[0] + 7] = np.r_[pos, quat]
        self.data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self.hold(0.1)

    def move(self, tips: Sequence[Sequence[float]], duration: float, turn: float = 0.0) -> None:
        """Drive the tip through straight segments [m] in `duration` [s], turning by `turn` [rad].

        Each segment is traversed with a smooth (cubic ease-in/out) profile.
        """
        points = np.asarray(tips, float)
        n_seg = len(points) - 1
        steps = max(1, int(round(duration / self.model.opt.timestep)))
        a0 = self.angle
        for i in range(1, steps + 1):
            s = i / steps * n_seg
            k = min(int(s), n_seg - 1)
            f = s - k
            f = f * f * (3 - 2 * f)
            g = i / steps
            g = g * g * (3 - 2 * g)
            self.angle = a0 + turn * g
            self._aim(points[k] * (1 - f) + points[k + 1] * f, self.angle)
            mujoco.mj_step(self.model, self.data)

    def follow(self, path: Callable[[float], np.ndarray], duration: float) -> float:
        """Drive the tip along `path(s)` [m], s = 0..1 eased (cubic in/out), in `duration` [s].

        The tool keeps its orientation (translation only). Returns the largest angle [rad]
        between the tool's x axis (the stick) and world +x seen during the motion.
        """
        steps = max(1, int(round(duration / self.model.opt.timestep)))
        carriage = self.model.body("carriage").id  # the head is fixed to it
        tilt = 0.0
        for i in range(1, steps + 1):
            g = i / steps
            self._aim(np.asarray(path(g * g * (3 - 2 * g)), float), self.angle)
            mujoco.mj_step(self.model, self.data)
            x_axis = self.data.xmat[carriage].reshape(3, 3)[:, 0]
            tilt = max(tilt, float(np.arccos(np.clip(x_axis[0], -1.0, 1.0))))
        return tilt

    def hold(self, duration: float) -> None:
        """Step `duration` [s] with the target still."""
        for _ in range(int(round(duration / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)

    def check_sane(self) -> None:
        """No MuJoCo warning and no NaN so far."""
        assert not _warnings(self.data)
        assert np.all(np.isfinite(self.data.qpos))


def _socket_offset(rig: ToolRig, joint: str) -> np.ndarray:
    """Socket seat minus ball centre [m] for joint 'upper' or 'lower'."""
    return rig.site(f"{joint}_socket_seat") - rig.site(f"{joint}_ball_center")


def _is_seated(rig: ToolRig, joint: str) -> bool:
    """Ball on the rims (< 1 mm vertical) and within the seat's +-3 mm play along the slot."""
    offset = _socket_offset(rig, joint)
    return abs(offset[2]) < 1e-3 and abs(offset[1]) < 4e-3 and abs(offset[0]) < 1e-6


# --------------------------------------------------------------------------- mesh generator


def test_mesh_generator_is_deterministic_and_committed(tmp_path: Path) -> None:
    """Two runs give the same bytes, and the committed meshes are the generator's output."""
    first = insulator_mesh.generate(tmp_path / "a")
    second = insulator_mesh.generate(tmp_path / "b")
    assert [p.name for p in first] == [p.name for p in second]
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes()
        committed = LIVELINE / "assets" / a.name
        assert committed.read_bytes() == a.read_bytes(), f"regenerate {committed}"


def test_mesh_dimensions() -> None:
    """Closed meshes with the 52-3 dimensions: 254 mm disc, ball 146 mm below the socket."""
    meshes = insulator_mesh.meshes()
    for mesh in meshes.values():
        assert mesh.is_watertight and mesh.volume > 0
    shell = meshes["insulator_shell"].bounds
    np.testing.assert_allclose(shell[1, :2] - shell[0, :2], [0.254, 0.254], atol=1e-3)
    pin = meshes["insulator_pin"].bounds
    assert pin[0, 2] == pytest.approx(-0.146 - BALL_RADIUS, abs=1e-6)
    nut = meshes["hex_nut"].bounds
    np.testing.assert_allclose(nut[1] - nut[0], [0.013, 0.024, 2 * 0.024 / np.sqrt(3)], atol=1e-9)


def test_mesh_cli(tmp_path: Path) -> None:
    """The CLI entry writes the files."""
    assert insulator_mesh.main([str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{k}.stl" for k in {**insulator_mesh.meshes(), **insulator_mesh.visual_meshes()}
    )


def test_one_visual_mesh_per_body_and_material() -> None:
    """Each body shows its visual parts as one closed mesh per material: the parts' volumes add
    up, and the string's steel is three caps and three pins, 146 mm apart."""
    parts = insulator_mesh.meshes()
    merged = insulator_mesh.visual_meshes()
    for stem, mesh in merged.items():
        assert mesh.is_watertight, stem
        assert mesh.volume == pytest.approx(
            sum(
                insulator_mesh.part_mesh(k, size, parts).volume
                for k, size, _, _ in insulator_mesh.VISUAL_PARTS[stem]
            ),
            rel=1e-9,
        ), stem
    steel = merged["string_steel"].bounds
    assert steel[0, 2] == pytest.approx(-2 * 0.146 - 0.146 - BALL_RADIUS, abs=1e-6)
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    for b in range(model.nbody):
        visual = [
            int(model.geom_matid[g])
            for g in range(model.ngeom)
            if model.geom_bodyid[g] == b and model.geom_group[g] == 2
        ]
        assert len(visual) == len(set(visual)), model.body(b).name


# --------------------------------------------------------------------------- model structure


def test_sites_and_work_area() -> None:
    """Every documented site exists; the work area is 2.2-3.0 m ahead at 1.2-1.85 m."""
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    names = {model.site(i).name for i in range(model.nsite)}
    assert set(SITES) <= names, sorted(set(SITES) - names)
    for name in ("upper_pin_axis", "upper_socket_target", "lower_socket_target", "nut_center"):
        x, _, z = data.site(name).xpos
        assert 2.2 <= x <= 3.0 and 1.2 <= z <= 1.85, name
    # The conductor is a capsule along y.
    geom = next(
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == model.body("yoke").id
        and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
        and model.geom_group[g] == 3
    )
    axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(np.abs(axis), [0, 1, 0], atol=1e-12)


def test_liveline_attaches_from_another_folder() -> None:
    """liveline.xml loads with MjSpec.from_file and attaches into a spec elsewhere (degrees)."""
    parent = mujoco.MjSpec.from_string('<mujoco><compiler angle="degree"/><worldbody/></mujoco>')
    child = mujoco.MjSpec.from_file(str(LIVELINE / "liveline.xml"))
    parent.attach(child, prefix="ll/", frame=parent.worldbody.add_frame())
    model = parent.compile()
    assert model.jnt_range[model.joint("ll/nut_turn").id][1] == pytest.approx(94.0)
    assert model.npair == 14 and model.neq == 1


#: The structure-only scenes; the generated work scenes (scene_<tool>.xml, with the hydraulic arm)
#: are stepped with their actuators in tests/test_scenes.py and tests/test_work_scene.py.
STRUCTURE_SCENES = sorted(
    p for p in LIVELINE.glob("scene*.xml") if p.stem.removeprefix("scene_") not in TOOLS
)


@pytest.mark.parametrize("scene", STRUCTURE_SCENES, ids=lambda p: p.name)
def test_scene_steps_5s_with_random_mocap_motion(scene: Path) -> None:
    """Each scene steps 5 s (mocap bodies wander +-2 cm) with no warning, no NaN, string seated."""
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    home = data.mocap_pos.copy()
    rng = np.random.default_rng(1)
    goal = home.copy()
    for step in range(int(5.0 / model.opt.timestep)):
        if step % 200 == 0:
            goal = home + rng.uniform(-0.02, 0.02, home.shape)
        data.mocap_pos[:] += 0.01 * (goal - data.mocap_pos)
        mujoco.mj_step(model, data)
    assert not _warnings(data)
    assert np.all(np.isfinite(data.qpos))
    for joint in ("string_lift", "string_side", "yoke_lift", "yoke_side"):
        assert abs(data.joint(joint).qpos[0]) < 1e-3, joint
    for joint in ("upper_pin_slide", "lower_pin_slide", "nut_turn", "nut_slide"):
        assert abs(data.joint(joint).qpos[0]) < 1e-4, joint


def test_line_weight_held_by_the_couplings() -> None:
    """At rest both couplings carry the line: seat within 1 mm of the ball, contact force ~ mg."""
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    for _ in range(2000):
        mujoco.mj_step(model, data)
    for joint in ("upper", "lower"):
        offset = data.site(f"{joint}_socket_seat").xpos - data.site(f"{joint}_ball_center").xpos
        assert np.linalg.norm(offset) < 1e-3
    ball = model.geom("upper_ball").id
    force = np.zeros(6)
    total = np.zeros(3)
    for i, contact in enumerate(data.contact[: data.ncon]):
        if ball in (contact.geom1, contact.geom2):
            mujoco.mj_contactForce(model, data, i, force)
            sign = 1.0 if contact.geom1 == ball else -1.0
            total += sign * contact.frame.reshape(3, 3).T @ force[:3]
    weight = (model.body("string").subtreemass[0]) * 9.81
    assert abs(total[2]) == pytest.approx(weight, rel=0.02)


# --------------------------------------------------------------------------- cotter keys


@pytest.mark.parametrize("joint", ["upper", "lower"])
def test_hook_pulls_pin_out_along_its_axis_and_pushes_it_back(joint: str) -> None:
    """Hook in the eye, pulled 95 mm along -x: the key comes out by more than its length."""
    rig = ToolRig("hook")
    eye = rig.site(f"{joint}_pin_axis")
    rig.teleport(eye + [-0.08, 0, 0.02])
    rig.move([eye + [-0.08, 0, 0.02], eye + [0, 0, 0.02], eye], 1.0)
    assert rig.q(f"{joint}_pin_slide") < 1e-3
    rig.move([eye, eye + [-0.095, 0, 0]], 1.5)
    rig.hold(0.1)
    assert rig.q(f"{joint}_pin_slide") >= PIN_LENGTH
    # Inserting: push the eye back along +x.
    pulled_eye = rig.site(f"{joint}_pin_eye")
    rig.move([rig.site("tool/tool_tip"), pulled_eye + [-0.01, 0, 0]], 0.3)
    rig.move([pulled_eye + [-0.01, 0, 0], eye + [0.012, 0, 0]], 1.5)
    rig.hold(0.1)
    assert abs(rig.q(f"{joint}_pin_slide")) < 2e-3
    rig.check_sane()


@pytest.mark.parametrize("joint", ["upper", "lower"])
@pytest.mark.parametrize("dy", [0.04, -0.04])
def test_hook_pulled_sideways_does_not_pull_pin(joint: str, dy: float) -> None:
    """Hook in the eye, pulled 40 mm along +-y: the eye stops it and the key stays in."""
    rig = ToolRig("hook")
    eye = rig.site(f"{joint}_pin_axis")
    rig.teleport(eye + [-0.08, 0, 0.02])
    rig.move([eye + [-0.08, 0, 0.02], eye + [0, 0, 0.02], eye], 1.0)
    rig.move([eye, eye + [0, dy, 0]], 1.0)
    rig.hold(0.1)
    lag = dy - (rig.site("tool/tool_tip") - eye)[1]
    assert abs(lag) > 0.015, "the eye must have stopped the hook"
    assert abs(rig.q(f"{joint}_pin_slide")) < 3e-3
    rig.check_sane()


# --------------------------------------------------------------------------- ball and socket


def _u_tool_at(joint: str, pin_out: bool) -> tuple[ToolRig, np.ndarray, np.ndarray]:
    """U-tool engaged under the collar of a socket; returns rig, engaged tip and start tip."""
    rig = ToolRig("u_tool")
    if pin_out:
        rig.set_q(f"{joint}_pin_slide", 0.09)
    target = rig.site(f"{joint}_socket_target")
    start = target + [-0.15, 0, -0.01]
    engaged = target + [0, 0, -0.01]
    rig.teleport(start)
    rig.move([start, engaged], 0.7)
    return rig, engaged, start


@pytest.mark.parametrize("joint", ["upper", "lower"])
def test_socket_disconnects_after_lift_then_side_and_reconnects(joint: str) -> None:
    """Fig. 4.3(d): up 38 mm, sideways 90 mm, down 80 mm; then the reverse reconnects."""
    rig, engaged, start = _u_tool_at(joint, pin_out=True)
    up = engaged + [0, 0, 0.038]
    side = up + [0, 0.09, 0]
    away = side + [0, 0, -0.08]
    rig.move([engaged, up], 0.7)
    assert _socket_offset(rig, joint)[2] > 0.02  # lifted clear of the dam
    rig.move([up, side], 0.8)
    rig.move([side, away], 0.7)
    rig.hold(0.2)
    offset = _socket_offset(rig, joint)
    assert offset[1] > BALL_RADIUS + 0.04, "ball outside the socket's open end"
    assert offset[2] < -0.04, "socket hangs below the ball (line weight)"
    # Reverse: up, back, down; then withdraw the tool.
    rig.move([away, side, up, engaged], 2.2)
    rig.move([engaged, start], 0.7)
    rig.hold(0.5)
    assert _is_seated(rig, joint), "seated again and holding"
    rig.check_sane()


@pytest.mark.parametrize("joint", ["upper", "lower"])
def test_socket_does_not_disconnect_sideways_without_lift(joint: str) -> None:
    """Pushed 60 mm sideways without lifting, the socket moves < 8 mm and stays on the ball."""
    rig, engaged, start = _u_tool_at(joint, pin_out=True)
    rig.move([engaged, engaged + [0, 0.06, 0]], 0.8)
    rig.hold(0.2)
    offset = _socket_offset(rig, joint)
    assert offset[1] < 0.008 and abs(offset[2]) < 2e-3
    rig.move([engaged + [0, 0.06, 0], engaged, start], 1.0)
    rig.hold(0.3)
    assert abs(_socket_offset(rig, joint)[2]) < 1e-3
    rig.check_sane()


@pytest.mark.parametrize("joint", ["upper", "lower"])
def test_cotter_pin_locks_the_socket(joint: str) -> None:
    """With the key in, the socket lifts < 5 mm and the sideways move does not disconnect."""
    rig, engaged, _ = _u_tool_at(joint, pin_out=False)
    up = engaged + [0, 0, 0.038]
    rig.move([engaged, up], 0.7)
    assert _socket_offset(rig, joint)[2] < 0.005
    rig.move([up, up + [0, 0.09, 0]], 0.8)
    rig.hold(0.1)
    assert _socket_offset(rig, joint)[1] < 0.008
    rig.check_sane()


# --------------------------------------------------------------------------- nut


def _nut_angle(rig: ToolRig) -> float:
    """Heading [rad] of the handle pin about the bolt, seen from above (pi at nut_turn = 0)."""
    arm = rig.site("nut_handle") - rig.site("bolt_axis")
    return float(np.arctan2(arm[1], arm[0]))


def _crank_engaged(turn: float = 0.0) -> tuple[ToolRig, np.ndarray]:
    """Nut set to `turn` [rad] (on its thread); the wrench's cup lowered 40 mm onto the handle pin.

    Returns the rig and the bolt axis at the tool tip's height (the circle's centre).
    """
    rig = ToolRig("socket_wrench")
    rig.set_q("nut_turn", turn)
    rig.set_q("nut_slide", PITCH * turn / (2 * np.pi))
    handle = rig.site("nut_handle")
    rig.teleport(handle + [0, 0, 0.04])
    rig.move([handle + [0, 0, 0.04], handle], 0.5)
    rig.hold(0.1)
    center = rig.site("bolt_axis")
    center[2] = handle[2]
    return rig, center


def _circle(center: np.ndarray, start: float, sweep: float) -> Callable[[float], np.ndarray]:
    """Horizontal circle of radius LEVER about `center` [m], from heading `start` by `sweep`."""
    return lambda s: (
        center + LEVER * np.array([np.cos(start + sweep * s), np.sin(start + sweep * s), 0.0])
    )


def test_nut_turns_about_a_vertical_bolt_with_its_crank() -> None:
    """The bolt is vertical; the handle pin is LEVER from it, towards the arm (-x) at 0, and goes
    round counter-clockwise (seen from above) as the nut loosens and rises on its thread."""
    rig = ToolRig("socket_wrench")
    for joint in ("nut_turn", "nut_slide"):
        np.testing.assert_allclose(rig.data.joint(joint).xaxis, [0, 0, 1], atol=1e-12)
    bolt, center = rig.site("bolt_axis"), rig.site("nut_center")
    handle = rig.site("nut_handle")
    np.testing.assert_allclose(center[:2], bolt[:2], atol=1e-12)
    np.testing.assert_allclose(handle - bolt, [-LEVER, 0, 0], atol=1e-12)
    assert 2.4 <= handle[0] <= 2.6 and 1.15 <= handle[2] <= 1.3
    rig.set_q("nut_turn", np.pi / 2)
    rig.set_q("nut_slide", PITCH / 4)
    np.testing.assert_allclose(
        rig.site("nut_handle") - handle, [LEVER, -LEVER, PITCH / 4], atol=1e-12
    )


def test_crank_full_circle_loosens_and_reverse_circle_tightens() -> None:
    """Fig. 4.3(a): the tool tip goes once round the horizontal circle (centre bolt_axis, radius
    LEVER) counter-clockwise, translation only: the nut turns >= 355 deg and rises one pitch
    (+- 10 %); the same circle clockwise turns it back."""
    rig, center = _crank_engaged()
    start = _nut_angle(rig)
    assert start == pytest.approx(np.pi)
    tilt = rig.follow(_circle(center, start, 2 * np.pi), 3.0)
    rig.hold(0.2)
    turn, slide = rig.q("nut_turn"), rig.q("nut_slide")
    # The pin has 6 mm of play in the cup: at the 60 mm lever the nut lags by up to ~6 deg.
    assert np.radians(350) <= turn <= np.radians(365)
    assert slide == pytest.approx(PITCH, rel=0.1)
    assert slide == pytest.approx(PITCH * turn / (2 * np.pi), abs=2e-5)
    assert tilt < np.radians(1), "the stick stays horizontal along +x"
    # Clockwise: tightens it back to within the cup's play.
    tilt = rig.follow(_circle(center, start, -2 * np.pi), 3.0)
    rig.hold(0.2)
    assert turn - rig.q("nut_turn") >= np.radians(345)
    assert rig.q("nut_turn") == pytest.approx(0.0, abs=np.radians(12))
    assert rig.q("nut_slide") == pytest.approx(PITCH * rig.q("nut_turn") / (2 * np.pi), abs=2e-5)
    assert tilt < np.radians(1)
    rig.check_sane()


@pytest.mark.parametrize("turn", [0.0, np.pi / 2], ids=["lever_to_arm", "lever_to_side"])
def test_crank_pushed_and_pulled_along_the_lever_does_not_turn_nut(turn: float) -> None:
    """Engaged, the tip moves 10 mm out and 10 mm in along the lever: the nut turns < 5 deg."""
    rig, center = _crank_engaged(turn)
    tip = rig.site("tool/tool_tip")
    radial = tip - center
    radial /= np.linalg.norm(radial)
    rig.move([tip, tip + 0.01 * radial, tip - 0.01 * radial, tip], 1.5)
    rig.hold(0.2)
    assert abs(rig.q("nut_turn") - turn) < np.radians(5)
    rig.check_sane()


@pytest.mark.parametrize("miss", ["wrong_centre", "lifted_off"])
def test_crank_circle_that_misses_the_handle_does_not_turn_nut(miss: str) -> None:
    """A full circle about a centre 0.15 m towards the arm, or about the bolt with the cup lifted
    35 mm off the pin: the nut turns < 5 deg."""
    rig, center = _crank_engaged()
    tip = rig.site("tool/tool_tip")
    lift = np.array([0, 0, 0.035 if miss == "lifted_off" else 0.04])
    rig.move([tip, tip + lift], 0.4)
    if miss == "wrong_centre":
        center = center + [-0.15, 0, 0]
        rig.move([tip + lift, center + [-LEVER, 0, 0.04], center + [-LEVER, 0, 0]], 0.8)
    else:
        center = center + lift
    rig.follow(_circle(center, np.pi, 2 * np.pi), 3.0)
    rig.hold(0.1)
    assert abs(rig.q("nut_turn")) < np.radians(5)
    rig.check_sane()


def test_nut_holds_without_wrench() -> None:
    """Loosened by hand to 3 turns, the nut stays there (frictionloss) while the line hangs; its
    weight sags the thread equality by a few micrometres at most."""
    model = mujoco.MjModel.from_xml_path(str(SCENE))
    data = mujoco.MjData(model)
    data.joint("nut_turn").qpos[0] = 6 * np.pi
    data.joint("nut_slide").qpos[0] = 3 * PITCH
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert data.joint("nut_turn").qpos[0] == pytest.approx(6 * np.pi, abs=1e-3)
    assert data.joint("nut_slide").qpos[0] == pytest.approx(3 * PITCH, abs=1e-5)
