"""Triangle meshes for ``mesh`` forbidden regions: from a model geom, or from a mesh file."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

from hapto_sim.exceptions import InvalidInput

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb")
"""Mesh file formats a ``file`` region may use."""
MAX_MESH_BYTES = 32 * 1024 * 1024
"""Largest mesh file read [bytes]."""
MAX_MESH_FACES = 200_000
"""Most triangles in a mesh region."""


def load_mesh_file(path: Path) -> Any:
    """The triangle mesh in ``path`` (a regular .stl/.obj/.ply/.off/.glb file) as a Trimesh.

    Raises:
        InvalidInput: If the file is not a regular file, too large, of another format, or holds
            no triangles (text, an image, a truncated file, ...).
    """
    import trimesh

    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InvalidInput(f"expected a mesh file ({', '.join(MESH_SUFFIXES)}), got {path.name!r}")
    try:
        st = os.stat(path)
    except OSError as exc:
        raise InvalidInput(f"cannot read mesh file {path.name!r} ({exc.strerror})") from exc
    if not stat.S_ISREG(st.st_mode):
        raise InvalidInput(f"mesh file {path.name!r} is not a regular file")
    if st.st_size > MAX_MESH_BYTES:
        raise InvalidInput(
            f"mesh file {path.name!r} is {st.st_size} bytes (at most {MAX_MESH_BYTES})"
        )
    try:
        mesh = trimesh.load(path, force="mesh", file_type=suffix[1:])
    except Exception as exc:  # trimesh raises anything from a malformed file
        raise InvalidInput(f"{path.name!r} is not a readable {suffix[1:]} mesh") from exc
    faces = getattr(mesh, "faces", None)
    vertices = getattr(mesh, "vertices", None)
    if faces is None or vertices is None or len(faces) == 0:
        raise InvalidInput(f"{path.name!r} holds no triangles")
    if len(faces) > MAX_MESH_FACES:
        raise InvalidInput(f"{path.name!r} has {len(faces)} triangles (at most {MAX_MESH_FACES})")
    if not np.all(np.isfinite(np.asarray(vertices, dtype=np.float64))):
        raise InvalidInput(f"{path.name!r} has non-finite vertices")
    return mesh


def geom_trimesh(model: Any, data: Any, geom: str) -> Any:
    """World-frame triangle mesh of a model geom, for a ``mesh`` forbidden region.

    Mesh geoms give their (compiled) mesh, or its convex hull if it is not watertight (MuJoCo
    collides with the hull anyway); boxes, spheres, capsules, cylinders and ellipsoids are
    tessellated with ``trimesh.creation``.

    Args:
        model: ``mujoco.MjModel``.
        data: ``mujoco.MjData`` with current ``geom_xpos`` / ``geom_xmat`` (after mj_forward).
        geom: Geom name.

    Raises:
        InvalidInput: If there is no such geom or its type has no closed surface (plane, ...).
    """
    import mujoco
    import trimesh

    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if gid < 0:
        raise InvalidInput(f"no geom named {geom!r} in the model")
    gtype = int(model.geom_type[gid])
    size = np.asarray(model.geom_size[gid], dtype=np.float64)
    g = mujoco.mjtGeom
    if gtype == int(g.mjGEOM_MESH):
        mid = int(model.geom_dataid[gid])
        va, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        local = trimesh.Trimesh(
            vertices=np.array(model.mesh_vert[va : va + nv], dtype=np.float64),
            faces=np.array(model.mesh_face[fa : fa + nf]),
            process=True,
        )
        if not local.is_watertight:
            local = local.convex_hull
    elif gtype == int(g.mjGEOM_BOX):
        local = trimesh.creation.box(extents=2.0 * size)
    elif gtype == int(g.mjGEOM_SPHERE):
        local = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif gtype == int(g.mjGEOM_CAPSULE):
        local = trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 8])
    elif gtype == int(g.mjGEOM_CYLINDER):
        local = trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    elif gtype == int(g.mjGEOM_ELLIPSOID):
        local = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        local.vertices = np.asarray(local.vertices) * size
    else:
        raise InvalidInput(f"geom {geom!r} has no closed surface for a mesh region")
    rot = np.asarray(data.geom_xmat[gid], dtype=np.float64).reshape(3, 3)
    pos = np.asarray(data.geom_xpos[gid], dtype=np.float64)
    vertices = np.asarray(local.vertices) @ rot.T + pos
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(local.faces), process=False)
