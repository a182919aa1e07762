"""Cost of the virtual fixtures' 1 kHz query (``FixtureSet.force_at``), in thread CPU time.

    python benchmarks/fixtures.py [--json] [--core N] [--queries 3000] [--coal]

* ``mesh_far_us``: one forbidden mesh region of ~5 000 faces (an icosphere, r = 5 cm), the
  point 20 cm away (outside its bounding box: the broad phase answers);
* ``mesh_near_us``: the same mesh, points inside its bounding box, within ±1 cm of the surface
  (the mesh's nearest-point query, compiled or coal's, and the pseudo-normal inside test run
  every query; ``mesh_query`` says which);
* ``insulator_near_us``: the concave insulator shell (1 152 faces), points near its surface;
* ``primitives_16_us``: 16 primitive forbidden regions (spheres, capsules, boxes; 2–3.5 cm)
  spread over a 0.16 × 0.12 × 0.12 m master workspace, the point moving through it (on average
  about 0.6 of the regions' boxes hold the point, ``primitives_near_per_query``): the whole
  set's query.

Targets: mesh_far_us <= 5, mesh_near_us <= 20 (up to 5 000 faces), primitives_16_us <= 10.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh
from _common import add_common_args, emit, pin_core

from hapto_sim.assets.insulator_mesh import meshes
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    FixtureSet,
    ForbiddenRegionFixture,
    MeshRegion,
    SphereRegion,
)


def per_query(fs: FixtureSet, points: np.ndarray, velocity: np.ndarray) -> float:
    """Mean thread CPU time of ``fs.force_at`` over ``points`` [µs], best of 3 (the rows are
    made into arrays beforehand: the loop's stylus position is one already)."""
    rows = list(points)
    best = float("inf")
    for _ in range(3):
        t0 = time.thread_time()
        for p in rows:
            fs.force_at(p, velocity)
        best = min(best, time.thread_time() - t0)
    return 1e6 * best / len(rows)


def near_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points within ±1 cm (per axis) of the surface, as a plain ``ndarray`` (the loop's
    stylus position is one; trimesh's ``TrackedArray`` rows would add its hashing hooks)."""
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=1)
    return np.array(pts + rng.uniform(-0.01, 0.01, size=pts.shape), dtype=np.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--queries", type=int, default=3000)
    parser.add_argument(
        "--coal", action="store_true", help="mesh regions on coal's query, not the compiled one"
    )
    args = parser.parse_args()
    core = pin_core(args.core)
    rng = np.random.default_rng(0)
    v = np.array([0.01, 0.0, 0.0])
    n = args.queries

    ico = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5 120 faces
    options = {"compiled": False} if args.coal else {}
    ico_region = MeshRegion(ico, **options)
    mesh_set = FixtureSet([ForbiddenRegionFixture(ico_region)])
    far = np.array([0.2, 0.0, 0.0]) + rng.uniform(-0.01, 0.01, size=(n, 3))
    near = near_surface(ico, n, rng)
    shell = meshes()["insulator_shell"]
    shell_set = FixtureSet([ForbiddenRegionFixture(MeshRegion(shell, **options))])
    shell_near = near_surface(shell, n, rng)

    lo, hi = np.array([-0.08, -0.06, -0.06]), np.array([0.08, 0.06, 0.06])
    prims = []
    for k in range(16):
        c = rng.uniform(lo, hi)
        size = rng.uniform(0.02, 0.035)
        if k % 3 == 0:
            prims.append(SphereRegion(c, size))
        elif k % 3 == 1:
            prims.append(CapsuleRegion(c, c + rng.uniform(-0.03, 0.03, 3), 0.5 * size))
        else:
            prims.append(BoxRegion(c, (size, 0.6 * size, 0.8 * size)))
    prim_set = FixtureSet([ForbiddenRegionFixture(r) for r in prims])
    path = rng.uniform(lo, hi, size=(n, 3))
    near_share = float(
        np.mean(
            [
                sum(bool(np.all(p >= r.bounds()[0]) and np.all(p <= r.bounds()[1])) for r in prims)
                for p in path
            ]
        )
    )
    emit(
        {
            "mesh_far_us": round(per_query(mesh_set, far, v), 2),
            "mesh_near_us": round(per_query(mesh_set, near, v), 2),
            "mesh_faces": len(ico.faces),
            "insulator_near_us": round(per_query(shell_set, shell_near, v), 2),
            "insulator_faces": len(shell.faces),
            "primitives_16_us": round(per_query(prim_set, path, v), 2),
            "primitives_near_per_query": round(near_share, 2),
            "mesh_query": "compiled" if getattr(ico_region, "compiled", False) else "coal",
            "core": core,
            "clock": "thread_time",
            "targets": {"mesh_far_us": 5, "mesh_near_us": 20, "primitives_16_us": 10},
        },
        args.json,
    )


if __name__ == "__main__":
    main()
