"""The control panel one browser client sees, and its hand gizmo.

Every connected client gets its own panel (``client.gui``) so that roles can differ: the first
client to connect *controls* the session (its buttons work and it gets the hand gizmo in its
own scene, ``client.scene``); later clients are *read-only* — a notice tells them "session in
use", their controls are disabled, they have no gizmo, and the app ignores their events anyway.

Layout::

    notice (role)
    Task     task dropdown · Start · Pause · Reset · Next phase · status · instructions
    Stylus   Stylus button · Clutch · timing (real-time factor, pose rate, latency)
    Score    score parts
    Plots    tool error · haptic force · valve signals (uPlot, updated at 10 Hz)
    Report   the report of a finished session
    Replay   log dropdown · Load log · time scrubber · Back to live
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import viser
from viser import uplot

if TYPE_CHECKING:
    from hapto_sim.ui.app import ServeApp

#: Markdown of the read-only notice.
READ_ONLY_NOTICE = (
    "**Session in use** — another browser controls this session. This view is read-only: you "
    "can watch, the controls are disabled."
)
CONTROLLER_NOTICE = "**You control this session.** Drag the gizmo (your hand) to move the tool."

_VALVE_COLOURS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")


def _series(label: str, colour: str) -> uplot.Series:
    return uplot.Series(label=label, stroke=colour, width=1.5)


class ClientPanel:
    """The GUI (and, for the controller, the hand gizmo) of one client.

    Args:
        app: The app whose actions the controls call.
        client: The viser client.
        controller: Whether this client controls the session.
    """

    def __init__(self, app: ServeApp, client: viser.ClientHandle, controller: bool) -> None:
        self.app = app
        self.client = client
        self.client_id = client.client_id
        self.controller = False
        self.shown_status: object = None
        """The session status the report was last drawn for."""
        self.gizmo: viser.TransformControlsHandle | None = None
        gui = client.gui
        self.notice = gui.add_markdown(READ_ONLY_NOTICE, order=0)
        with gui.add_folder("Task", order=1):
            labels = app.task_labels()
            self.task = gui.add_dropdown("Task", labels, initial_value=app.task_label)
            self.start = gui.add_button("Start", color="green", hint="start or resume the task")
            self.pause = gui.add_button("Pause", hint="hold the arm (valves closed)")
            self.reset = gui.add_button("Reset", color="red", hint="end and start over")
            self.next_phase = gui.add_button("Next phase", hint="end the phase in progress")
            self.status = gui.add_markdown("**Status:** idle")
            self.instructions = gui.add_markdown("")
        with gui.add_folder("Stylus", order=2):
            self.button = gui.add_button("Stylus button", hint="press: capture a point")
            self.clutch = gui.add_checkbox("Clutch", False, hint="hold the arm, move the hand")
            self.timing = gui.add_markdown("")
        with gui.add_folder("Score", order=3):
            self.score = gui.add_markdown("")
        with gui.add_folder("Plots", order=4):
            empty = (np.zeros(1), np.zeros(1))
            self.plot_error = gui.add_uplot(
                data=empty,
                series=(uplot.Series(label="t [s]"), _series("|tool error| [mm]", "#d62728")),
                title="Tool error",
                aspect=2.0,
            )
            self.plot_force = gui.add_uplot(
                data=empty,
                series=(uplot.Series(label="t [s]"), _series("|F| [N]", "#9467bd")),
                title="Haptic force",
                aspect=2.0,
            )
            self.plot_valve = gui.add_uplot(
                data=(np.zeros(1),) + tuple(np.zeros(1) for _ in range(6)),
                series=(uplot.Series(label="t [s]"),)
                + tuple(_series(f"u{i + 1} [V]", c) for i, c in enumerate(_VALVE_COLOURS)),
                title="Valve signals",
                aspect=2.0,
            )
        with gui.add_folder("Report", order=5):
            self.report = gui.add_markdown("_The report appears when the session ends._")
        with gui.add_folder("Replay", order=6, expand_by_default=False):
            logs = app.log_labels() or ["(no logs yet)"]
            self.replay_log = gui.add_dropdown("Log", logs, initial_value=logs[0])
            self.replay_refresh = gui.add_button("Refresh logs")
            self.replay_load = gui.add_button("Load log")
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
            self.button,
            self.clutch,
            self.replay_log,
            self.replay_refresh,
            self.replay_load,
            self.replay_time,
            self.replay_live,
        )
        cid = self.client_id
        self.start.on_click(lambda _: app.start_session(cid))
        self.pause.on_click(lambda _: app.pause_session(cid))
        self.reset.on_click(lambda _: app.reset_session(cid))
        self.next_phase.on_click(lambda _: app.next_phase(cid))
        self.button.on_click(lambda _: app.press_button(cid))
        self.clutch.on_update(lambda _: app.set_clutch(cid, bool(self.clutch.value)))
        self.task.on_update(lambda _: app.select_task(cid, str(self.task.value)))
        self.replay_refresh.on_click(lambda _: app.refresh_logs())
        self.replay_load.on_click(lambda _: app.load_replay(cid, str(self.replay_log.value)))
        self.replay_time.on_update(lambda _: app.seek_replay(cid, float(self.replay_time.value)))
        self.replay_live.on_click(lambda _: app.stop_replay(cid))
        self.set_controller(controller)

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
                position=self.app.hand_world_position(),
                depth_test=False,
            )
            cid = self.client_id
            self.gizmo.on_update(lambda event: self.app.on_hand_moved(cid, event.target.position))
        elif not controller and self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None

    def move_gizmo(self, position: Sequence[float]) -> None:
        """Put the gizmo at ``position`` [m, world] (after a reset)."""
        if self.gizmo is not None:
            self.gizmo.position = np.asarray(position, dtype=float)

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
