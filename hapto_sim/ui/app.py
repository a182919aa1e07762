"""``hapto-sim serve``: operator training in the browser (viser).

:class:`ServeApp` ties together

* the MuJoCo scene (:class:`~hapto_sim.ui.mujoco_scene.MujocoSceneView`: every visual geom,
  meshes included), posed from the simulation by a UI thread at ``ui_rate`` (60 Hz);
* a :class:`~hapto_sim.session.Session` (the headless session engine ``check`` and ``replay``
  drive too: teleop loop, task, phases, fixtures, predicates, score, events, log; the app only
  forwards inputs and renders its snapshots; composite tasks run step by step) stepped by a
  :class:`~hapto_sim.ui.pacer.Pacer` physics thread at the control rate (1 kHz), paced to the wall
  clock and independent of the UI;
* the operator's hand: a transform gizmo (controller only, in its own client scene) whose world
  position is mapped into the master workspace by the session's start mapping; the device
  stylus, its workspace and the haptic force arrow (:class:`~hapto_sim.ui.stylus_view.StylusView`);
* the fixtures, coloured by state (:class:`~hapto_sim.ui.fixture_view.FixtureView`);
* one :class:`~hapto_sim.ui.panel.ClientPanel` per browser client: the first client controls, the
  others are read-only ("session in use");
* replay of a session log like a video: Play, Pause, speed and a time scrubber
  (:class:`~hapto_sim.session.log_poses.LogPoses`,
  :class:`~hapto_sim.session.log_poses.ReplayClock`); the
  scene, the stylus ghost, the force arrow, the hand gizmo and the fixtures follow the log;
* rendering that adapts (:mod:`hapto_sim.ui.render_mode`): each page reports its WebGL
  renderer; a software one switches the light rendering on by itself (unless it was chosen
  by hand), and every panel has the "Light rendering" toggle;
* camera presets per client ("Close-up" following the tool tip, "Operator view", "Side view",
  :mod:`hapto_sim.ui.camera`) and a legend of everything drawn (:mod:`hapto_sim.ui.legend`).

Faults: when the controlling client disconnects, the session is paused (every valve closed,
``ctrl = 0``, the teleop loop and the simulation no longer stepped) and its log flushed (it stays
readable: :class:`~hapto_sim.logs.LogStream` recovers every complete chunk); the oldest
remaining client, or the next one to connect, becomes the controller and may resume with Start.
An exception in the physics (e.g. a diverged simulation) ends the session as failed, closes its
log with the reason, and the server keeps serving (Reset starts over).

Timing shown in the panel: the real-time factor of the physics thread, the rate at which pose
updates are sent, and the drag-to-command latency (gizmo event → physics step using it → first
pose sent after it, :mod:`hapto_sim.ui.latency`).

Threads: viser's event loop and callback pool, the physics thread and the UI thread. Everything
that touches the session runs under :attr:`ServeApp.lock`; the physics thread publishes a
:class:`Frame` (a snapshot of the poses and signals) for the UI thread every
:data:`FRAME_BLOCKS` blocks of the session engine (20 ms). It wakes every :data:`WAKE_FRAMES`
frames (40 ms), and within one frame (20 ms) of a new input (:data:`INPUT_WAIT_FRAMES`); it runs
every frame begun in one call (frames at multiples of :data:`FRAME_BLOCKS` blocks; those inside
the call taken between its blocks), and the UI shows the frames one frame period apart
(docs/performance.md, "A running serve").
"""

from __future__ import annotations

import datetime as _dt
import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
import viser
from numpy.typing import NDArray

from hapto_sim.allow_list import AllowList
from hapto_sim.exceptions import HaptoSimError, InvalidInput
from hapto_sim.paths import FREE_PRACTICE_TASK, MODELS_DIR, TASKS_DIR, default_log_dir
from hapto_sim.session import Command, Session, SessionState
from hapto_sim.session.inputs import InputBlock, held_inputs
from hapto_sim.session.log_poses import LogPoses, ReplayClock
from hapto_sim.session.report import report_markdown, score_markdown, status_markdown
from hapto_sim.session.run import BLOCK_PERIODS
from hapto_sim.tasks import TaskSpec, load_task
from hapto_sim.teleop.link import LinkParams
from hapto_sim.ui.camera import OPERATOR_VIEW, preset_pose
from hapto_sim.ui.capture_view import CaptureView, capture_text
from hapto_sim.ui.client_page import viser_server
from hapto_sim.ui.fixture_view import FixtureView
from hapto_sim.ui.latency import HandInput, LatencyMeter
from hapto_sim.ui.legend import device_rows, fixture_rows, legend_html
from hapto_sim.ui.mujoco_scene import MujocoSceneView
from hapto_sim.ui.pacer import Pacer
from hapto_sim.ui.panel import ClientPanel
from hapto_sim.ui.render_mode import (
    FULL,
    LIGHT,
    RenderMode,
    SceneLighting,
    apply_render_scale,
    browser_renderer,
    is_software_renderer,
)
from hapto_sim.ui.stylus_view import StylusView
from hapto_sim.validation import check_bindable

FloatArray = NDArray[np.float64]
#: (points captured in this phase, points needed, fixtures, defined ones, whether the task
#: captures at all, why the last points were rejected).
CaptureState = tuple[
    tuple[tuple[float, ...], ...], int, tuple[str, ...], tuple[str, ...], bool, str | None
]
_log = logging.getLogger(__name__)

#: Session log files a client may pick for replay, in the log directory.
LOG_PATTERNS = ("*.hslog", "*.mcap")

#: Dropdown label of free practice.
FREE_PRACTICE = "Free practice"
#: Seconds of signals the plots show.
PLOT_WINDOW = 5.0
#: Plot samples per second (the physics thread samples every 1/PLOT_RATE s of session time).
PLOT_RATE = 50.0
#: The UI thread's sleep [s] while no browser is connected (it does no work then).
UI_IDLE_PERIOD = 0.1
#: Blocks of the session engine (:data:`~hapto_sim.session.run.BLOCK_PERIODS` periods each)
#: between two frames for the UI: 20 ms, 50 new frames a second (the UI's 60 Hz rounded to
#: whole blocks). The light rendering, which sends the scene 30 times a second, takes as many
#: whole blocks as fit its scene period: 3 (:meth:`ServeApp._frame_blocks`).
FRAME_BLOCKS = 2
#: Frames the physics thread builds per regular wake (while no input arrives): it wakes every
#: ``WAKE_FRAMES`` × :data:`FRAME_BLOCKS` blocks (40 ms), runs them in one
#: ``Session.step_block`` call (a frame taken between its blocks), and the UI shows the
#: frames one frame period apart (:meth:`ServeApp._publish`): still 50 new frames a second,
#: shown 20 ms after their simulated time. A wake after a sleep of ~10 ms or more runs on cold
#: caches and costs about a block more than a warm one, so halving the wakes saves about that
#: much per frame (docs/performance.md, "A running serve"). A new input (gizmo, button,
#: clutch) wakes it sooner (:data:`INPUT_WAIT_FRAMES`, :meth:`ServeApp._wake_physics`) and its
#: frame is shown at once.
WAKE_FRAMES = 2
#: Frames an input waits at most for the physics thread (the pacer's ``coalesce``): a new
#: input wakes it at the latest one frame period (20 ms) after it arrived, or earlier if a
#: wake is due anyway, and the inputs that arrive meanwhile are run by the same wake. A
#: browser's drag sends a new hand target every ~17 ms; waking for each cost a wake-up every
#: 17 ms (on this VM the first work after any sleep runs slowly, so wake-ups are what cost);
#: coalesced, a drag wakes it ~30 times a second, about as often as a held hand (25).
#: The trade-off: drag → physics ~12 ms median, ≤ 20 ms (+ the block's run), instead of
#: ~1.5 ms (docs/training.md, "Input latency").
INPUT_WAIT_FRAMES = 1
#: Periods of backlog the physics thread still catches up in one wake (0.2 s; more is dropped:
#: the machine cannot keep up). Five regular wakes of the light rendering, so that a wake the
#: OS delays on a loaded machine does not lose simulated time.
MAX_BACKLOG = 200


class Frame(NamedTuple):
    """A snapshot the physics thread publishes at the UI rate (and for every new input);
    immutable (a tuple: the cheapest object to build, 50 times a second)."""

    xpos: FloatArray
    """Body positions (``data.xpos``) [m]."""
    xquat: FloatArray
    """Body orientations (``data.xquat``, wxyz)."""
    stylus: FloatArray
    """Stylus position drawn in the world [m]."""
    force: FloatArray
    """The fixtures' haptic force on the stylus, world direction [N]."""
    felt_force: FloatArray
    """The felt environment force on the stylus (bilateral mode), world direction [N]."""
    tip: FloatArray
    """Tool tip [m], world."""
    revision: int
    """The session's run revision the snapshot belongs to."""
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
        log_dir: Directory of the session logs (default: :func:`default_log_dir`).
        tasks_dir: Directory listed in the task dropdown (``tasks/`` of the project).
        ui_rate: Scene update rate [Hz] (≤ 60; the light rendering sends at most
            :attr:`~hapto_sim.ui.render_mode.RenderMode.scene_rate`).
        panel_rate: Fixture colour, panel and plot update rate [Hz] (≤ 10; the light
            rendering updates the panel and plots at most at
            :attr:`~hapto_sim.ui.render_mode.RenderMode.panel_rate`).
        record: Write session logs.
        light_graphics: Start in the light rendering (:data:`~hapto_sim.ui.render_mode.LIGHT`)
            and keep it whatever the pages report. By default the rendering is full until a
            page reports software WebGL, which switches to light by itself.
        link: The master–slave link model of every session (``serve --link``): the slave's
            commands cross it, the fixtures stay on the master side; its statistics go in the
            session's report and log (None: no link).
        bilateral: The arm's bilateral mode for every session (``serve --bilateral``; the
            page draws the felt force beside the fixture force); None: as each task file's
            ``[bilateral]`` table says; False: off.

    Raises:
        InvalidInput: the task file is missing or malformed.
    """

    def __init__(
        self,
        task: str | Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        log_dir: str | Path | None = None,
        tasks_dir: str | Path = TASKS_DIR,
        ui_rate: float = 60.0,
        panel_rate: float = 10.0,
        record: bool = True,
        light_graphics: bool = False,
        link: LinkParams | None = None,
        bilateral: bool | None = None,
    ) -> None:
        self.host = host
        self.link = link
        """The master–slave link model of every session (None: no link)."""
        self.bilateral = bilateral
        """The bilateral mode of every session (None: as each task file says)."""
        self.render_mode: RenderMode = LIGHT if light_graphics else FULL
        """How the scene is drawn now (scene-wide)."""
        self.render_auto = not light_graphics
        """Whether a page reporting software WebGL may switch the light rendering on."""
        self.renderers: dict[int, str | None] = {}
        """The WebGL renderer each client's page reported."""
        self.lighting: SceneLighting | None = None
        self.replay_clock: ReplayClock | None = None
        self.requested_port = int(port)
        self.log_dir = Path(log_dir) if log_dir is not None else default_log_dir()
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
        self.session = self._new_session(self.task_spec)
        self._revision = self.session.run_revision
        self._scene_key = ""
        self.input = HandInput()
        self.drag_to_physics = LatencyMeter()
        self.drag_to_pose = LatencyMeter()
        self.panels: dict[int, ClientPanel] = {}
        self.controller_id: int | None = None
        self.replay: LogPoses | None = None
        self.diverged: list[str] = []
        """One line per session whose simulation diverged (``serve`` prints them, exit 1)."""
        self._reported: Session | None = None
        self.pose_updates = 0
        """Scene pose updates sent (ticks that moved at least one node)."""
        self.pose_rate = 0.0
        """Pose updates sent per second over the last second [Hz]."""
        self._pose_times: deque[float] = deque(maxlen=400)
        self._plot: deque[tuple[float, ...]] = deque(maxlen=int(PLOT_WINDOW * PLOT_RATE))
        self._frame: Frame | None = None
        self._consumed_seq = 0
        self._frame_steps = 0  # run steps when the last frame was built
        self._since = 0  # run steps at the last frame point (_frame_point)
        self._call_seq = 0  # the input sequence number of the call in progress
        self._call = (0, 1)  # (run steps at its end, periods per frame)
        self._frame_stepped = False  # whether that frame came from a stepped period
        self._every = (-1, 1, 1)  # (run revision, plot and frame periods in steps)
        self._shown: tuple[tuple[float, Frame], ...] = ()  # (when to show [s], frame), by time
        self._frame_blocks_now = self._frame_blocks()
        self._pending_pose: tuple[int, float] | None = None
        self._held: tuple[tuple[int, bool, bool], dict[int, InputBlock]] | None = None
        self.replay_shown = 0.0
        """Log time [s] the replay shows."""
        self.server: viser.ViserServer | None = None
        self.pacer: Pacer | None = None
        self._ui_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.scene_view: MujocoSceneView | None = None
        self.fixture_view: FixtureView | None = None
        self.stylus_view: StylusView | None = None
        self.capture_view: CaptureView | None = None

    # ============================================================================ set-up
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

    def _new_session(self, spec: TaskSpec | None = None) -> Session:
        """A fresh, idle session of ``spec`` (None: free practice, a task file too)."""
        task = spec if spec is not None else load_task(FREE_PRACTICE_TASK)
        return Session(
            task,
            log_dir=self.log_dir if self.record else None,
            log_prefix=_utc_stamp,
            meta={"source": "hapto-sim serve", "free_practice": spec is None},
            link=self.link,
            bilateral=self.bilateral,
            block_periods=BLOCK_PERIODS,
        )

    @property
    def model(self) -> mujoco.MjModel:
        """The current session's model (of the step in progress)."""
        return self.session.run.model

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
            return self.session.world_from_hand(self.input.hand)

    # ============================================================================ lifecycle
    def start(self) -> ServeApp:
        """Start the viser server, the physics thread and the UI thread; returns ``self``.

        Raises:
            InvalidInput: the port is taken (viser would silently move to the next one).
        """
        if self.requested_port != 0:
            check_bindable(self.host, self.requested_port)
        self.server = viser_server(self.host, self.requested_port)
        srv = self.server
        if self.requested_port != 0 and srv.get_port() != self.requested_port:
            srv.stop()
            self.server = None
            raise InvalidInput(
                f"cannot listen on {self.host}:{self.requested_port} (taken; try --port 0)"
            )
        srv.gui.configure_theme(control_width="large")
        # Docked beside the 3D view, not floating over it: the panel hides none of the scene,
        # and a software-WebGL page composites 20 % fewer pixels a frame (the display
        # compositor took 7.2–7.6 ms a frame instead of 10.7–11.9 at 1920×1080).
        srv.gui.main_panel.dock_right()
        self.lighting = SceneLighting(srv)
        self.lighting.apply(self.render_mode)
        work = self.hand_world_position()
        position, look = preset_pose(OPERATOR_VIEW, work, work)
        srv.initial_camera.look_at = tuple(look.tolist())
        srv.initial_camera.position = tuple(position.tolist())
        self._build_scene()
        srv.on_client_connect(self._on_connect)
        srv.on_client_disconnect(self._on_disconnect)
        self._stop.clear()
        self.pacer = Pacer(
            self._physics_step,
            rate=1.0 / self.session.run.loop.config.control_period,
            thread_context=Session.physics_context,
            wake_period=self._wake_period(),
            coalesce=self._input_wait(),
            pass_due=True,
            max_batch=MAX_BACKLOG,
        )
        self.pacer.start()
        self._ui_thread = threading.Thread(target=self._ui_loop, name="hapto-ui", daemon=True)
        self._ui_thread.start()
        return self

    def _frame_blocks(self) -> int:
        """Blocks between two UI frames: :data:`FRAME_BLOCKS`, or as many whole blocks as fit
        in the render mode's scene period when that is longer (the light rendering sends 30
        poses a second: every 3 blocks, 33 new frames a second)."""
        block = BLOCK_PERIODS * self.session.run.loop.config.control_period
        scene = 1.0 / min(self.ui_rate, self.render_mode.scene_rate)
        return max(FRAME_BLOCKS, int(scene / block + 1e-9))

    def _wake_period(self) -> float:
        """The physics thread's regular wake period [s]: :data:`WAKE_FRAMES` frames."""
        return self._frame_period() * WAKE_FRAMES

    def _input_wait(self) -> float:
        """The longest an input waits for the physics thread [s]: :data:`INPUT_WAIT_FRAMES`
        frames (the pacer's ``coalesce``)."""
        return self._frame_period() * INPUT_WAIT_FRAMES

    def _frame_period(self) -> float:
        """Simulated time between two UI frames [s]."""
        block = BLOCK_PERIODS * self.session.run.loop.config.control_period
        return block * self._frame_blocks()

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
        with self.lock:  # never taken while holding the view lock (lock order: lock, view)
            session = self.session
            key = str(session.step_task.scene)
            model, data = session.run.model, session.run.data
            fixtures, workspace = session.fixtures, session.workspace
            self._revision = session.run_revision
        with self._view_lock:
            # Sessions of one scene share the geometry: the view stays, posed from any of them.
            if self.scene_view is not None and key != self._scene_key:
                self.scene_view.remove()
                self.scene_view = None
            mode = self.render_mode
            if self.scene_view is None:
                self.scene_view = MujocoSceneView(
                    srv,
                    model,
                    data=data,
                    sphere_subdivisions=mode.sphere_subdivisions,
                    cylinder_sections=mode.cylinder_sections,
                    material=mode.material,
                    merge_geoms=mode.merge_geoms,
                    vertex_colours=mode.vertex_colours,
                    unlit_planes=mode.unlit_planes,
                    max_faces=mode.max_mesh_faces,
                )
                self._scene_key = key
            if self.fixture_view is not None:
                self.fixture_view.remove()
            self.fixture_view = FixtureView(
                srv,
                fixtures,
                sections=min(16, mode.cylinder_sections),
                max_faces=mode.max_mesh_faces,
            )
            if self.stylus_view is not None:
                self.stylus_view.remove()
            self.stylus_view = StylusView(srv, workspace)
            if self.capture_view is not None:
                self.capture_view.remove()
            self.capture_view = CaptureView(srv)

    # ============================================================================ clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        with self.lock:
            controller = self.controller_id is None
            if controller:
                self.controller_id = client.client_id
        panel = ClientPanel(self, client, controller)
        self.panels[client.client_id] = panel
        self._refresh_panel(panel, full=True)
        threading.Thread(
            target=self._detect_renderer, args=(client,), name="hapto-webgl", daemon=True
        ).start()

    def _detect_renderer(self, client: viser.ClientHandle) -> None:
        """Ask the page for its WebGL renderer; software WebGL switches light rendering on."""
        name = None
        for _ in range(4):  # a page busy with its first frames answers late
            name = browser_renderer(client, timeout=20.0)
            if name is not None or client.client_id not in self.panels:
                break
        panel = self.panels.get(client.client_id)
        if panel is None or name is None:
            return
        self.renderers[client.client_id] = name
        if is_software_renderer(name) and self.render_auto and self.render_mode is not LIGHT:
            self.set_render_mode(None, True)  # starts every page's render-scale controller
            client.add_notification(
                "Light rendering on",
                f"This browser draws WebGL in software ({name}), so the light rendering was "
                "switched on. Untick View → Light rendering for full quality.",
                auto_close_seconds=8,
            )
        else:
            apply_render_scale(client, self.render_mode)
        self._refresh_render_info()

    def set_render_mode(self, client_id: int | None, light: bool) -> None:
        """Light rendering on or off (the toggle, the page's report, or code when None).

        Rebuilds the scene's meshes with the mode's detail and switches the lights; a choice by
        hand (a client id) stops the automatic switch."""
        mode = LIGHT if light else FULL
        if client_id is not None:
            self.render_auto = False
        if mode is self.render_mode:
            self._refresh_render_info()
            return
        with self.lock:
            self.render_mode = mode
            self._frame_blocks_now = self._frame_blocks()
            if self.pacer is not None:
                self.pacer.wake_period = self._wake_period()
                self.pacer.coalesce = self._input_wait()
            if self.server is not None:
                if self.lighting is not None:
                    self.lighting.apply(mode)
                with self._view_lock:
                    if self.scene_view is not None:
                        self.scene_view.remove()
                        self.scene_view = None
                self._build_scene()
        for panel in list(self.panels.values()):
            apply_render_scale(panel.client, mode)
            if panel.gizmo is not None:
                panel.gizmo.disable_sliders = not mode.gizmo_planes
        self._refresh_render_info()

    def _refresh_render_info(self) -> None:
        light = self.render_mode is LIGHT
        how = "automatic" if self.render_auto else "chosen"
        for cid, panel in list(self.panels.items()):
            panel.light.value = light
            renderer = self.renderers.get(cid)
            soft = " (software)" if is_software_renderer(renderer) else ""
            scale = (
                f" The 3D resolution adapts to hold {self.render_mode.target_fps:g} frames/s."
                if self.render_mode.min_render_scale < 1.0
                else ""
            )
            panel.render_info.content = (
                f"Rendering: **{self.render_mode.name}** ({how}). "
                f"WebGL: {renderer or 'unknown'}{soft}.{scale}"
            )

    def camera_preset(self, client_id: int, name: str) -> None:
        """A camera button: move that client's camera (any client may, it is its own view)."""
        panel = self.panels.get(client_id)
        if panel is None:
            return
        frame = self._ui_frame()
        tip = frame.tip if frame is not None else self.hand_world_position()
        with self.lock:
            centre = self.session.world_from_hand(np.zeros(3))
        panel.camera.apply(name, tip, centre)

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
        if self.pacer is not None:
            self.pacer.wake()  # it sleeps while idle: step now, not after its idle period

    def pause_session(self, client_id: int | None = None) -> None:
        """Pause button."""
        if client_id is None or not self._refuse(client_id):
            self.hold("paused by the operator")

    def reset_session(self, client_id: int | None = None) -> None:
        """Reset button: end the session (log closed) and start a fresh one, idle."""
        if client_id is not None and self._refuse(client_id):
            return
        self._replace_session(self.task_spec)

    def next_phase_question(self) -> str | None:
        """None if the phase in progress may be ended at once (the task marks it ``skippable``,
        or there is nothing to skip); else the question to confirm."""
        with self.lock:
            s = self.session
            spec = self.task_spec
            spec = s.step_task
            if s.state is not SessionState.RUNNING or not spec.phases:
                return None  # Next phase does nothing then
            i = s.run.phase_index
            if i >= len(spec.phases) or spec.phases[i].skippable:
                return None
            name = spec.phases[i].name
        return (
            f"The task does not mark phase **{name}** as one to skip. End it now and move on? "
            "Its fixtures change (the new ones engage over 1.5 s)."
        )

    def next_phase(self, client_id: int | None = None) -> None:
        """Next phase (confirmed where the phase is not skippable)."""
        if client_id is None or not self._refuse(client_id):
            with self.lock:
                self.session.command(Command.NEXT_PHASE)

    def finish_session(self, client_id: int | None = None) -> None:
        """Finish button: end the session now, judged as it stands."""
        if client_id is None or not self._refuse(client_id):
            with self.lock:
                self.session.command(Command.FINISH)

    def press_button(self, client_id: int) -> None:
        """Stylus button (one press); the client is told what it did."""
        if self._refuse(client_id):
            return
        self.input.press_button()
        self._wake_physics()
        _, needed, _, _, task_captures, _ = self.capture_state()
        panel = self.panels.get(client_id)
        if panel is None:
            return
        if needed == 0:
            body = (
                "This phase captures no points."
                if task_captures
                else "This task captures no points: the Stylus button does nothing here."
            )
            panel.client.add_notification("Stylus button", body, auto_close_seconds=3)
        elif self.session.state is not SessionState.RUNNING:
            panel.client.add_notification(
                "Stylus button",
                "Press Start first: points are captured while running.",
                auto_close_seconds=3,
            )
        else:
            panel.client.add_notification("Stylus button", "Point captured.", auto_close_seconds=2)

    def capture_state(self) -> CaptureState:
        """The capture in the phase in progress (:data:`CaptureState`)."""
        with self.lock:
            spec = self.session.step_task
            task_captures = any(f.capture for f in spec.fixtures)
            if self.session.state is SessionState.IDLE:
                return (), 0, (), (), task_captures, None
            prog = self.session.run.capture_progress()
        return prog.points, prog.needed, prog.fixtures, prog.built, task_captures, prog.error

    def set_clutch(self, client_id: int, pressed: bool) -> None:
        """Clutch checkbox."""
        if not self._refuse(client_id):
            self.input.clutch_pressed = bool(pressed)
            self._wake_physics()

    def on_hand_moved(
        self, client_id: int, position: FloatArray, stamp: float | None = None
    ) -> None:
        """Gizmo ``on_update``: the hand moved to ``position`` [m, world]."""
        stamp = time.perf_counter() if stamp is None else stamp
        if not self.is_controller(client_id):
            return
        with self.lock:
            hand = self.session.hand_from_world(position)
        self.input.set_hand(hand, stamp)
        self._wake_physics()

    def _wake_physics(self) -> None:
        """A new input: the physics thread runs it within :data:`INPUT_WAIT_FRAMES` frames
        instead of at its next regular wake (:data:`WAKE_FRAMES`), with the inputs that
        arrive meanwhile (the pacer's ``coalesce``)."""
        if self.pacer is not None:
            self.pacer.wake()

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
        new = self._new_session(spec)
        with self.lock:
            if self.replay is not None:
                self._end_replay()
            self.session.close("reset")
            self.task_spec = spec
            self.task_label = self._label_for(spec)
            self.session = new
            self.input.set_hand(np.zeros(3), stamp=0.0)  # not a drag
            self.input.clutch_pressed = False
            self.drag_to_physics.reset()
            self.drag_to_pose.reset()
            self._pending_pose = None
            self._plot.clear()
            self._frame = None
            self._shown = ()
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

    def load_replay(self, client_id: int | None, name: str) -> LogPoses | None:
        """Load log ``name`` (in the log directory) for replay; the session is held."""
        if client_id is not None and self._refuse(client_id):
            return None
        try:
            replay = LogPoses(self.log_files.resolve(name), self.model)
        except (HaptoSimError, OSError) as exc:
            for panel in self.panels.values():
                if panel.controller:
                    panel.replay_info.content = f"Cannot replay `{str(name)[:80]}`: {exc}"
            return None
        self.hold("replaying a log")
        with self._view_lock:
            self.replay = replay
            self.replay_clock = ReplayClock(replay.start, replay.end)
        for panel in list(self.panels.values()):
            s = panel.replay_time
            s.min, s.max = replay.start, max(replay.end, replay.start + 1e-3)
            s.value = replay.start
            panel.replay_info.content = (
                f"Replaying `{name}`: {len(replay.t)} steps, {replay.duration:.2f} s "
                f"({replay.meta.get('task', '?')}). Play, or drag the slider to scrub."
            )
        self.seek_replay(None, replay.start)
        return replay

    def seek_replay(self, client_id: int | None, t: float) -> None:
        """Time scrubber: pose the scene from the log at time ``t`` [s]."""
        if client_id is not None and not self.is_controller(client_id):
            return
        with self._view_lock:
            if self.replay_clock is not None:
                t = self.replay_clock.seek(t)
        self._show_replay(t)

    def play_replay(self, client_id: int | None, play: bool) -> None:
        """Play / Pause of the replay."""
        if client_id is not None and self._refuse(client_id):
            return
        with self._view_lock:
            clock = self.replay_clock
            if clock is None:
                return
            if play:
                clock.play()
            else:
                clock.pause()

    def set_replay_speed(self, client_id: int | None, speed: float) -> None:
        """Replay speed [× real time], 0.25–4."""
        if client_id is not None and self._refuse(client_id):
            return
        with self._view_lock:
            if self.replay_clock is not None:
                self.replay_clock.set_speed(speed)

    def _show_replay(self, t: float) -> None:
        """Pose the scene, the stylus ghost, the force, the gizmo and the fixtures from the log
        at time ``t`` [s]."""
        with self._view_lock:
            replay = self.replay
            if replay is None or self.scene_view is None:
                return
            self.scene_view.update(replay.pose_at(t))
            master = replay.sample("master", t)
            force = replay.sample("force", t)
            felt = replay.sample("felt_force", t)  # None in a log from before it was logged
            if force is None:
                force = np.zeros(3)
            fixture = force if felt is None else force - felt
            if self.stylus_view is not None and master is not None:
                with self.lock:
                    stylus, f_world = self.session.world_stylus(master, fixture)
                    felt_world = self.session.world_stylus(
                        master, felt if felt is not None else np.zeros(3)
                    )[1]
                self.stylus_view.update(stylus, f_world, felt_world)
            tip = replay.sample("tip", t)
            if self.fixture_view is not None and tip is not None:
                self.fixture_view.update(tip, self._replay_active_fixtures(replay, t))
        hand = replay.sample("hand", t)
        if hand is not None:
            with self.lock:
                world = self.session.world_from_hand(hand)
            for panel in list(self.panels.values()):
                panel.move_gizmo(world)
        self.replay_shown = float(t)

    def _replay_active_fixtures(self, replay: LogPoses, t: float) -> tuple[str, ...]:
        """The fixtures of the logged phase at ``t`` (from the task's phase table)."""
        phase = replay.sample("phase", t)
        spec = self.session.step_task
        if phase is None or not spec.phases:
            return tuple(self.session.fixtures)
        i = int(round(float(phase[0])))
        return spec.phases[i].fixtures if 0 <= i < len(spec.phases) else ()

    def replay_last_session(self, client_id: int | None) -> LogPoses | None:
        """The report's *Replay this session*: load the finished session's log and play it."""
        logs = self.session.log_paths
        if not logs or not self.session.ended:
            return None
        path = logs[-1]
        replay = self.load_replay(client_id, path.name)
        if replay is not None:
            for panel in list(self.panels.values()):
                panel.replay_log.value = path.name
            self.play_replay(client_id, True)
        return replay

    def stop_replay(self, client_id: int | None) -> None:
        """Back to live."""
        if client_id is not None and self._refuse(client_id):
            return
        self._end_replay()

    def _end_replay(self) -> None:
        with self._view_lock:
            self.replay = None
            self.replay_clock = None
        live = self.hand_world_position()
        for panel in list(self.panels.values()):
            panel.replay_info.content = "Live."
            panel.move_gizmo(live)  # the gizmo followed the replayed hand

    # ============================================================================ physics
    def _physics_step(self, due: int = 1) -> int | bool:
        """Every UI frame the wall clock has begun, in one call (the pacer's thread; ``due`` ≥ 1
        periods are due): the blocks up to the first multiple of :data:`FRAME_BLOCKS` blocks
        at or after ``due``, so every call ends on a frame's period; a batch's end (a batch is
        a whole number of frames) may cut it, and the pacer calls again for the rest. The
        simulation leads the wall clock by less than a frame. The latest inputs into the
        session, held for them (:meth:`~hapto_sim.session.Session.step_block`: blocks of
        :data:`~hapto_sim.session.run.BLOCK_PERIODS` periods, whose measures and log rows are
        taken once; one period when idle, paused or in the bilateral mode); the frames at the
        frame periods inside the call are taken by the run's ``block_hook``
        (:meth:`_block_frame`). Returns the periods run.

        Returns False when there was nothing to simulate (the session idle, paused or ended):
        the pacer then sleeps instead of waking every millisecond. The UI frame is built at the
        UI rate (every ``control rate / ui_rate`` steps, and when a new input was consumed) and
        handed to the UI thread with the time to show it (:meth:`_publish`); the plot sample
        at its own rate, not every physics step.
        """
        with self.lock:
            session = self.session
            run = session.run
            before = run.steps
            room = session.block_room()
            hook = None
            if room > 1:  # blocks: every frame begun, in one call (frames inside it: the hook)
                frames = self._frame_blocks_now * run.block_periods
                first = frames - before % frames
                begun = first + frames * max(0, -(-(due - first) // frames))
                room = min(session.batch_room(), max(room, begun))
                hook = self._block_frame if room > first else None
                self._call = (before + room, frames)
            run.block_hook = hook
            hand, seq, _, button, clutch_pressed = self.input.snapshot(room)
            self._since, self._call_seq = before, seq
            try:  # a block of periods at these inputs (they change at the UI rate anyway)
                used = session.step_block(self._held_block(hand, seq, button, clutch_pressed, room))
                stepped = session.run is not run or session.run.steps != before
            except Exception as exc:  # a bug, not the physics (the engine reports divergence)
                _log.exception("session step failed")
                session.abort(f"internal error: {type(exc).__name__}: {exc}")
                stepped, used = False, 1
            finally:
                run.block_hook = None
            if session.broken and self._reported is not session:  # reported once per session
                self._reported = session
                if session.reason.startswith("simulation diverged"):
                    self.diverged.append(f"{session.title}: {session.reason}")
            self._frame_point(session, stepped)
            return used if stepped else False

    def _block_frame(self) -> None:
        """:attr:`~hapto_sim.session.run.TaskRun.block_hook` of a call that runs more than
        one frame: the frames at the frame periods inside it."""
        session = self.session
        steps = session.run.steps
        end, frames = self._call
        if steps % frames == 0 and steps < end:
            self._frame_point(session, True)

    def _frame_point(self, session: Session, stepped: bool) -> None:
        """After a call, or at a frame's period inside one (``stepped``: periods were run
        since the last point): the latency of the drags it used, the plot sample and the UI
        frame when due."""
        seq = self._call_seq
        if stepped and seq != self._consumed_seq:
            now = time.perf_counter()
            for drag in self.input.taken(seq):  # each drag this block used
                self.drag_to_physics.add(now - drag)
            self._consumed_seq = seq
        revision = session.run_revision
        if self._every[0] != revision:  # the run's rates, once per run
            period = session.run.loop.config.control_period
            self._every = (
                revision,
                max(1, round(1.0 / (PLOT_RATE * period))),
                max(1, round(1.0 / (self.ui_rate * period))),
            )
        _, plot_every, frame_every = self._every
        steps = session.run.steps
        since, self._since = self._since, steps
        frame = self._frame
        plot_due = stepped and steps // plot_every != since // plot_every
        frame_due = (
            frame is None
            or frame.revision != revision
            or frame.seq != self._consumed_seq
            or (stepped and steps - self._frame_steps >= frame_every)
            or (not stepped and self._frame_stepped)
        )
        if not (plot_due or frame_due):
            return
        snap = session.snapshot(stepped)
        if plot_due and snap.signals is not None:
            self._plot.append(snap.signals)
        if frame_due:
            # shown the simulated time after the frame before, or now (a new input's frame,
            # a new run, a pause: nothing waits)
            gap = (steps - self._frame_steps) * session.run.loop.config.control_period
            at_once = (
                frame is None
                or frame.seq != self._consumed_seq
                or frame.revision != revision
                or not stepped
            )
            self._frame_steps, self._frame_stepped = steps, stepped
            step = self.pacer.steps if self.pacer is not None else 0
            self._frame = Frame(*snap[:6], revision, step, self._consumed_seq)
            self._publish(self._frame, time.perf_counter(), None if at_once else gap)

    def _publish(self, frame: Frame, now: float, spacing: float | None) -> None:
        """Hand ``frame`` to the UI thread: shown ``spacing`` [s] (its simulated time) after
        the frame before it, so that the frames a wake builds back to back reach the pose
        stream one frame period apart, or now (``spacing`` None)."""
        shown = self._shown
        at = now if spacing is None or not shown else max(now, shown[-1][0] + spacing)
        if at <= now:
            self._shown = ((now, frame),)  # shown now; anything still waiting was older
            return
        due = [entry for entry in shown if entry[0] <= now]
        self._shown = (*due[-1:], *(e for e in shown if e[0] > now), (at, frame))

    def _ui_frame(self, now: float | None = None) -> Frame | None:
        """The frame the UI shows now: the latest one whose time has come."""
        shown = self._shown
        if not shown:
            return None
        now = time.perf_counter() if now is None else now
        frame = shown[0][1]
        for at, later in shown[1:]:
            if at <= now:
                frame = later
        return frame

    def _held_block(
        self, hand: FloatArray, seq: int, button: bool, clutch_pressed: bool, n: int
    ) -> InputBlock:
        """:func:`~hapto_sim.session.inputs.held_inputs`, built once per length until an input
        changes (the hand is held for many calls between drags, whose lengths vary: a wake's
        frames, a batch's end); its arrays are read-only."""
        key = (seq, button, clutch_pressed)
        cached = self._held
        if cached is None or cached[0] != key:
            cached = self._held = (key, {})
        blocks = cached[1]
        block = blocks.get(n)
        if block is None:
            block = blocks[n] = held_inputs(hand, button, clutch_pressed, n)
            for a in (block.hands, block.buttons, block.clutch, block.phase):
                a.flags.writeable = False
        return block

    # ============================================================================ UI thread
    def _ui_loop(self) -> None:
        period = 1.0 / self.ui_rate
        fixture_every = max(1, int(round(self.ui_rate / self.panel_rate)))
        tick = 0
        next_t = last = time.perf_counter()
        while not self._stop.is_set():
            if not self.panels and self.replay_clock is None:
                # Nobody is watching (no browser connected): nothing to pose or refresh. The
                # next client's panel wakes the ticks within UI_IDLE_PERIOD. Only a composite
                # task's next step still rebuilds the scene, so that client gets its tool head.
                frame, srv = self._frame, self.server
                if srv is not None and frame is not None and frame.revision != self._revision:
                    self._build_scene()
                self._stop.wait(UI_IDLE_PERIOD)
                next_t = last = time.perf_counter()
                continue
            now = time.perf_counter()
            wall_dt, last = now - last, now
            try:
                mode = self.render_mode  # the light mode sends less (see RenderMode)
                scene_every = max(1, int(round(self.ui_rate / min(self.ui_rate, mode.scene_rate))))
                panel_rate = min(self.panel_rate, mode.panel_rate)
                panel_every = max(1, int(round(self.ui_rate / panel_rate)))
                self._replay_tick(min(wall_dt, 0.25))
                if tick % scene_every == 0:
                    self._scene_tick()
                    self._camera_tick()
                if tick % fixture_every == 0:
                    self._fixture_tick()
                if tick % panel_every == 0:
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

    def _replay_tick(self, dt: float) -> None:
        """Advance a playing replay by ``dt`` [s] of wall time and show it."""
        clock = self.replay_clock
        if clock is None or not clock.playing:
            return
        t = clock.advance(dt)
        self._show_replay(t)
        for panel in list(self.panels.values()):
            panel.show_replay_time(t)

    def _camera_tick(self) -> None:
        """The close-up cameras follow the tool tip (live or replayed)."""
        tip = None
        frame = self._ui_frame()
        if self.replay is not None:
            tip = self.replay.sample("tip", self.replay_shown)
        elif frame is not None:
            tip = frame.tip
        if tip is None:
            return
        for panel in list(self.panels.values()):
            panel.camera.follow(tip)

    def _scene_tick(self) -> None:
        """Pose the scene and the stylus from the frame due now; count what was sent."""
        frame = self._ui_frame()
        if frame is None or self.server is None:
            return
        if frame.revision != self._revision:  # a composite task's next step: a new scene
            self._build_scene()
            return
        with self._view_lock:
            if self.replay is not None or self.scene_view is None:
                return
            moved = self.scene_view.update(frame)  # duck-typed: xpos / xquat
            if self.stylus_view is not None:
                moved += int(self.stylus_view.update(frame.stylus, frame.force, frame.felt_force))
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
        pending = self._pending_pose
        if pending is None or (pending[1] == 0.0 and seq > pending[0]):
            # a drag newer than every one posed (a newer one does not replace it while it
            # waits: the physics may run both in one wake)
            pending = self._pending_pose = (seq, stamp)
        pend_seq, pend_stamp = pending
        if pend_seq > 0 and frame.seq >= pend_seq and pend_stamp > 0.0:
            self.drag_to_pose.add(now - pend_stamp)
            self._pending_pose = (frame.seq, 0.0)  # posed, and every drag before the frame's

    def _fixture_tick(self) -> None:
        """Colour the fixtures by their state at the tool tip."""
        frame = self._ui_frame()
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
                view = self.fixture_view = FixtureView(
                    self.server, fixtures, sections=min(16, self.render_mode.cylinder_sections)
                )
            if self.replay is None:
                view.update(frame.tip, active)
        points, needed, *_ = self.capture_state()
        with self._view_lock:
            if self.capture_view is not None and self.replay is None:
                self.capture_view.update(points, needed)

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
            status_md = status_markdown(s)
            text = s.instructions or "Drag the gizmo to move the tool."
            instructions = f"**Instructions:** {text}"
            score_md = score_markdown(s)
            finished = s.ended
            report = report_markdown(s) if finished else None
            status = (s.state, s.run_revision)
            log_path = s.log_paths[-1] if s.log_paths else None
        points, needed, fixtures, built, task_captures, error = self.capture_state()
        panel.capture_info.content = capture_text(
            len(points), needed, fixtures, built, task_captures, error
        )
        legend = legend_html([*fixture_rows(self.fixture_view), *device_rows(bool(points))])
        if panel.legend.content != legend:
            panel.legend.content = legend
        panel.status.content = status_md
        panel.instructions.content = instructions
        panel.score.content = score_md
        panel.timing.content = self.timing_markdown()
        if full or panel.shown_status != status:
            replayable = finished and log_path is not None and log_path.exists()
            if report is not None and replayable:
                assert log_path is not None
                report += (
                    f"\n\n**Replay:** `{log_path.name}` — press *Replay this session* "
                    "(or pick it under Replay)."
                )
            panel.report.content = (
                report if report is not None else "_The report appears when the session ends._"
            )
            panel.report_replay.visible = replayable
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


def _utc_stamp() -> str:
    """UTC time of a session's start, the prefix of its log's name."""
    return _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S_%f_")
