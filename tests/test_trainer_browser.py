"""The browser trainer as a trainee and an instructor use it (issue 11), in Debian's Chromium,
headless, with software WebGL (SwiftShader), at 1920×1080.

One walk through the page checks, in order: the page picks the light rendering by itself, its
canvas is not multisampled, and, with a task running and the hand moving, once its render
scale has settled, it draws at least 30 frames/s (``requestAnimationFrame`` callbacks over
5 s), every frame counted a frame rendered. The target is judged when the machine is the
test's: when other processes used more than a tenth of it while the frames were counted (on a
shared development machine, even at nice 19, they cost the page a third of its frames), the
test ends as skipped, with the figures and their names, after all its other checks
(``benchmarks/browser_fps.py`` and ``benchmarks/browser_floor.py`` give the CPU per frame);
the latency readout shows "–" before the first drag;
the three camera buttons move the camera (the close-up follows the tool tip); two Stylus-button
presses define the nut's circle ("2 of 2"), which then appears; "Next phase" asks for
confirmation where the phase is not skippable; the plots' first x tick label is a number of
seconds; the report links to its replay, and Replay's Play moves the scene and the gizmo. The
screenshots of docs/training.md are taken on the way (written there when
``HAPTO_SIM_DOC_SHOTS=1``). Headless parts (presets, the replay clock, the latency meter, the
capture text, the port check) are tested without a browser.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hapto_sim.paths import ROOT, TASKS_DIR
from hapto_sim.session.log_poses import ReplayClock
from hapto_sim.ui.camera import CLOSE_UP, OPERATOR_VIEW, PRESETS, preset_pose
from hapto_sim.ui.capture_view import capture_text
from hapto_sim.ui.latency import LatencyMeter
from hapto_sim.ui.render_mode import (
    FULL,
    LIGHT,
    RENDER_SCALE_OBJECT,
    is_software_renderer,
    render_scale_js,
)

DOC_IMAGES = ROOT / "docs" / "images"
#: The issue's frame-rate target at 1920×1080 [frames/s].
FPS_TARGET = 30.0
#: Share of the machine other processes may use while the frames are counted for the target to
#: be judged (on a shared machine it is not: see test_trainer_in_the_browser).
FOREIGN_CPU_MAX = 0.10
#: Triangles drawn in the page's last frame (three.js renderer info, viser's test point).
TRIANGLES_JS = "() => window.__viserTestpoints.rendererInfo.render.triangles"
#: The light mode's render-scale controller in the page (scale, measured fps, changes).
RENDER_SCALE_JS = f"""() => {{ const s = window.{RENDER_SCALE_OBJECT};
    return {{scale: s.scale, fps: s.fps, changes: s.changes}}; }}"""
#: Whether the 3D canvas' WebGL context is multisampled.
MULTISAMPLED_JS = """() => window.__viserMutable.canvas.getContext("webgl2")
    .getContextAttributes().antialias"""


def wait_for(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


# -- headless ---------------------------------------------------------------------------------


def test_software_renderers_are_recognised() -> None:
    swiftshader = "ANGLE (Google, Vulkan 1.3.0 (SwiftShader Device (Subzero)), SwiftShader driver)"
    assert is_software_renderer(swiftshader)
    assert is_software_renderer("llvmpipe (LLVM 15.0.6, 256 bits)")
    assert not is_software_renderer("ANGLE (NVIDIA, NVIDIA GeForce RTX 3060 Direct3D11)")
    assert not is_software_renderer(None) and not is_software_renderer("")
    assert LIGHT.cylinder_sections < FULL.cylinder_sections and not LIGHT.shadows


def test_light_mode_draws_less_and_adapts_its_resolution() -> None:
    assert '"min": 0.2' in render_scale_js(LIGHT) and '"start": 0.5' in render_scale_js(LIGHT)
    assert '"min": 1.0' in render_scale_js(FULL)  # the full mode always draws at full size
    assert LIGHT.merge_geoms and LIGHT.max_mesh_faces is not None and FULL.max_mesh_faces is None
    assert LIGHT.panel_rate < FULL.panel_rate and LIGHT.scene_rate <= LIGHT.target_fps
    # One draw call per body, an unlit floor, a gizmo of three arrows (software WebGL pays per
    # lit pixel and per draw call).
    assert LIGHT.vertex_colours and LIGHT.unlit_planes and not LIGHT.gizmo_planes
    assert not FULL.vertex_colours and not FULL.unlit_planes and FULL.gizmo_planes


def test_camera_presets_look_at_the_work() -> None:
    tip, work = np.array([2.4, 0.1, 1.3]), np.array([2.35, 0.0, 1.33])
    poses = {name: preset_pose(name, tip, work) for name in PRESETS}
    position, look = poses[CLOSE_UP]
    np.testing.assert_allclose(look, tip)
    assert 0.3 < np.linalg.norm(position - tip) < 0.6  # close to the tool head
    position, look = poses[OPERATOR_VIEW]
    np.testing.assert_allclose(look, work)
    assert position[0] < work[0] - 1.0  # from behind the arm
    assert len({tuple(np.round(p, 3)) for p, _ in poses.values()}) == 3
    with pytest.raises(KeyError):
        preset_pose("Top view", tip, work)


def test_replay_clock_plays_at_its_speed_and_stops_at_the_end() -> None:
    clock = ReplayClock(1.0, 3.0)
    assert clock.t == 1.0 and not clock.playing
    assert clock.advance(0.5) == 1.0  # paused
    clock.play()
    assert clock.advance(0.5) == pytest.approx(1.5)
    clock.set_speed(4.0)
    assert clock.advance(0.25) == pytest.approx(2.5)
    clock.set_speed(10.0)  # clamped to 4×
    assert clock.speed == 4.0
    assert clock.advance(1.0) == 3.0 and not clock.playing  # stops at the end
    clock.play()  # from the start again
    assert clock.t == 1.0 and clock.playing
    clock.set_speed(0.1)
    assert clock.speed == 0.25
    assert clock.seek(99.0) == 3.0 and clock.seek(-1.0) == 1.0


def test_latency_is_median_and_p95_of_the_last_100_drags() -> None:
    meter = LatencyMeter()
    assert meter.text() == "–"
    for k in range(150):
        meter.add(1.0 if k < 50 else 0.001 * (k - 49))  # the first 50 fall out of the window
    assert meter.median() == pytest.approx(0.0505)
    assert meter.p95() == pytest.approx(np.percentile(np.arange(1, 101) * 1e-3, 95))
    assert "median 50.5 ms" in meter.text() and "last 100 drags" in meter.text()
    meter.reset()
    assert meter.text() == "–" and meter.count == 0


def test_capture_text_says_what_the_stylus_button_does() -> None:
    assert "does nothing" in capture_text(0, 0, (), (), task_captures=False)
    assert "captures nothing in this phase" in capture_text(0, 0, (), (), task_captures=True)
    one = capture_text(1, 2, ("nut_circle",), (), task_captures=True)
    assert "Captured 1 of 2" in one and "press the Stylus button" in one
    done = capture_text(2, 2, ("nut_circle",), ("nut_circle",), task_captures=True)
    assert "Captured 2 of 2" in done and "Defined" in done


def test_the_page_runs_our_start_up_script_before_viser_and_keeps_the_rest(
    tmp_path: Path,
) -> None:
    import urllib.request

    import viser.infra

    from hapto_sim.ui.client_page import (
        PAGE_OBJECT,
        PAGE_SCRIPT,
        page_html,
        page_root,
        viser_server,
    )
    from hapto_sim.ui.render_mode import SOFTWARE_RENDERER_PATTERN

    html = page_html("<html><head><script>viser()</script></head></html>", "ours()")
    assert html.index("ours()") < html.index("viser()")
    with pytest.raises(ValueError, match="<head>"):
        page_html("<html></html>")
    assert PAGE_OBJECT in PAGE_SCRIPT and "antialias: false" in PAGE_SCRIPT
    assert json.dumps(SOFTWARE_RENDERER_PATTERN) in PAGE_SCRIPT  # one list of software names
    # Made once per viser version and script, then reused.
    root = page_root(cache_dir=tmp_path)
    assert page_root(cache_dir=tmp_path) == root and len(list(tmp_path.iterdir())) == 1
    viser_index = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    ours = (root / "index.html").read_text()
    assert ours == page_html(viser_index) and ours.index(PAGE_OBJECT) < ours.index("<script data")
    original = viser.infra.WebsockServer
    server = viser_server("127.0.0.1", 0)
    try:
        assert viser.infra.WebsockServer is original  # viser is left as it was
        with urllib.request.urlopen(f"http://127.0.0.1:{server.get_port()}/", timeout=10) as r:
            served = r.read().decode()
        assert PAGE_OBJECT in served and served.endswith(viser_index[-200:])
    finally:
        server.stop()


def test_foreign_cpu_counts_other_processes_and_not_this_ones_children() -> None:
    import signal

    from hapto_sim.ui.browser import foreign_cpu

    def spin(name: str) -> str:
        return f"nice -n 19 bash -c \"exec -a {name} sh -c 'while :; do :; done'\""

    # A child of this process is its own; an orphan (its parent shell exits at once) is not.
    child = subprocess.Popen(["bash", "-c", f"exec {spin('hapto-own-spin')}"])
    orphan_shell = f"({spin('hapto-other-spin')} >/dev/null 2>&1 </dev/null) & echo $!"
    started = subprocess.run(["bash", "-c", orphan_shell], capture_output=True, text=True)
    orphan = int(started.stdout.split()[-1])
    try:
        with foreign_cpu() as foreign:
            time.sleep(1.0)
    finally:
        child.kill()
        child.wait(10)
        os.kill(orphan, signal.SIGKILL)
    (measured,) = foreign
    names = dict(measured.by_name)
    assert "hapto-other-spin" in names and "hapto-own-spin" not in names, measured
    assert 0.0 < measured.share <= 1.0 and measured.seconds >= 1.0
    assert "% of the machine (" in measured.describe()


def _taken_port() -> tuple[socket.socket, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    return sock, int(sock.getsockname()[1])


def test_a_second_server_on_a_taken_port_exits_2_naming_it(tmp_path: Path) -> None:
    sock, port = _taken_port()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "hapto_sim.cli", "serve", "--port", str(port),
             "--log-dir", str(tmp_path), "--duration", "5"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        sock.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f":{port}" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_port_0_picks_a_free_port_and_prints_it(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "serve", "--port", "0",
         "--log-dir", str(tmp_path), "--duration", "0.5"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "http://127.0.0.1:" in proc.stdout and ":0/" not in proc.stdout
    assert str(tmp_path) in proc.stdout  # where the logs go


def test_logs_go_to_the_per_user_data_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hapto_sim.paths import default_log_dir
    from hapto_sim.ui.app import ServeApp

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert default_log_dir() == tmp_path / "data" / "hapto_sim" / "sessions"
    assert ServeApp(record=False).log_dir == default_log_dir()
    assert ServeApp(record=False, log_dir=tmp_path / "mine").log_dir == tmp_path / "mine"


# -- the browser ------------------------------------------------------------------------------


def _shot(page: object, name: str, tmp_path: Path, clip: dict | None = None) -> Path:
    """Screenshot into tmp_path, and into docs/images with HAPTO_SIM_DOC_SHOTS=1."""
    path = tmp_path / name
    page.screenshot(path=str(path), clip=clip)  # type: ignore[attr-defined]
    if os.environ.get("HAPTO_SIM_DOC_SHOTS") == "1":
        DOC_IMAGES.mkdir(parents=True, exist_ok=True)
        (DOC_IMAGES / name).write_bytes(path.read_bytes())
    return path


def test_trainer_in_the_browser(tmp_path: Path) -> None:  # noqa: PLR0915 (one walk-through)
    from hapto_sim.ui.app import ServeApp
    from hapto_sim.ui.browser import HeadlessBrowser, foreign_cpu, require_browser

    require_browser()
    # The task with a long time-out: a loaded machine's browser is slow, the physics is not.
    task = tmp_path / "a_loosen_nut.toml"
    text = (TASKS_DIR / "a_loosen_nut.toml").read_text()
    assert "timeout = 40.0" in text
    task.write_text(text.replace("timeout = 40.0", "timeout = 900.0"))
    # Threads other tests may have left running in this process slow the page too: named here.
    figures: dict[str, object] = {
        "load_before": os.getloadavg()[0],
        "threads_before": sorted(t.name for t in threading.enumerate()),
    }
    app = ServeApp(task, port=0, log_dir=tmp_path / "logs", tasks_dir=TASKS_DIR).start()
    try:
        assert app.render_mode is FULL and app.render_auto  # nothing chosen by hand
        with HeadlessBrowser(viewport=(1920, 1080), timeout_s=90.0) as browser:
            vp = browser.open_viser(app.url)
            page = vp.page
            assert wait_for(lambda: app.controller_id is not None)
            cid = app.controller_id
            assert cid is not None
            panel = app.panels[cid]
            client = panel.client

            # -- the page reports software WebGL and switches to the light rendering itself
            assert wait_for(lambda: app.renderers.get(cid) is not None, 60)
            assert is_software_renderer(app.renderers[cid]), app.renderers
            assert wait_for(lambda: app.render_mode is LIGHT, 30)
            assert app.render_auto  # switched by the page, not by hand
            page.get_by_text("Rendering: light (automatic)").wait_for()
            assert page.get_by_label("Light rendering").is_checked()

            # -- latency: "–" before the first drag
            page.get_by_text("Drag → physics: –").wait_for()
            page.get_by_text("Drag → pose: –").wait_for()

            # -- frame rate at 1920×1080 with the task running and the hand moving
            page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.elapsed > 0.5)
            rest = app.hand_world_position()

            def wiggle(k: int) -> None:
                s = k / 30.0
                app.on_hand_moved(cid, rest + 0.02 * np.array([math.sin(s), math.cos(s) - 1, 0]))

            # Warm-up: until the light mode's render scale has settled (no change for 2 s).
            figures["warmup_s"] = vp.settle_while(
                wiggle, lambda: page.evaluate(RENDER_SCALE_JS)["changes"]
            )
            with foreign_cpu() as foreign:
                light = vp.frame_stats_while(wiggle, 5.0)
            scale = page.evaluate(RENDER_SCALE_JS)
            figures.update(
                fps_light=light.fps,
                renders_per_s_light=light.render_rate,
                render_scale=scale,
                triangles_light=page.evaluate(TRIANGLES_JS),
                multisampled=page.evaluate(MULTISAMPLED_JS),
                load=os.getloadavg()[0],
                foreign_cpu=foreign[0].share if foreign else None,
                foreign_top=foreign[0].by_name[:3] if foreign else None,
            )
            print("frame rates:", json.dumps(figures))
            # On software WebGL the canvas is not multisampled (the page's start-up script).
            assert figures["multisampled"] is False, figures
            # The frames counted are frames drawn: three.js rendered (nearly) every one of them.
            assert light.renders is not None and light.renders >= 0.8 * light.fps * 5.0, figures
            # The light mode adapted its resolution within its bounds.
            assert LIGHT.min_render_scale <= scale["scale"] <= 1.0, figures
            # The target, outright, whenever the machine is the test's: other processes,
            # even at nice 19, cost a software-WebGL page a third of its frames (each of its
            # many thread hand-offs a frame may wait out their time slice).
            judged = not foreign or foreign[0].share <= FOREIGN_CPU_MAX
            if judged:
                assert light.fps >= FPS_TARGET, figures
            # The same page in the full rendering draws more triangles.
            app.set_render_mode(None, False)
            page.wait_for_function(  # the full scene has arrived and is drawn
                f"(n) => ({TRIANGLES_JS})() > n", arg=figures["triangles_light"], timeout=120_000
            )
            figures["triangles_full"] = page.evaluate(TRIANGLES_JS)
            app.set_render_mode(None, True)
            assert figures["triangles_light"] < figures["triangles_full"], figures
            assert app.render_auto  # code switched it, the automatic choice stands
            assert wait_for(lambda: app.render_mode is LIGHT)
            page.wait_for_timeout(1500)
            assert "median" in page.inner_text("body")  # the drags are measured now

            # -- camera presets: each button moves the camera; the close-up follows the tip
            def cam() -> np.ndarray:
                return np.array([*client.camera.position, *client.camera.look_at])

            work = app.session.world_from_hand(np.zeros(3))
            for name in ("Side view", OPERATOR_VIEW, CLOSE_UP):  # the page opens in the 2nd
                before = cam()
                page.get_by_role("button", name=name, exact=True).click()
                frame = app._frame
                assert frame is not None
                want, _ = preset_pose(name, frame.tip, work)
                assert wait_for(lambda b=before: np.abs(cam() - b).max() > 0.05, 20), name
                assert wait_for(lambda w=want: np.linalg.norm(cam()[:3] - w) < 0.05, 20), name
            page.wait_for_timeout(1500)
            _shot(page, "training_close_up.png", tmp_path)

            # -- a fresh session: Reset clears the latency readout too
            page.get_by_role("button", name="Reset", exact=True).click()
            page.get_by_text("Drag → physics: –").wait_for()
            page.get_by_role("button", name="Start", exact=True).click()
            assert wait_for(lambda: app.session.elapsed > 0.2)

            # -- point capture: two Stylus-button presses define the nut's circle
            assert app.session.phase == "approach"
            assert "nut_circle" not in app.session.fixtures
            page.get_by_text("Captured 0 of 2").wait_for()

            def move_to(site: str, offset: tuple[float, float, float]) -> None:
                with app.lock:
                    target = app.session.run.data.site(site).xpos + np.array(offset)
                app.on_hand_moved(cid, target)
                t0 = app.session.elapsed  # settle 2 s of simulated time (slower on a busy machine)
                assert wait_for(lambda: app.session.elapsed > t0 + 2.0, 120)

            move_to("bolt_axis", (0.0, 0.0, 0.045))  # above the bolt: the centre
            page.get_by_role("button", name="Stylus button", exact=True).click()
            page.get_by_text("Captured 1 of 2").wait_for()
            move_to("bolt_axis", (-0.06, 0.0, 0.0))  # on the handle pin: a point on the circle
            page.get_by_role("button", name="Stylus button", exact=True).click()
            page.get_by_text("Captured 2 of 2").wait_for()
            assert wait_for(lambda: "nut_circle" in app.session.fixtures)
            assert wait_for(
                lambda: app.fixture_view is not None and "nut_circle" in app.fixture_view.nodes
            )
            circle = app.session.fixtures["nut_circle"]
            assert circle.path.radius == pytest.approx(0.06, abs=0.01)  # the lever's length
            assert app.capture_view is not None and len(app.capture_view._handles) == 3
            page.wait_for_timeout(1500)
            _shot(page, "training_capture.png", tmp_path)
            legend = page.get_by_text("name", exact=True).first.locator("xpath=../../..")
            box = legend.bounding_box()
            assert box is not None and "nut_circle" in legend.inner_text()
            _shot(page, "training_legend.png", tmp_path, clip=box)

            # -- Next phase asks first (the approach is not skippable), then moves on
            page.get_by_role("button", name="Next phase", exact=True).click()
            confirm = page.get_by_role("button", name="End the phase", exact=True)
            confirm.wait_for()
            assert "does not mark phase" in page.inner_text("body")
            assert app.session.phase == "approach"
            confirm.click()
            assert wait_for(lambda: app.session.phase == "task")
            assert "nut_circle" in app.session.active_fixtures

            # -- plots: time axis in seconds since Start
            page.wait_for_timeout(1500)
            ticks = page.evaluate(
                """() => Object.values(window.__viserTestpoints.uplots || {})
                    .map((u) => [u.chart.scales.x.time, u.chart.axes[0]._values])"""
            )
            assert len(ticks) == 3
            for is_time, values in ticks:
                assert is_time is False and values, ticks
                first = float(values[0])  # a number, not "1/1/70 12:03am"
                assert 0.0 <= first <= app.session.elapsed + 1.0
            _shot(page, "training_page.png", tmp_path)

            # -- the report links to its replay; Play moves the scene and the gizmo
            with app.lock:
                app.session.finish()  # judged as it stands
            page.get_by_role("button", name="Replay this session", exact=True).wait_for()
            (log_path,) = app.session.log_paths
            page.get_by_text(log_path.name).first.wait_for()
            body = int(app.model.site_bodyid[app.session.run.tip_site_id])
            node = app.scene_view.body_nodes[body]
            page.get_by_role("button", name="Replay this session", exact=True).click()
            assert wait_for(lambda: app.replay_clock is not None and app.replay_clock.playing)
            assert app.replay is not None
            app.play_replay(cid, False)
            app.seek_replay(cid, app.replay.start)  # the hand moved to the bolt right after
            p0, g0 = np.array(node.position), np.array(panel.gizmo.position)
            page.get_by_role("button", name="Play", exact=True).click()
            page.wait_for_timeout(3000)
            assert app.replay_clock.t > app.replay.start + 1.0
            assert np.linalg.norm(np.array(node.position) - p0) > 1e-3  # the tool head moved
            assert np.linalg.norm(np.array(panel.gizmo.position) - g0) > 1e-3  # the hand too
            page.get_by_role("button", name="Pause replay", exact=True).click()
            assert wait_for(lambda: not app.replay_clock.playing)
            _shot(page, "training_replay.png", tmp_path)
            assert not [line for line in browser.console if line.startswith("pageerror")]
    finally:
        app.stop()
        (tmp_path / "figures.json").write_text(json.dumps(figures, allow_nan=False))
    if not judged:  # everything else held; the frame rate could not be judged
        pytest.skip(
            f"30 frames/s not judged: while the frames were counted, other processes used "
            f"{foreign[0].describe()}; the trainer drew {light.fps:.1f} frames/s"
        )


def test_next_phase_asks_unless_the_task_marks_the_phase_skippable(tmp_path: Path) -> None:
    from hapto_sim.tasks import load_task
    from hapto_sim.ui.app import ServeApp

    text = (TASKS_DIR / "a_loosen_nut.toml").read_text()
    assert load_task(TASKS_DIR / "a_loosen_nut.toml").phases[0].skippable is False
    marked = text.replace('name = "approach"\n', 'name = "approach"\nskippable = true\n', 1)
    assert marked != text
    (tmp_path / "skip.toml").write_text(marked)
    assert load_task(tmp_path / "skip.toml").phases[0].skippable is True
    for path, asks in ((TASKS_DIR / "a_loosen_nut.toml", True), (tmp_path / "skip.toml", False)):
        app = ServeApp(path, record=False)
        try:
            assert app.next_phase_question() is None  # idle: nothing to end
            app.start_session()
            question = app.next_phase_question()
            assert (question is not None) is asks
            if asks:
                assert "approach" in str(question)
        finally:
            app.session.close()
    bad = text.replace('name = "approach"\n', 'name = "approach"\nskippable = "yes"\n', 1)
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(Exception, match="skippable"):
        load_task(tmp_path / "bad.toml")
