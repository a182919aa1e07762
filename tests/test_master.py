"""Haptic device + operator arm (3.1), force limit, workspace clamp, button; master-side loop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.master import HapticDevice, HapticDeviceParams
from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath, SpringParams


def test_defaults_are_table_3_1_and_data_sheet() -> None:
    p = HapticDeviceParams()
    assert (p.mass, p.damping, p.stiffness) == (0.545, 2.0, 10.0)
    np.testing.assert_allclose(p.half_extents, [0.080, 0.060, 0.060])
    assert (p.peak_force, p.continuous_force) == (7.9, 0.88)
    assert p.control_period == 1e-3


@pytest.mark.parametrize(
    "bad",
    [
        {"mass": 0.0},
        {"damping": -1.0},
        {"stiffness": 0.0},
        {"workspace_width": -0.1},
        {"peak_force": 0.5},  # below the continuous force
        {"control_period": float("inf")},
        {"peak_duration": -1.0},
        {"mass": None},
    ],
)
def test_invalid_params_raise(bad: dict) -> None:
    with pytest.raises(InvalidParameter):
        HapticDeviceParams(**bad)


def test_equilibrium_is_hand_target_without_fixture_force() -> None:
    dev = HapticDevice(rest_position=(0.01, -0.01, 0.02))
    hand = np.array([0.05, 0.02, -0.01])
    for _ in range(20000):  # 20 s ≫ 1/(ζ ω_n) ≈ 0.55 s
        dev.step(hand)
    np.testing.assert_allclose(dev.position, hand, atol=1e-9)
    np.testing.assert_allclose(dev.velocity, 0.0, atol=1e-9)
    force = np.array([0.1, -0.2, 0.05])
    for _ in range(20000):
        dev.step(hand, force)
    np.testing.assert_allclose(dev.position, hand + force / 10.0, atol=1e-9)
    np.testing.assert_allclose(dev.equilibrium(hand, force), hand + force / 10.0)


def test_step_matches_ode_solution_of_3_1() -> None:
    params = HapticDeviceParams()
    dev = HapticDevice(params)
    hand = np.array([0.03, -0.02, 0.01])
    force = np.array([0.2, 0.1, -0.3])
    for _ in range(1500):
        dev.step(hand, force)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        x, v = y[:3], y[3:]
        acc = params.stiffness * hand + force - params.damping * v - params.stiffness * x
        return np.concatenate([v, acc / params.mass])

    sol = solve_ivp(rhs, (0.0, 1.5), np.zeros(6), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(dev.position, sol.y[:3, -1], atol=1e-9)
    np.testing.assert_allclose(dev.velocity, sol.y[3:, -1], atol=1e-8)
    assert dev.time == pytest.approx(1.5)


def test_exact_discretisation_is_step_size_independent() -> None:
    fine, coarse = HapticDevice(), HapticDevice()
    hand = np.array([0.02, 0.0, -0.03])
    for _ in range(1000):
        fine.step(hand, (0.1, 0, 0), dt=1e-3)
    for _ in range(20):
        coarse.step(hand, (0.1, 0, 0), dt=5e-2)
    np.testing.assert_allclose(fine.position, coarse.position, atol=1e-12)


def test_force_saturation_peak_then_continuous() -> None:
    params = HapticDeviceParams(peak_duration=0.5)
    dev = HapticDevice(params)
    demand = np.array([30.0, 40.0, 0.0])  # 50 N
    applied = dev.step(np.zeros(3), demand)
    assert float(np.linalg.norm(applied)) == pytest.approx(7.9)
    np.testing.assert_allclose(applied / np.linalg.norm(applied), [0.6, 0.8, 0.0])
    mags = []
    for _ in range(1000):
        mags.append(float(np.linalg.norm(dev.step(np.zeros(3), demand))))
    mags = np.array(mags)
    assert np.all(mags <= 7.9 + 1e-12)
    n_peak = int(np.sum(mags > 1.0))
    assert 0.45 / 1e-3 <= n_peak + 1 <= 0.51 / 1e-3  # peak held for ≈ peak_duration
    assert mags[-1] == pytest.approx(0.88)
    # A demand below the continuous rating passes unchanged and cools the limiter down.
    for _ in range(2000):
        out = dev.step(np.zeros(3), (0.0, 0.0, 0.5))
    np.testing.assert_allclose(out, [0.0, 0.0, 0.5])
    assert float(np.linalg.norm(dev.step(np.zeros(3), demand))) == pytest.approx(7.9)


def test_continuous_limit_only_when_no_peak_duration() -> None:
    dev = HapticDevice(HapticDeviceParams(peak_duration=0.0))
    assert float(np.linalg.norm(dev.step(np.zeros(3), (5.0, 0, 0)))) == pytest.approx(0.88)
    with pytest.raises(InvalidParameter):
        dev.step(np.zeros(3), (np.nan, 0, 0))
    with pytest.raises(InvalidParameter):
        dev.step(np.zeros(3), (0, 0, 0), dt=0.0)


def test_workspace_limits_clamp_position_and_velocity() -> None:
    dev = HapticDevice()
    far = np.array([1.0, -1.0, 0.01])  # far outside in x and y
    inside_all_along = True
    for _ in range(8000):
        dev.step(far)
        inside_all_along &= dev.in_workspace(dev.position)
    assert inside_all_along
    np.testing.assert_allclose(dev.position[:2], [0.08, -0.06])
    assert dev.velocity[0] == 0.0 and dev.velocity[1] == 0.0
    assert dev.position[2] == pytest.approx(0.01, abs=1e-6)  # free axis unaffected
    # The stylus leaves the wall again as soon as the hand comes back.
    for _ in range(5000):
        dev.step(np.zeros(3))
    np.testing.assert_allclose(dev.position, 0.0, atol=1e-5)
    assert HapticDevice(position=(0.5, 0.0, 0.0)).position[0] == pytest.approx(0.08)


def test_button_records_rising_edges() -> None:
    dev = HapticDevice()
    assert dev.set_button(True) is not None
    assert dev.set_button(True) is None  # held, no new press
    dev.set_button(False)
    for _ in range(500):
        dev.step((0.02, 0.0, 0.0))
    press = dev.click()
    assert press.time == pytest.approx(0.5)
    np.testing.assert_array_equal(press.position, dev.position)
    assert len(dev.presses) == 2 and not dev.button
    pts = dev.pop_captures()
    assert len(pts) == 2 and dev.presses == []
    np.testing.assert_allclose(pts[0], 0.0)


def test_hand_drifting_off_line_is_held_within_tolerance() -> None:
    """Master side of Fig. 4.1 at 1 kHz: hand drifts 30 mm off a line, the stylus does not.

    Expected margin: the hand spring pulls with at most k_h·30 mm = 0.3 N, balanced by the
    fixture at a deviation beyond the tolerance of 0.3 N / k = 0.6 mm; 1 mm margin is stated.
    """
    spring = SpringParams(stiffness=500.0, tolerance=0.002, damping=0.5, max_force=3.0)
    line = GuidanceFixture(LinePath((-0.07, 0.0, 0.0), (0.07, 0.0, 0.0)), spring)
    margin = 1e-3
    dev = HapticDevice(position=(-0.05, 0.0, 0.0))
    free = HapticDevice(position=(-0.05, 0.0, 0.0))
    worst, max_force_y, restoring_ok = 0.0, 0.0, True
    dt = 1e-3
    for i in range(4000):
        t = i * dt
        drift = min(0.03, 0.01 * t)  # 10 mm/s sideways, up to 30 mm
        hand = np.array([-0.05 + 0.025 * t, drift, 0.5 * drift])
        before = dev.position.copy()
        out = line.evaluate(before, dev.velocity)
        applied = dev.step(hand, out.force)
        free.step(hand)
        worst = max(worst, out.distance)
        if out.violated:
            # Restoring: the force points from the stylus back toward the line.
            restoring_ok &= float(applied @ (out.target - before)) >= 0.0
            max_force_y = max(max_force_y, -float(applied[1]))
    assert restoring_ok
    assert worst <= spring.tolerance + margin
    assert max_force_y > 0.2  # the operator feels ≈ k_h·drift pulling back
    off_line = float(np.hypot(free.position[1], free.position[2]))
    assert off_line > 0.03  # without the fixture the stylus follows the hand off the line
