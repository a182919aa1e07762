"""Generate the arm's visual meshes (``models/arm/assets/``): one per body and colour class.

Each link of ``models/arm/arm.xml`` shows its visual boxes and cylinders of one colour class
(``visual``, ``visual_dark``) as one mesh in the link's frame, the union of the primitives it
used to show one by one (:data:`ARM_VISUAL_PARTS`, the same sizes and placements), so the arm
looks as before with 8 geoms fewer for MuJoCo to pose and bound each step (see
:mod:`hapto_sim.assets.insulator_mesh`, whose merging this reuses). The links' single visual
primitives (the joint housings, the yellow stick) stay primitives.

Run ``python -m hapto_sim.assets.arm_mesh [out_dir]`` to regenerate; the output is byte-for-byte
deterministic.
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from hapto_sim.assets.insulator_mesh import Part, generator_cli, merge_parts, write_stls

#: Default output folder, relative to the repository root.
DEFAULT_OUT_DIR = Path(__file__).resolve().parents[2] / "models" / "arm" / "assets"

_HEADER = b"hapto_sim arm mesh"
_UP = (1.0, 0.0, 0.0, 0.0)
_ALONG_X = (0.7071068, 0.0, 0.7071068, 0.0)  # local +z -> +x

#: Visual parts of each merged mesh, in arm.xml's link frames [m].
ARM_VISUAL_PARTS: dict[str, tuple[Part, ...]] = {
    # pedestal: foot plate and column (visual_dark)
    "base_dark": (
        ("cylinder", (0.25, 0.02), (0.0, 0.0, 0.02), _UP),
        ("cylinder", (0.12, 0.28), (0.0, 0.0, 0.30), _UP),
    ),
    # turret: slewing ring and housing (visual)
    "turret": (
        ("cylinder", (0.17, 0.05), (0.0, 0.0, 0.05), _UP),
        ("box", (0.2, 0.15, 0.2), (0.05, 0.0, 0.25), _UP),
    ),
    # upper arm: beam and the two cylinder lugs (visual)
    "upper_arm": (
        ("box", (0.4, 0.06, 0.07), (0.45, 0.0, 0.0), _UP),
        ("box", (0.06, 0.06, 0.06), (0.6, 0.0, -0.09), _UP),
        ("box", (0.06, 0.06, 0.06), (0.15, 0.0, -0.09), _UP),
    ),
    # forearm: beam and the two cylinder lugs (visual)
    "forearm": (
        ("box", (0.36, 0.05, 0.06), (0.4, 0.0, 0.0), _UP),
        ("box", (0.05, 0.05, 0.04), (0.2, 0.0, 0.09), _UP),
        ("box", (0.05, 0.05, 0.04), (0.2, 0.0, -0.03), _UP),
    ),
    # wrist pitch: housing and the cylinder's lever, 45 deg down (visual)
    "wrist_pitch": (
        ("box", (0.07, 0.07, 0.07), (0.05, 0.0, 0.0), _UP),
        ("box", (0.03, 0.04, 0.06), (-0.09, 0.0, -0.07), (0.9239557, 0.0, 0.3824995, 0.0)),
    ),
    # hot stick: flange clamp and universal head (visual_dark)
    "hotstick_dark": (
        ("cylinder", (0.045, 0.04), (0.04, 0.0, 0.0), _ALONG_X),
        ("cylinder", (0.036, 0.02), (1.18, 0.0, 0.0), _ALONG_X),
    ),
}


def visual_meshes() -> dict[str, trimesh.Trimesh]:
    """The arm's merged visual meshes, keyed by file stem."""
    return {stem: merge_parts(placed, {}) for stem, placed in ARM_VISUAL_PARTS.items()}


def generate(out_dir: str | Path = DEFAULT_OUT_DIR) -> list[Path]:
    """Write every mesh as binary STL into ``out_dir`` (created if missing); the paths, sorted."""
    return write_stls(visual_meshes(), out_dir, _HEADER)


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m hapto_sim.assets.arm_mesh [out_dir]``."""
    return generator_cli(argv, __doc__ or "", DEFAULT_OUT_DIR, generate)


if __name__ == "__main__":
    raise SystemExit(main())
