"""Forbidden-region fixtures (Section 2.2, Fig. 2.4): sphere, capsule, box and closed mesh.

Signed distances are checked against closed-form references written here; the mesh region is
checked against the analytic box it triangulates and against ``trimesh.triangles.closest_point``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.master import WorkspaceMapping, quaternion_to_matrix
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    FixtureMode,
    ForbiddenRegionFixture,
    MeshRegion,
    SphereRegion,
    SpringParams,
)

SPRING = SpringParams(stiffness=600.0, tolerance=0.0, damping=0.5, max_force=2.0)
K = SPRING.stiffness

coord = st.floats(-0.06, 0.06, allow_nan=False, allow_infinity=False)
points = st.tuples(coord, coord, coord).map(np.array)
small = st.floats(-5e-4, 5e-4, allow_nan=False, allow_infinity=False)
steps = st.tuples(small, small, small).map(np.array)
speed = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
velocities = st.tuples(speed, speed, speed).map(np.array)
FAST = settings(max_examples=150, deadline=None)
MESH = settings(max_examples=60, deadline=None)

BOX_ROT = quaternion_to_matrix((0.9, 0.2, -0.3, 0.25))
BOX_CENTRE = np.array([0.005, -0.01, 0.0])
BOX_HALF = np.array([0.03, 0.02, 0.025])


# -- independent reference signed distances -------------------------------------------------
def sd_sphere(p: np.ndarray) -> float:
    return float(np.linalg.norm(p - np.array([0.01, 0.0, -0.005]))) - 0.03


def sd_capsule(p: np.ndarray) -> float:
    a, b = np.array([-0.04, 0.0, 0.01]), np.array([0.04, 0.01, 0.01])
    d = b - a
    t = min(1.0, max(0.0, float((p - a) @ d) / float(d @ d)))
    return float(np.linalg.norm(p - a - t * d)) - 0.015


def sd_box(p: np.ndarray) -> float:
    q = np.abs(BOX_ROT.T @ (p - BOX_CENTRE)) - BOX_HALF
    return float(np.linalg.norm(np.maximum(q, 0.0))) + min(float(q.max()), 0.0)


def _box_mesh() -> trimesh.Trimesh:
    tf = np.eye(4)
    tf[:3, :3] = BOX_ROT
    tf[:3, 3] = BOX_CENTRE
    return trimesh.creation.box(extents=2 * BOX_HALF, transform=tf)


REGIONS = {
    "sphere": (SphereRegion((0.01, 0.0, -0.005), 0.03), sd_sphere),
    "capsule": (CapsuleRegion((-0.04, 0.0, 0.01), (0.04, 0.01, 0.01), 0.015), sd_capsule),
    "box": (BoxRegion(BOX_CENTRE, BOX_HALF, BOX_ROT), sd_box),
    "mesh_box": (MeshRegion(_box_mesh()), sd_box),
}
names = st.sampled_from(sorted(REGIONS))


def fixture(name: str, mode: FixtureMode = FixtureMode.IMPEDANCE) -> ForbiddenRegionFixture:
    return ForbiddenRegionFixture(REGIONS[name][0], SPRING, mode)


@FAST
@given(name=names, p=points)
def test_signed_distance_and_surface_point(name: str, p: np.ndarray) -> None:
    region, ref = REGIONS[name]
    out = fixture(name).evaluate(p)
    assert out.distance == pytest.approx(ref(p), abs=1e-12)
    assert abs(ref(out.target)) < 1e-12  # S is on the surface
    assert float(np.linalg.norm(p - out.target)) == pytest.approx(abs(ref(p)), abs=1e-12)
    assert region.contains(p) == (ref(p) < 0.0) or abs(ref(p)) < 1e-12
    assert out.progress is None


@FAST
@given(name=names, p=points, v=velocities)
def test_zero_force_outside(name: str, p: np.ndarray, v: np.ndarray) -> None:
    assume(REGIONS[name][1](p) >= 0.0)
    out = fixture(name).evaluate(p, v)
    assert not out.violated and out.violation == 0.0
    assert np.all(out.force == 0.0)


@FAST
@given(name=names, p=points, v=velocities)
def test_force_pushes_out_of_region(name: str, p: np.ndarray, v: np.ndarray) -> None:
    ref = REGIONS[name][1]
    depth = -ref(p)
    assume(depth > 1e-6)
    out = fixture(name).evaluate(p, v)
    assert out.violated and out.violation == pytest.approx(depth, abs=1e-12)
    static = fixture(name).evaluate(p).force
    assert float(np.linalg.norm(static)) == pytest.approx(min(K * depth, SPRING.max_force))
    for f in (out.force, static):
        mag = float(np.linalg.norm(f))
        if mag == 0.0:
            continue
        assert float(f @ (out.target - p)) > 0.0  # toward the nearest allowed point
        assert ref(p + 1e-4 * min(1.0, depth) * f / mag) > ref(p)  # moves out


@FAST
@given(name=names, p=points, v=velocities, vscale=st.floats(0.0, 1e3))
def test_force_saturated(name: str, p: np.ndarray, v: np.ndarray, vscale: float) -> None:
    assert float(np.linalg.norm(fixture(name).evaluate(p, v * vscale).force)) <= 2.0 * (1 + 1e-12)


def _lipschitz_ok(name: str, p: np.ndarray, dp: np.ndarray) -> bool:
    f = fixture(name)
    df = f.evaluate(p + dp).force - f.evaluate(p).force
    return float(np.linalg.norm(df)) <= K * float(np.linalg.norm(dp)) * (1 + 1e-9) + 1e-12


@FAST
@given(name=st.sampled_from(["sphere", "capsule"]), p=points, dp=steps)
def test_round_region_force_lipschitz(name: str, p: np.ndarray, dp: np.ndarray) -> None:
    # Bound k·|Δp| holds for penetration <= radius/2 (tangential gain (r − ρ)/ρ <= 1) and,
    # trivially, outside; this covers the surface crossing.
    radius = REGIONS[name][0].radius
    for q in (p, p + dp):
        assume(-REGIONS[name][1](q) <= 0.5 * radius)
    assert _lipschitz_ok(name, p, dp)


@FAST
@given(name=st.sampled_from(["box", "mesh_box"]), p=points, dp=steps)
def test_box_force_lipschitz_off_medial_surfaces(name: str, p: np.ndarray, dp: np.ndarray) -> None:
    # Inside a box the nearest face switches across its medial surfaces; away from them (the
    # least-penetrated axis wins by more than the step) the force is k·|Δp|-Lipschitz.
    for q in (p, p + dp):
        margins = np.sort(BOX_HALF - np.abs(BOX_ROT.T @ (q - BOX_CENTRE)))
        assume(margins[0] < 0.0 or margins[1] - margins[0] > 4 * float(np.linalg.norm(dp)))
    assert _lipschitz_ok(name, p, dp)


@FAST
@given(name=names, p=points)
def test_admittance_never_inside(name: str, p: np.ndarray) -> None:
    ref = REGIONS[name][1]
    f = fixture(name, FixtureMode.ADMITTANCE)
    q = f.constrain(p)
    assert ref(q) >= -1e-9
    assert f.is_allowed(q)
    if ref(p) >= 0.0:
        np.testing.assert_array_equal(q, p)
    else:
        assert float(np.linalg.norm(q - p)) == pytest.approx(-ref(p), abs=1e-12)
    assert np.all(f.evaluate(p).force == 0.0)


def test_tolerated_penetration_depth() -> None:
    sphere = SphereRegion((0, 0, 0), 0.02)
    f = ForbiddenRegionFixture(sphere, SpringParams(stiffness=100.0, tolerance=0.002))
    assert np.all(f.evaluate((0.0, 0.0, 0.019)).force == 0.0)  # 1 mm deep < 2 mm tolerated
    out = f.evaluate((0.0, 0.0, 0.015))  # 5 mm deep
    np.testing.assert_allclose(out.force, [0.0, 0.0, 100.0 * 0.003])
    # At the centre a deterministic direction is chosen (+z).
    np.testing.assert_allclose(sphere.surface(np.zeros(3))[0], [0, 0, 0.02])


# -- mesh region ----------------------------------------------------------------------------
ICO = trimesh.creation.icosphere(subdivisions=2, radius=0.025)
ICO_REGION = MeshRegion(ICO)


@MESH
@given(p=points)
def test_mesh_nearest_matches_trimesh(p: np.ndarray) -> None:
    s, d, face = ICO_REGION.nearest(p)
    tri = np.asarray(ICO.triangles)
    ref = trimesh.triangles.closest_point(tri, np.broadcast_to(p, (len(tri), 3)))
    dref = np.linalg.norm(ref - p, axis=1)
    assert d == pytest.approx(float(dref.min()), abs=1e-12)
    assert float(np.linalg.norm(s - p)) == pytest.approx(d, abs=1e-12)
    assert dref[face] == pytest.approx(d, abs=1e-12)


@MESH
@given(p=points)
def test_mesh_inside_matches_sphere(p: np.ndarray) -> None:
    rho = float(np.linalg.norm(p))
    # The icosphere's faces lie between the inscribed radius (~0.98 r) and r.
    assume(rho < 0.97 * 0.025 or rho > 0.025)
    assert ICO_REGION.contains(p) == (rho < 0.025)
    f = ForbiddenRegionFixture(ICO_REGION, SPRING, FixtureMode.ADMITTANCE)
    q = f.constrain(p)
    assert ICO_REGION.signed_distance(q) >= -1e-9
    assert float(np.linalg.norm(q)) >= 0.97 * 0.025


def test_mesh_orientation_and_validation() -> None:
    inverted = ICO.copy()
    inverted.invert()
    region = MeshRegion(inverted)
    assert region.contains((0.0, 0.0, 0.01)) and not region.contains((0.0, 0.0, 0.03))
    assert region.winding_number((0, 0, 0)) == pytest.approx(1.0)
    assert region.winding_number((0.1, 0, 0)) == pytest.approx(0.0, abs=1e-9)
    open_mesh = ICO.copy()
    open_mesh.update_faces(np.arange(len(open_mesh.faces) - 1))
    with pytest.raises(InvalidParameter):
        MeshRegion(open_mesh)
    with pytest.raises(InvalidParameter):
        MeshRegion("mesh.stl")  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["sphere", "capsule", "box", "mesh_box"])
def test_transformed_region_scales_distances(name: str) -> None:
    mapping = WorkspaceMapping(scale=5.0, rotation=(0.5, 0.5, 0.5, 0.5), offset=(1.0, 0.0, -2.0))
    region = REGIONS[name][0]
    moved = region.transformed(mapping)
    back = moved.transformed(mapping.inverse())
    rng = np.random.default_rng(1)
    for p in rng.uniform(-0.06, 0.06, size=(40, 3)):
        phi = region.signed_distance(p)
        assert moved.signed_distance(mapping.to_slave(p)) == pytest.approx(5 * phi, abs=1e-12)
        assert back.signed_distance(p) == pytest.approx(phi, abs=1e-12)


def test_region_validation() -> None:
    with pytest.raises(InvalidParameter):
        SphereRegion((0, 0, 0), 0.0)
    with pytest.raises(InvalidParameter):
        CapsuleRegion((0, 0, 0), (1, 0, 0), -1.0)
    with pytest.raises(InvalidParameter):
        BoxRegion((0, 0, 0), (1, 0, 1))
    with pytest.raises(InvalidParameter):
        BoxRegion((0, 0, 0), (1, 1, 1), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidParameter):
        SphereRegion((0, math.nan, 0), 1.0)
    with pytest.raises(InvalidParameter):
        ForbiddenRegionFixture(SphereRegion((0, 0, 0), 1.0), mode="soft")


def test_degenerate_capsule_is_a_sphere() -> None:
    cap = CapsuleRegion((0, 0, 0), (0, 0, 0), 0.01)
    for p in ((0.02, 0, 0), (0, 0.003, 0.004), (0, 0, 0)):
        assert cap.signed_distance(p) == pytest.approx(float(np.linalg.norm(p)) - 0.01)


# -- pseudo-normal inside test, bounds, broad phase ----------------------------------------------
def test_mesh_inside_matches_winding_number_on_concave_insulator_parts() -> None:
    """The pseudo-normal inside test agrees with the generalised winding number (the reference)
    on the concave insulator meshes (sheds, cap, pin), near and far from the surface."""
    from hapto_sim.assets.insulator_mesh import meshes

    rng = np.random.default_rng(11)
    for name in ("insulator_shell", "insulator_cap", "insulator_pin", "cotter_eye"):
        mesh = meshes()[name]
        assert not mesh.is_convex
        region = MeshRegion(mesh)
        lo, hi = mesh.bounds
        pts = rng.uniform(lo - 0.01, hi + 0.01, size=(400, 3))
        # Points near the surface too (the concave folds are where a face-sign test fails).
        surf, _ = trimesh.sample.sample_surface(mesh, 200, seed=3)
        pts = np.vstack([pts, surf + rng.normal(scale=2e-4, size=surf.shape)])
        for p in pts:
            ref = region.winding_number(p) > 0.5
            assert region.inside(p) == ref, (name, p)
            assert (region.signed_distance(p) < 0.0) == ref


@pytest.mark.parametrize(
    "region",
    [
        SphereRegion((0.01, -0.02, 0.03), 0.02),
        CapsuleRegion((0.0, 0.0, 0.0), (0.03, -0.02, 0.01), 0.01),
        BoxRegion((0.01, 0.0, 0.0), (0.02, 0.01, 0.005), quaternion_to_matrix((9, 1, 3, 2))),
        ICO_REGION,
    ],
    ids=["sphere", "capsule", "box", "mesh"],
)
def test_bounds_hold_the_region(region: object) -> None:
    lo, hi = region.bounds()  # type: ignore[attr-defined]
    rng = np.random.default_rng(2)
    pts = rng.uniform(lo - 0.02, hi + 0.02, size=(3000, 3))
    inside = np.array([region.contains(p) for p in pts])  # type: ignore[attr-defined]
    assert inside.any()
    assert np.all((pts[inside] >= lo) & (pts[inside] <= hi))


def test_broad_phase_agrees_with_full_evaluation() -> None:
    """FixtureSet.force_at (broad phase) equals evaluate()'s force and violation, and
    constrain() equals the projection of every admittance fixture without the broad phase."""
    from hapto_sim.virtual_fixtures import FixtureSet, GuidanceFixture, LinePath

    rng = np.random.default_rng(4)
    fixtures = [GuidanceFixture(LinePath((-0.05, 0.0, 0.0), (0.05, 0.0, 0.0)))]
    for k in range(16):
        c = rng.uniform(-0.05, 0.05, 3)
        kind = k % 4
        region = (
            SphereRegion(c, 0.008)
            if kind == 0
            else CapsuleRegion(c, c + rng.uniform(-0.02, 0.02, 3), 0.005)
            if kind == 1
            else BoxRegion(c, (0.006, 0.004, 0.008), quaternion_to_matrix(rng.normal(size=4)))
            if kind == 2
            else MeshRegion(trimesh.creation.icosphere(1, 0.01).apply_translation(c))
        )
        mode = FixtureMode.ADMITTANCE if k % 3 == 0 else FixtureMode.IMPEDANCE
        fixtures.append(ForbiddenRegionFixture(region, SPRING, mode))
    fs = FixtureSet(fixtures, max_force=3.0)
    admittance = [f for f in fixtures[1:] if f.mode is FixtureMode.ADMITTANCE]
    for _ in range(400):
        p = rng.uniform(-0.06, 0.06, 3)
        v = rng.normal(scale=0.1, size=3)
        full = fs.evaluate(p, v)
        force, violated = fs.force_at(p, v)
        np.testing.assert_allclose(force, full.force, rtol=1e-14, atol=1e-15)
        assert violated == full.violated
        q = p.copy()  # the reference projection: every admittance region, no broad phase
        for _ in range(fs.max_passes):
            for f in admittance:
                q = f.project(q)
            if all(f.is_allowed(q) for f in admittance):
                break
        np.testing.assert_array_equal(fs.constrain(p), q)
