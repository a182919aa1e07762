"""Generate the visual meshes of the live-line scene (``models/liveline/assets/``).

The meshes are revolved profiles (``trimesh.creation.revolve``) of an ANSI C29.2 class 52-3
cap-and-pin (bell) suspension insulator: 254 mm (10 in) porcelain disc, 146 mm (5 3/4 in)
coupling spacing, 16 mm ball-and-socket coupling. They are *visual only*; collisions use
primitives in ``models/liveline/liveline.xml``.

Frames (all lengths in [m]):
    Insulator parts (``insulator_cap``, ``insulator_shell``, ``insulator_pin``): the symmetry
    axis is +z and the origin is the centre of the ball of the unit *above*, seated in this
    unit's socket. This unit's own ball centre is at ``z = -SPACING``.
    ``cotter_eye``: a torus in the xy plane centred at the origin.
    ``hex_nut``: a hexagonal prism with its axis along +x, centred at the origin, with corners
    at 30, 90, ... 330 deg in the yz plane, measured from +y towards +z (flats' normals at
    0, 60, ... deg: two flats face +-y).

Per-body visual meshes (:func:`visual_meshes`): each moving or static body of ``liveline.xml``
shows one mesh per material, the union of its visual parts (the insulator units, the pole and
crossarm, the key, the clamp and conductor, the nut and its crank), in that body's frame. Every
visual geom costs MuJoCo its pose each step and a term in the broad phase's bounding box of its
body, though it never collides: 21 fewer geoms make the work scene's ``mj_step`` ~4 % cheaper.
The parts are those of the primitives and meshes the scene used to show one by one
(:data:`VISUAL_PARTS`), so the scene looks as before.

Run ``python -m hapto_sim.assets.insulator_mesh [out_dir]`` to regenerate. The output is
byte-for-byte deterministic (binary STL, fixed header, fixed tessellation).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh

#: Coupling spacing of a 52-3 bell [m] (5 3/4 in).
SPACING: float = 0.146
#: Disc (shed) radius [m] (254 mm diameter).
DISC_RADIUS: float = 0.127
#: Coupling ball radius [m] and pin (neck) radius [m].
BALL_RADIUS: float = 0.017
PIN_RADIUS: float = 0.008
#: Hex nut: M16, 24 mm across flats, 13 mm thick [m].
NUT_ACROSS_FLATS: float = 0.024
NUT_THICKNESS: float = 0.013
#: Cotter-pin eye: ring radius to the wire centre and wire radius [m].
EYE_RADIUS: float = 0.017
EYE_WIRE_RADIUS: float = 0.003

#: Tessellation of the revolved profiles (sections per revolution).
SECTIONS: int = 48

#: Fixed 80-byte binary-STL header, so that output does not depend on the trimesh version.
_STL_HEADER = b"hapto_sim liveline mesh".ljust(80, b" ")

#: Default output folder, relative to the repository root.
DEFAULT_OUT_DIR = Path(__file__).resolve().parents[2] / "models" / "liveline" / "assets"


def _arc(center: tuple[float, float], radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """Points of a circular arc in the (r, z) plane; angles in [rad], from +r towards +z."""
    t = np.linspace(a0, a1, n)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def cap_profile() -> np.ndarray:
    """(r, z) profile [m] of the malleable-iron cap (socket housing, collar and flange)."""
    return np.array(
        [
            [0.0, -0.085],
            [0.056, -0.085],
            [0.056, -0.076],
            [0.034, -0.070],
            [0.032, -0.012],
            [0.052, -0.010],
            [0.052, 0.005],
            [0.028, 0.006],
            [0.028, 0.024],
            [0.024, 0.026],
            [0.0, 0.026],
        ]
    )


def shell_profile() -> np.ndarray:
    """(r, z) profile [m] of the porcelain shell: shed with two under-ribs."""
    return np.array(
        [
            [0.0, -0.100],
            [0.045, -0.100],
            [0.058, -0.104],
            [0.060, -0.114],
            [0.066, -0.114],
            [0.068, -0.104],
            [0.093, -0.104],
            [0.095, -0.113],
            [0.101, -0.113],
            [0.103, -0.104],
            [DISC_RADIUS, -0.106],
            [DISC_RADIUS, -0.100],
            [0.056, -0.084],
            [0.0, -0.084],
        ]
    )


def pin_profile() -> np.ndarray:
    """(r, z) profile [m] of the steel pin and its coupling ball (centre at z = -SPACING)."""
    zc = -SPACING
    top_angle = float(np.arcsin(PIN_RADIUS / BALL_RADIUS))  # angle from +z of the neck
    ball = _arc((0.0, zc), BALL_RADIUS, -np.pi / 2, np.pi / 2 - top_angle, 17)
    ball[0, 0] = 0.0  # exactly on the axis
    return np.vstack([ball, [[PIN_RADIUS, -0.090], [0.0, -0.090]]])


def _revolve(profile: np.ndarray) -> trimesh.Trimesh:
    """Revolve a counter-clockwise (r, z) profile about +z into a closed mesh."""
    mesh = trimesh.creation.revolve(profile, sections=SECTIONS)
    mesh.merge_vertices()
    return mesh


def hex_nut() -> trimesh.Trimesh:
    """Hexagonal prism [m], axis +x, corners at 30, 90, ... deg in the yz plane."""
    circumradius = NUT_ACROSS_FLATS / np.sqrt(3.0)
    mesh = trimesh.creation.cylinder(circumradius, NUT_THICKNESS, sections=6)
    # Corners of trimesh's prism start at angle 0 in xy. Rotate +120 deg about z, then map
    # z -> x (rotation +90 deg about y): a corner at angle phi in xy lands at phi - 90 deg in
    # the yz plane (measured from +y towards +z), so corners end at 30, 90, ... deg.
    rot = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]) @ (
        trimesh.transformations.rotation_matrix(2 * np.pi / 3, [0, 0, 1])
    )
    mesh.apply_transform(rot)
    return mesh


def cotter_eye() -> trimesh.Trimesh:
    """Torus [m] in the xy plane: the eye of a cotter key."""
    return trimesh.creation.torus(EYE_RADIUS, EYE_WIRE_RADIUS, major_sections=32, minor_sections=12)


def meshes() -> dict[str, trimesh.Trimesh]:
    """The scene's parts (one insulator unit, the nut, the key's eye), keyed by file stem."""
    return {
        "insulator_cap": _revolve(cap_profile()),
        "insulator_shell": _revolve(shell_profile()),
        "insulator_pin": _revolve(pin_profile()),
        "hex_nut": hex_nut(),
        "cotter_eye": cotter_eye(),
    }


#: A visual part: a primitive (``box`` half sizes, ``cylinder`` radius and half length,
#: ``capsule`` radius and half length between the cap centres) or one of :func:`meshes` (no
#: sizes), placed at ``pos`` [m] with the unit quaternion ``quat`` (w, x, y, z) in its body's
#: frame; the primitives' axis is their local +z, as in MJCF.
Part = tuple[str, tuple[float, ...], tuple[float, float, float], tuple[float, float, float, float]]

_UP: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
_ALONG_X = (0.7071068, 0.0, 0.7071068, 0.0)  # local +z -> +x
_ALONG_Y = (0.7071068, -0.7071068, 0.0, 0.0)  # local +z -> +y

#: Visual parts of each merged mesh (liveline.xml's body frames).
VISUAL_PARTS: dict[str, tuple[Part, ...]] = {
    # liveline (static): wood pole 0.9 m behind the string and the crossarm at 1.95 m
    "pole_wood": (
        ("cylinder", (0.15, 1.175), (0.9, 0.0, 1.175), _UP),
        ("box", (0.6, 0.05, 0.05), (0.45, 0.0, 1.95), _UP),
    ),
    # liveline (static): the ball-eye fitting under the crossarm, its ball the upper coupling's
    "crossarm_fitting_steel": (
        ("box", (0.03, 0.03, 0.005), (0.0, 0.0, 1.895), _UP),
        ("capsule", (0.009, 0.017), (0.0, 0.0, 1.873), _UP),
        ("insulator_pin", (), (0.0, 0.0, 1.946), _UP),
    ),
    # string: three units, 146 mm apart
    "string_steel": tuple(
        (part, (), (0.0, 0.0, -SPACING * k), _UP)
        for k in range(3)
        for part in ("insulator_cap", "insulator_pin")
    ),
    "string_porcelain": tuple(
        ("insulator_shell", (), (0.0, 0.0, -SPACING * k), _UP) for k in range(3)
    ),
    # upper_pin, lower_pin: shank and eye of a cotter key
    "cotter_key_zinc": (
        ("capsule", (0.003, 0.04), (-0.01, 0.0, 0.0), _ALONG_X),
        ("cotter_eye", (), (-0.067, 0.0, 0.0), _UP),
    ),
    # yoke: socket-eye (head, collar, housing), tongue and bracket plate; clamp and conductor;
    # the nut's bolt and its head
    "yoke_steel": (
        ("cylinder", (0.028, 0.0105), (0.0, 0.0, 0.0155), _UP),
        ("cylinder", (0.052, 0.0075), (0.0, 0.0, -0.0025), _UP),
        ("cylinder", (0.032, 0.030), (0.0, 0.0, -0.040), _UP),
        ("box", (0.008, 0.025, 0.0325), (0.0, 0.0, -0.1075), _UP),
        ("box", (0.0435, 0.022, 0.005), (-0.0785, 0.0, -0.142), _UP),
    ),
    "yoke_aluminium": (
        ("box", (0.035, 0.07, 0.03), (0.0, 0.0, -0.17), _UP),
        ("capsule", (0.0125, 2.0), (0.0, 0.0, -0.17), _ALONG_Y),
    ),
    "yoke_zinc": (
        ("cylinder", (0.008, 0.026), (-0.10, 0.0, -0.126), _UP),
        ("cylinder", (0.012, 0.004), (-0.10, 0.0, -0.151), _UP),
    ),
    # nut: the hexagon and the crank's handle pin; the box-end ring, bar and boss
    "nut_zinc": (
        ("hex_nut", (), (0.0, 0.0, 0.0), (0.7071068, 0.0, -0.7071068, 0.0)),
        ("capsule", (0.006, 0.0145), (-0.06, 0.0, 0.019), _UP),
    ),
    "nut_steel": (
        ("cylinder", (0.018, 0.004), (0.0, 0.0, 0.0025), _UP),
        ("box", (0.03, 0.006, 0.004), (-0.03, 0.0, 0.0025), _UP),
        ("cylinder", (0.009, 0.004), (-0.06, 0.0, 0.0025), _UP),
    ),
}


def part_mesh(
    kind: str, size: tuple[float, ...], parts: dict[str, trimesh.Trimesh]
) -> trimesh.Trimesh:
    """One :data:`Part`'s mesh [m] in its own frame (``parts``: :func:`meshes`)."""
    if kind == "box":
        return trimesh.creation.box(extents=2.0 * np.asarray(size))
    if kind == "cylinder":
        return trimesh.creation.cylinder(size[0], 2.0 * size[1], sections=SECTIONS)
    if kind == "capsule":
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[32, 16])
    return parts[kind].copy()


def merge_parts(placed: Sequence[Part], parts: dict[str, trimesh.Trimesh]) -> trimesh.Trimesh:
    """The union of ``placed`` parts as one mesh, in their body's frame."""
    pieces = []
    for kind, size, pos, quat in placed:
        mesh = part_mesh(kind, size, parts)
        transform = trimesh.transformations.quaternion_matrix(quat)
        transform[:3, 3] = pos
        mesh.apply_transform(transform)
        pieces.append(mesh)
    return trimesh.util.concatenate(pieces)


def visual_meshes() -> dict[str, trimesh.Trimesh]:
    """One mesh per body and material of ``liveline.xml``, keyed by file stem (the union of
    :data:`VISUAL_PARTS`, in the body's frame)."""
    parts = meshes()
    return {stem: merge_parts(placed, parts) for stem, placed in VISUAL_PARTS.items()}


def stl_bytes(mesh: trimesh.Trimesh, header: bytes = _STL_HEADER) -> bytes:
    """Binary STL with a fixed 80-byte ``header``; vertices rounded to 1e-9 m so the bytes are
    stable."""
    tris = np.round(np.asarray(mesh.triangles, dtype=np.float64), 9).astype("<f4")
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    normals = np.round(normals, 7).astype("<f4")
    record = np.zeros(len(tris), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"] = normals
    record["v"] = tris
    return header.ljust(80, b" ")[:80] + np.uint32(len(tris)).tobytes() + record.tobytes()


def generate(out_dir: str | Path = DEFAULT_OUT_DIR) -> list[Path]:
    """Write every mesh as binary STL into ``out_dir``.

    Args:
        out_dir: Output folder (created if missing).

    Returns:
        The written paths, sorted by name.
    """
    return write_stls({**meshes(), **visual_meshes()}, out_dir)


def write_stls(
    named: dict[str, trimesh.Trimesh], out_dir: str | Path, header: bytes = _STL_HEADER
) -> list[Path]:
    """Write each mesh as ``<stem>.stl`` (:func:`stl_bytes`) into ``out_dir`` (created if
    missing); the paths, sorted by name."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, mesh in sorted(named.items()):
        path = out / f"{stem}.stl"
        path.write_bytes(stl_bytes(mesh, header))
        written.append(path)
    return written


def generator_cli(
    argv: list[str] | None, doc: str, default_out: Path, write: Callable[[Path], list[Path]]
) -> int:
    """The generators' command line: ``[out_dir]`` (default ``default_out``), then the written
    paths, one a line."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", default=str(default_out), help="output folder")
    args = parser.parse_args(argv)
    for path in write(Path(args.out_dir)):
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m hapto_sim.assets.insulator_mesh [out_dir]``."""
    return generator_cli(argv, __doc__ or "", DEFAULT_OUT_DIR, generate)


if __name__ == "__main__":
    raise SystemExit(main())
