"""Position IK with the hot stick horizontal (hapto_sim.kinematics.ik, Section 3.1, Fig. 3.3)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.kinematics import ArmKinematics
from hapto_sim.kinematics.ik import IKParams, StickIK
from hapto_sim.teleop import compile_work_scene

HOME = np.array([0.0, 1.2217, -1.9199, 0.6981, 0.0, 0.0])
#: The live-line work area (models/arm/README.md): the core box, 100 % reachable with the stick
#: horizontal.
CORE_LO = np.array([2.2, -0.4, 1.25])
CORE_HI = np.array([2.9, 0.4, 1.75])
HOOK_OFFSET = np.array([0.12, 0.0, -0.025])


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics()


@pytest.fixture(scope="module")
def ik(kin: ArmKinematics) -> StickIK:
    return StickIK(kin)


@pytest.fixture(scope="module")
def reachable_cloud(ik: StickIK) -> np.ndarray:
    """Tool-tip positions over a 40³ grid of the feasible (θ1, θ2, θ3) set."""
    n = 40
    grid = [np.linspace(ik.lower[i], ik.upper[i], n) for i in range(3)]
    pts = []
    for a in grid[0]:
        for b in grid[1]:
            for c in grid[2]:
                if -ik.upper[3] <= b + c <= -ik.lower[3]:
                    pts.append(ik.tip_position(ik.full_configuration([a, b, c])))
    return np.array(pts)


def tip_fk(kin: ArmKinematics, q: np.ndarray, offset: np.ndarray | None = None) -> np.ndarray:
    """Independent FK: ArmKinematics' tool_mount pose applied to the offset."""
    pose = kin.site_pose(q, "tool_mount")
    return pose.translation if offset is None else pose.rotation @ offset + pose.translation


def stick_pitch(kin: ArmKinematics, q: np.ndarray) -> float:
    """Angle of the stick axis (tool_mount +x) above the horizontal [rad]."""
    axis = kin.site_rotation(q, "tool_mount")[:, 0]
    return math.asin(max(-1.0, min(1.0, axis[2])))


def in_limits(ik: StickIK, q: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(np.all(q >= ik.lower - tol) and np.all(q <= ik.upper + tol))


# -------------------------------------------------------------------------- the horizontal rule
def test_rule_theta4_keeps_the_stick_horizontal(kin: ArmKinematics) -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = kin.random_configuration(rng)
        q[4] = 0.0
        q[3] = StickIK.wrist_pitch(q[1], q[2])
        assert abs(stick_pitch(kin, q)) < 1e-12
        # Orientation fixed up to the base yaw: R = Rz(θ1)·Rx(θ6).
        expect = pin.utils.rotate("z", q[0]) @ pin.utils.rotate("x", q[5])
        np.testing.assert_allclose(kin.site_rotation(q, "tool_mount"), expect, atol=1e-12)
        # Any other θ4 tilts it by exactly the difference.
        q2 = q.copy()
        q2[3] += 0.1
        assert stick_pitch(kin, q2) == pytest.approx(0.1, abs=1e-12)


# -------------------------------------------------------------------------- round trips
def test_round_trip_work_area_targets(ik: StickIK, kin: ArmKinematics) -> None:
    rng = np.random.default_rng(0)
    targets = rng.uniform(CORE_LO, CORE_HI, size=(300, 3))
    for p in targets:
        res = ik.solve(p, HOME)
        assert res.reached, p
        assert np.linalg.norm(tip_fk(kin, res.q) - p) < 1e-6
        assert res.error < 1e-6
        assert abs(stick_pitch(kin, res.q)) < 1e-9
        assert res.q[4] == 0.0
        assert res.q[5] == HOME[5]
        assert in_limits(ik, res.q)
        assert res.iterations <= 20


def test_round_trip_from_random_feasible_configurations(ik: StickIK, kin: ArmKinematics) -> None:
    """Every configuration the rule allows is found again (the elbow-up solution is unique)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = ik._project(list(rng.uniform(ik.lower[:3], ik.upper[:3])))
        q_true = ik.full_configuration(x, roll=0.4)
        p = tip_fk(kin, q_true)
        res = ik.solve(p, HOME, roll=0.4)
        assert res.reached
        assert np.linalg.norm(tip_fk(kin, res.q) - p) < 1e-6
        np.testing.assert_allclose(res.q, q_true, atol=1e-6)


def test_tool_offset_and_held_roll_match_mujoco(kin: ArmKinematics) -> None:
    """With the hook's tool_tip offset and θ6 ≠ 0, MuJoCo's hook_tool_tip site lands on target."""
    model = compile_work_scene("hook")
    data = mujoco.MjData(model)
    ik = StickIK(kin, tip_offset=HOOK_OFFSET)
    sid = model.site("hook_tool_tip").id
    rng = np.random.default_rng(2)
    q = HOME.copy()
    for roll in (0.0, 0.7, -1.2):
        q[5] = roll
        for p in rng.uniform(CORE_LO, CORE_HI, size=(20, 3)):
            res = ik.solve(p, q)
            assert res.reached
            assert res.q[5] == roll
            data.qpos[:6] = res.q
            mujoco.mj_kinematics(model, data)
            assert np.linalg.norm(data.site_xpos[sid] - p) < 1e-6
            assert np.linalg.norm(tip_fk(kin, res.q, HOOK_OFFSET) - p) < 1e-6


def test_warm_started_tracking_takes_one_step(kin: ArmKinematics) -> None:
    """1 kHz tracking: 0.1 mm per call from the previous solution converges in one Newton
    iteration (closed form off)."""
    ik = StickIK(kin, params=IKParams(closed_form=False))
    q = ik.solve([2.3, -0.2, 1.4], HOME).q
    p0 = np.array([2.3, -0.2, 1.4])
    for k in range(1, 500):
        res = ik.solve(p0 + 1e-4 * k * np.array([0.8, 0.6, 0.0]), q)
        assert res.reached and res.iterations == 1
        q = res.q


def test_closed_form_agrees_with_newton(kin: ArmKinematics) -> None:
    """The closed form (iterations = 0) finds the configuration exactly (1e-9 rad) and agrees
    with Gauss–Newton (closed form off) to Newton's own tolerance (1e-8 m → 1e-7 rad)."""
    fast = StickIK(kin, tip_offset=HOOK_OFFSET)
    newton = StickIK(kin, tip_offset=HOOK_OFFSET, params=IKParams(closed_form=False))
    assert fast._geometry is not None and newton._geometry is None
    rng = np.random.default_rng(5)
    used = 0
    for _ in range(300):
        x = fast._project(list(rng.uniform(fast.lower[:3], fast.upper[:3])))
        roll = float(rng.uniform(-1.5, 1.5))
        q_true = fast.full_configuration(x, roll=roll)
        p = tip_fk(kin, q_true, HOOK_OFFSET)
        a, b = fast.solve(p, HOME, roll=roll), newton.solve(p, HOME, roll=roll)
        assert a.reached and b.reached
        np.testing.assert_allclose(a.q, b.q, atol=1e-7)
        np.testing.assert_allclose(a.q, q_true, atol=1e-6)
        if a.iterations == 0:
            used += 1
            np.testing.assert_allclose(a.q, q_true, atol=1e-9)
            assert np.linalg.norm(tip_fk(kin, a.q, HOOK_OFFSET) - p) < 1e-12
    assert used > 200  # most of the feasible set is strictly inside the limits


def test_closed_form_declines_at_limits_and_out_of_reach(ik: StickIK) -> None:
    """Out of reach the closed form hands over to Newton (iterations > 0); a target that needs
    θ2 + θ3 just beyond θ4's limit is clamped by Newton, flagged as wrist-limited."""
    far = ik.solve([4.5, 0.0, 1.4], HOME)
    assert not far.reached and far.iterations > 0
    x = ik._project([0.2, 1.0, -2.6])  # θ2 + θ3 at θ4's upper limit
    beyond = [x[0], x[1], x[2] - 0.01]
    p = ik.tip_position(np.array([*beyond, -(beyond[1] + beyond[2]), 0.0, 0.0]))
    res = ik.solve(p, HOME)
    assert res.iterations > 0 and res.wrist_limited


# -------------------------------------------------------------------------- limits, reach
def test_theta4_limit_clamps_and_flags(ik: StickIK, kin: ArmKinematics) -> None:
    """A horizontal-stick target that needs θ4 beyond its limit: θ4 clamped, flagged, stick kept
    horizontal, nearest point returned."""
    x = [0.0, 0.4, -2.0]  # θ4 = 1.6 > 1.3963 [rad]
    q_bad = np.array([*x, 1.6, 0.0, 0.0])
    p = tip_fk(kin, q_bad)
    res = ik.solve(p, HOME)
    assert not res.reached
    assert res.wrist_limited
    assert res.q[3] == pytest.approx(ik.upper[3], abs=1e-9)
    assert abs(stick_pitch(kin, res.q)) < 1e-9
    assert in_limits(ik, res.q)
    np.testing.assert_allclose(res.clamped_target, tip_fk(kin, res.q), atol=1e-12)
    assert res.error == pytest.approx(np.linalg.norm(p - res.clamped_target), rel=1e-9)


@pytest.mark.parametrize(
    "target",
    [
        (5.0, 0.0, 1.3),  # too far ahead
        (2.5, 0.0, 4.0),  # too high
        (2.5, 0.0, -1.0),  # below the floor
        (1.0, 0.0, 1.3),  # too close
        (0.0, 3.0, 1.3),  # beyond the base yaw range, aside
        (3.5, 1.0, 2.0),
        (2.5, -2.5, 0.5),
        (4.4, -0.6, 1.9),
    ],
)
def test_out_of_reach_is_clamped_to_the_nearest_point(
    ik: StickIK, kin: ArmKinematics, reachable_cloud: np.ndarray, target: tuple[float, ...]
) -> None:
    t = np.array(target)
    res = ik.solve(t, HOME)
    assert not res.reached
    assert np.all(np.isfinite(res.q)) and in_limits(ik, res.q)
    np.testing.assert_allclose(res.clamped_target, tip_fk(kin, res.q), atol=1e-12)
    assert res.error == pytest.approx(np.linalg.norm(t - res.clamped_target), rel=1e-9)
    nearest_sampled = np.min(np.linalg.norm(reachable_cloud - t, axis=1))
    assert res.error <= nearest_sampled + 1e-6
    assert abs(stick_pitch(kin, res.q)) < 1e-9


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(
        st.floats(-50, 50, allow_nan=False),
        st.floats(-50, 50, allow_nan=False),
        st.floats(-50, 50, allow_nan=False),
    ),
    st.lists(st.floats(-4, 4, allow_nan=False), min_size=6, max_size=6),
)
def test_never_nan_and_always_within_limits(target: tuple[float, ...], q0: list[float]) -> None:
    ik = _IK
    res = ik.solve(np.array(target), np.array(q0))
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.clamped_target))
    assert math.isfinite(res.error)
    assert in_limits(ik, res.q)
    assert res.q[3] == -(res.q[1] + res.q[2]) and res.q[4] == 0.0


_IK = StickIK()


@pytest.mark.parametrize(
    "target",
    [(np.nan, 0.0, 1.0), (2.0, np.inf, 1.0), (2.0, 0.0, -np.inf), (1.0, 2.0), "abc"],
)
def test_bad_targets_raise(ik: StickIK, target: object) -> None:
    with pytest.raises(InvalidParameter):
        ik.solve(target, HOME)  # type: ignore[arg-type]


def test_bad_initial_guess_and_roll_raise(ik: StickIK) -> None:
    q = HOME.copy()
    q[2] = np.nan
    with pytest.raises(InvalidParameter):
        ik.solve([2.5, 0.0, 1.4], q)
    with pytest.raises(InvalidParameter):
        ik.solve([2.5, 0.0, 1.4], HOME[:5])
    with pytest.raises(InvalidParameter):
        ik.solve([2.5, 0.0, 1.4], HOME, roll=math.inf)


def test_out_of_range_initial_guess_is_projected(ik: StickIK) -> None:
    res = ik.solve([2.5, 0.1, 1.4], np.array([3.0, -2.0, 1.0, 5.0, 2.0, 9.0]))
    assert res.reached and in_limits(ik, res.q)
    assert res.q[5] == ik.upper[5]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"tolerance": 0.0},
        {"damping": -1.0},
        {"max_step": math.nan},
        {"max_iterations": 0},
        {"max_iterations": 2.5},
        {"limit_margin": -0.1},
    ],
)
def test_invalid_params_raise(kwargs: dict[str, float]) -> None:
    with pytest.raises(InvalidParameter):
        IKParams(**kwargs)


def test_invalid_offset_raises(kin: ArmKinematics) -> None:
    with pytest.raises(InvalidParameter):
        StickIK(kin, tip_offset=(0.1, np.nan, 0.0))
    with pytest.raises(InvalidParameter):
        StickIK(kin, tip_offset=(0.1, 0.0))


def test_limit_margin_tightens_the_ranges(kin: ArmKinematics) -> None:
    ik = StickIK(kin, params=IKParams(limit_margin=0.05))
    res = ik.solve([5.0, 0.0, 1.3], HOME)
    assert not res.reached
    assert np.all(res.q[:4] <= kin.upper[:4] - 0.05 + 1e-12)
    assert np.all(res.q[:4] >= kin.lower[:4] + 0.05 - 1e-12)
