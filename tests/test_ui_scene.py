"""MujocoSceneView: MuJoCo geoms in a viser scene, the server's port life cycle, and the scene as
headless Chromium draws it."""

from __future__ import annotations

import json
import socket
import struct
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
import trimesh.creation
import viser

from hapto_sim.paths import MODELS_DIR
from hapto_sim.ui import MujocoSceneView, geom_rgba, geom_trimesh
from hapto_sim.ui.mujoco_scene import UP_FACE_SHADE, simplified, srgb_to_linear

# Every primitive type, a mesh, a height field; a material colour; a collision-only geom
# (group 3) and an invisible one (alpha 0), both to be skipped; a static body, a hinged body
# with a nested slide body, and a mocap body.
SCENE_XML = """
<mujoco model="ui_scene">
  <compiler angle="radian"/>
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
    <hfield name="terrain" nrow="3" ncol="4" size="0.5 0.4 0.1 0.05"
            elevation="0 0.5 1 0.5  0 0 0 0  1 1 0.5 0"/>
    <material name="red" rgba="1 0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.05" rgba="0.9 0.9 0.9 1"/>
    <geom name="ground" type="plane" size="0 0 0.05" pos="0 0 -0.5"/>
    <geom name="terrain" type="hfield" hfield="terrain" pos="2 0 0"/>
    <body name="pedestal" pos="0 0 0.1">
      <geom name="base" type="box" size="0.1 0.2 0.05" material="red"/>
      <geom name="base_collision" type="box" size="0.1 0.2 0.05" group="3"/>
    </body>
    <body name="arm" pos="0 0 0.3">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="0.05" pos="0.1 0 0" rgba="0 1 0 0.5"/>
      <geom name="pill" type="capsule" size="0.02 0.1" euler="0 1.5708 0"/>
      <geom name="egg" type="ellipsoid" size="0.03 0.04 0.05" pos="0 0.1 0"/>
      <geom name="ghost" type="sphere" size="0.05" rgba="1 1 1 0"/>
      <body name="slider" pos="0.3 0 0">
        <joint name="slide" type="slide" axis="1 0 0"/>
        <geom name="can" type="cylinder" size="0.03 0.05" material="red" rgba="0 0 1 1"/>
        <geom name="tetra" type="mesh" mesh="tetra" pos="0 0 0.1"/>
      </body>
    </body>
    <body name="target" mocap="true" pos="0.5 0.5 0.5">
      <geom type="sphere" size="0.02" group="1"/>
    </body>
  </worldbody>
</mujoco>
"""

VISUAL_GEOMS = {"floor", "ground", "terrain", "base", "ball", "pill", "egg", "can", "tetra"}


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (as of now)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def port_is_free(port: int) -> bool:
    """Whether a listening socket can be bound to ``port`` on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # SO_REUSEADDR ignores TIME_WAIT left by closed connections, but not a listener.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
            sock.listen(1)
        except OSError:
            return False
        return True


def quat_close(a: np.ndarray, b: np.ndarray, atol: float = 1e-6) -> bool:
    """Whether two unit quaternions are the same rotation (q and -q are)."""
    return bool(np.allclose(a, b, atol=atol) or np.allclose(a, -np.asarray(b), atol=atol))


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(SCENE_XML)


@pytest.fixture
def view(server: viser.ViserServer, model: mujoco.MjModel) -> Iterator[MujocoSceneView]:
    v = MujocoSceneView(server, model, root="/unit")
    yield v
    v.remove()


# -- (a) the scene, without a browser ---------------------------------------------------------


def test_view_adds_one_mesh_per_visual_geom_under_one_frame_per_body(
    view: MujocoSceneView, model: mujoco.MjModel
) -> None:
    names = {model.geom(g).name for g in view.geom_nodes}
    assert names == VISUAL_GEOMS | {""}  # "" is the mocap body's unnamed sphere (group 1)
    assert len(view.geom_nodes) == len(VISUAL_GEOMS) + 1
    bodies = {model.body(b).name for b in view.body_nodes}
    assert bodies == {"world", "pedestal", "arm", "slider", "target"}
    assert view.node_count == 1 + 5 + 10
    # Each mesh is the child of its body's frame, by name.
    for geom_id, node in view.geoms.items():
        body_frame = view.body_nodes[int(model.geom_bodyid[geom_id])]
        assert node.name.startswith(body_frame.name + "/")
        assert body_frame.name.startswith("/unit/")


def test_geoms_are_placed_at_their_local_pose_with_their_colour(
    view: MujocoSceneView, model: mujoco.MjModel
) -> None:
    for geom_id, handle in view.geom_nodes.items():
        np.testing.assert_allclose(handle.position, model.geom_pos[geom_id], atol=1e-12)
        np.testing.assert_allclose(handle.wxyz, model.geom_quat[geom_id], atol=1e-12)
    by_name = {model.geom(g).name: g for g in view.geom_nodes}
    # Material colour when the geom's rgba is left at its default; the geom's own otherwise.
    np.testing.assert_allclose(view.geoms[by_name["base"]].rgba, [1, 0, 0, 1])
    np.testing.assert_allclose(view.geoms[by_name["can"]].rgba, [0, 0, 1, 1])
    assert tuple(view.geom_nodes[by_name["base"]].color) == (255, 0, 0)
    # Transparency becomes opacity; opaque geoms have none.
    assert view.geom_nodes[by_name["ball"]].opacity == pytest.approx(0.5)
    assert view.geom_nodes[by_name["pill"]].opacity is None
    assert {view.geoms[g].type_name for g in view.geoms} == {
        "plane",
        "hfield",
        "sphere",
        "capsule",
        "ellipsoid",
        "cylinder",
        "box",
        "mesh",
    }


def test_merged_view_draws_a_bodys_geoms_of_one_colour_as_one_mesh(
    server: viser.ViserServer, model: mujoco.MjModel
) -> None:
    merged = MujocoSceneView(server, model, root="/merged", merge_geoms=True)
    try:
        by_name = {model.geom(g).name: g for g in merged.geom_nodes}
        pill, egg = merged.geom_nodes[by_name["pill"]], merged.geom_nodes[by_name["egg"]]
        assert pill is egg  # one body, one colour, both smooth: one mesh
        assert merged.geom_nodes[by_name["ball"]] is not pill  # another colour
        assert merged.geom_nodes[by_name["can"]] is not merged.geom_nodes[by_name["tetra"]]
        assert merged.node_count == 1 + 5 + 9  # one mesh node fewer than one per geom
        assert len(merged.mesh_handles) == 9
        assert merged.geoms[by_name["egg"]].name == merged.geoms[by_name["pill"]].name
        # The merged vertices are in the body frame: the pill lies along x (±0.12 m), the egg
        # sits 0.1 m along y (up to 0.14 m).
        np.testing.assert_allclose(pill.position, 0.0, atol=1e-12)
        lo, hi = pill.vertices.min(axis=0), pill.vertices.max(axis=0)
        np.testing.assert_allclose([lo[0], hi[0], hi[1]], [-0.12, 0.12, 0.14], atol=2e-3)
    finally:
        merged.remove()
    assert merged.node_count == 1 and not merged.geom_nodes


def _glb(handle: object) -> tuple[dict, np.ndarray]:
    """The glTF JSON of a GLB node and its vertex colours (uint8 rgba, or none)."""
    glb = handle.glb_data  # type: ignore[attr-defined]
    (length,) = struct.unpack_from("<I", glb, 12)
    tree = json.loads(glb[20 : 20 + length])
    binary = glb[20 + length + 8 :]
    (primitive,) = tree["meshes"][0]["primitives"]
    if "COLOR_0" not in primitive["attributes"]:
        return tree, np.zeros((0, 4), dtype=np.uint8)
    accessor = tree["accessors"][primitive["attributes"]["COLOR_0"]]
    assert accessor["componentType"] == 5121 and accessor["type"] == "VEC4"  # uint8 rgba
    view = tree["bufferViews"][accessor["bufferView"]]
    start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    data = np.frombuffer(binary, dtype=np.uint8, count=4 * accessor["count"], offset=start)
    return tree, data.reshape(-1, 4)


def test_vertex_coloured_view_draws_a_bodys_opaque_geoms_as_one_matte_mesh(
    server: viser.ViserServer, model: mujoco.MjModel
) -> None:
    view = MujocoSceneView(
        server, model, root="/vc", merge_geoms=True, vertex_colours=True, unlit_planes=True
    )
    by_colour = MujocoSceneView(server, model, root="/vc_ref", merge_geoms=True)
    try:
        node = {model.geom(g).name: h for g, h in view.geom_nodes.items()}
        can, tetra = node["can"], node["tetra"]
        assert can is tetra and isinstance(can, viser.GlbHandle)  # two colours, one mesh
        tree, rgba = _glb(can)
        (material,) = tree["materials"]
        pbr = material["pbrMetallicRoughness"]
        assert pbr["metallicFactor"] == 0.0 and pbr["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0]
        assert "extensions" not in material  # lit
        colours = {tuple(c) for c in rgba[:, :3]}
        blue, grey = (0, 0, 255), (round(255 * float(srgb_to_linear(0.5))),) * 3
        assert colours == {blue, grey}  # linear, as glTF wants them
        assert isinstance(node["ball"], viser.MeshHandle)  # transparent: its own mesh
        assert node["ball"].opacity == pytest.approx(0.5)
        assert node["pill"] is node["egg"] and isinstance(node["pill"], viser.MeshHandle)
        # The floors are drawn unlit in their lit shade; the height field stays lit.
        floor = node["floor"]
        assert floor is node["ground"] and floor is not node["terrain"]
        tree, _ = _glb(floor)
        (material,) = tree["materials"]
        assert "KHR_materials_unlit" in material["extensions"] and material["doubleSided"]
        assert material["pbrMetallicRoughness"]["baseColorFactor"][0] == UP_FACE_SHADE
        assert isinstance(node["terrain"], viser.MeshHandle)  # lit, as before
        assert len(view.mesh_handles) < len(by_colour.mesh_handles)
    finally:
        view.remove()
        by_colour.remove()


def test_simplified_caps_the_triangles_and_keeps_the_shape() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    assert simplified(sphere, None) is sphere and simplified(sphere, 5000) is sphere
    small = simplified(sphere, 100)
    assert 50 <= len(small.faces) <= 100 < len(sphere.faces)
    np.testing.assert_allclose(np.linalg.norm(small.vertices, axis=1), 0.1, atol=0.01)


def test_geom_surfaces_have_the_mujoco_size(model: mujoco.MjModel) -> None:
    def bounds(name: str) -> np.ndarray:
        mesh = geom_trimesh(model, model.geom(name).id, plane_extent=3.0)
        assert mesh is not None
        return np.asarray(mesh.bounds)

    np.testing.assert_allclose(bounds("floor"), [[-1, -1, 0], [1, 1, 0]])
    np.testing.assert_allclose(bounds("ground"), [[-3, -3, 0], [3, 3, 0]])  # infinite plane
    np.testing.assert_allclose(bounds("base"), [[-0.1, -0.2, -0.05], [0.1, 0.2, 0.05]])
    np.testing.assert_allclose(bounds("pill"), [[-0.02, -0.02, -0.12], [0.02, 0.02, 0.12]])
    np.testing.assert_allclose(bounds("can"), [[-0.03, -0.03, -0.05], [0.03, 0.03, 0.05]])
    np.testing.assert_allclose(bounds("egg"), [[-0.03, -0.04, -0.05], [0.03, 0.04, 0.05]])
    np.testing.assert_allclose(bounds("ball"), [[-0.05] * 3, [0.05] * 3], atol=1e-9)
    np.testing.assert_allclose(bounds("terrain"), [[-0.5, -0.4, 0], [0.5, 0.4, 0.1]])
    # The mesh is taken from mesh_vert/mesh_face at its own addresses.
    mesh_id = model.mesh("tetra").id
    tetra = geom_trimesh(model, model.geom("tetra").id)
    assert tetra is not None
    assert len(tetra.vertices) == model.mesh_vertnum[mesh_id]
    assert len(tetra.faces) == model.mesh_facenum[mesh_id]
    assert np.all(tetra.faces < model.mesh_vertnum[mesh_id])


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a wxyz quaternion."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def test_mesh_vertices_land_where_the_mjcf_put_them(
    view: MujocoSceneView, model: mujoco.MjModel
) -> None:
    # MuJoCo recentres mesh vertices and moves geom_pos/geom_quat to compensate; the node's
    # local pose applied to its vertices gives back the MJCF's vertices plus the geom's pos.
    handle = view.geom_nodes[model.geom("tetra").id]
    local = np.asarray(handle.vertices, dtype=float) @ quat_to_mat(handle.wxyz).T
    local += handle.position
    expected = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]) + [0, 0, 0.1]
    np.testing.assert_allclose(np.sort(local, axis=0), np.sort(expected, axis=0), atol=1e-6)


def test_geom_rgba_follows_mujoco_material_rule(model: mujoco.MjModel) -> None:
    np.testing.assert_allclose(geom_rgba(model, model.geom("base").id), [1, 0, 0, 1])
    np.testing.assert_allclose(geom_rgba(model, model.geom("can").id), [0, 0, 1, 1])
    np.testing.assert_allclose(geom_rgba(model, model.geom("pill").id), [0.5, 0.5, 0.5, 1])


def test_group_selection_skips_collision_geoms_unless_asked(
    server: viser.ViserServer, model: mujoco.MjModel
) -> None:
    collision = MujocoSceneView(server, model, root="/collision", groups=(3,))
    try:
        assert {model.geom(g).name for g in collision.geom_nodes} == {"base_collision"}
        assert collision.moving_body_ids == ()
        assert collision.update(mujoco.MjData(model)) == 0
    finally:
        collision.remove()


def test_update_moves_moving_bodies_only(view: MujocoSceneView, model: mujoco.MjModel) -> None:
    ids = {model.body(n).id for n in ("arm", "slider", "target")}
    assert set(view.moving_body_ids) == ids
    assert {model.body(b).name for b in view.static_body_ids} == {"world", "pedestal"}
    np.testing.assert_allclose(view.body_node("pedestal").position, [0, 0, 0.1])

    data = mujoco.MjData(model)
    data.qpos[:] = [0.7, 0.25]
    data.mocap_pos[0] = [0.1, -0.2, 0.9]
    mujoco.mj_kinematics(model, data)
    assert view.update(data) == 3
    for name in ("arm", "slider", "target"):
        handle = view.body_node(name)
        body_id = model.body(name).id
        np.testing.assert_allclose(handle.position, data.xpos[body_id], atol=1e-12)
        assert quat_close(handle.wxyz, data.xquat[body_id])
    # The slider's frame is its world pose, not relative to the arm.
    np.testing.assert_allclose(
        view.body_node("slider").position,
        [0.55 * np.cos(0.7), 0.55 * np.sin(0.7), 0.3],
        atol=1e-9,
    )
    # Body frame composed with the geom's local pose is MuJoCo's world pose of every geom.
    for geom_id, geom_handle in view.geom_nodes.items():
        body = view.body_nodes[int(model.geom_bodyid[geom_id])]
        rot = quat_to_mat(body.wxyz)
        np.testing.assert_allclose(
            body.position + rot @ geom_handle.position, data.geom_xpos[geom_id], atol=1e-9
        )
        np.testing.assert_allclose(
            rot @ quat_to_mat(geom_handle.wxyz), data.geom_xmat[geom_id].reshape(3, 3), atol=1e-6
        )
    # A scene at rest sends nothing; moving one body sends one.
    assert view.update(data) == 0
    data.qpos[1] = -0.1
    mujoco.mj_kinematics(model, data)
    assert view.update(data) == 1
    np.testing.assert_allclose(
        view.body_node("slider").position, data.xpos[model.body("slider").id], atol=1e-12
    )


def test_remove_takes_every_node_away(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    v = MujocoSceneView(server, model, root="/removed")
    handles = [*v.geom_nodes.values(), *v.body_nodes.values()]
    v.remove()
    assert v.node_count == 1 and not v.geom_nodes
    assert all(h._impl.removed for h in handles)  # viser's own record of removal


def chain_model(n_bodies: int) -> mujoco.MjModel:
    """A chain of ``n_bodies`` hinged links, two geoms each, over a floor."""
    links = "".join(
        f'<body name="link{i}" pos="0.1 0 0"><joint type="hinge" axis="0 0 1"/>'
        '<geom type="capsule" size="0.01 0.04" euler="0 1.5708 0"/>'
        '<geom type="box" size="0.02 0.02 0.02"/>'
        for i in range(n_bodies)
    )
    xml = (
        '<mujoco><worldbody><geom type="plane" size="2 2 0.1"/>'
        f"{links}{'</body>' * n_bodies}</worldbody></mujoco>"
    )
    return mujoco.MjModel.from_xml_string(xml)


def test_an_update_sends_the_moving_bodies_and_nothing_at_rest(server: viser.ViserServer) -> None:
    """Every moved body is sent once; a second update of the same state sends nothing (what
    keeps a resting scene cheap: ~20 µs against ~2.7 ms for 50 moving bodies, measured by hand;
    not timed here)."""
    model = chain_model(50)
    data = mujoco.MjData(model)
    v = MujocoSceneView(server, model, root="/chain")
    try:
        assert len(v.moving_body_ids) == 50
        rng = np.random.default_rng(0)
        for _ in range(5):
            data.qpos[:] = rng.uniform(-1.0, 1.0, model.nq)
            mujoco.mj_kinematics(model, data)
            assert v.update(data) == 50
            assert v.update(data) == 0
    finally:
        v.remove()


# -- (b) the server frees its port ------------------------------------------------------------


def test_server_serves_and_frees_its_port_on_stop() -> None:
    port = free_port()
    srv = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        assert srv.get_port() == port
        assert not port_is_free(port)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as response:
            assert response.status == 200
            assert b"<html" in response.read().lower()
    finally:
        srv.stop()
    assert port_is_free(port)


# -- (c) headless Chromium draws the scene ----------------------------------------------------


def test_blank_and_difference_measures() -> None:
    from hapto_sim.ui.browser import image_difference, image_std, is_blank

    flat = np.full((40, 60, 3), 250, dtype=np.uint8)
    drawn = flat.copy()
    drawn[10:30, 20:40] = (200, 30, 30)
    assert is_blank(flat) and image_std(flat) == 0.0
    assert not is_blank(drawn)
    assert image_difference(flat, flat) == 0.0
    assert image_difference(flat, drawn) == pytest.approx(400 / 2400)


def test_missing_browser_or_playwright_skips_with_the_reason(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import sys

    from hapto_sim.ui.browser import browser_unavailable_reason, require_browser

    missing = tmp_path / "no-chromium"
    with pytest.raises(pytest.skip.Exception, match="not found"):
        require_browser(missing)
    fake = tmp_path / "chromium"
    fake.touch()
    monkeypatch.setitem(sys.modules, "playwright.sync_api", None)
    reason = browser_unavailable_reason(fake)
    assert reason is not None and "playwright" in reason


def test_chromium_draws_the_rig_and_follows_update() -> None:
    from hapto_sim.ui.browser import (
        HeadlessBrowser,
        image_difference,
        is_blank,
        require_browser,
    )

    require_browser()
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "rig" / "scene.xml"))
    data = mujoco.MjData(model)
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    srv.initial_camera.position = (0.6, -0.9, 0.6)
    srv.initial_camera.look_at = (0.1, 0.2, 0.0)
    try:
        with HeadlessBrowser(viewport=(640, 480)) as browser:
            page = browser.open_viser(f"http://127.0.0.1:{srv.get_port()}")
            page.hide_overlays()
            assert page.wait_until(lambda: len(srv.get_clients()) == 1)
            page.wait_frames(2)
            assert is_blank(page.screenshot_canvas()), "an empty scene should be blank"

            # Nodes added while the client is connected reach the canvas.
            view = MujocoSceneView(srv, model)
            drawn = page.wait_until_not_blank()
            assert not is_blank(drawn)
            assert image_difference(drawn, page.screenshot_canvas()) < 1e-4  # at rest

            # Moving the piston and the stylus moves their nodes, and the picture.
            data.qpos[model.joint("slave_joint").qposadr[0]] = 0.1
            data.qpos[model.joint("master_joint").qposadr[0]] = 0.3
            mujoco.mj_kinematics(model, data)
            assert view.update(data) == 2
            for name in ("slave_piston", "master_stylus"):
                body_id = model.body(name).id
                np.testing.assert_allclose(view.body_node(name).position, data.xpos[body_id])
            moved = page.wait_until_changed(drawn)
            assert image_difference(drawn, moved) > 1e-4

            moved = page.screenshot_canvas()
            page.close()  # two tabs rendering in software would share the CPU

            # A client that connects now gets the scene as it is, moved bodies included.
            late = browser.open_viser(f"http://127.0.0.1:{srv.get_port()}")
            late.hide_overlays()
            late.wait_until_not_blank()
            late.wait_frames(2)
            assert image_difference(moved, late.screenshot_canvas()) < 1e-3
            assert not [line for line in browser.console if line.startswith("pageerror")]
    finally:
        srv.stop()
