"""The 1 kHz teleoperation loop of Fig. 4.1 (hapto_sim.teleop.loop) on the live-line scene.

Measured with these scenarios (hook on the stick, live-line structures present, default gains):
a 0.29 m line followed in 3 s: tool-tip error ≤ 7.1 mm after 0.5 s of settling (mean 2.5 mm while
moving), ≤ 1.6 mm from 1 s after the hand stops; a hand drifting 10 mm (master) off the line:
restoring force ≈ 0.094 N against the drift, slave command within 3.8 mm of the line, tool tip
within 7.0 mm; an admittance sphere across the path: the command never enters it (to 1e-15 m),
the tool tip penetrates at most 3.9 mm and lags the command by up to 14 mm while the command
slides round the border. The assertions below leave margin over these figures.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.kinematics import ArmKinematics
from hapto_sim.master import HapticDeviceParams
from hapto_sim.teleop import (
    StepRecord,
    TeleopConfig,
    TeleopLoop,
    TeleopRecording,
    compile_work_scene,
    replay,
)
from hapto_sim.virtual_fixtures import (
    FixtureMode,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    SphereRegion,
)

DT = 1e-3
CFG = TeleopConfig()
START = np.array(CFG.start_tip)
MAPPING = CFG.mapping
#: The slave line: from the start tool tip, 0.25 m ahead and 0.15 m to the right (clear of the
#: insulator string at x = 2.6 m); in master space 30 × 50 mm, inside the stylus workspace.
LINE_VECTOR = np.array([0.25, -0.15, 0.0])
LINE = LinePath(START, START + LINE_VECTOR)


def line_hand(n: int, t_start: float = 0.5, duration: float = 3.0) -> np.ndarray:
    """Hand targets (n, 3), master coordinates: rest, then along the line, then rest at its end."""
    t = np.arange(n) * DT
    s = np.clip((t - t_start) / duration, 0.0, 1.0)
    return MAPPING.to_master(START + np.outer(s, LINE_VECTOR))


def distance_to_line(points: np.ndarray) -> np.ndarray:
    return np.array([np.linalg.norm(p - LINE.closest(p)[0]) for p in points])


def make_loop(fixtures: object = None, config: TeleopConfig = CFG) -> TeleopLoop:
    return TeleopLoop(compile_work_scene("hook"), fixtures, config=config)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def line_run() -> TeleopRecording:
    loop = make_loop(GuidanceFixture(LINE))
    rec = loop.run(line_hand(5000))
    loop.close()
    return rec


# ------------------------------------------------------------------------------- tracking
def test_tool_tip_follows_the_line(line_run: TeleopRecording) -> None:
    rec = line_run
    err = np.linalg.norm(rec.tip_error, axis=1)
    assert np.all(np.isfinite(err))
    assert err[500:].max() < 0.010  # < 10 mm after settling, moving at 0.1 m/s
    assert err[4500:].max() < 0.003  # holding at the end of the line (the stylus settles)
    # The desired tool tip is the mapped stylus: on the line's axis within the fixture's 2 mm
    # tolerance (the stylus overshoots the line's end a little as it stops), and ending there.
    axis = LINE_VECTOR / np.linalg.norm(LINE_VECTOR)
    rel = rec.desired_tip - START
    off_axis = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    assert off_axis.max() < 0.002 + 1e-6
    np.testing.assert_allclose(rec.desired_tip[-1], START + LINE_VECTOR, atol=2e-3)
    assert np.linalg.norm(rec.tip[-1] - (START + LINE_VECTOR)) < 0.005


def test_joint_signals_are_bounded_and_the_stick_stays_horizontal(
    line_run: TeleopRecording,
) -> None:
    rec = line_run
    kin = ArmKinematics()
    assert not rec.valve_saturated.any()
    assert np.abs(rec.valve).max() < 10.0
    assert np.all(rec.ik_reached) and not rec.ik_wrist_limited.any()
    np.testing.assert_array_equal(rec.q_desired[:, 3], -(rec.q_desired[:, 1] + rec.q_desired[:, 2]))
    assert np.all(rec.q_desired[:, 4] == 0.0) and np.all(rec.q_desired[:, 5] == CFG.roll)
    assert np.all(rec.q_desired >= kin.lower - 1e-12) and np.all(rec.q_desired <= kin.upper + 1e-12)
    assert np.abs(rec.joint_error[500:]).max() < 0.01  # [rad]
    np.testing.assert_allclose(rec.joint_error, rec.q_desired - rec.q, atol=1e-15)


# ------------------------------------------------------------------------------- guidance force
def test_hand_drifting_off_the_line_feels_a_restoring_force() -> None:
    n = 4000
    hand = line_hand(n)
    # Drift, horizontal and perpendicular to the line, ramping to 10 mm (master) from 1 s to 2 s.
    perp_slave = np.array([LINE_VECTOR[1], -LINE_VECTOR[0], 0.0])
    perp = MAPPING.vector_to_master(perp_slave)
    perp /= np.linalg.norm(perp)
    t = np.arange(n) * DT
    hand = hand + np.clip(t - 1.0, 0.0, 1.0)[:, None] * 0.010 * perp
    loop = make_loop(GuidanceFixture(LINE))
    rec = loop.run(hand)
    loop.close()
    late = slice(2500, n)
    # The force pushes back against the drift (along the line's middle; near its end the
    # closest point becomes the end point), and is zero while the stylus is on the line.
    assert np.all(rec.force[2500:3500] @ perp < -0.05)
    assert np.all(rec.fixture_violated[late])
    away = rec.master[late] - MAPPING.to_master(
        np.array([LINE.closest(p)[0] for p in rec.slave_target[late]])
    )
    assert np.all(np.einsum("ij,ij->i", rec.force[late], away) < 0.0)
    assert np.all(rec.force[:500] == 0.0) and not rec.fixture_violated[:500].any()
    # The stylus is held near the line (fixture 500 N/m against the arm's 10 N/m): the slave
    # command stays within a few mm of the line, the tool tip too.
    assert distance_to_line(rec.desired_tip).max() < 0.006
    assert distance_to_line(rec.tip[500:]).max() < 0.012
    assert not rec.force_saturated.any()


def test_force_is_saturated_to_the_device_limit() -> None:
    stiff = GuidanceFixture(LINE)
    loop = make_loop(
        stiff, TeleopConfig(device=HapticDeviceParams(peak_force=0.1, continuous_force=0.05))
    )
    hand = np.tile(MAPPING.to_master(START) + np.array([0.02, 0.0, 0.0]), (300, 1))
    rec = loop.run(hand)
    loop.close()
    assert rec.force_saturated.any()
    assert np.linalg.norm(rec.force, axis=1).max() <= 0.1 + 1e-12
    assert np.all(
        np.linalg.norm(rec.force_requested, axis=1) >= np.linalg.norm(rec.force, axis=1) - 1e-12
    )


# ------------------------------------------------------------------------------- admittance
def test_admittance_region_is_never_entered_by_the_slave_command() -> None:
    # A sphere across the path, its centre 15 mm beside the line (a path through the very centre
    # is degenerate: the border projection has no preferred side to slide round).
    side = np.array([LINE_VECTOR[1], -LINE_VECTOR[0], 0.0]) / np.linalg.norm(LINE_VECTOR)
    centre = START + 0.5 * LINE_VECTOR + 0.015 * side
    radius = 0.04
    region = ForbiddenRegionFixture(SphereRegion(centre, radius), mode=FixtureMode.ADMITTANCE)
    loop = make_loop(region)
    rec = loop.run(line_hand(4500))
    loop.close()
    dist = np.linalg.norm(rec.desired_tip - centre, axis=1)
    assert dist.min() >= radius - 1e-9
    assert all(loop.fixtures.is_allowed(p) for p in rec.desired_tip)
    assert rec.admittance_active.sum() > 100  # the hand did pass through the sphere
    assert np.all(rec.force == 0.0)  # admittance type: no force
    # The slave slides around the border and reaches the end; the tool tip only grazes it.
    np.testing.assert_allclose(rec.desired_tip[-1], START + LINE_VECTOR, atol=2e-3)
    assert np.linalg.norm(rec.tip - centre, axis=1).min() > radius - 0.008
    assert np.linalg.norm(rec.tip_error, axis=1)[500:].max() < 0.025


def test_admittance_guidance_moves_the_slave_at_a_speed_proportional_to_the_force() -> None:
    """The thesis' admittance guidance (Section 2.2): the stylus is held at the slave command;
    the hand's force F_h = k_h·(h − r) drives the command along the line at K_a·(t·F_h), the
    force across the line moves nothing, and the command stays on the line."""
    gain = 0.02
    guide = GuidanceFixture(LINE, mode=FixtureMode.ADMITTANCE, admittance_gain=gain)
    loop = make_loop(guide)
    t_slave = LINE_VECTOR / np.linalg.norm(LINE_VECTOR)
    along = MAPPING.to_master(START + t_slave) - MAPPING.to_master(START)
    along /= np.linalg.norm(along)
    across = np.cross(along, (0.0, 0.0, 1.0))
    rest = loop.device.position.copy()
    hands = np.concatenate(
        [
            np.tile(rest + 0.006 * across, (300, 1)),  # across the line only
            np.tile(rest + 0.004 * along + 0.003 * across, (400, 1)),
            np.tile(rest + 0.008 * along, (400, 1)),
        ]
    )
    rec = loop.run(hands)
    loop.close()
    cmd = rec.desired_tip
    assert max(float(np.linalg.norm(p - LINE.closest(p)[0])) for p in cmd) < 1e-9
    np.testing.assert_allclose(cmd[299], cmd[0], atol=1e-12)  # across: no motion
    k_h = loop.device.params.stiffness
    f_h = k_h * (rec.hand[1:] - rec.master[:-1])  # the hand force of each step
    f_along = (f_h @ MAPPING.rotation.T) @ t_slave
    speed = (np.diff(cmd, axis=0) @ t_slave) / DT
    moving = slice(310, None)
    np.testing.assert_allclose(speed[moving], gain * f_along[moving], rtol=1e-6, atol=1e-9)
    assert speed[-100:].mean() > 1.5 * speed[400:700].mean() > 0.0
    assert np.all(rec.force[350:] @ along < 0.0)  # the held stylus pushes back on the hand


# ------------------------------------------------------------------------------- records
def test_records_have_the_documented_arrays_and_flags(line_run: TeleopRecording) -> None:
    rec = line_run
    n = len(rec)
    assert n == 5000
    widths = {"hand": 3, "master": 3, "force": 3, "force_requested": 3, "slave_target": 3}
    widths |= {"desired_tip": 3, "tip": 3, "tip_error": 3}
    widths |= {"q_desired": 6, "q": 6, "joint_error": 6, "valve": 6, "valve_saturated": 6}
    for name, w in widths.items():
        assert getattr(rec, name).shape == (n, w), name
    for name in (
        "button",
        "clutch_pressed",
        "force_saturated",
        "fixture_violated",
        "admittance_active",
        "command_rate_limited",
        "ik_reached",
        "ik_wrist_limited",
        "valve_saturated",
    ):
        assert getattr(rec, name).dtype == bool, name
    np.testing.assert_allclose(np.diff(rec.time), DT, atol=1e-12)
    np.testing.assert_allclose(rec.tip_error, rec.tip - rec.desired_tip, atol=1e-15)
    assert set(rec.as_dict()) == set(StepRecord._fields)


def test_step_returns_a_record_and_rejects_bad_input() -> None:
    loop = make_loop()
    rec = loop.step(np.zeros(3))
    assert isinstance(rec, StepRecord) and rec.time == 0.0
    assert not hasattr(loop, "records")  # the loop keeps no per-step history
    np.testing.assert_allclose(rec.desired_tip, START, atol=1e-8)
    np.testing.assert_allclose(rec.tip, START, atol=1e-8)
    for bad in ([np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0]):
        with pytest.raises(InvalidParameter):
            loop.step(bad)
    assert loop.time == pytest.approx(DT)
    loop.close()


def test_empty_recording_has_the_right_shapes() -> None:
    rec = TeleopRecording.from_records([])
    assert len(rec) == 0 and rec.q.shape == (0, 6) and rec.tip.shape == (0, 3)


# ------------------------------------------------------------------------------- clutch, button
def test_clutch_holds_the_slave_target_and_reengages_without_a_jump() -> None:
    loop = make_loop()
    n = 1500
    t = np.arange(n) * DT
    hand = np.outer(np.clip(t / 1.0, 0.0, 1.0), [0.03, 0.0, 0.0])
    clutch = (t >= 0.3) & (t < 0.8)
    rec = loop.run(hand, clutch_pressed=clutch)
    loop.close()
    held = rec.slave_target[clutch]
    assert np.ptp(held, axis=0).max() == 0.0  # target frozen while clutched
    steps = np.linalg.norm(np.diff(rec.slave_target, axis=0), axis=1)
    assert steps.max() < 1e-3  # no jump on re-engagement
    assert rec.clutch_pressed.sum() == clutch.sum()


def test_button_press_captures_the_stylus_position() -> None:
    loop = make_loop()
    buttons = np.zeros(200, bool)
    buttons[100:110] = True
    rec = loop.run(np.zeros((200, 3)), buttons=buttons)
    assert len(loop.device.presses) == 1
    np.testing.assert_allclose(loop.device.presses[0].position, rec.master[99], atol=1e-12)
    loop.close()


# ------------------------------------------------------------------------------- reach, replay
def test_unreachable_command_is_clamped_and_flagged() -> None:
    cfg = TeleopConfig(mapping_scale=40.0, max_command_speed=None)
    loop = make_loop(config=cfg)
    rec = loop.run(np.tile([0.0, 0.06, 0.06], (400, 1)))  # 2.4 m ahead, 2.4 m up in the slave
    loop.close()
    assert not rec.ik_reached[-1]
    assert np.all(np.isfinite(rec.q_desired))
    assert np.linalg.norm(rec.desired_tip[-1] - rec.slave_target[-1]) > 0.5


def test_replay_from_seed_and_inputs_is_exact() -> None:
    rng = np.random.default_rng(7)
    n = 600
    hand = np.cumsum(rng.normal(0.0, 2e-4, (n, 3)), axis=0)
    clutch = np.zeros(n, bool)
    clutch[200:300] = True
    buttons = np.zeros(n, bool)
    buttons[400:420] = True
    cfg = TeleopConfig(sensor_noise=1e-5, seed=11)
    first = make_loop(GuidanceFixture(LINE), cfg)
    rec = first.run(hand, buttons, clutch)
    first.close()
    again = replay(make_loop(GuidanceFixture(LINE), cfg), rec)
    for name, value in rec.as_dict().items():
        np.testing.assert_array_equal(getattr(again, name), value, err_msg=name)
    other = make_loop(GuidanceFixture(LINE), TeleopConfig(sensor_noise=1e-5, seed=12)).run(
        hand, buttons, clutch
    )
    assert not np.array_equal(other.q, rec.q)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"control_period": 0.0},
        {"mapping_scale": -1.0},
        {"sensor_noise": -1e-3},
        {"seed": -1},
        {"start_tip": (1.0, 2.0)},
        {"max_command_speed": 0.0},
        {"roll": float("nan")},
    ],
)
def test_invalid_config_raises(kwargs: dict[str, object]) -> None:
    with pytest.raises(InvalidParameter):
        TeleopConfig(**kwargs)  # type: ignore[arg-type]


def test_unreachable_start_and_bad_period_raise() -> None:
    with pytest.raises(InvalidParameter):
        make_loop(config=TeleopConfig(start_tip=(6.0, 0.0, 1.3)))
    with pytest.raises(InvalidParameter):
        make_loop(config=TeleopConfig(control_period=1.5e-3))


def _switch_on_run(ramp_time: float) -> tuple[float, float, float]:
    """Hand at rest; at 0.5 s a guidance line 10 cm (slave) beside the tool comes on.

    Returns the largest tool-tip error [m] and valve signal [V] from then on, and the tool's
    distance to the line at the end [m]."""
    loop = make_loop(config=TeleopConfig(fixture_ramp_time=ramp_time))
    side = np.array([0.0, 0.1, 0.0])
    line = GuidanceFixture(LinePath(START + side - [0.2, 0, 0], START + side + [0.2, 0, 0]))
    err = volts = 0.0
    with loop:
        for k in range(4000):
            if k == 500:
                loop.set_fixtures([line])
            rec = loop.step(np.zeros(3))
            if k >= 500:
                err = max(err, float(np.linalg.norm(rec.tip_error)))
                volts = max(volts, float(np.abs(rec.valve).max()))
    return err, volts, float(np.linalg.norm(rec.tip - (START + side)))


def test_a_fixture_switched_on_10cm_away_engages_smoothly() -> None:
    err, volts, dist = _switch_on_run(CFG.fixture_ramp_time)
    assert err < 0.015 and volts < 5.0, (err, volts)
    assert dist < 0.01  # and it did pull the tool onto the line
    jolt_err, _, _ = _switch_on_run(0.0)  # switched on at once: the stylus snaps over
    assert jolt_err > 2.0 * err, (jolt_err, err)


def test_fixture_weights_ramp_in_only_the_new_fixtures() -> None:
    loop = make_loop()
    keep = GuidanceFixture(LinePath(START, START + LINE_VECTOR))
    loop.set_fixtures([keep])  # t = 0
    assert loop.fixture_weights() is not None and loop.fixture_weights()[0] == 0.0
    t_half = 0.5 * CFG.fixture_ramp_time
    assert loop.fixture_weights(t_half)[0] == pytest.approx(0.5)
    assert loop.fixture_weights(CFG.fixture_ramp_time) is None  # fully engaged
    ball = ForbiddenRegionFixture(SphereRegion(START + [0.3, 0, 0], 0.05))
    loop.set_fixtures([keep, ball])
    w = loop.fixture_weights(t_half)
    assert w is not None and w[0] == 1.0 and w[1] == pytest.approx(0.5)
