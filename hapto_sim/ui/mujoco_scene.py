"""Mirror a MuJoCo model's visual geoms into a viser scene.

Every visual geom becomes a mesh node that is a child of a frame node for its body, placed at
the geom's local pose (``geom_pos``/``geom_quat``) in that body. A simulation frame then costs one
pose update per moving body (:meth:`MujocoSceneView.update`); bodies welded to the world are
placed once. MuJoCo and viser both write quaternions as ``wxyz``, so ``data.xquat`` is passed
through unchanged.

Scene tree (names are viser node names)::

    /world                       root frame (``root``)
    /world/<body>                one frame per body that has at least one visual geom
    /world/<body>/<geom>         one mesh per visual geom (with ``merge_geoms``: per colour,
                                 named ``<first geom>_and_<n>`` when it holds n more; with
                                 ``vertex_colours`` too, one per body for its opaque geoms)

Geoms are skipped when their group is not in ``groups`` (MuJoCo's convention puts collision
geoms in group 3), when their alpha is 0, or when their type has no surface to draw (SDF).
"""

from __future__ import annotations

import io
import json
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import trimesh.creation
import viser

#: MuJoCo's default geom rgba; a geom with a material and this rgba takes the material's colour
#: (the same rule as MuJoCo's own renderer).
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)

_GEOM_TYPE_NAMES: dict[int, str] = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_HFIELD): "hfield",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}

#: Geom types drawn with flat shading (their faces meet at sharp edges).
_FLAT_TYPES = frozenset(
    {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_PLANE)},
)


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """The colour MuJoCo draws geom ``geom_id`` with, as float rgba in [0, 1].

    The geom's own ``rgba`` wins unless the geom has a material and its rgba was left at
    MuJoCo's default (0.5, 0.5, 0.5, 1); then the material's ``rgba`` is used.
    """
    rgba = np.asarray(model.geom_rgba[geom_id], dtype=np.float32)
    matid = int(model.geom_matid[geom_id])
    if matid >= 0 and np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
        rgba = np.asarray(model.mat_rgba[matid], dtype=np.float32)
    return rgba.copy()


def geom_trimesh(
    model: mujoco.MjModel,
    geom_id: int,
    *,
    plane_extent: float = 5.0,
    sphere_subdivisions: int = 3,
    cylinder_sections: int = 32,
) -> trimesh.Trimesh | None:
    """The surface of geom ``geom_id`` in the geom's own frame, or ``None`` if it has none.

    Args:
        model: The compiled model.
        geom_id: Index of the geom.
        plane_extent: Half-size used for a plane whose size is 0 (infinite in MuJoCo).
        sphere_subdivisions: Icosphere subdivisions for spheres, ellipsoids and capsule caps.
        cylinder_sections: Segments around the axis of cylinders and capsules.

    Returns:
        A triangle mesh (vertices in metres, geom frame), or ``None`` for geom types that are
        not drawn (SDF).
    """
    gtype = int(model.geom_type[geom_id])
    size = np.asarray(model.geom_size[geom_id], dtype=float)
    if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else plane_extent
        hy = size[1] if size[1] > 0 else plane_extent
        vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        faces = np.array([[0, 1, 2], [0, 2, 3]])
        return trimesh.Trimesh(vertices, faces, process=False)
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=sphere_subdivisions, radius=size[0])
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=sphere_subdivisions, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # MuJoCo: size = (radius, half-length of the cylindrical part), axis z.
        return trimesh.creation.capsule(
            height=2.0 * size[1], radius=size[0], count=[cylinder_sections, cylinder_sections]
        )
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(
            radius=size[0], height=2.0 * size[1], sections=cylinder_sections
        )
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size[:3])
    if gtype == mujoco.mjtGeom.mjGEOM_MESH:
        mesh_id = int(model.geom_dataid[geom_id])
        if mesh_id < 0:
            return None
        vadr, vnum = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
        fadr, fnum = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
        vertices = np.array(model.mesh_vert[vadr : vadr + vnum], dtype=float)
        faces = np.array(model.mesh_face[fadr : fadr + fnum], dtype=np.int64)
        return trimesh.Trimesh(vertices, faces, process=False)
    if gtype == mujoco.mjtGeom.mjGEOM_HFIELD:
        return _hfield_trimesh(model, int(model.geom_dataid[geom_id]))
    return None


def simplified(mesh: trimesh.Trimesh, max_faces: int | None) -> trimesh.Trimesh:
    """``mesh`` with at most ``max_faces`` triangles (quadric decimation, fast-simplification;
    unchanged if it has fewer or ``max_faces`` is None). Software WebGL pays ~2 µs a triangle."""
    if max_faces is None or len(mesh.faces) <= max_faces:
        return mesh
    out = mesh.simplify_quadric_decimation(face_count=int(max_faces))
    return out if len(out.faces) > 0 else mesh


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """sRGB colour components in [0, 1] to linear ones (glTF vertex colours are linear; three.js
    converts a material's sRGB colour the same way, so both look alike)."""
    c = np.asarray(rgb, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


#: How bright the light rendering's lights make a face turned up, as a factor on its (linear)
#: colour before tone mapping: a white floor draws as 235/255 (sRGB, read off a light-mode
#: frame), i.e. 0.830 linear, which three.js' ACES filmic tone mapping (react-three-fiber's
#: default, also applied to unlit materials) gives for 1.376. An unlit plane
#: (:func:`vertex_coloured_glb` with ``unlit``) is drawn with that factor, so it looks as lit.
UP_FACE_SHADE = 1.376


def vertex_coloured_glb(
    mesh: trimesh.Trimesh, colours: np.ndarray, *, double_sided: bool, unlit: bool = False
) -> bytes:
    """A binary glTF of ``mesh`` with per-vertex ``colours`` (sRGB, ``(n, 3)`` in [0, 1]) and one
    matte material: not metallic (glTF's default material is fully metallic, which draws black
    without an environment map), roughness 1, white base colour, as viser's "standard" mesh.

    With ``unlit`` the material is unlit (``KHR_materials_unlit``: three.js draws it without
    lights, the cheapest per pixel) and its base colour is :data:`UP_FACE_SHADE` (above glTF's
    range; three.js takes it as it is): for a plane facing up, whose lit shade is one colour
    anyway."""
    rgba = np.ones((len(mesh.vertices), 4))
    rgba[:, :3] = srgb_to_linear(colours)
    out = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    out.visual = trimesh.visual.ColorVisuals(
        out, vertex_colors=np.round(255.0 * rgba).astype(np.uint8)
    )
    with io.BytesIO() as buffer:
        out.export(buffer, file_type="glb")  # viser computes the normals
        glb = buffer.getvalue()
    # Give the primitive its material: rewrite the JSON chunk (GLB 2.0: 12-byte header, then
    # chunks of [length, type, data], the JSON one first, padded with spaces to 4 bytes).
    (json_len,) = struct.unpack_from("<I", glb, 12)
    tree = json.loads(glb[20 : 20 + json_len])
    base = UP_FACE_SHADE if unlit else 1.0
    material: dict[str, object] = {
        "pbrMetallicRoughness": {
            "baseColorFactor": [base, base, base, 1.0],
            "metallicFactor": 0.0,
            "roughnessFactor": 1.0,
        },
        "doubleSided": bool(double_sided),
    }
    if unlit:
        material["extensions"] = {"KHR_materials_unlit": {}}
        tree["extensionsUsed"] = sorted({*tree.get("extensionsUsed", []), "KHR_materials_unlit"})
    tree["materials"] = [material]
    for gltf_mesh in tree["meshes"]:
        for primitive in gltf_mesh["primitives"]:
            primitive["material"] = 0
    text = json.dumps(tree, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    rest = glb[20 + json_len :]
    body = struct.pack("<I", len(text)) + b"JSON" + text + rest
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def _hfield_trimesh(model: mujoco.MjModel, hfield_id: int) -> trimesh.Trimesh | None:
    """The top surface of height field ``hfield_id`` (MuJoCo's layout: rows along y)."""
    if hfield_id < 0:
        return None
    nrow, ncol = int(model.hfield_nrow[hfield_id]), int(model.hfield_ncol[hfield_id])
    adr = int(model.hfield_adr[hfield_id])
    rx, ry, elev, _base = (float(v) for v in model.hfield_size[hfield_id])
    heights = np.asarray(model.hfield_data[adr : adr + nrow * ncol]).reshape(nrow, ncol)
    xs = np.linspace(-rx, rx, ncol)
    ys = np.linspace(-ry, ry, nrow)
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), elev * heights.ravel()])
    idx = np.arange(nrow * ncol).reshape(nrow, ncol)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return trimesh.Trimesh(vertices, faces, process=False)


def _node_part(name: str, fallback: str) -> str:
    """A viser node-name component: the MuJoCo name with '/' and spaces replaced."""
    return re.sub(r"[/\s]", "_", name) if name else fallback


@dataclass(frozen=True)
class GeomNode:
    """A geom that was added to the scene.

    Attributes:
        geom_id: Index of the geom in the model.
        body_id: Index of its body.
        name: The viser node name of its mesh.
        type_name: MuJoCo geom type ("box", "mesh", ...).
        rgba: The colour it is drawn with (float rgba in [0, 1]).
    """

    geom_id: int
    body_id: int
    name: str
    type_name: str
    rgba: np.ndarray


class MujocoSceneView:
    """The visual geoms of a MuJoCo model in a viser scene, posed from an ``MjData``.

    Args:
        server: The viser server whose (shared) scene receives the nodes.
        model: The compiled model. Geometry and colours are read once, here.
        root: Name of the root frame node; everything is added beneath it.
        groups: Geom groups to draw. MuJoCo convention: 0–2 visual, 3 collision.
        data: Optional state for the first pose; by default the model's ``qpos0`` (via
            ``mj_kinematics`` on a fresh ``MjData``).
        plane_extent: Half-size of planes whose MuJoCo size is 0 (infinite).
        sphere_subdivisions: Icosphere subdivisions for round geoms.
        cylinder_sections: Segments around cylinders and capsules.
        tolerance: A body's position [m] or quaternion component is sent again only once it
            has moved by more than this since it was last sent.
        material: viser's mesh material: "standard" (physically based) or "toon3"/"toon5"
            (cheaper per pixel).
        merge_geoms: Merge a body's geoms of one colour into one mesh node (one draw call;
            :attr:`geom_nodes` then maps those geoms to the same handle).
        max_faces: Decimate every geom surface to at most this many triangles
            (:func:`simplified`); None keeps them as they are.
        vertex_colours: With ``merge_geoms``, merge a body's opaque geoms of every colour
            into one mesh whose vertices carry the colours (one draw call per body; box and
            plane faces stay flat). Such meshes are GLB nodes with a matte material
            (:func:`vertex_coloured_glb`); transparent geoms keep one mesh per colour.
        unlit_planes: Draw opaque planes (a floor) unlit in the shade a face turned up gets
            from the light rendering's lights (:data:`UP_FACE_SHADE`): a plane is one shade
            when lit, and unlit pixels are the cheapest for software WebGL.

    Attributes:
        body_nodes: Frame handle per body id that has visual geoms (static ones included).
        geom_nodes: Mesh handle per drawn geom id.
        geoms: Description per drawn geom id.
        moving_body_ids: Bodies whose pose :meth:`update` sets, i.e. not welded to the world
            (mocap bodies count as moving).
        static_body_ids: Bodies welded to the world, posed once at construction.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        *,
        root: str = "/world",
        groups: Iterable[int] = (0, 1, 2),
        data: mujoco.MjData | None = None,
        plane_extent: float = 5.0,
        sphere_subdivisions: int = 3,
        cylinder_sections: int = 32,
        tolerance: float = 1e-6,
        material: str = "standard",
        merge_geoms: bool = False,
        max_faces: int | None = None,
        vertex_colours: bool = False,
        unlit_planes: bool = False,
    ) -> None:
        self.material = material
        self.vertex_colours = bool(vertex_colours)
        self.unlit_planes = bool(unlit_planes)
        self.server = server
        self.tolerance = float(tolerance)
        self.model = model
        self.root = root.rstrip("/") or "/world"
        self.groups = frozenset(int(g) for g in groups)
        self.body_nodes: dict[int, viser.FrameHandle] = {}
        self.geom_nodes: dict[int, viser.MeshHandle | viser.GlbHandle] = {}
        self.geoms: dict[int, GeomNode] = {}

        if data is None:
            data = mujoco.MjData(model)
            mujoco.mj_kinematics(model, data)

        geoms_by_body = self._visual_geoms_by_body()
        body_names = self._body_node_names(geoms_by_body)
        with server.atomic():
            self.root_node = server.scene.add_frame(self.root, show_axes=False)
            for body_id, geom_ids in geoms_by_body.items():
                body_name = body_names[body_id]
                self.body_nodes[body_id] = server.scene.add_frame(
                    body_name,
                    show_axes=False,
                    position=np.array(data.xpos[body_id], dtype=float),
                    wxyz=np.array(data.xquat[body_id], dtype=float),
                )
                used: set[str] = set()
                meshes: dict[int, trimesh.Trimesh] = {}
                for geom_id in geom_ids:
                    mesh = geom_trimesh(
                        model,
                        geom_id,
                        plane_extent=plane_extent,
                        sphere_subdivisions=sphere_subdivisions,
                        cylinder_sections=cylinder_sections,
                    )
                    if mesh is not None and len(mesh.faces) > 0:
                        meshes[geom_id] = simplified(mesh, max_faces)
                groups = self._mesh_groups(list(meshes)) if merge_geoms else [[g] for g in meshes]
                for group in groups:
                    self._add_geoms(body_name, body_id, group, meshes, used)

        weld = np.asarray(model.body_weldid)
        ids = sorted(self.body_nodes)
        self.moving_body_ids: tuple[int, ...] = tuple(b for b in ids if b != 0 and weld[b] != 0)
        self.static_body_ids: tuple[int, ...] = tuple(b for b in ids if b == 0 or weld[b] == 0)
        self._moving_index = np.array(self.moving_body_ids, dtype=np.intp)
        self._moving_handles = [self.body_nodes[b] for b in self.moving_body_ids]
        # The poses last sent, to skip unchanged bodies with one vectorised comparison (viser's
        # own per-setter check costs ~25 µs a call).
        self._sent_xpos = np.array(data.xpos[self._moving_index], dtype=float)
        self._sent_xquat = np.array(data.xquat[self._moving_index], dtype=float)

    # -- construction ------------------------------------------------------------------------

    def _is_visual(self, geom_id: int) -> bool:
        """Whether geom ``geom_id`` is drawn: in a shown group, not transparent, a drawable type."""
        m = self.model
        return (
            int(m.geom_group[geom_id]) in self.groups
            and int(m.geom_type[geom_id]) in _GEOM_TYPE_NAMES
            and geom_rgba(m, geom_id)[3] > 0.0
        )

    def _visual_geoms_by_body(self) -> dict[int, list[int]]:
        """Drawn geom ids per body id, in model order."""
        out: dict[int, list[int]] = {}
        for geom_id in range(self.model.ngeom):
            if self._is_visual(geom_id):
                out.setdefault(int(self.model.geom_bodyid[geom_id]), []).append(geom_id)
        return out

    def _body_node_names(self, geoms_by_body: dict[int, list[int]]) -> dict[int, str]:
        """A unique node name per body: the body's name, or ``body<id>`` when unnamed."""
        names: dict[int, str] = {}
        used: set[str] = set()
        for body_id in geoms_by_body:
            part = _node_part(self.model.body(body_id).name, f"body{body_id}")
            if part in used:
                part = f"{part}_{body_id}"
            used.add(part)
            names[body_id] = f"{self.root}/{part}"
        return names

    def _style(self, geom_id: int) -> tuple[bytes, bool, str]:
        """What a geom's mesh node is drawn with: rgba, flat shading, faces drawn."""
        gtype = int(self.model.geom_type[geom_id])
        side = (
            "double"
            if gtype in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
            else "front"
        )
        return geom_rgba(self.model, geom_id).tobytes(), gtype in _FLAT_TYPES, side

    def _mesh_groups(self, geom_ids: list[int]) -> list[list[int]]:
        """A body's geoms grouped by :meth:`_style` (each group becomes one mesh node); with
        :attr:`vertex_colours`, opaque geoms only by the faces drawn (and unlit planes apart)."""
        groups: dict[tuple[bytes, bool, str] | tuple[str], list[int]] = {}
        for geom_id in geom_ids:
            key = self._style(geom_id)
            if self.vertex_colours and geom_rgba(self.model, geom_id)[3] >= 1.0:
                plane = int(self.model.geom_type[geom_id]) == mujoco.mjtGeom.mjGEOM_PLANE
                key = ("plane" if plane and self.unlit_planes else key[2],)
            groups.setdefault(key, []).append(geom_id)
        return list(groups.values())

    def _add_geoms(
        self,
        body_name: str,
        body_id: int,
        geom_ids: list[int],
        meshes: dict[int, trimesh.Trimesh],
        used: set[str],
    ) -> None:
        """Add the surfaces of ``geom_ids`` (one style, see :meth:`_style`, or opaque ones of
        several colours, see :meth:`_add_vertex_coloured`) as one mesh child of the frame
        ``body_name``: one draw call however many geoms (software WebGL pays ~1 ms per draw
        call of a lit mesh here).

        A single geom is placed at its local pose; several are merged with their vertices in
        the body frame. ``used`` holds the node names already taken under that frame; the new
        one is added.
        """
        m = self.model
        first = geom_ids[0]
        part = _node_part(m.geom(first).name, f"geom{first}")
        if len(geom_ids) > 1:
            part = f"{part}_and_{len(geom_ids) - 1}"
        if part in used:
            part = f"{part}_{first}"
        used.add(part)
        name = f"{body_name}/{part}"
        rgba_bytes, flat, side = self._style(first)
        rgba = np.frombuffer(rgba_bytes, dtype=np.float32).copy()
        plane = int(mujoco.mjtGeom.mjGEOM_PLANE)
        planes = all(int(m.geom_type[g]) == plane for g in geom_ids)
        unlit = self.unlit_planes and rgba[3] >= 1.0 and planes
        if unlit or len({self._style(g) for g in geom_ids}) > 1:  # several colours
            self._add_vertex_coloured(name, body_id, geom_ids, meshes, side, unlit=unlit)
            return
        if len(geom_ids) == 1:
            mesh = meshes[first]
            position = np.array(m.geom_pos[first], dtype=float)
            wxyz = np.array(m.geom_quat[first], dtype=float)
        else:
            mesh = trimesh.util.concatenate(self._placed(geom_ids, meshes))
            position, wxyz = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        opacity = float(rgba[3]) if rgba[3] < 1.0 else None
        color = np.clip(np.round(rgba[:3] * 255.0), 0, 255).astype(np.uint8)
        handle = self.server.scene.add_mesh_simple(
            name,
            vertices=np.asarray(mesh.vertices, dtype=np.float32),
            faces=np.asarray(mesh.faces, dtype=np.uint32),
            color=color,
            opacity=opacity,
            material=self.material,  # type: ignore[arg-type]
            flat_shading=flat,
            side=side,  # type: ignore[arg-type]
            position=position,
            wxyz=wxyz,
        )
        self._register(handle, name, body_id, geom_ids)

    def _placed(
        self, geom_ids: list[int], meshes: dict[int, trimesh.Trimesh], *, flat: bool = False
    ) -> list[trimesh.Trimesh]:
        """The surfaces of ``geom_ids`` in their body's frame; with ``flat``, the vertices of
        flat-shaded geoms (boxes, planes) unshared, so that their faces keep their own normals
        in a smooth-shaded mesh."""
        m = self.model
        parts = []
        for geom_id in geom_ids:
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, m.geom_quat[geom_id])
            placed = meshes[geom_id].copy()
            transform = np.eye(4)
            transform[:3, :3] = rot.reshape(3, 3)
            transform[:3, 3] = m.geom_pos[geom_id]
            placed.apply_transform(transform)
            if flat and int(m.geom_type[geom_id]) in _FLAT_TYPES:
                placed.unmerge_vertices()
            parts.append(placed)
        return parts

    def _add_vertex_coloured(
        self,
        name: str,
        body_id: int,
        geom_ids: list[int],
        meshes: dict[int, trimesh.Trimesh],
        side: str,
        *,
        unlit: bool = False,
    ) -> None:
        """One opaque mesh for ``geom_ids`` of any colours, the colours on its vertices (unlit:
        see :func:`vertex_coloured_glb`)."""
        parts = self._placed(geom_ids, meshes, flat=True)
        colours = np.concatenate(
            [
                np.tile(geom_rgba(self.model, g)[:3], (len(part.vertices), 1))
                for g, part in zip(geom_ids, parts, strict=True)
            ]
        )
        mesh = trimesh.util.concatenate(parts)
        handle = self.server.scene.add_glb(
            name,
            vertex_coloured_glb(mesh, colours, double_sided=side == "double", unlit=unlit),
            cast_shadow=False,
            receive_shadow=False,
        )
        self._register(handle, name, body_id, geom_ids)

    def _register(
        self,
        handle: viser.MeshHandle | viser.GlbHandle,
        name: str,
        body_id: int,
        geom_ids: list[int],
    ) -> None:
        """Record the node drawing ``geom_ids``."""
        m = self.model
        for geom_id in geom_ids:
            self.geom_nodes[geom_id] = handle
            self.geoms[geom_id] = GeomNode(
                geom_id=geom_id,
                body_id=body_id,
                name=name,
                type_name=_GEOM_TYPE_NAMES[int(m.geom_type[geom_id])],
                rgba=geom_rgba(m, geom_id),
            )

    # -- per frame ---------------------------------------------------------------------------

    @property
    def node_count(self) -> int:
        """Scene nodes this view added: root frame, body frames and geom meshes."""
        return 1 + len(self.body_nodes) + len(self.mesh_handles)

    @property
    def mesh_handles(self) -> list[viser.MeshHandle | viser.GlbHandle]:
        """The mesh nodes, each once (merged geoms share one)."""
        return list({id(h): h for h in self.geom_nodes.values()}.values())

    def body_node(self, body: int | str) -> viser.FrameHandle:
        """The frame handle of a body, by id or name (``KeyError`` if it has no visual geoms)."""
        body_id = self.model.body(body).id if isinstance(body, str) else int(body)
        return self.body_nodes[body_id]

    def update(self, data: mujoco.MjData) -> int:
        """Set every moving body's frame to ``data.xpos``/``data.xquat``, as one atomic update.

        ``data`` must hold current kinematics (after ``mj_step``, ``mj_forward`` or
        ``mj_kinematics``). Only bodies that moved by more than :attr:`tolerance` since their
        pose was last sent are touched, so a scene at rest costs a few microseconds.

        Returns:
            The number of bodies whose pose was sent.
        """
        if not self._moving_handles:
            return 0
        xpos = data.xpos[self._moving_index]
        xquat = data.xquat[self._moving_index]
        pos_changed = np.abs(xpos - self._sent_xpos).max(axis=1) > self.tolerance
        quat_changed = np.abs(xquat - self._sent_xquat).max(axis=1) > self.tolerance
        changed = np.flatnonzero(pos_changed | quat_changed)
        if changed.size == 0:
            return 0
        with self.server.atomic():
            for i in changed:
                handle = self._moving_handles[i]
                if pos_changed[i]:
                    handle.position = xpos[i]
                if quat_changed[i]:
                    handle.wxyz = xquat[i]
        self._sent_xpos[pos_changed] = xpos[pos_changed]
        self._sent_xquat[quat_changed] = xquat[quat_changed]
        return int(changed.size)

    def set_visible(self, visible: bool) -> None:
        """Show or hide the whole model."""
        self.root_node.visible = visible

    def remove(self) -> None:
        """Remove every node this view added from the scene."""
        with self.server.atomic():
            for handle in self.mesh_handles:
                handle.remove()
            for handle in self.body_nodes.values():
                handle.remove()
            self.root_node.remove()
        self.geom_nodes.clear()
        self.body_nodes.clear()
        self.geoms.clear()
        self._moving_handles = []
        self._moving_index = np.zeros(0, dtype=np.intp)
        self._sent_xpos = np.zeros((0, 3))
        self._sent_xquat = np.zeros((0, 4))
