"""``hapto-sim serve``: operator training in the browser (viser).

:class:`ServeApp` ties together

* the MuJoCo scene (:class:`~hapto_sim.ui.mujoco_scene.MujocoSceneView`: every visual geom,
  meshes included), posed from the simulation by a UI thread at ``ui_rate`` (60 Hz);
* a :class:`~hapto_sim.ui.session.TrainingSession` (teleop loop + task + score + log) stepped by a
  :class:`~hapto_sim.ui.pacer.Pacer` physics thread at the control rate (1 kHz), paced to the wall
  clock and independent of the UI;
* the operator's hand: a transform gizmo (controller only, in its own client scene) whose world
  position is mapped into the master workspace by the session's start mapping; the device
  stylus, its workspace and the haptic force arrow (:class:`~hapto_sim.ui.stylus_view.StylusView`);
* the fixtures, coloured by state (:class:`~hapto_sim.ui.fixture_view.FixtureView`);
* one :class:`~hapto_sim.ui.panel.ClientPanel` per browser client: the first client controls, the
  others are read-only ("session in use");
* replay of a session log with a time scrubber (:class:`~hapto_sim.ui.replay.LogReplay`).

Faults: when the controlling client disconnects, the session is paused (every valve closed,
``ctrl = 0``, the teleop loop and the simulation no longer stepped) and its log flushed (it stays
readable: :class:`~hapto_sim.session_log.SessionLog` recovers a log without footer); the oldest
remaining client, or the next one to connect, becomes the controller and may resume with Start.
An exception in the physics (e.g. a diverged simulation) ends the session as failed, closes its
log with the reason, and the server keeps serving (Reset starts over).

Timing shown in the panel: the real-time factor of the physics thread, the rate at which pose
updates are sent, and the drag-to-command latency (gizmo event → physics step using it → first
pose sent after it, :mod:`hapto_sim.ui.latency`).

Threads: viser's event loop and callback pool, the physics thread and the UI thread. Everything
that touches the session runs under :attr:`ServeApp.lock`; the physics thread publishes a
:class:`Frame` (a snapshot of the poses and signals) after every step for the UI thread.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray

from hapto_sim.allow_list import AllowList
from hapto_sim.exceptions import HaptoSimError
from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import MODELS_DIR, TASKS_DIR
from hapto_sim.tasks import TaskSpec, load_task
from hapto_sim.ui.fixture_view import FixtureView
from hapto_sim.ui.latency import HandInput, LatencyMeter
from hapto_sim.ui.mujoco_scene import MujocoSceneView
from hapto_sim.ui.pacer import Pacer
from hapto_sim.ui.panel import ClientPanel
from hapto_sim.ui.replay import LogReplay
from hapto_sim.ui.session import FREE_PRACTICE_SCENE, TrainingSession
from hapto_sim.ui.stylus_view import StylusView

FloatArray = NDArray[np.float64]
_log = logging.getLogger(__name__)

#: Session log files a client may pick for replay, in the log directory.
LOG_PATTERNS = ("*.hslog", "*.mcap")

#: Dropdown label of free practice.
FREE_PRACTICE = "Free practice"
#: Seconds of signals the plots show.
PLOT_WINDOW = 5.0
#: Plot samples per second (the physics thread samples every 1/PLOT_RATE s of session time).
PLOT_RATE = 50.0


@dataclass(frozen=True)
class Frame:
    """A snapshot the physics thread publishes after every step."""

    xpos: FloatArray
    """Body positions (``data.xpos``) [m]."""
    xquat: FloatArray
    """Body orientations (``data.xquat``, wxyz)."""
    master: FloatArray
    """Stylus position [m], master coordinates."""
    force: FloatArray
    """Haptic force on the stylus [N], master coordinates."""
    tip: FloatArray
    """Tool tip [m], world."""
    step: int
    """Physics steps so far (pacer count)."""
    seq: int
    """Sequence number of the latest hand input the physics loop has consumed."""


class ServeApp:
    """The browser training app; start it with :meth:`start`, stop it with :meth:`stop`.

    Args:
        task: A task file to open first (default: free practice).
        host: Interface to bind (127.0.0.1 unless given explicitly).
        port: TCP port (0: any free port).
        log_dir: Directory of the session logs.
        tasks_dir: Directory listed in the task dropdown (``tasks/`` of the project).
        ui_rate: Scene update rate [Hz] (≤ 60).
        panel_rate: Panel and plot update rate [Hz] (≤ 10).
        record: Write session logs.
        light_graphics: No shadows and no environment map (image-based lighting): about 40×
            faster in software WebGL (headless Chromium: ~60 instead of ~1.5 frames/s).

    Raises:
        InvalidInput: the task file is missing or malformed.
    """

    def __init__(
        self,
        task: str | Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        log_dir: str | Path = "sessions",
        tasks_dir: str | Path = TASKS_DIR,
        ui_rate: float = 60.0,
        panel_rate: float = 10.0,
        record: bool = True,
        light_graphics: bool = False,
    ) -> None:
        self.host = host
        self.light_graphics = light_graphics
        self.requested_port = int(port)
        self.log_dir = Path(log_dir)
        self.tasks_dir = Path(tasks_dir)
        self.ui_rate = min(float(ui_rate), 60.0)
        self.panel_rate = min(float(panel_rate), 10.0)
        self.record = record
        self.lock = threading.RLock()
        """Guards the session (physics thread, GUI callbacks)."""
        self._view_lock = threading.RLock()
        self._extra_task: Path | None = Path(task).resolve() if task is not None else None
        # Confinement: what a client can choose is looked up by key in lists built here.
        self.task_files = AllowList(
            [self.tasks_dir], "*.toml", files=[task] if task is not None else [], what="task file"
        )
        self.log_files = AllowList(
            [self.log_dir], LOG_PATTERNS, what="session log", key="name", newest_first=True
        )
        # A task may reference scenes, meshes, fragments and steps only inside these roots.
        self.task_roots: tuple[Path, ...] = (
            self.tasks_dir,
            MODELS_DIR,
            *(() if self._extra_task is None else (self._extra_task.parent,)),
        )
        self.task_spec: TaskSpec | None = (
            load_task(task, roots=self.task_roots) if task is not None else None
        )
        self.task_label = self._label_for(self.task_spec)
        self.session = self._new_session()
        self._scene_key = ""
        self.input = HandInput()
        self.drag_to_physics = LatencyMeter()
        self.drag_to_pose = LatencyMeter()
        self.panels: dict[int, ClientPanel] = {}
        self.controller_id: int | None = None
        self.replay: LogReplay | None = None
        self.pose_updates = 0
        """Scene pose updates sent (ticks that moved at least one node)."""
        self.pose_rate = 0.0
        """Pose updates sent per second over the last second [Hz]."""
        self._pose_times: deque[float] = deque(maxlen=400)
        self._plot: deque[tuple[float, ...]] = deque(maxlen=int(PLOT_WINDOW * PLOT_RATE))
        self._frame: Frame | None = None
        self._consumed_seq = 0
        self._pending_pose: tuple[int, float] | None = None
        self.server: viser.ViserServer | None = None
        self.pacer: Pacer | None = None
        self._ui_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.scene_view: MujocoSceneView | None = None
        self.fixture_view: FixtureView | None = None
        self.stylus_view: StylusView | None = None

    # ============================================================================ set-up
    def _scene_path(self, task: TaskSpec | None) -> Path:
        return Path(task.scene) if task is not None else FREE_PRACTICE_SCENE

    def _label_for(self, task: TaskSpec | None) -> str:
        if task is None:
            return FREE_PRACTICE
        return task.path.stem

    def task_labels(self) -> list[str]:
        """Dropdown labels: free practice, then ``tasks_dir/*.toml`` (and the ``--task`` file)."""
        return [FREE_PRACTICE, *self.task_files.refresh()]

    def log_labels(self) -> list[str]:
        """Replay dropdown labels: the log files' names, newest first."""
        return self.log_files.refresh()

    def _new_session(self) -> TrainingSession:
        return TrainingSession(self.task_spec, log_dir=self.log_dir, record=self.record)

    @property
    def model(self) -> mujoco.MjModel:
        """The current session's model."""
        return self.session.model

    @property
    def port(self) -> int:
        """The port the server listens on (after :meth:`start`)."""
        if self.server is None:
            raise RuntimeError("the app is not started")
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        """http://host:port/ of the page."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def hand_world_position(self) -> FloatArray:
        """Where the hand gizmo goes: the world point of the current hand target."""
        with self.lock:
            return self.session.config.mapping.to_slave(self.input.hand)

    # ============================================================================ lifecycle
    def start(self) -> ServeApp:
        """Start the viser server, the physics thread and the UI thread; returns ``self``."""
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        srv = self.server
        srv.gui.configure_theme(control_width="large")
        if self.light_graphics:
            srv.scene.configure_default_lights(cast_shadow=False)
            srv.scene.configure_environment_map(None)
        # Look at the tool from behind the arm's right shoulder.
        look = self.hand_world_position()
        srv.initial_camera.look_at = tuple(look.tolist())
        srv.initial_camera.position = tuple((look + np.array([-1.7, -2.1, 0.9])).tolist())
        self._build_scene()
        srv.on_client_connect(self._on_connect)
        srv.on_client_disconnect(self._on_disconnect)
        self._stop.clear()
        self.pacer = Pacer(
            self._physics_step,
            rate=1.0 / self.session.config.control_period,
            thread_context=callbacks.installed,
        )
        self.pacer.start()
        self._ui_thread = threading.Thread(target=self._ui_loop, name="hapto-ui", daemon=True)
        self._ui_thread.start()
        return self

    def stop(self) -> None:
        """Stop the threads, close the session (its log is closed as aborted) and the server."""
        self._stop.set()
        if self._ui_thread is not None:
            self._ui_thread.join(5.0)
            self._ui_thread = None
        if self.pacer is not None:
            self.pacer.stop()
            self.pacer = None
        with self.lock:
            self.session.close("server stopped")
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> ServeApp:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _build_scene(self) -> None:
        """(Re)build the scene nodes for the current model and session."""
        srv = self.server
        assert srv is not None
        with self._view_lock:
            # Sessions of one scene share the geometry: the view stays, posed from any of them.
            key = str(self._scene_path(self.task_spec))
            if self.scene_view is not None and key != self._scene_key:
                self.scene_view.remove()
                self.scene_view = None
            if self.scene_view is None:
                self.scene_view = MujocoSceneView(srv, self.model, data=self.session.data)
                self._scene_key = key
            if self.fixture_view is not None:
                self.fixture_view.remove()
            self.fixture_view = FixtureView(srv, self.session.fixtures)
            if self.stylus_view is not None:
                self.stylus_view.remove()
            cfg = self.session.config
            self.stylus_view = StylusView(srv, cfg.mapping, cfg.device.half_extents)

    # ============================================================================ clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        with self.lock:
            controller = self.controller_id is None
            if controller:
                self.controller_id = client.client_id
        panel = ClientPanel(self, client, controller)
        self.panels[client.client_id] = panel
        self._refresh_panel(panel, full=True)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        panel = self.panels.pop(client.client_id, None)
        if panel is not None:
            panel.remove()
        with self.lock:
            if client.client_id != self.controller_id:
                return
            self.controller_id = None
            self.hold("controller disconnected")
            # Promote the oldest remaining client; the session stays paused until Start.
            if self.panels:
                new_id = min(self.panels)
                self.controller_id = new_id
                self.panels[new_id].set_controller(True)

    def is_controller(self, client_id: int) -> bool:
        """Whether ``client_id`` controls the session (others are read-only)."""
        return client_id == self.controller_id

    def _refuse(self, client_id: int) -> bool:
        """True (and a notification) if ``client_id`` may not act."""
        if self.is_controller(client_id):
            return False
        panel = self.panels.get(client_id)
        if panel is not None:
            panel.client.add_notification(
                "Session in use", "Another browser controls this session.", auto_close_seconds=3
            )
        return True

    # ============================================================================ actions
    def hold(self, reason: str) -> None:
        """Pause the session (valves closed, loop paused) and flush its log."""
        with self.lock:
            self.session.pause(reason)

    def start_session(self, client_id: int | None = None) -> None:
        """Start button: start or resume the session (``client_id`` None: from code)."""
        if client_id is not None and self._refuse(client_id):
            return
        if self.replay is not None:
            self._end_replay()
        with self.lock:
            self.session.start()

    def pause_session(self, client_id: int | None = None) -> None:
        """Pause button."""
        if client_id is None or not self._refuse(client_id):
            self.hold("paused by the operator")

    def reset_session(self, client_id: int | None = None) -> None:
        """Reset button: end the session (log closed) and start a fresh one, idle."""
        if client_id is not None and self._refuse(client_id):
            return
        self._replace_session(self.task_spec)

    def next_phase(self, client_id: int | None = None) -> None:
        """Next phase button."""
        if client_id is None or not self._refuse(client_id):
            with self.lock:
                self.session.next_phase()

    def press_button(self, client_id: int) -> None:
        """Stylus button (one press)."""
        if not self._refuse(client_id):
            self.input.press_button()

    def set_clutch(self, client_id: int, pressed: bool) -> None:
        """Clutch checkbox."""
        if not self._refuse(client_id):
            self.input.clutch = bool(pressed)

    def on_hand_moved(
        self, client_id: int, position: FloatArray, stamp: float | None = None
    ) -> None:
        """Gizmo ``on_update``: the hand moved to ``position`` [m, world]."""
        stamp = time.perf_counter() if stamp is None else stamp
        if not self.is_controller(client_id):
            return
        hand = self.session.config.mapping.to_master(np.asarray(position, dtype=float))
        self.input.set_hand(hand, stamp)

    def select_task(self, client_id: int | None, label: str) -> bool:
        """Task dropdown: load the task (or free practice) as a fresh, idle session.

        Returns:
            True if the task was loaded (a bad task file leaves the current session running
            and notifies the client).
        """
        if label == self.task_label or (client_id is not None and self._refuse(client_id)):
            return False
        try:
            self.task_labels()  # refresh the label → file table
            spec = (
                None
                if label == FREE_PRACTICE
                else load_task(self.task_files.resolve(label), roots=self.task_roots)
            )
            self._replace_session(spec)
        except (HaptoSimError, KeyError) as exc:
            panel = self.panels.get(client_id) if client_id is not None else None
            if panel is not None:
                panel.client.add_notification("Task not loaded", str(exc), color="red")
                panel.task.value = self.task_label
            return False
        return True

    def _replace_session(self, spec: TaskSpec | None) -> None:
        """End the session and start a fresh, idle one of ``spec`` (raises if it fails to
        build; the current session then stays)."""
        new = TrainingSession(spec, log_dir=self.log_dir, record=self.record)
        with self.lock:
            if self.replay is not None:
                self._end_replay()
            self.session.close("reset")
            self.task_spec = spec
            self.task_label = self._label_for(spec)
            self.session = new
            self.input.set_hand(np.zeros(3))
            self.input.clutch = False
            self._plot.clear()
            self._frame = None
            if self.server is not None:
                self._build_scene()
        labels = self.task_labels()
        world = self.hand_world_position()
        for panel in list(self.panels.values()):
            panel.move_gizmo(world)
            panel.set_task_options(labels, self.task_label)
            panel.clutch.value = False
            panel.set_log_options(self.log_labels())
            self._refresh_panel(panel, full=True)

    # ============================================================================ replay
    def refresh_logs(self) -> None:
        """Refresh every panel's log list."""
        labels = self.log_labels()
        for panel in list(self.panels.values()):
            panel.set_log_options(labels)

    def load_replay(self, client_id: int | None, name: str) -> LogReplay | None:
        """Load log ``name`` (in the log directory) for replay; the session is held."""
        if client_id is not None and self._refuse(client_id):
            return None
        try:
            replay = LogReplay(self.log_files.resolve(name), self.model)
        except (HaptoSimError, OSError) as exc:
            for panel in self.panels.values():
                if panel.controller:
                    panel.replay_info.content = f"Cannot replay `{str(name)[:80]}`: {exc}"
            return None
        self.hold("replaying a log")
        with self._view_lock:
            self.replay = replay
        for panel in list(self.panels.values()):
            s = panel.replay_time
            s.min, s.max = replay.start, max(replay.end, replay.start + 1e-3)
            s.value = replay.start
            panel.replay_info.content = (
                f"Replaying `{name}`: {len(replay.t)} steps, {replay.duration:.2f} s "
                f"({replay.log.meta.get('task', '?')}). Drag the slider to scrub."
            )
        self.seek_replay(None, replay.start)
        return replay

    def seek_replay(self, client_id: int | None, t: float) -> None:
        """Time scrubber: pose the scene from the log at time ``t`` [s]."""
        if client_id is not None and not self.is_controller(client_id):
            return
        with self._view_lock:
            if self.replay is None or self.scene_view is None:
                return
            self.scene_view.update(self.replay.pose_at(t))

    def stop_replay(self, client_id: int | None) -> None:
        """Back to live."""
        if client_id is not None and self._refuse(client_id):
            return
        self._end_replay()

    def _end_replay(self) -> None:
        with self._view_lock:
            self.replay = None
        for panel in list(self.panels.values()):
            panel.replay_info.content = "Live."

    # ============================================================================ physics
    def _physics_step(self) -> None:
        """One control period (the pacer's thread)."""
        with self.lock:
            session = self.session
            hand, seq, stamp, button, clutch = self.input.snapshot()
            try:
                stepped = session.step(hand, button, clutch)
            except Exception as exc:  # e.g. SimulationDiverged: end the session, keep serving
                session.abort(f"simulation error: {type(exc).__name__}: {exc}")
                stepped = False
            if stepped and seq != self._consumed_seq:
                if seq > 0 and stamp > 0.0:
                    self.drag_to_physics.add(time.perf_counter() - stamp)
                self._consumed_seq = seq
            d = session.data
            rec = session.last
            if rec is not None and stepped:
                master, force, tip = rec.master, rec.force, rec.tip
                every = max(1, round(1.0 / (PLOT_RATE * session.config.control_period)))
                if session.steps % every == 0:
                    err = 1e3 * math.sqrt(float(rec.tip_error @ rec.tip_error))
                    f = math.sqrt(float(rec.force @ rec.force))
                    self._plot.append((session.elapsed, err, f, *rec.valve.tolist()))
            else:
                dev = session.loop.device
                master, force = dev.position.copy(), np.zeros(3)
                tip = d.site_xpos[session.tip_site_id].copy()
            self._frame = Frame(
                xpos=d.xpos.copy(),
                xquat=d.xquat.copy(),
                master=np.array(master),
                force=np.array(force),
                tip=np.array(tip),
                step=(self.pacer.steps if self.pacer is not None else 0),
                seq=self._consumed_seq,
            )

    # ============================================================================ UI thread
    def _ui_loop(self) -> None:
        period = 1.0 / self.ui_rate
        panel_every = max(1, int(round(self.ui_rate / self.panel_rate)))
        tick = 0
        next_t = time.perf_counter()
        while not self._stop.is_set():
            try:
                self._scene_tick()
                if tick % panel_every == 0:
                    self._fixture_tick()
                    for panel in list(self.panels.values()):
                        self._refresh_panel(panel)
            except Exception:  # e.g. a client vanished mid-update; keep serving
                if self._stop.is_set():
                    break
                _log.exception("UI update failed")
            tick += 1
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.perf_counter()

    def _scene_tick(self) -> None:
        """Pose the scene and the stylus from the latest frame; count what was sent."""
        frame = self._frame
        if frame is None or self.server is None:
            return
        with self._view_lock:
            if self.replay is not None or self.scene_view is None:
                return
            moved = self.scene_view.update(frame)  # duck-typed: xpos / xquat
            if self.stylus_view is not None:
                moved += int(self.stylus_view.update(frame.master, frame.force))
        if moved == 0:
            return
        now = time.perf_counter()
        self.pose_updates += 1
        self._pose_times.append(now)
        while self._pose_times and now - self._pose_times[0] > 1.0:
            self._pose_times.popleft()
        self.pose_rate = float(len(self._pose_times))
        # Drag → pose: the first pose sent that was computed from the latest hand input.
        seq, stamp = self.input.seq, self.input.stamp
        if self._pending_pose is None or self._pending_pose[0] != seq:
            self._pending_pose = (seq, stamp)
        pend_seq, pend_stamp = self._pending_pose
        if pend_seq > 0 and frame.seq >= pend_seq and pend_stamp > 0.0:
            self.drag_to_pose.add(now - pend_stamp)
            self._pending_pose = (pend_seq, 0.0)

    def _fixture_tick(self) -> None:
        """Colour the fixtures by their state at the tool tip."""
        frame = self._frame
        if frame is None:
            return
        with self.lock:
            active = self.session.active_fixtures
            fixtures = self.session.fixtures
        with self._view_lock:
            view = self.fixture_view
            if view is None or self.server is None:
                return
            if set(fixtures) != set(view.fixtures):  # captured fixtures were built
                view.remove()
                view = self.fixture_view = FixtureView(self.server, fixtures)
            view.update(frame.tip, active)

    def timing_markdown(self) -> str:
        """Real-time factor, pose rate and latency as markdown."""
        pacer = self.pacer
        rtf = pacer.realtime_factor if pacer is not None else 0.0
        rate = pacer.step_rate if pacer is not None else 0.0
        behind = " — **cannot keep up**, running as fast as possible" if 0.0 < rtf < 0.9 else ""
        return "  \n".join(
            [
                f"**Physics:** {rate:.0f} Hz, real-time factor {rtf:.2f}×{behind}",
                f"**Pose stream:** {self.pose_rate:.0f} updates/s",
                f"**Drag → physics:** {self.drag_to_physics.text()}",
                f"**Drag → pose:** {self.drag_to_pose.text()}",
            ]
        )

    def _refresh_panel(self, panel: ClientPanel, full: bool = False) -> None:
        with self.lock:
            s = self.session
            status_md = s.status_markdown()
            instructions = f"**Instructions:** {s.instructions}"
            score_md = s.score.markdown()
            finished = s.finished
            report = s.report_markdown() if finished else None
            status = s.status
        panel.status.content = status_md
        panel.instructions.content = instructions
        panel.score.content = score_md
        panel.timing.content = self.timing_markdown()
        if full or panel.shown_status is not status:
            panel.report.content = (
                report if report is not None else "_The report appears when the session ends._"
            )
            if finished:
                panel.set_log_options(self.log_labels())
            panel.shown_status = status
        rows = list(self._plot)
        if rows:
            arr = np.array(rows)
            t = arr[:, 0]
            panel.plot_error.data = (t, arr[:, 1])
            panel.plot_force.data = (t, arr[:, 2])
            panel.plot_valve.data = (t, *(arr[:, 3 + i] for i in range(6)))
