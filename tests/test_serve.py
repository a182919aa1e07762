"""``hapto-sim serve``: the browser training app, its physics pacing, sessions, faults and replay.

The browser test drives Debian's Chromium headless through Playwright (skipped with the reason
when either is missing). A gizmo drag is simulated on the server's real message path: a
``TransformControlsUpdateMessage`` from the browser's client id is dispatched through its
websocket connection, so viser's ``on_update`` machinery and the app's handler run as for a drag.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest
import viser
from viser import _messages

from hapto_sim.exceptions import SimulationDiverged
from hapto_sim.hydraulics import installed
from hapto_sim.kinematics.arm_model import ARM_JOINTS
from hapto_sim.logs import read_log
from hapto_sim.paths import FREE_PRACTICE_TASK
from hapto_sim.session import Command, Inputs, Session, SessionState
from hapto_sim.session.report import report_markdown
from hapto_sim.tasks import load_task
from hapto_sim.ui.app import Frame, ServeApp
from hapto_sim.ui.browser import ViserPage
from hapto_sim.ui.fixture_view import FixtureState, FixtureView, fixture_state
from hapto_sim.ui.pacer import Pacer
from hapto_sim.ui.panel import GIZMO_OFFSET
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    CirclePath,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    PolylinePath,
    SphereRegion,
    SpringParams,
)

TASK_TOML = """\
[task]
name = "follow_line"
title = "Follow a line"
description = "Slide the hook along the guidance line, clear of the keep-out sphere."
scene = "liveline/scene_hook.xml"
tool = "hook"
timeout = 120

[mapping]
scale = 5.0
rotation = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
offset = [2.2, 0.0, 1.35]

[[fixtures]]
name = "line"
type = "guidance"
kind = "line"
points = [[2.2, 0.0, 1.35], [2.2, 0.3, 1.35]]
tolerance = 0.01

[[fixtures]]
name = "keep_out"
type = "forbidden"
kind = "sphere"
points = [[2.45, 0.0, 1.2]]
radius = 0.05

[[fixtures]]
name = "arc"
type = "guidance"
kind = "circle"
points = [[2.2, 0.0, 1.2], [2.3, 0.0, 1.2]]

[[phases]]
name = "approach"
instructions = "Bring the hook onto the line."
fixtures = ["line", "keep_out"]
until = "duration"
duration = 0.5

[[phases]]
name = "slide"
instructions = "Slide the hook along the line, then press Next phase."
skippable = true
fixtures = ["line", "keep_out"]
until = "operator"

[[phases]]
name = "circle"
instructions = "Follow the circle, then press Next phase."
skippable = true
fixtures = ["arc"]
until = "operator"

[[failure]]
kind = "timeout"
timeout = 120
"""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (as of now)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def port_is_free(port: int) -> bool:
    """Whether a listening socket can be bound to ``port`` on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
            sock.listen(1)
        except OSError:
            return False
        return True


def wait_for(predicate: Callable[[], bool], timeout: float = 15.0) -> bool:
    """Poll ``predicate`` until true or ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.fixture
def task_dir(tmp_path: Path) -> Path:
    d = tmp_path / "tasks"
    d.mkdir()
    (d / "follow_line.toml").write_text(TASK_TOML)
    return d


def drag_gizmo(app: ServeApp, client: viser.ClientHandle, position: np.ndarray) -> None:
    """Deliver a gizmo update from ``client`` through viser's incoming-message path."""
    msg = _messages.TransformControlsUpdateMessage(
        name="/hand",
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=tuple(float(v) for v in position),
        owner=str(client.client_id),
    )
    conn = client._websock_connection
    assert app.server is not None
    fut = asyncio.run_coroutine_threadsafe(
        conn._handle_incoming_message(client.client_id, msg), app.server.get_event_loop()
    )
    fut.result(5.0)


def project_to_canvas(camera: viser.CameraHandle, point: np.ndarray, box: dict) -> np.ndarray:
    """Page pixel (x, y) of a world point seen by a client's perspective camera."""
    pos, look = np.asarray(camera.position), np.asarray(camera.look_at)
    forward = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(forward, np.asarray(camera.up_direction))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(point) - pos
    t = math.tan(camera.fov / 2.0)
    ndc = np.array(
        [(d @ right) / ((d @ forward) * t * camera.aspect), (d @ up) / ((d @ forward) * t)]
    )
    return np.array(
        [box["x"] + (ndc[0] + 1) / 2 * box["width"], box["y"] + (1 - ndc[1]) / 2 * box["height"]]
    )


def mouse_drag_gizmo_axis(
    page: ViserPage, camera: viser.CameraHandle, centre: np.ndarray, axis: np.ndarray
) -> None:
    """Drag the gizmo's translation arrow along ``axis`` by 0.1 m with the mouse."""
    box = page.canvas_box()
    grab = centre + 0.24 * axis  # on the arrow (the gizmo's scale is 0.3 m)
    a = project_to_canvas(camera, grab, box)
    b = project_to_canvas(camera, grab + 0.1 * axis, box)
    mouse = page.page.mouse
    mouse.move(*a)
    page.wait_frames(2)
    mouse.down()
    for k in range(1, 11):
        mouse.move(*(a + (b - a) * k / 10))
        page.page.wait_for_timeout(30)
    mouse.up()
    page.wait_frames(2)


# -- the physics pacer ------------------------------------------------------------------------


def test_pacer_follows_the_wall_clock_at_1khz() -> None:
    count = [0]
    first: list[float] = []

    def step() -> None:
        if not first:
            first.append(time.perf_counter())
        count[0] += 1

    pacer = Pacer(step, rate=1000.0)
    pacer.start()
    time.sleep(0.6)
    pacer.stop()
    wall = time.perf_counter() - first[0]  # from the thread's first step: no start-up latency
    assert pacer.error is None
    assert count[0] == pacer.steps
    # Every period of the wall clock is either run or counted as dropped (a loaded machine may
    # starve the thread), and never more than the clock allows; the reported factor is what was
    # delivered in this run.
    assert abs(pacer.steps + pacer.dropped - 1000.0 * wall) < 0.08 * 1000.0 * wall + 2
    delivered = pacer.steps / (1000.0 * wall)
    assert pacer.realtime_factor == pytest.approx(delivered, rel=0.2)


def test_pacer_that_cannot_keep_up_runs_flat_out_and_reports_it() -> None:
    pacer = Pacer(lambda: time.sleep(0.002), rate=1000.0, max_batch=5)  # 2 ms per 1 ms step
    t0 = time.perf_counter()
    pacer.start()
    time.sleep(0.5)
    pacer.stop()
    # What the machine delivered: each step sleeps ≥ 2 ms (longer on a loaded machine).
    delivered = pacer.steps / (1000.0 * (time.perf_counter() - t0))
    assert 0.0 < delivered <= 0.55
    assert 0.0 < pacer.realtime_factor < 0.7
    assert pacer.realtime_factor == pytest.approx(delivered, rel=0.5)
    assert pacer.dropped > 0


class _CountingPacer:
    """Stands in for the app's pacer: counts the wake-ups the app asks for."""

    steps = 0

    def __init__(self) -> None:
        self.wakes = 0
        self.wake_period = 0.0
        self.coalesce = 0.0

    def wake(self) -> None:
        self.wakes += 1


def test_inputs_wake_the_physics_and_a_held_hand_is_built_once(
    task_dir: Path, tmp_path: Path
) -> None:
    """A gizmo drag, the stylus button and the clutch wake the physics thread (it sleeps four
    blocks otherwise); the block of a held hand is built once, read-only, and again for a new
    hand. Each call runs every frame begun (frames at multiples of two blocks), whatever is
    due: every call ends on the frame grid."""
    app = ServeApp(task_dir / "follow_line.toml", port=0, log_dir=tmp_path, tasks_dir=task_dir)
    pacer = _CountingPacer()
    app.pacer = pacer  # type: ignore[assignment]
    try:
        app.session.start()
        with Session.physics_context():
            assert app._physics_step() == 20
            assert app._held is not None
            block = app._held[1][20]
            assert not block.hands.flags.writeable
            app._physics_step()
            assert app._held[1][20] is block  # the same inputs: not built again
            app._physics_step(40)  # a longer call: its own block, the first one kept
            assert app._held[1][20] is block and len(app._held[1][40]) == 40
            world = app.hand_world_position() + np.array([0.0, 0.01, 0.0])
            app.on_hand_moved(app.controller_id, world)
            assert pacer.wakes == 1
            app._physics_step()
            assert app._held[1][20] is not block and list(app._held[1]) == [20]
            np.testing.assert_allclose(app._held[1][20].hands[0], app.input.hand)
            # Every frame begun (frames at multiples of two blocks) in one call, whatever is
            # due: one period due (a wake on input) runs a frame, forty (the pacer's regular
            # wake) two; a batch's end (every 100) cuts a call, the pacer calls again.
            for due, ran in ((1, 20), (40, 40), (60, 40), (13, 20), (21, 40), (40, 40)):
                assert app._physics_step(due) == ran
            assert app.session.run.steps == 300
            app.set_render_mode(None, True)  # the light rendering: three blocks a frame
            assert app._physics_step(60) == 60  # to 360, a multiple of 30
            assert app._physics_step(60) == 40  # the batch's end at 400
            assert app._physics_step(50) == 50  # every frame begun: to 450 (30 × 15)
            app.set_render_mode(None, False)
            assert app._physics_step(1) == 10  # back on the grid of 20
            assert app.session.run.steps % 20 == 0
        app.press_button(app.controller_id)  # type: ignore[arg-type]
        app.set_clutch(app.controller_id, True)  # type: ignore[arg-type]
        assert pacer.wakes == 3
        # Two frames per regular wake: four blocks; the light rendering (30 poses a second)
        # takes three blocks a frame.
        # An input waits at most a frame period.
        assert app._wake_period() == pytest.approx(0.04)
        assert app._input_wait() == pytest.approx(0.02)
        app.set_render_mode(None, True)
        assert pacer.wake_period == pytest.approx(0.06)
        assert pacer.coalesce == pytest.approx(0.03)
        app.set_render_mode(None, False)
        assert pacer.wake_period == pytest.approx(0.04)
        assert pacer.coalesce == pytest.approx(0.02)
    finally:
        app.session.close()


def test_the_frames_of_a_wake_reach_the_ui_one_frame_period_apart(
    task_dir: Path, tmp_path: Path
) -> None:
    """Frames built back to back (a regular wake runs two frames' blocks in one call, the first
    frame taken inside it) reach the UI one frame period (20 ms) apart, the first at once; a
    new input's frame is shown at once and drops those still waiting."""
    app = ServeApp(task_dir / "follow_line.toml", port=0, log_dir=tmp_path, tasks_dir=task_dir)
    app.pacer = _CountingPacer()  # type: ignore[assignment]
    try:
        app.session.start()
        with Session.physics_context():
            app._physics_step(20)
            app._physics_step(40)  # one call, two frames: the second inside it
            (t0, f0), (t1, f1), (t2, f2) = app._shown
            assert f2 is app._frame and app._frame_steps == 60
            assert (t1 - t0, t2 - t1) == (pytest.approx(0.02), pytest.approx(0.02))
            assert len(app._plot) == 3  # a plot sample at every frame too
            assert app._ui_frame(t0) is f0 and app._ui_frame(t1 - 1e-4) is f0
            assert app._ui_frame(t1) is f1 and app._ui_frame(t2 + 1.0) is f2
            world = app.hand_world_position() + np.array([0.0, 0.01, 0.0])
            app.on_hand_moved(app.controller_id, world)
            app._physics_step(1)
            assert len(app._shown) == 1 and app._ui_frame() is app._frame
            assert app._frame.seq == app.input.seq
            assert app._frame_steps % 20 == 0  # on the frame grid like every other frame
    finally:
        app.session.close()


def test_a_frame_inside_a_call_is_the_state_at_its_period(task_dir: Path, tmp_path: Path) -> None:
    """The frame a call takes at a frame's period inside it (``TaskRun.block_hook``) is the
    frame a call ending there takes: the same poses, stylus, forces and plot sample, bit for
    bit; the hook leaves the run as a call without it would (the same next frame)."""

    def frames(dues: tuple[int, ...], log: Path) -> tuple[list[Frame], list[tuple[float, ...]]]:
        app = ServeApp(task_dir / "follow_line.toml", port=0, log_dir=log, tasks_dir=task_dir)
        app.pacer = _CountingPacer()  # type: ignore[assignment]
        app.session.start()
        centre = app.hand_world_position()
        app.on_hand_moved(app.controller_id, centre + 0.01, stamp=0.0)
        got = []
        try:
            with Session.physics_context():
                for due in dues:
                    app._physics_step(due)
                    got.extend(f for _, f in app._shown if all(f is not g for g in got))
        finally:
            app.session.close()
        return got, list(app._plot)

    one, plot_one = frames((20, 40, 40), tmp_path / "a")  # a frame inside each 40-period call
    two, plot_two = frames((20, 20, 20, 20, 20), tmp_path / "b")
    assert len(one) == len(two) == 5 and len(plot_one) == len(plot_two) == 5
    for a, b in zip(one, two, strict=True):
        for x, y in zip(a[:6], b[:6], strict=True):
            np.testing.assert_array_equal(x, y)
    assert plot_one == plot_two


def test_each_drag_a_wake_runs_is_one_latency_sample(task_dir: Path, tmp_path: Path) -> None:
    """Two drags that wait for the same wake (the pacer coalesces inputs within a frame) are
    two samples of drag → physics, the older one the longer: the meter does not keep only the
    newest (which waited least). A target set by code is no drag."""
    app = ServeApp(task_dir / "follow_line.toml", port=0, log_dir=tmp_path, tasks_dir=task_dir)
    app.pacer = _CountingPacer()  # type: ignore[assignment]
    try:
        app.session.start()
        centre = app.hand_world_position()
        with Session.physics_context():
            app._physics_step(20)
            now = time.perf_counter()
            app.on_hand_moved(app.controller_id, centre + 0.01, stamp=now - 0.015)
            app.on_hand_moved(app.controller_id, centre + 0.02, stamp=now - 0.002)
            app._physics_step(1)
            assert app.drag_to_physics.count == 2
            older, newer = app.drag_to_physics._samples
            assert older >= 0.015 and newer >= 0.002 and older - newer == pytest.approx(0.013)
            app._physics_step(20)  # no new drag: no sample
            app.input.set_hand(np.zeros(3), stamp=0.0)
            app._physics_step(20)
            assert app.drag_to_physics.count == 2
    finally:
        app.session.close()


def test_a_session_stepped_as_serve_wakes_replays_identically(
    task_dir: Path, tmp_path: Path
) -> None:
    """Batches of the blocks due (two a regular wake, one or two on an input's wake), hand
    moves, a button press and the clutch between them: the log replays bit for bit."""
    from hapto_sim.session import replay_log

    app = ServeApp(task_dir / "follow_line.toml", port=0, log_dir=tmp_path, tasks_dir=task_dir)
    app.pacer = _CountingPacer()  # type: ignore[assignment]
    app.session.start()
    centre = app.hand_world_position()
    with Session.physics_context():
        for k in range(150):
            if k % 3 == 0:  # a drag: the pacer then runs what is due at once
                offset = 0.02 * np.array([math.cos(k / 20), math.sin(k / 20), 0.0])
                app.on_hand_moved(app.controller_id, centre + offset)
            if k == 40:
                app.press_button(app.controller_id)  # type: ignore[arg-type]
            if k in (70, 90):
                app.set_clutch(app.controller_id, k == 70)  # type: ignore[arg-type]
            app._physics_step((1, 13, 20, 7, 25, 40)[k % 6])
    steps = app.session.run.steps
    assert steps > 2000
    (log,) = app.session.log_paths
    app.session.close("done")
    replayed = replay_log(log)
    assert replayed.identical and replayed.steps == steps
    assert replayed.keyframes >= 3  # every second and the last state, compared bit for bit


@pytest.mark.parametrize("bilateral", [False, True])
def test_a_snapshot_draws_the_last_record_through_the_start_mapping(
    task_dir: Path, tmp_path: Path, bilateral: bool
) -> None:
    """Session.snapshot's plain-float drawing (serve's UI frame) agrees with the mapping's own
    array transforms: the stylus, the fixture and felt forces, the tip, the plot signals; an
    unstepped snapshot draws the device at rest with no force."""
    from hapto_sim.session.inputs import held_inputs

    s = Session(load_task(task_dir / "follow_line.toml"), bilateral=bilateral, block_periods=10)
    try:
        with Session.physics_context():
            rest = s.snapshot(False)
            np.testing.assert_allclose(
                rest.stylus, s.world_from_hand(s.run.loop.device.position), rtol=0, atol=1e-15
            )
            assert not rest.force.any() and not rest.felt_force.any() and rest.signals is None
            s.start()
            hand = s.hand_from_world(s.world_from_hand(s.run.loop.device.position) + 0.02)
            while s.run.steps < 300:  # bilateral: period by period
                s.step_block(held_inputs(hand, False, False, s.block_room()))
            snap = s.snapshot(True)
        rec = s.run.last
        assert rec is not None
        fixture, felt = s.run.force_split(rec)
        rot = np.asarray(s.mapping.rotation)
        assert np.linalg.norm(fixture) > 0.01  # the guidance spring pulls
        assert (np.linalg.norm(felt) > 0.0) == bilateral
        np.testing.assert_allclose(snap.stylus, s.world_from_hand(rec.master), rtol=0, atol=1e-15)
        np.testing.assert_allclose(snap.force, rot @ fixture, rtol=0, atol=1e-12)
        np.testing.assert_allclose(snap.felt_force, rot @ felt, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(snap.tip, rec.tip)
        np.testing.assert_array_equal(snap.xpos, s.run.data.xpos)
        assert not np.shares_memory(snap.xpos, s.run.data.xpos)
        assert snap.signals is not None
        assert snap.signals[0] == s.elapsed
        assert snap.signals[1] == pytest.approx(1e3 * np.linalg.norm(rec.tip_error), rel=1e-12)
        assert snap.signals[2] == pytest.approx(np.linalg.norm(rec.force), rel=1e-12)
        assert snap.signals[3:] == tuple(rec.valve.tolist())
    finally:
        s.close()


# -- session, score, fixtures (headless) ------------------------------------------------------


def test_fixture_colour_states_on_approach_and_violation() -> None:
    line = GuidanceFixture(LinePath([0, 0, 0], [1, 0, 0]), spring=SpringParams(tolerance=0.01))
    assert fixture_state(line, np.array([0.5, 0.005, 0])) is FixtureState.ACTIVE
    assert fixture_state(line, np.array([0.5, 0.015, 0])) is FixtureState.NEAR
    assert fixture_state(line, np.array([0.5, 0.05, 0])) is FixtureState.VIOLATED
    assert fixture_state(line, np.array([0.5, 0.05, 0]), active=False) is FixtureState.OFF
    ball = ForbiddenRegionFixture(SphereRegion([0, 0, 0], 0.1))
    assert fixture_state(ball, np.array([0.2, 0, 0])) is FixtureState.ACTIVE
    assert fixture_state(ball, np.array([0.115, 0, 0])) is FixtureState.NEAR  # 15 mm away
    assert fixture_state(ball, np.array([0.05, 0, 0])) is FixtureState.VIOLATED


def test_fixture_view_draws_every_kind_and_recolours_on_change() -> None:
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        fixtures = {
            "line": GuidanceFixture(LinePath([0, 0, 0], [1, 0, 0])),
            "circle": GuidanceFixture(CirclePath([0, 0, 1], 0.2)),
            "poly": GuidanceFixture(PolylinePath([[0, 0, 0], [0, 1, 0], [1, 1, 0]])),
            "sphere": ForbiddenRegionFixture(SphereRegion([2, 0, 0], 0.1)),
            "capsule": ForbiddenRegionFixture(CapsuleRegion([0, 2, 0], [0, 2, 1], 0.05)),
            "box": ForbiddenRegionFixture(BoxRegion([3, 0, 0], [0.1, 0.2, 0.3])),
        }
        view = FixtureView(srv, fixtures)
        assert set(view.nodes) == set(fixtures)
        assert len(view.nodes["line"]) == 2  # centre line + tolerance tube
        tube = view.nodes["circle"][1]
        assert np.ptp(np.asarray(tube.vertices)[:, 0]) == pytest.approx(0.4, abs=0.02)
        states = view.update(np.array([2.05, 0, 0]), active=list(fixtures))
        assert states["sphere"] is FixtureState.VIOLATED
        red = tuple(int(c) for c in view.nodes["sphere"][0].color)
        states = view.update(np.array([2.5, 0, 0]), active=list(fixtures))
        assert states["sphere"] is FixtureState.ACTIVE
        assert tuple(int(c) for c in view.nodes["sphere"][0].color) != red
        view.remove()
    finally:
        srv.stop()


def test_session_holds_the_arm_when_paused_and_writes_a_readable_log(
    task_dir: Path, tmp_path: Path
) -> None:
    task = load_task(task_dir / "follow_line.toml")
    session = Session(task, log_dir=tmp_path / "logs", log_prefix="t_")
    try:
        assert session.state is SessionState.IDLE and not session.log_paths[0].exists()
        assert session.score() is None  # no score before the start
        session.start()
        assert session.state is SessionState.RUNNING
        assert set(session.fixtures) == {"line", "keep_out", "arc"}
        assert session.active_fixtures == ("line", "keep_out")
        run = session.run
        hyd = np.asarray(run.loop.hydraulics.actuator_ids)
        with installed():
            for k in range(700):
                hand = np.array([0.0, 0.0, 0.01 * min(k / 300, 1.0)])
                session.step(Inputs(hand, button=200 <= k < 250))
            assert session.phase == "slide"  # the 0.5 s phase ended by its duration
            assert session.active_fixtures == ("line", "keep_out")
            assert [e["kind"] for e in run.events].count("capture") == 1  # the stylus button
            assert np.any(run.data.ctrl[hyd] != 0.0)
            session.pause("test")
            assert session.state is SessionState.PAUSED
            q, t = run.loop.joint_angles(), session.elapsed
            for _ in range(300):
                assert session.step(Inputs(np.array([0.0, 0.05, 0.0]))) is False  # not stepped
            assert np.all(run.data.ctrl[hyd] == 0.0)  # valves closed
            assert np.array_equal(run.loop.joint_angles(), q)  # held
            assert session.elapsed == t  # the timers stop
        # The paused log is readable (flushed) before it is closed.
        (log_path,) = session.log_paths
        log = read_log(log_path)
        assert len(log["inputs"]) == 700 and log.truncated
        assert [e.kind for e in log.events_of("pause")] == ["pause"]
        assert len(log["slave"]) == 70
        assert log.events_of("capture")
        with installed():
            session.start()  # resume
            session.step(Inputs(np.array([0.0, 0.0, 0.01])))
            session.command(Command.NEXT_PHASE)
            assert session.phase == "circle" and session.active_fixtures == ("arc",)
            session.step(Inputs(np.array([0.0, 0.0, 0.01])))
            session.command(Command.NEXT_PHASE)
        assert session.state is SessionState.PASSED, session.reason
        assert "Report: Follow a line" in report_markdown(session)
        log = read_log(log_path)
        assert log.complete and log.summary["completed"] is True
        assert log.summary["score"] == session.score().as_dict()  # type: ignore[union-attr]
    finally:
        session.close()


def test_a_simulation_error_ends_the_session_and_keeps_the_log(
    task_dir: Path, tmp_path: Path
) -> None:
    app = ServeApp(task_dir / "follow_line.toml", port=free_port(), log_dir=tmp_path).start()
    try:
        app.start_session()
        assert wait_for(lambda: app.session.run.steps > 200)

        def diverge(*args: object, **kwargs: object) -> None:
            raise SimulationDiverged("simulation diverged: non-finite pressures at t = 1 s")

        with app.lock:  # the per-period step and the session engine's block step (its runs
            # of blocks, one runner a batch)
            loop = app.session.run.loop
            loop.step = diverge  # type: ignore[method-assign]
            loop.rows_runner = lambda *arrays: diverge  # type: ignore[method-assign]
        # The physics thread records the divergence just after it ends the session.
        assert wait_for(lambda: app.session.state is SessionState.FAILED and app.diverged)
        assert app.session.reason.startswith("simulation diverged: non-finite pressures")
        assert app.diverged == ["Follow a line: " + app.session.reason]  # serve exits 1
        assert app.pacer is not None and app.pacer.running  # still serving
        (log_path,) = app.session.log_paths
        log = read_log(log_path)
        assert log.complete and "non-finite" in str(log.aborted or log.summary)
        app.reset_session()
        assert app.session.state is SessionState.IDLE
    finally:
        app.stop()


def test_free_practice_is_a_task_file_and_runs_until_finished(tmp_path: Path) -> None:
    session = Session(load_task(FREE_PRACTICE_TASK))
    try:
        assert session.task.title == "Free practice" and not session.fixtures
        session.start()
        with installed():
            for _ in range(100):
                assert session.step(Inputs(np.array([0.0, 0.01, 0.0])))
        assert session.state is SessionState.RUNNING
        session.command(Command.NEXT_PHASE)
        assert session.state is SessionState.PASSED, session.reason
        assert session.log_paths == []
    finally:
        session.close()


# -- the server -------------------------------------------------------------------------------


def test_cli_binds_loopback_by_default() -> None:
    from hapto_sim.cli import build_parser

    args = build_parser().parse_args(["serve"])
    assert args.host == "127.0.0.1" and args.port == 8080 and args.log_dir is None  # per user
    args = build_parser().parse_args(["serve", "--host", "0.0.0.0", "--port", "9000"])
    assert args.host == "0.0.0.0" and args.port == 9000


def test_server_serves_the_page_and_frees_its_port_on_stop(tmp_path: Path) -> None:
    port = free_port()
    app = ServeApp(port=port, log_dir=tmp_path / "logs").start()
    try:
        assert app.server is not None and app.server.get_host() == "127.0.0.1"
        assert not port_is_free(port)
        with urllib.request.urlopen(app.url, timeout=10) as response:
            assert response.status == 200
        # Idle (no session started): the pacer sleeps instead of stepping a resting scene at
        # 1 kHz (issue 14), so it runs but hardly simulates and hardly costs CPU.
        assert wait_for(lambda: app.pacer is not None and app.pacer.running, 5)
        time.sleep(0.5)
        assert app.pacer is not None and app.pacer.error is None
        assert app.pacer.realtime_factor < 0.2 and app.pacer.cpu_fraction < 0.05
    finally:
        app.stop()
    assert port_is_free(port)


def test_task_dropdown_switches_sessions_and_survives_a_bad_file(task_dir: Path) -> None:
    (task_dir / "broken.toml").write_text("[task]\nname = 3\n")
    app = ServeApp(port=free_port(), tasks_dir=task_dir, record=False).start()
    try:
        assert app.task_labels() == ["Free practice", "broken", "follow_line"]
        assert app.session.title == "Free practice" and app.fixture_view is not None
        assert not app.fixture_view.fixtures
        view = app.scene_view
        assert app.select_task(None, "broken") is False  # the current session stays
        assert app.task_label == "Free practice"
        assert app.select_task(None, "follow_line") is True
        assert app.session.title == "Follow a line"
        assert set(app.fixture_view.fixtures) == {"line", "keep_out", "arc"}
        assert app.scene_view is view  # same scene: the geometry is not sent again
        assert app.select_task(None, "Free practice") is True
        assert not app.fixture_view.fixtures
    finally:
        app.stop()


def test_replay_poses_the_scene_from_the_log(task_dir: Path, tmp_path: Path) -> None:
    app = ServeApp(
        task_dir / "follow_line.toml", port=free_port(), log_dir=tmp_path / "logs"
    ).start()
    try:
        # the hand target before the start: from the first period on, whenever this thread
        # runs (set after it, a loaded machine could run the physics for a while first, and the
        # tool then moved less than the centimetre asked below)
        app.input.set_hand(np.array([0.02, 0.02, 0.01]))
        app.start_session()
        assert wait_for(lambda: app.session.elapsed > 1.0)
        (log_path,) = app.session.log_paths
        app.reset_session()  # closes the log
        assert app.session.state is SessionState.IDLE
        replay = app.load_replay(None, log_path.name)
        assert replay is not None and replay.duration > 0.9
        log = read_log(log_path)
        assert log.complete
        assert app.scene_view is not None
        # The tool head's body: it moves by centimetres (viser skips sub-0.01 mm changes).
        body = int(app.model.site_bodyid[app.session.run.tip_site_id])
        assert body in app.scene_view.moving_body_ids
        slave, hardware = log["slave"], log["hardware"]
        positions = []
        for t in (replay.start, 0.5 * (replay.start + replay.end), replay.end):
            app.seek_replay(None, t)
            data = mujoco.MjData(app.model)
            if t > slave.t[-1]:  # after the last observation: the final key frame
                assert log.keyframes[-1].final and t == log.keyframes[-1].t == replay.end
                data.qpos[:] = log.keyframes[-1].mujoco["qpos"]
            else:  # the pose from the log's own observations at (or before) t
                i = int(np.searchsorted(slave.t, t, side="right")) - 1
                for j, name in enumerate(ARM_JOINTS):
                    data.joint(name).qpos[0] = slave["q"][i, j]
                for j, name in enumerate(log.meta["object_joints"]):
                    data.joint(name).qpos[0] = hardware["objects"][i, j]
            mujoco.mj_kinematics(app.model, data)
            node = app.scene_view.body_nodes[body]
            np.testing.assert_allclose(node.position, data.xpos[body], atol=1e-5)
            positions.append(np.array(node.position))
        for frame in log.keyframes:  # the full state, every second and as the run ended
            np.testing.assert_allclose(replay.qpos_at(frame.t), frame.mujoco["qpos"], atol=1e-5)
        assert np.linalg.norm(positions[2] - positions[0]) > 0.01  # the scrubber moved it
        # The hand target is replayed too (the gizmo follows it): the log's /inputs rows come
        # in packed blocks at MuJoCo's exact times, the observations at rounded ones.
        hand = replay.sample("hand", 0.5 * (replay.start + replay.end))
        assert hand is not None
        np.testing.assert_allclose(hand, [0.02, 0.02, 0.01])
        app.stop_replay(None)
        assert app.replay is None
    finally:
        app.stop()


# -- the browser ------------------------------------------------------------------------------


def test_browser_training_session(task_dir: Path, tmp_path: Path) -> None:
    """Page, Start, stylus → arm, status, pose stream, screenshot; second tab read-only;
    disconnect holds the arm and keeps the log; the promoted tab finishes with a report."""
    from hapto_sim.ui.browser import HeadlessBrowser, is_blank, require_browser

    require_browser()
    app = ServeApp(
        task_dir / "follow_line.toml",
        port=free_port(),
        log_dir=tmp_path / "logs",
        tasks_dir=task_dir,
        light_graphics=True,  # software WebGL: ~60 instead of ~1.5 frames/s
    ).start()
    try:
        with HeadlessBrowser(viewport=(1200, 750)) as browser:
            # -- the page loads; the first client controls
            page = browser.new_page()
            frames: list[float] = []
            page.on(
                "websocket",
                lambda ws: ws.on("framereceived", lambda _: frames.append(time.perf_counter())),
            )
            page.goto(app.url, wait_until="load")
            page.wait_for_selector("canvas", state="visible")
            assert wait_for(lambda: len(app.panels) == 1)
            first_id = app.controller_id
            assert first_id is not None
            page.get_by_text("You control this session").wait_for()
            assert "idle" in page.inner_text("body")

            # -- Start (by its role and exact name); the status on the page changes
            page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.state is SessionState.RUNNING)
            page.get_by_text("Status: running").wait_for(timeout=10_000)

            # -- a real mouse drag on the gizmo's +y arrow fires on_update: a new hand target
            panel = app.panels[first_id]
            client = panel.client
            assert panel.gizmo is not None
            centre = np.array(panel.gizmo.position)
            seq0 = app.input.seq
            mouse_drag_gizmo_axis(ViserPage(page), client.camera, centre, np.array([0, 1.0, 0]))
            assert app.input.seq > seq0  # on_update events reached the app
            moved = np.array(panel.gizmo.position) - centre
            assert moved[1] == pytest.approx(0.1, abs=0.03) and abs(moved[0]) < 1e-6
            # The gizmo is drawn GIZMO_OFFSET away from the hand target it stands for.
            hand_world = np.array(panel.gizmo.position) - GIZMO_OFFSET
            hand = app.session.hand_from_world(hand_world)
            np.testing.assert_allclose(app.input.hand, hand, atol=1e-9)

            # -- moving the stylus (gizmo) moves the arm in MuJoCo
            time.sleep(0.5)
            with app.lock:
                q0 = app.session.run.loop.joint_angles()
                tip0 = app.session.run.data.site_xpos[app.session.run.tip_site_id].copy()
            start = np.array(panel.gizmo.position)
            n0, t0 = len(frames), time.perf_counter()
            for k in range(45):  # 1.5 s of dragging at 30 Hz
                s = (k + 1) / 45
                drag_gizmo(app, client, start + np.array([0.0, 0.15 * s, 0.05 * math.sin(6 * s)]))
                page.wait_for_timeout(1000 / 30)  # lets Playwright deliver the frame events
            elapsed = time.perf_counter() - t0
            browser_rate = (len(frames) - n0) / elapsed
            server_rate = app.pose_rate
            # What this machine delivered in this run: the drags this test could send per second
            # (30/s on an idle machine, fewer when the CPU is shared).
            drag_rate = 45 / elapsed
            time.sleep(0.5)
            with app.lock:
                dq = np.abs(app.session.run.loop.joint_angles() - q0).max()
                tip = app.session.run.data.site_xpos[app.session.run.tip_site_id].copy()
            assert dq > 0.02
            assert tip[1] - tip0[1] > 0.08  # the tool followed the hand along +y
            # Pose stream: the server sends a pose update for (nearly) every drag, and the page
            # receives at least as many websocket frames, relative to the drags delivered.
            assert server_rate >= 0.8 * drag_rate, (server_rate, drag_rate)
            assert browser_rate >= 0.8 * drag_rate, (browser_rate, drag_rate)
            assert app.drag_to_physics.count > 0 and app.drag_to_physics.median() < 0.05
            assert app.drag_to_pose.count > 0
            assert "Drag → physics" in page.inner_text("body")  # the latency is shown
            # Real time unless the machine is loaded; the factor is shown either way, and it is
            # what the physics thread delivered (every wall-clock period run or dropped).
            assert app.pacer is not None and app.pacer.realtime_factor > 0.0
            assert app.pacer.steps > 0
            assert "real-time factor" in page.inner_text("body")
            shot = page.screenshot()
            assert not is_blank(shot)

            # -- a second tab is read-only
            second = browser.open_viser(app.url)
            assert wait_for(lambda: len(app.panels) == 2)
            second.page.get_by_text("Session in use").wait_for()
            second_id = next(i for i in app.panels if i != first_id)
            assert app.controller_id == first_id
            assert second.page.get_by_role("button", name="Pause", exact=True).is_disabled()
            app.pause_session(second_id)  # its events are ignored
            drag_gizmo(app, app.panels[second_id].client, start)
            assert app.session.state is SessionState.RUNNING
            assert app.panels[second_id].gizmo is None

            # -- the controller disconnects: the arm is held and the log stays readable
            page.close()
            assert wait_for(lambda: app.session.state is SessionState.PAUSED)
            assert app.session.reason == "controller disconnected"
            hyd = np.asarray(app.session.run.loop.hydraulics.actuator_ids)
            time.sleep(0.4)  # settling onto the oil columns
            with app.lock:
                assert np.all(app.session.run.data.ctrl[hyd] == 0.0)
                q_held = app.session.run.loop.joint_angles()
                steps = app.session.run.steps
            time.sleep(0.3)
            with app.lock:
                assert app.session.run.steps == steps  # the teleop loop is paused
                assert np.abs(app.session.run.loop.joint_angles() - q_held).max() < 2e-3
            (log_path,) = app.session.log_paths
            log = read_log(log_path)
            assert len(log["inputs"]) >= 1000 and log.events_of("pause")

            # -- the second tab takes over, resumes and finishes: a report is shown
            assert wait_for(lambda: app.controller_id == second_id)
            second.page.get_by_text("You control this session").wait_for()
            second.page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.state is SessionState.RUNNING)
            for _ in range(2):  # slide → circle → done
                second.page.get_by_role("button", name="Next phase", exact=True).click()
                second.page.wait_for_timeout(200)
            assert wait_for(lambda: app.session.ended)
            second.page.get_by_text("Report: Follow a line").wait_for(timeout=10_000)
            assert read_log(log_path).complete
            assert not [line for line in browser.console if line.startswith("pageerror")]
    finally:
        app.stop()


# -- honest outcomes in the page --------------------------------------------------------------

#: A task failed by touching the insulator string with the hook (or by waiting for the timeout).
TOUCH_TOML = """\
[task]
name = "{name}"
title = "Touch the string"
description = "Drive the hook into the insulator string."
scene = "liveline/scene_hook.xml"
tool = "hook"
timeout = {timeout}

[mapping]
scale = 5.0
rotation = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
offset = [2.35, 0.0, 1.6]

[groups]
arm = ["turret_link", "upper_arm_link", "forearm_link", "wrist_pitch_link", "wrist_yaw_link",
       "tool_roll_link", "hotstick_link", "hook_hook"]
energised = ["string", "yoke", "liveline"]

[[phases]]
name = "reach"
instructions = "Reach for the string."

[[failure]]
kind = "collision"
name = "arm_hits_energised"
group_a = "arm"
group_b = "energised"
"""


def page_score(text: str) -> float:
    """The total of the page's "Score N / M" line."""
    import re

    match = re.search(r"Score (\d+) / 100", text)
    assert match is not None, text
    return float(match.group(1))


def test_browser_shows_the_real_reason_and_score_of_a_time_out_and_a_collision(
    tmp_path: Path,
) -> None:
    """In the page: a task left to time out and a task driven into the string end as failed
    with their real reasons and a score below the pass mark, the numbers the log re-scored
    headless gives."""
    from hapto_sim.session import replay_log
    from hapto_sim.ui.browser import HeadlessBrowser, require_browser

    require_browser()
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    (tasks / "wait_out.toml").write_text(TOUCH_TOML.format(name="wait_out", timeout=2))
    (tasks / "touch_string.toml").write_text(TOUCH_TOML.format(name="touch_string", timeout=30))
    app = ServeApp(
        tasks / "wait_out.toml",
        port=free_port(),
        log_dir=tmp_path / "logs",
        tasks_dir=tasks,
        light_graphics=True,
    ).start()
    try:
        with HeadlessBrowser(viewport=(1200, 750)) as browser:
            page = browser.new_page()
            page.goto(app.url, wait_until="load")
            page.get_by_text("You control this session").wait_for()
            assert "Score –" in page.inner_text("body")  # no score before the start
            # -- a time-out
            page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.ended, 120)
            page.get_by_text("time-out in phase 'reach' after 2.0 s").first.wait_for()
            page.get_by_text("Report: Touch the string").wait_for()
            body = page.inner_text("body")
            assert "Status: failed" in body and "simulation error" not in body
            (log,) = app.session.log_paths
            rescored = replay_log(log).result.score
            assert rescored is not None
            assert page_score(body) == round(rescored.total) < rescored.pass_mark
            # -- a collision: the hand driven into the string
            controller = app.controller_id
            assert controller is not None and app.select_task(controller, "touch_string")
            page.get_by_text("Score –").first.wait_for()
            page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.state is SessionState.RUNNING)
            client = app.panels[controller].client
            start = app.hand_world_position()
            for k in range(60):
                if app.session.ended:
                    break
                x = 0.3 * min((k + 1) / 30, 1.0)
                drag_gizmo(app, client, start + np.array([x, 0.0, 0.0]))
                page.wait_for_timeout(100)
            assert wait_for(lambda: app.session.ended, 60)
            page.get_by_text(
                "arm_hits_energised: contact between 'arm' and 'energised'"
            ).first.wait_for()
            body = page.inner_text("body")
            assert "Status: failed" in body and "hook_hook vs string" in body
            (log,) = app.session.log_paths
            rescored = replay_log(log).result.score
            assert rescored is not None
            assert page_score(body) == round(rescored.total) < rescored.pass_mark
            assert not [line for line in browser.console if line.startswith("pageerror")]
    finally:
        app.stop()


def test_a_composite_task_runs_in_the_browser_step_by_step(tmp_path: Path) -> None:
    """Two steps in two scenes (the tool head changed between them): the app follows the
    session onto the second step's scene, the hardware's state is carried over, and the result
    combines both steps."""
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    first = TOUCH_TOML.format(name="hook_step", timeout=30)
    second = first.replace('name = "hook_step"', 'name = "wrench_step"')
    second = second.replace("scene_hook.xml", "scene_socket_wrench.xml")
    second = second.replace('tool = "hook"', 'tool = "socket_wrench"')
    second = second.replace('"hook_hook"', '"socket_wrench_socket_wrench"')
    (tasks / "hook_step.toml").write_text(first)
    (tasks / "wrench_step.toml").write_text(second)
    (tasks / "both.toml").write_text(
        '[task]\nname = "both"\ntitle = "Both steps"\nsteps = ["hook_step", "wrench_step"]\n'
    )
    app = ServeApp(
        tasks / "both.toml", port=free_port(), log_dir=tmp_path / "logs", tasks_dir=tasks
    ).start()
    try:
        assert app.session.task.is_composite and app.session.step_task.name == "hook_step"
        hook_view = app.scene_view
        app.start_session()
        assert wait_for(lambda: app.session.run.steps > 100)
        app.next_phase()  # the only phase: the first step ends, completed
        assert wait_for(lambda: app.session.step_task.name == "wrench_step")
        assert app.session.state is SessionState.RUNNING
        assert wait_for(lambda: "socket_wrench" in app._scene_key)  # the new tool head's scene
        assert app.scene_view is not hook_view
        assert wait_for(lambda: app.session.run.steps > 100)
        app.next_phase()
        assert wait_for(lambda: app.session.ended)
        assert app.session.state is SessionState.PASSED, app.session.reason
        result = app.session.result
        assert result is not None and [s.task for s in result.steps] == ["hook_step", "wrench_step"]
        assert len(app.session.log_paths) == 2 and all(p.exists() for p in app.session.log_paths)
        second_log = read_log(app.session.log_paths[1])
        assert second_log.meta["composite"] == "both" and second_log.meta["step"] == 1
    finally:
        app.stop()
