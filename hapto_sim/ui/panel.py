"""The control panel one browser client sees, and its hand gizmo.

Every connected client gets its own panel (``client.gui``) so that roles can differ: the first
client to connect *controls* the session (its buttons work and it gets the hand gizmo in its
own scene, ``client.scene``); later clients are *read-only* — a notice tells them "session in
use", their controls are disabled, they have no gizmo, and the app ignores their events anyway.

Layout::

    notice (role)
    View     Close-up · Operator view · Side view · Light rendering · legend
    Task     task dropdown · Start · Pause · Reset · Next phase · Finish · status · instructions
    Stylus   Stylus button · what it does in this task (captured points) · Clutch · timing
    Score    score parts
    Plots    tool error · haptic force · valve signals (uPlot, seconds since Start, 10 Hz)
    Report   the report of a finished session (with a link to its replay)
    Replay   log dropdown · Load log · Play · Pause · speed · time scrubber · Back to live

The hand gizmo is drawn :data:`GIZMO_OFFSET` away from the hand target it stands for, so it
never hides the tool head: the panel adds the offset when it places the gizmo and takes it off
the gizmo's position before handing it to the app.

"Next phase" ends a phase at once only where the task file marks it ``skippable``; otherwise a
dialog asks the trainee to confirm.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import viser
from numpy.typing import NDArray
from viser import uplot

from hapto_sim.session.log_poses import REPLAY_SPEEDS
from hapto_sim.ui.camera import PRESETS, CameraPresets

#: Markdown of the read-only notice.
READ_ONLY_NOTICE = (
    "**Session in use** — another browser controls this session. This view is read-only: you "
    "can watch, the controls are disabled."
)
CONTROLLER_NOTICE = "**You control this session.** Drag the gizmo (your hand) to move the tool."

_VALVE_COLOURS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")

#: Where the hand gizmo is drawn relative to the hand target [m, world]: back towards the
#: operator and up, clear of the tool head.
GIZMO_OFFSET = np.array([-0.22, 0.0, 0.22])


class PanelActions(Protocol):
    """What a panel's controls call (the app implements it; the panel does not import the app)."""

    task_label: str

    def task_labels(self) -> list[str]: ...
    def log_labels(self) -> list[str]: ...
    def hand_world_position(self) -> NDArray[np.float64]: ...
    def start_session(self, client_id: int | None = None) -> None: ...
    def pause_session(self, client_id: int | None = None) -> None: ...
    def reset_session(self, client_id: int | None = None) -> None: ...
    def next_phase(self, client_id: int | None = None) -> None: ...
    def finish_session(self, client_id: int | None = None) -> None: ...
    def press_button(self, client_id: int) -> None: ...
    def set_clutch(self, client_id: int, pressed: bool) -> None: ...
    def select_task(self, client_id: int | None, label: str) -> bool: ...
    def refresh_logs(self) -> None: ...
    def load_replay(self, client_id: int | None, name: str) -> object: ...
    def seek_replay(self, client_id: int | None, t: float) -> None: ...
    def stop_replay(self, client_id: int | None) -> None: ...
    def on_hand_moved(
        self, client_id: int, position: NDArray[np.float64], stamp: float | None = None
    ) -> None: ...
    @property
    def render_mode(self) -> Any: ...
    def set_render_mode(self, client_id: int, light: bool) -> None: ...
    def play_replay(self, client_id: int | None, play: bool) -> None: ...
    def set_replay_speed(self, client_id: int | None, speed: float) -> None: ...
    def replay_last_session(self, client_id: int | None) -> object: ...
    def camera_preset(self, client_id: int, name: str) -> None: ...
    def next_phase_question(self) -> str | None: ...


def _series(label: str, colour: str) -> uplot.Series:
    return uplot.Series(label=label, stroke=colour, width=1.5)


def _scales(soft_min: float, soft_max: float) -> dict[str, uplot.Scale]:
    """x: seconds since Start (a number, not a date); y: at least [soft_min, soft_max] so that
    small values still get readable ticks (uPlot's range config: soft limits, mode 1)."""
    y_range = {
        "min": {"pad": 0.1, "soft": soft_min, "mode": 1},
        "max": {"pad": 0.1, "soft": soft_max, "mode": 1},
    }
    return {"x": {"time": False}, "y": {"auto": True, "range": y_range}}  # type: ignore[typeddict-item]


def _axes(y_label: str) -> tuple[uplot.Axis, ...]:
    return ({"label": "time since Start [s]"}, {"label": y_label})


class ClientPanel:
    """The GUI (and, for the controller, the hand gizmo) of one client.

    Args:
        app: The app whose actions the controls call.
        client: The viser client.
        controller: Whether this client controls the session.
    """

    def __init__(self, app: PanelActions, client: viser.ClientHandle, controller: bool) -> None:
        self.app = app
        self.client = client
        self.client_id = client.client_id
        self.controller = False
        self.shown_status: object = None
        """The session status the report was last drawn for."""
        self.gizmo: viser.TransformControlsHandle | None = None
        gui = client.gui
        self.notice = gui.add_markdown(READ_ONLY_NOTICE, order=0)
        self.camera = CameraPresets(client)
        with gui.add_folder("View", order=0.5):
            self.camera_buttons = {
                name: gui.add_button(name, hint=f"camera: {name.lower()}") for name in PRESETS
            }
            self.light = gui.add_checkbox(
                "Light rendering",
                app.render_mode.name == "light",
                hint="simple lighting, no shadows, fewer triangles: for software WebGL",
            )
            self.render_info = gui.add_markdown("")
            self.legend = gui.add_html("")
        with gui.add_folder("Task", order=1):
            labels = app.task_labels()
            self.task = gui.add_dropdown("Task", labels, initial_value=app.task_label)
            self.start = gui.add_button("Start", color="green", hint="start or resume the task")
            self.pause = gui.add_button("Pause", hint="hold the arm (valves closed)")
            self.reset = gui.add_button("Reset", color="red", hint="end and start over")
            self.next_phase = gui.add_button("Next phase", hint="end the phase in progress")
            self.finish = gui.add_button("Finish", hint="end the session now and score it")
            self.status = gui.add_markdown("**Status:** idle")
            self.instructions = gui.add_markdown("")
        with gui.add_folder("Stylus", order=2):
            self.button = gui.add_button("Stylus button", hint="press: capture a point")
            self.capture_info = gui.add_markdown("")
            self.clutch = gui.add_checkbox("Clutch", False, hint="hold the arm, move the hand")
            self.timing = gui.add_markdown("")
        with gui.add_folder("Score", order=3):
            self.score = gui.add_markdown("")
        with gui.add_folder("Plots", order=4):
            empty = (np.zeros(1), np.zeros(1))
            self.plot_error = gui.add_uplot(
                data=empty,
                series=(uplot.Series(label="t [s]"), _series("|tool error| [mm]", "#d62728")),
                scales=_scales(0.0, 5.0),
                axes=_axes("mm"),
                title="Tool error",
                aspect=2.0,
            )
            self.plot_force = gui.add_uplot(
                data=empty,
                series=(uplot.Series(label="t [s]"), _series("|F| [N]", "#9467bd")),
                scales=_scales(0.0, 1.0),
                axes=_axes("N"),
                title="Haptic force",
                aspect=2.0,
            )
            self.plot_valve = gui.add_uplot(
                data=(np.zeros(1),) + tuple(np.zeros(1) for _ in range(6)),
                series=(uplot.Series(label="t [s]"),)
                + tuple(_series(f"u{i + 1} [V]", c) for i, c in enumerate(_VALVE_COLOURS)),
                scales=_scales(-1.0, 1.0),
                axes=_axes("V"),
                title="Valve signals",
                aspect=2.0,
            )
        with gui.add_folder("Report", order=5):
            self.report = gui.add_markdown("_The report appears when the session ends._")
            self.report_replay = gui.add_button(
                "Replay this session", icon=viser.Icon.PLAYER_PLAY, visible=False
            )
        with gui.add_folder("Replay", order=6):
            logs = app.log_labels() or ["(no logs yet)"]
            self.replay_log = gui.add_dropdown("Log", logs, initial_value=logs[0])
            self.replay_refresh = gui.add_button("Refresh logs")
            self.replay_load = gui.add_button("Load log")
            self.replay_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.replay_pause = gui.add_button("Pause replay", icon=viser.Icon.PLAYER_PAUSE)
            self.replay_speed = gui.add_dropdown(
                "Speed", tuple(f"{v:g}×" for v in REPLAY_SPEEDS), initial_value="1×"
            )
            self.replay_time = gui.add_slider(
                "Replay time [s]", min=0.0, max=1.0, step=0.001, initial_value=0.0
            )
            self.replay_live = gui.add_button("Back to live")
            self.replay_info = gui.add_markdown("")
        self._controls = (
            self.task,
            self.start,
            self.pause,
            self.reset,
            self.next_phase,
            self.finish,
            self.button,
            self.clutch,
            self.replay_log,
            self.replay_refresh,
            self.replay_load,
            self.replay_play,
            self.replay_pause,
            self.replay_speed,
            self.replay_time,
            self.replay_live,
            self.report_replay,
        )
        cid = self.client_id
        self.start.on_click(lambda _: app.start_session(cid))
        self.pause.on_click(lambda _: app.pause_session(cid))
        self.reset.on_click(lambda _: app.reset_session(cid))
        self.next_phase.on_click(lambda _: self._ask_next_phase())
        self.finish.on_click(lambda _: app.finish_session(cid))
        self.button.on_click(lambda _: app.press_button(cid))
        self.clutch.on_update(lambda _: app.set_clutch(cid, bool(self.clutch.value)))
        self.task.on_update(lambda _: app.select_task(cid, str(self.task.value)))
        self.replay_refresh.on_click(lambda _: app.refresh_logs())
        self.replay_load.on_click(lambda _: app.load_replay(cid, str(self.replay_log.value)))
        self.replay_time.on_update(self._on_scrub)
        self.replay_live.on_click(lambda _: app.stop_replay(cid))
        self.replay_play.on_click(lambda _: app.play_replay(cid, True))
        self.report_replay.on_click(lambda _: app.replay_last_session(cid))
        self.replay_pause.on_click(lambda _: app.play_replay(cid, False))
        self.replay_speed.on_update(
            lambda _: app.set_replay_speed(cid, float(str(self.replay_speed.value).rstrip("×")))
        )
        for name, button in self.camera_buttons.items():
            button.on_click(lambda _, name=name: app.camera_preset(cid, name))
        self.light.on_update(self._on_light_toggle)
        self._shown_scrub: float | None = None
        self.set_controller(controller)

    # ---------------------------------------------------------------------------- actions
    def _on_light_toggle(self, _: object) -> None:
        light = bool(self.light.value)
        if light != (self.app.render_mode.name == "light"):  # not the app's own echo
            self.app.set_render_mode(self.client_id, light)

    def _on_scrub(self, _: object) -> None:
        value = float(self.replay_time.value)
        if self._shown_scrub is not None and abs(value - self._shown_scrub) < 1e-9:
            return  # the app moved the slider while playing
        self.app.seek_replay(self.client_id, value)

    def show_replay_time(self, t: float) -> None:
        """Move the scrubber to ``t`` [s] (while playing) without seeking."""
        self._shown_scrub = round(float(t), 3)
        self.replay_time.value = self._shown_scrub

    def _ask_next_phase(self) -> None:
        """Next phase: at once where the phase is skippable, else after a confirmation."""
        question = self.app.next_phase_question()
        if question is None:
            self.app.next_phase(self.client_id)
            return
        modal = self.client.gui.add_modal("End this phase?")
        with modal:
            self.client.gui.add_markdown(question)
            yes = self.client.gui.add_button("End the phase", color="red")
            no = self.client.gui.add_button("Keep going")

        def confirm(_: object) -> None:
            modal.close()
            self.app.next_phase(self.client_id)

        yes.on_click(confirm)
        no.on_click(lambda _: modal.close())

    # ---------------------------------------------------------------------------- role
    def set_controller(self, controller: bool) -> None:
        """Give this client control (gizmo, enabled controls) or make it read-only."""
        self.controller = controller
        self.notice.content = CONTROLLER_NOTICE if controller else READ_ONLY_NOTICE
        for handle in self._controls:
            handle.disabled = not controller
        if controller and self.gizmo is None:
            self.gizmo = self.client.scene.add_transform_controls(
                "/hand",
                scale=0.3,
                disable_rotations=True,
                disable_sliders=not self.app.render_mode.gizmo_planes,
                position=self.app.hand_world_position() + GIZMO_OFFSET,
                depth_test=False,
            )
            cid = self.client_id
            self.gizmo.on_update(
                lambda event: self.app.on_hand_moved(
                    cid, np.asarray(event.target.position) - GIZMO_OFFSET
                )
            )
        elif not controller and self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None

    def move_gizmo(self, position: Sequence[float]) -> None:
        """Put the gizmo for the hand target ``position`` [m, world] (reset, replay)."""
        if self.gizmo is not None:
            self.gizmo.position = np.asarray(position, dtype=float) + GIZMO_OFFSET

    def set_task_options(self, labels: Sequence[str], value: str) -> None:
        """Refresh the task dropdown."""
        self.task.options = tuple(labels)
        self.task.value = value

    def set_log_options(self, labels: Sequence[str]) -> None:
        """Refresh the replay log dropdown."""
        options = tuple(labels) or ("(no logs yet)",)
        self.replay_log.options = options
        if self.replay_log.value not in options:
            self.replay_log.value = options[0]

    def remove(self) -> None:
        """Remove the gizmo (the GUI goes with the client)."""
        if self.gizmo is not None:
            try:
                self.gizmo.remove()
            except Exception:  # the client is gone already
                pass
            self.gizmo = None
