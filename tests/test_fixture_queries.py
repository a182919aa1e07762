"""The 1 kHz fixture query (``FixtureSet.force_at``) against its references.

* the mesh region's signed distance, direction and inside test against a brute force: every
  triangle's closest point (``trimesh.triangles.closest_point``) and the generalised winding
  number, on points near, inside and at the edges and corners of concave meshes, for both of
  its queries (the compiled tree and coal's);
* ``Fixture.force_violated`` (the per-fixture query) against ``Fixture.evaluate``, bit for bit;
* the broad phase's box index against the plain comparisons, faces and NaN included.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from hapto_sim.master import quaternion_to_matrix
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    FixtureMode,
    FixtureSet,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    MeshRegion,
    SphereRegion,
    SpringParams,
    mesh_region,
)
from hapto_sim.virtual_fixtures.fixture_set import _BoxIndex

COMPILED = pytest.param(
    True,
    id="compiled",
    marks=pytest.mark.skipif(
        mesh_region.compiled_query()[0] is None,
        reason=f"_mesh_query not built: {mesh_region.compiled_query()[1]}",
    ),
)

SPRING = SpringParams(stiffness=600.0, tolerance=0.0, damping=0.5, max_force=2.0)


def _meshes() -> dict[str, trimesh.Trimesh]:
    from hapto_sim.assets.insulator_mesh import meshes

    out = {name: meshes()[name] for name in ("insulator_shell", "insulator_cap", "cotter_eye")}
    out["icosphere"] = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    return out


def _probe_points(mesh: trimesh.Trimesh, rng: np.random.Generator) -> np.ndarray:
    """Points within ±1 cm and ±0.2 mm of the surface, and 0.2–20 mm in random directions
    from the sharpest edges (their midpoints and end points), where the nearest feature is an
    edge or a corner and the direction to it need not be on its faces' side: the pseudo-normal
    cases, which a face-normal test gets wrong."""
    surf, _ = trimesh.sample.sample_surface(mesh, 120, seed=5)
    sharp = np.argsort(mesh.face_adjacency_angles)[-60:]
    ends = mesh.vertices[mesh.face_adjacency_edges[sharp]]
    anchors = np.vstack([ends.mean(axis=1), ends[:, 0], ends[:, 1]])
    rays = rng.normal(size=anchors.shape)
    rays *= rng.uniform(2e-4, 2e-2, size=(len(rays), 1)) / np.linalg.norm(rays, axis=1)[:, None]
    return np.vstack(
        [
            surf[:60] + rng.uniform(-0.01, 0.01, size=(60, 3)),
            surf[60:] + rng.normal(scale=2e-4, size=(60, 3)),
            anchors + rays,
        ]
    )


@pytest.mark.parametrize("compiled", [COMPILED, pytest.param(False, id="coal")])
@pytest.mark.parametrize("name", ["insulator_shell", "insulator_cap", "cotter_eye", "icosphere"])
def test_mesh_query_matches_brute_force(name: str, compiled: bool) -> None:
    mesh = _meshes()[name]
    region = MeshRegion(mesh, compiled=compiled)
    assert region.compiled == compiled
    tri = np.asarray(mesh.triangles)
    fs = FixtureSet([ForbiddenRegionFixture(region, SPRING)])
    rng = np.random.default_rng(21)
    features = 0
    for p in _probe_points(mesh, rng):
        closest = trimesh.triangles.closest_point(tri, np.broadcast_to(p, (len(tri), 3)))
        dist = np.linalg.norm(closest - p, axis=1)
        k = int(np.argmin(dist))
        d_ref, s_ref = float(dist[k]), closest[k]
        inside_ref = region.winding_number(p) > 0.5
        phi, nx, ny, nz = region.surface_values(p)
        assert abs(abs(phi) - d_ref) <= 1e-12, (name, p)
        assert (phi < 0.0) == inside_ref, (name, p)
        assert region.inside(p) == inside_ref
        n = np.array([nx, ny, nz])
        # n is the unit direction from the nearest point out of the region.
        outward = (p - s_ref) / d_ref * (-1.0 if inside_ref else 1.0)
        np.testing.assert_allclose(n, outward, atol=1e-6)
        target, phi2, n2 = region.surface(p)
        assert phi2 == phi and n2.tolist() == [nx, ny, nz]
        assert abs(float(np.linalg.norm(target - p)) - d_ref) <= 1e-12
        # The spring force: k·depth along n inside, nothing outside.
        force, violated = fs.force_at(p, None)
        assert violated == inside_ref
        expected = SPRING.magnitude(d_ref) * outward if inside_ref else np.zeros(3)
        np.testing.assert_allclose(force, expected, atol=1e-9)
        bary = trimesh.triangles.points_to_barycentric(tri[k : k + 1], s_ref[None, :])[0]
        features += bool(np.any(bary < 1e-7))
    assert features >= 15  # the edge and corner cases were exercised


@pytest.mark.parametrize("compiled", [COMPILED])
def test_compiled_mesh_query_is_coal_s(compiled: bool) -> None:
    """The compiled tree against coal's query on 4 000 points around the insulator shell and
    a moved copy of it (``transformed`` keeps the choice): the same nearest points and
    distances to 1e-12, the same side; a point the tree refuses (NaN) gets coal's answer."""
    from hapto_sim.assets.insulator_mesh import meshes
    from hapto_sim.master import WorkspaceMapping

    shell = meshes()["insulator_shell"]
    mapping = WorkspaceMapping(scale=2.0, rotation=(0.9, 0.1, 0.3, -0.2), offset=(0.1, 0.0, 0.4))
    fast, ref = MeshRegion(shell), MeshRegion(shell, compiled=False)
    pairs = [(fast, ref), (fast.transformed(mapping), ref.transformed(mapping))]
    assert pairs[1][0].compiled and not pairs[1][1].compiled
    rng = np.random.default_rng(2)
    for a, b in pairs:
        lo, hi = a.bounds()
        pts = rng.uniform(lo - 0.02, hi + 0.02, size=(2000, 3))
        for p in pts:
            got, want = a._signed(p), b._signed(p)
            assert abs(got[0] - want[0]) <= 1e-12
            assert (got[0] < 0.0) == (want[0] < 0.0)
            np.testing.assert_allclose(got[4:7], want[4:7], atol=1e-12)
    nan = np.array([math.nan, 0.0, 0.0])
    np.testing.assert_array_equal(fast._compiled_signed(nan), fast._coal_signed(nan))


def _regions() -> list[object]:
    rot = quaternion_to_matrix((9, 1, 3, 2))
    return [
        SphereRegion((0.01, -0.02, 0.03), 0.02),
        CapsuleRegion((0.0, 0.0, 0.0), (0.03, -0.02, 0.01), 0.01),
        CapsuleRegion((0.01, 0.0, 0.0), (0.01, 0.0, 0.0), 0.01),  # degenerate: a ball
        BoxRegion((0.01, 0.0, 0.0), (0.02, 0.01, 0.005), rot),
        MeshRegion(trimesh.creation.icosphere(2, 0.02).apply_translation((0.0, 0.01, 0.0))),
    ]


def _reference_force(
    f: ForbiddenRegionFixture, p: np.ndarray, velocity: object
) -> tuple[list[float], bool]:
    """Fig. 4.2's spring from ``Region.surface`` in numpy (the earlier ``evaluate``)."""
    _, phi, normal = f.region.surface(p)
    depth = -phi
    if depth - f.spring.tolerance <= 0.0:
        return [0.0, 0.0, 0.0], False
    if f.mode != FixtureMode.IMPEDANCE:
        return [0.0, 0.0, 0.0], True
    rate = 0.0 if velocity is None else -float(normal @ np.asarray(velocity, dtype=np.float64))
    return (f.spring.magnitude(depth, rate) * normal).tolist(), True


@pytest.mark.parametrize("mode", [FixtureMode.IMPEDANCE, FixtureMode.ADMITTANCE])
def test_force_violated_is_evaluate_bit_for_bit(mode: FixtureMode) -> None:
    """Both of a forbidden region's force queries against the numpy reference, bit for bit
    (the sign of a zero aside, which the set's sum from +0.0 loses), and a guidance fixture's
    ``force_violated`` against its ``evaluate``."""
    rng = np.random.default_rng(8)
    spring = SpringParams(stiffness=700.0, tolerance=0.001, damping=0.7, max_force=2.5)
    regions = [ForbiddenRegionFixture(r, spring, mode) for r in _regions()]  # type: ignore[arg-type]
    guide = GuidanceFixture(LinePath((-0.03, 0.0, 0.0), (0.03, 0.01, 0.0)), mode=mode)
    hits = 0
    for _ in range(400):
        p = rng.uniform(-0.04, 0.05, 3)
        for velocity in (None, rng.normal(scale=0.2, size=3), [0.1, -0.2, 0.05]):
            for f in regions:
                force, violated = _reference_force(f, p, velocity)
                out = f.evaluate(p, velocity)
                fx, fy, fz, hit = f.force_violated(p, velocity)
                assert hit == violated == out.violated
                assert [fx, fy, fz] == out.force.tolist() == force
                hits += hit
            out = guide.evaluate(p, velocity)
            fx, fy, fz, hit = guide.force_violated(p, velocity)
            assert [fx, fy, fz] == out.force.tolist() and hit == out.violated
    assert hits > 60


def _primitive_probes(region: object, rng: np.random.Generator) -> list[np.ndarray]:
    """Random points around ``region`` and its degenerate ones: a sphere's centre, a capsule's
    axis, a box's centre, faces, edges and points equally deep below two or three faces."""
    lo, hi = region.bounds()  # type: ignore[attr-defined]
    pts = list(rng.uniform(lo - 0.01, hi + 0.01, size=(600, 3)))
    if isinstance(region, SphereRegion):
        pts.append(region.centre.copy())
    elif isinstance(region, CapsuleRegion):
        pts += [region.start + t * (region.end - region.start) for t in (-0.5, 0.0, 0.3, 1.0, 2)]
    elif isinstance(region, BoxRegion):
        h = region.half_extents
        local = [np.zeros(3), h * (1, 0, 0), h * (1, 1, 0), h, -h, h * (0.5, 0.5, 0.5)]
        m = float(h.min())
        local += [np.array([0.5 * m, 0.5 * m, 0.0]) + (h - m) * (1, 1, 0)]
        local += [(h - 0.25 * m) * (1, -1, 1), (h - 0.25 * m) * (-1, 1, 1)]
        pts += [region.centre + region.rotation @ q for q in local]
    return pts


@pytest.mark.parametrize(
    "region",
    [
        SphereRegion((0.01, -0.02, 0.03), 0.02),
        CapsuleRegion((0.0, 0.0, 0.0), (0.03, -0.02, 0.01), 0.01),
        CapsuleRegion((0.01, 0.0, 0.0), (0.01, 0.0, 0.0), 0.01),
        BoxRegion((0.01, 0.0, 0.0), (0.02, 0.01, 0.005), quaternion_to_matrix((9, 1, 3, 2))),
        BoxRegion((0.0, 0.01, 0.0), (0.01, 0.01, 0.01)),
        BoxRegion((0.0, 0.0, 0.02), (0.02, 0.01, 0.01), quaternion_to_matrix((1, 1, 0, 0))),
    ],
    ids=["sphere", "capsule", "ball_capsule", "box", "cube", "box_quarter_turn"],
)
def test_primitive_surface_values_are_surface_s(region: object) -> None:
    """A primitive's float query gives :meth:`surface`'s φ and normal exactly (a zero's sign
    aside): random points and the degenerate ones (centre, axis, ties between faces)."""
    rng = np.random.default_rng(13)
    for p in _primitive_probes(region, rng):
        _, phi, n = region.surface(p)  # type: ignore[attr-defined]
        values = region.surface_values(p)  # type: ignore[attr-defined]
        assert values[0] == phi and list(values[1:]) == n.tolist(), p
        assert all(type(v) is float for v in values)


def _brute_mask(boxes: list[tuple[float, ...] | None], p: tuple[float, float, float]) -> int:
    x, y, z = p
    mask = 0
    for i, b in enumerate(boxes):
        if b is None or (b[0] <= x <= b[3] and b[1] <= y <= b[4] and b[2] <= z <= b[5]):
            mask |= 1 << i
    return mask


def test_box_index_is_the_plain_comparisons() -> None:
    """Boxes on a coarse grid (shared faces, nested, touching), points on their faces and
    corners, between them, outside, and non-finite."""
    rng = np.random.default_rng(5)
    grid = np.linspace(-0.05, 0.05, 11)
    for n in (0, 1, 2, 5, 17, 40):
        boxes: list[tuple[float, ...] | None] = []
        for _ in range(n):
            if rng.random() < 0.1:
                boxes.append(None)
                continue
            a, b = rng.choice(grid, size=(2, 3))
            boxes.append((*np.minimum(a, b).tolist(), *np.maximum(a, b).tolist()))
        index = _BoxIndex(boxes)
        values = np.concatenate([grid, grid[:-1] + 0.005, [-1.0, 1.0]])
        pts = rng.choice(values, size=(600, 3)).tolist()
        pts += [[math.nan, 0.0, 0.0], [0.0, math.inf, 0.0], [0.0, 0.0, -math.inf]]
        for p in pts:
            assert index.holding(*p) == _brute_mask(boxes, tuple(p)), (n, p)


def test_force_at_is_evaluate_on_many_fixtures() -> None:
    """The broad phase and the per-fixture query together: force_at equals evaluate's force
    and violation exactly, for a set of 40 mixed fixtures (saturated and not)."""
    rng = np.random.default_rng(9)
    fixtures: list[object] = [GuidanceFixture(LinePath((-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)))]
    for k in range(40):
        c = rng.uniform(-0.05, 0.05, 3)
        region = (
            SphereRegion(c, 0.01)
            if k % 3 == 0
            else CapsuleRegion(c, c + rng.uniform(-0.02, 0.02, 3), 0.006)
            if k % 3 == 1
            else BoxRegion(c, (0.008, 0.005, 0.01), quaternion_to_matrix(rng.normal(size=4)))
        )
        mode = FixtureMode.ADMITTANCE if k % 7 == 0 else FixtureMode.IMPEDANCE
        fixtures.append(ForbiddenRegionFixture(region, SPRING, mode))
    for max_force in (None, 1.5):
        fs = FixtureSet(fixtures, max_force=max_force)  # type: ignore[arg-type]
        for _ in range(500):
            p = rng.uniform(-0.06, 0.06, 3)
            v = rng.normal(scale=0.1, size=3)
            full = fs.evaluate(p, v)
            force, violated = fs.force_at(p, v)
            assert force.tolist() == full.force.tolist()
            assert violated == full.violated
