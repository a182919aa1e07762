"""Guidance fixtures (Section 4.2, Fig. 4.2), fixture sets and the point-capture builder.

Reference distances are computed here independently of the fixture code (closed-form distance to
a segment / circle, minimum over segments for a polyline), so a wrong closest point is caught.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.master import HapticDevice, WorkspaceMapping
from hapto_sim.virtual_fixtures import (
    CirclePath,
    FixtureBuilder,
    FixtureMode,
    FixtureSet,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    PathKind,
    PolylinePath,
    SphereRegion,
    SpringParams,
    path_from_points,
)

SPRING = SpringParams(stiffness=400.0, tolerance=0.003, damping=0.8, max_force=2.5)
K = SPRING.stiffness
TOL = SPRING.tolerance

coord = st.floats(-0.08, 0.08, allow_nan=False, allow_infinity=False)
points = st.tuples(coord, coord, coord).map(np.array)
small = st.floats(-1e-3, 1e-3, allow_nan=False, allow_infinity=False)
steps = st.tuples(small, small, small).map(np.array)
speed = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
velocities = st.tuples(speed, speed, speed).map(np.array)
unit_interval = st.floats(0.0, 1.0, allow_nan=False)

FAST = settings(max_examples=150, deadline=None)


# -- independent reference geometry ---------------------------------------------------------
def seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = min(1.0, max(0.0, float((p - a) @ d) / float(d @ d)))
    return float(np.linalg.norm(p - (a + t * d)))


def circle_distance(p: np.ndarray, c: np.ndarray, r: float, n: np.ndarray) -> float:
    n = n / np.linalg.norm(n)
    w = p - c
    h = float(w @ n)
    rho = float(np.linalg.norm(w - h * n))
    return math.hypot(rho - r, h)


LINE = LinePath((-0.05, 0.01, 0.0), (0.05, 0.01, 0.0))
SLOPED = LinePath.sloped((-0.04, -0.02, 0.01), heading=0.3, length=0.08, slope=0.08)
CIRCLE = CirclePath.from_centre_and_point((0.0, 0.0, 0.0), (0.04, 0.0, 0.0))
TILTED = CirclePath.from_centre_and_point((0.01, 0.0, 0.02), (0.01, 0.03, 0.02), normal=(1, 0, 1))
BALL = PolylinePath.ball_and_socket(
    (-0.05, 0.0, -0.02), approach=0.04, lift=0.03, away=0.04, drop=0.05
)


def ref_distance(path: object, p: np.ndarray) -> float:
    if isinstance(path, LinePath):
        return seg_distance(p, path.start, path.end)
    if isinstance(path, CirclePath):
        return circle_distance(p, path.centre, path.radius, path.normal)
    assert isinstance(path, PolylinePath)
    pts = path.points
    return min(seg_distance(p, pts[i], pts[i + 1]) for i in range(len(pts) - 1))


PATHS = {"line": LINE, "sloped": SLOPED, "circle": CIRCLE, "tilted_circle": TILTED, "ball": BALL}
path_names = st.sampled_from(sorted(PATHS))


def fixture(name: str, mode: FixtureMode = FixtureMode.IMPEDANCE) -> GuidanceFixture:
    return GuidanceFixture(PATHS[name], SPRING, mode)


# -- geometry of the target point B ---------------------------------------------------------
@FAST
@given(name=path_names, p=points)
def test_target_is_closest_path_point(name: str, p: np.ndarray) -> None:
    out = fixture(name).evaluate(p)
    path = PATHS[name]
    assert out.distance == pytest.approx(ref_distance(path, p), abs=1e-12)
    assert ref_distance(path, out.target) < 1e-12  # B lies on the path
    assert out.distance == pytest.approx(float(np.linalg.norm(p - out.target)), abs=1e-12)
    assert 0.0 <= out.progress <= 1.0


@pytest.mark.parametrize("name", sorted(PATHS))
def test_progress_increases_along_path(name: str) -> None:
    path = PATHS[name]
    s = np.linspace(0.0, 0.999, 60)
    prog = [fixture(name).evaluate(path.point_at(x)).progress for x in s]
    np.testing.assert_allclose(prog, s, atol=1e-9)


# -- Fig. 4.2 force properties --------------------------------------------------------------
@FAST
@given(name=path_names, s=unit_interval, offset=points, frac=st.floats(0.0, 0.99), v=velocities)
def test_zero_force_inside_tolerance(
    name: str, s: float, offset: np.ndarray, frac: float, v: np.ndarray
) -> None:
    norm = float(np.linalg.norm(offset))
    assume(norm > 1e-9)
    p = PATHS[name].point_at(s) + offset * (frac * TOL / norm)  # within TOL of a path point
    out = fixture(name).evaluate(p, v)
    assert not out.violated
    assert out.violation == 0.0
    assert np.all(out.force == 0.0)


@FAST
@given(name=path_names, p=points, v=velocities)
def test_force_points_back_toward_the_tube(name: str, p: np.ndarray, v: np.ndarray) -> None:
    path = PATHS[name]
    d = ref_distance(path, p)
    assume(d > TOL + 1e-6)
    out = fixture(name).evaluate(p, v)
    assert out.violated and out.violation == pytest.approx(d - TOL, abs=1e-12)
    nearest_allowed = out.target + TOL * (p - out.target) / out.distance
    mag = float(np.linalg.norm(out.force))
    if mag > 0.0:
        assert float(out.force @ (nearest_allowed - p)) > 0.0
        # Moving a little along the force reduces the (independently computed) deviation.
        step = 1e-4 * min(1.0, d - TOL) * out.force / mag
        assert ref_distance(path, p + step) < d
    # Without velocity the force is never zero outside the tube.
    f0 = fixture(name).evaluate(p).force
    assert float(np.linalg.norm(f0)) == pytest.approx(min(K * (d - TOL), SPRING.max_force))
    assert float(f0 @ (nearest_allowed - p)) > 0.0


@FAST
@given(name=path_names, p=points, v=velocities, vscale=st.floats(0.0, 1e3))
def test_force_is_saturated(name: str, p: np.ndarray, v: np.ndarray, vscale: float) -> None:
    out = fixture(name).evaluate(p, v * vscale)
    assert float(np.linalg.norm(out.force)) <= SPRING.max_force * (1.0 + 1e-12)


def _lipschitz_ok(f: GuidanceFixture, p: np.ndarray, dp: np.ndarray) -> bool:
    """|Δf| ≤ k·|Δp| (spring.py: soft-threshold ∘ ball projection are non-expansive)."""
    df = f.evaluate(p + dp).force - f.evaluate(p).force
    return float(np.linalg.norm(df)) <= K * float(np.linalg.norm(dp)) * (1 + 1e-9) + 1e-12


@FAST
@given(name=st.sampled_from(["line", "sloped"]), p=points, dp=steps)
def test_line_force_lipschitz_everywhere(name: str, p: np.ndarray, dp: np.ndarray) -> None:
    # A segment is convex: the bound holds everywhere, across the tube boundary included.
    assert _lipschitz_ok(fixture(name), p, dp)


@FAST
@given(name=st.sampled_from(["circle", "tilted_circle"]), p=points, dp=steps)
def test_circle_force_lipschitz_off_axis(name: str, p: np.ndarray, dp: np.ndarray) -> None:
    # Away from the axis (in-plane radius >= r/2) the tangential gain |ρ − r|/ρ is <= 1.
    path = PATHS[name]
    for q in (p, p + dp):
        w = q - path.centre
        rho = float(np.linalg.norm(w - (w @ path.normal) * path.normal))
        assume(rho >= 0.5 * path.radius)
    assert _lipschitz_ok(fixture(name), p, dp)


@FAST
@given(p=points, dp=steps)
def test_polyline_force_lipschitz_on_one_segment(p: np.ndarray, dp: np.ndarray) -> None:
    # Continuous except across an inner corner's bisector, where the closest segment switches.
    _, _, i = BALL.closest_segment(p)
    _, _, j = BALL.closest_segment(p + dp)
    assume(i == j)
    assert _lipschitz_ok(fixture("ball"), p, dp)


@FAST
@given(
    name=path_names, s=st.floats(0.05, 0.95), offset=points, eps=st.floats(0.0, 1e-4), v=velocities
)
def test_force_continuous_across_tolerance_boundary(
    name: str, s: float, offset: np.ndarray, eps: float, v: np.ndarray
) -> None:
    path = PATHS[name]
    f = fixture(name)
    b = path.point_at(s)
    out_dir = offset - 0.0
    # Direction normal to the path at b: remove the tangent component.
    tangent = path.point_at(min(1.0, s + 1e-6)) - path.point_at(max(0.0, s - 1e-6))
    tangent /= np.linalg.norm(tangent)
    out_dir = out_dir - (out_dir @ tangent) * tangent
    assume(np.linalg.norm(out_dir) > 1e-6)
    out_dir /= np.linalg.norm(out_dir)
    p = b + (TOL + eps) * out_dir
    assume(abs(ref_distance(path, p) - (TOL + eps)) < 1e-9)  # b is p's closest point
    mag = float(np.linalg.norm(f.evaluate(p, v).force))
    # Spring + ramped damping: |f| <= (k + c |v| / e_ramp) · ε, → 0 at the boundary.
    bound = (K + SPRING.damping * float(np.linalg.norm(v)) / SPRING.damping_ramp) * eps
    assert mag <= bound * (1 + 1e-9) + 1e-12


def test_damping_opposes_outward_motion_and_is_unilateral() -> None:
    f = fixture("line")
    p = np.array([0.0, 0.01 + TOL + 0.002, 0.0])  # 2 mm beyond the tube, +y side
    static = f.evaluate(p).force
    outward = f.evaluate(p, (0.0, 0.1, 0.0)).force
    inward_fast = f.evaluate(p, (0.0, -100.0, 0.0)).force
    assert static[1] == pytest.approx(-K * 0.002)
    assert outward[1] == pytest.approx(-K * 0.002 - SPRING.damping * 0.1)
    assert np.all(inward_fast == 0.0)  # never pulls outward


# -- projection type ------------------------------------------------------------------------
@FAST
@given(name=path_names, p=points)
def test_projection_projects_into_tube(name: str, p: np.ndarray) -> None:
    f = fixture(name, FixtureMode.PROJECTION)
    q = f.constrain(p)
    d = ref_distance(PATHS[name], p)
    assert ref_distance(PATHS[name], q) <= TOL + 1e-9
    assert f.is_allowed(q)
    if d <= TOL:
        np.testing.assert_array_equal(q, p)
    else:
        assert float(np.linalg.norm(q - p)) == pytest.approx(d - TOL, abs=1e-12)
    out = f.evaluate(p)
    assert np.all(out.force == 0.0)
    assert out.violated == (d > TOL)


# -- admittance type (the thesis' form) ------------------------------------------------------
@FAST
@given(
    name=path_names,
    p=points,
    force=st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3).map(np.array),
    scale=st.floats(0.1, 5.0),
)
def test_admittance_velocity_is_proportional_to_the_force_along_the_path(
    name: str, p: np.ndarray, force: np.ndarray, scale: float
) -> None:
    """Section 2.2: v = K_a·(t·F)·t; the force across the path moves nothing; twice the force,
    twice the speed; no haptic force."""
    f = fixture(name, FixtureMode.ADMITTANCE)
    _, progress = PATHS[name].closest(p)
    t = f.tangent(progress)
    assert float(np.linalg.norm(t)) == pytest.approx(1.0, abs=1e-9)
    v = f.admittance_velocity(p, force)
    np.testing.assert_allclose(v, f.admittance_gain * float(t @ force) * t, atol=1e-12)
    np.testing.assert_allclose(f.admittance_velocity(p, scale * force), scale * v, atol=1e-12)
    across = force - float(t @ force) * t
    np.testing.assert_allclose(f.admittance_velocity(p, across), 0.0, atol=1e-9)
    assert np.all(f.evaluate(p).force == 0.0)
    # The command stays on the path.
    q = f.admittance_step(p, force, 1e-3)
    assert ref_distance(PATHS[name], q) <= 1e-9
    assert ref_distance(PATHS[name], f.constrain(p)) <= 1e-9


def test_admittance_step_moves_along_a_line_at_the_commanded_speed() -> None:
    f = GuidanceFixture(
        LinePath((0, 0, 0), (0.1, 0, 0)), SPRING, "admittance", admittance_gain=0.01
    )
    q = np.array([0.02, 0.0, 0.0])
    for _ in range(100):  # 2 N along +x and 5 N across for 0.1 s: 0.01·2·0.1 = 2 mm
        q = f.admittance_step(q, (2.0, 5.0, -3.0), 1e-3)
    np.testing.assert_allclose(q, [0.022, 0.0, 0.0], atol=1e-12)
    with pytest.raises(InvalidParameter):
        GuidanceFixture(LinePath((0, 0, 0), (0.1, 0, 0)), SPRING, admittance_gain=0.0)


def test_impedance_constrain_is_identity() -> None:
    p = np.array([0.0, 0.05, 0.05])
    np.testing.assert_array_equal(fixture("line").constrain(p), p)
    assert float(np.linalg.norm(fixture("line").project(p) - p)) > 0.0


# -- Section 4.2 paths ----------------------------------------------------------------------
def test_circle_from_centre_and_perimeter_point() -> None:
    c = np.array([0.01, -0.02, 0.03])
    perimeter = np.array([0.04, 0.02, 0.035])  # 5 mm above the centre's horizontal plane
    circle = CirclePath.from_centre_and_point(c, perimeter)
    assert circle.radius == pytest.approx(0.05)
    np.testing.assert_allclose(circle.normal, [0, 0, 1])
    np.testing.assert_allclose(circle.point_at(0.0), [0.04, 0.02, 0.03], atol=1e-15)
    for s in np.linspace(0, 1, 13):
        q = circle.point_at(s)
        assert q[2] == pytest.approx(0.03)  # horizontal
        assert np.linalg.norm(q - c) == pytest.approx(0.05)
    # Perimeter direction (0.6, 0.8); a quarter turn counter-clockwise is (-0.8, 0.6).
    out = GuidanceFixture(circle).evaluate(c + 0.03 * np.array([-0.8, 0.6, 0.0]))  # 2 cm inside
    assert out.distance == pytest.approx(0.02)
    assert out.progress == pytest.approx(0.25)
    with pytest.raises(InvalidParameter):
        CirclePath.from_centre_and_point(c, c + [0, 0, 0.01])  # projects onto the centre


def test_sloped_and_horizontal_lines() -> None:
    line = LinePath.sloped((0, 0, 0), heading=math.pi / 2, length=0.1, slope=0.05)
    assert line.slope == pytest.approx(0.05)
    assert line.length == pytest.approx(0.1)
    assert line.direction[0] == pytest.approx(0.0, abs=1e-15)
    assert LinePath.horizontal((0, 0, 0), 0.0, 0.05).slope == 0.0
    with pytest.raises(InvalidParameter):
        LinePath((0, 0, 0), (0, 0, 0))
    with pytest.raises(InvalidParameter):
        LinePath.sloped((0, 0, 0), 0.0, -1.0)


def test_ball_and_socket_segments_and_reverse() -> None:
    pts = BALL.points
    d = np.diff(pts, axis=0)
    assert d[0, 2] == 0 and d[0, 0] > 0  # horizontal approach
    assert np.all(d[1, :2] == 0) and d[1, 2] > 0  # vertical up
    assert d[2, 2] == 0 and d[2, 0] > 0  # horizontal away
    assert np.all(d[3, :2] == 0) and d[3, 2] < 0  # vertical away (down)
    rev = BALL.reversed()
    np.testing.assert_array_equal(rev.points, pts[::-1])
    assert rev.length == pytest.approx(BALL.length)


def test_polyline_builder_from_captured_points() -> None:
    device = HapticDevice()
    wobbly = [
        (-0.05, 0.0, -0.02),
        (-0.01, 0.001, -0.018),  # meant horizontal
        (-0.012, 0.002, 0.01),  # meant vertical
        (0.03, 0.0, 0.011),  # meant horizontal
        (0.031, -0.001, -0.04),  # meant vertical
    ]
    for p in wobbly:
        device.position = np.array(p)
        device.click()
    builder = FixtureBuilder(PathKind.BALL_AND_SOCKET, spring=SPRING)
    assert builder.remaining == 5
    assert builder.consume(device.pop_captures())
    assert device.presses == []
    f = builder.build()
    pts = f.path.points
    np.testing.assert_allclose(pts[0], wobbly[0])
    d = np.diff(pts, axis=0)
    assert d[0, 2] == 0 and np.all(d[1, :2] == 0) and d[2, 2] == 0 and np.all(d[3, :2] == 0)
    with pytest.raises(InvalidParameter):
        builder.add((0, 0, 0))  # already complete
    generic = FixtureBuilder("polyline", n_points=3)
    generic.consume([(0, 0, 0), (0.01, 0, 0), (0.01, 0.01, 0), (9, 9, 9)])
    np.testing.assert_allclose(generic.build().path.points[-1], [0.01, 0.01, 0])
    with pytest.raises(InvalidParameter):
        FixtureBuilder("polyline")  # needs n_points
    with pytest.raises(InvalidParameter):
        FixtureBuilder("line").build()  # incomplete


def test_builder_circle_and_lines() -> None:
    circle = FixtureBuilder("circle")
    circle.add((0.0, 0.0, 0.0))
    assert not circle.complete
    circle.add((0.0, 0.02, 0.004))
    f = circle.build()
    assert isinstance(f.path, CirclePath) and f.path.radius == pytest.approx(0.02)
    flat = path_from_points("horizontal_line", [(0, 0, 0.01), (0.05, 0.01, 0.02)])
    assert isinstance(flat, LinePath) and flat.end[2] == pytest.approx(0.01)
    sloped = path_from_points("line", [(0, 0, 0), (0.1, 0, 0.005)])
    assert sloped.slope == pytest.approx(0.05)
    with pytest.raises(InvalidParameter):
        path_from_points("circle", [(0, 0, 0)])
    with pytest.raises(InvalidParameter):
        path_from_points("spiral", [(0, 0, 0), (1, 0, 0)])


def test_builder_maps_slave_points_to_master() -> None:
    mapping = WorkspaceMapping(scale=4.0, rotation=(0.0, 0.0, 0.0, 1.0), offset=(1.0, 2.0, 0.5))
    slave_pts = [(1.0, 2.0, 0.5), (1.2, 2.0, 0.5)]
    builder = FixtureBuilder("line", spring=SPRING)
    builder.consume(slave_pts)
    f = builder.build(to_master=mapping.inverse())
    np.testing.assert_allclose(f.path.start, [0, 0, 0], atol=1e-12)
    assert f.path.length == pytest.approx(0.05)
    assert f.spring.tolerance == pytest.approx(TOL / 4.0)


# -- transformed fixtures -------------------------------------------------------------------
@FAST
@given(name=path_names, p=points)
def test_transformed_fixture_matches_in_both_spaces(name: str, p: np.ndarray) -> None:
    mapping = WorkspaceMapping(scale=3.0, rotation=(0.9, 0.1, -0.3, 0.2), offset=(0.5, -1, 2))
    master_fixture = fixture(name)
    slave_fixture = master_fixture.transformed(mapping)
    back = slave_fixture.transformed(mapping.inverse())
    if name == "ball":  # skip ties between two segments (inner-corner bisector)
        seg = sorted(seg_distance(p, BALL.points[i], BALL.points[i + 1]) for i in range(4))
        target = BALL.closest(p)[0]
        assume(seg[1] - seg[0] > 1e-9 or min(np.linalg.norm(BALL.points - target, axis=1)) < 1e-12)
    if isinstance(PATHS[name], CirclePath):  # skip the axis, where every rim point is closest
        c = PATHS[name]
        w = p - c.centre
        assume(float(np.linalg.norm(w - (w @ c.normal) * c.normal)) > 1e-9)
    ps = mapping.to_slave(p)
    out_m, out_s, out_b = master_fixture.evaluate(p), slave_fixture.evaluate(ps), back.evaluate(p)
    assert out_s.distance == pytest.approx(3.0 * out_m.distance, rel=1e-9, abs=1e-12)
    assert out_s.violated == out_m.violated or abs(out_m.violation) < 1e-12
    np.testing.assert_allclose(mapping.to_slave(out_m.target), out_s.target, atol=1e-9)
    np.testing.assert_allclose(out_b.force, out_m.force, atol=1e-9)


# -- fixture sets ---------------------------------------------------------------------------
def test_fixture_set_sums_and_saturates() -> None:
    a = GuidanceFixture(LINE, SPRING)
    b = ForbiddenRegionFixture(SphereRegion((0.0, 0.03, 0.0), 0.02), SpringParams(tolerance=0.0))
    p = np.array([0.0, 0.02, 0.0])  # 1 cm off the line and 1 cm inside the sphere
    fa, fb = a.evaluate(p).force, b.evaluate(p).force
    both = FixtureSet([a, b]).evaluate(p)
    np.testing.assert_allclose(both.force, fa + fb)
    assert both.violated and len(both.outputs) == 2
    capped = FixtureSet([a, b], max_force=1.0).force(p)
    assert float(np.linalg.norm(capped)) == pytest.approx(1.0)
    np.testing.assert_allclose(capped / np.linalg.norm(capped), (fa + fb) / np.linalg.norm(fa + fb))
    with pytest.raises(InvalidParameter):
        FixtureSet([a], max_force=0.0)


@FAST
@given(p=points)
def test_fixture_set_admittance_respects_tube_and_region(p: np.ndarray) -> None:
    tube = GuidanceFixture(LINE, SpringParams(tolerance=0.02), FixtureMode.PROJECTION)
    ball = ForbiddenRegionFixture(SphereRegion((0.0, 0.03, 0.0), 0.015), mode="admittance")
    impedance_only = GuidanceFixture(CIRCLE, SPRING)
    fs = FixtureSet([ball, tube, impedance_only])
    q = fs.constrain(p)
    assert ref_distance(LINE, q) <= 0.02 + 1e-9
    assert float(np.linalg.norm(q - ball.region.centre)) >= 0.015 - 1e-9
    assert fs.is_allowed(q)
    np.testing.assert_array_equal(FixtureSet([impedance_only]).constrain(p), p)


def test_spring_params_validation() -> None:
    for bad in (
        {"stiffness": -1.0},
        {"tolerance": -1e-3},
        {"damping": float("nan")},
        {"max_force": 0.0},
        {"damping_ramp": 0.0},
        {"stiffness": True},
    ):
        with pytest.raises(InvalidParameter):
            SpringParams(**bad)
    with pytest.raises(InvalidParameter):
        GuidanceFixture(LINE, SPRING, mode="sticky")
    with pytest.raises(InvalidParameter):
        GuidanceFixture("not a path")  # type: ignore[arg-type]
