"""Replay of a recorded session, like a video: pose a model from a session log at any time.

:class:`ReplayClock` is the player's clock (Play, Pause, speed 0.25×–4×, seek); the app
advances it at the UI rate and poses the scene, the stylus ghost, the force arrow, the hand gizmo
and the fixtures from the log's rows at its time (:meth:`LogReplay.sample`).

A session log of :class:`~hapto_sim.tasks.runner.TaskSession` holds ``state`` = [qpos, qvel,
act] every control step (``meta["state_layout"]`` gives the widths); a ``qpos`` channel is read
too. :meth:`LogReplay.pose_at` sets a private
``MjData`` to the row at (or just before) a time and runs the kinematics, so a
:class:`~hapto_sim.ui.mujoco_scene.MujocoSceneView` can be updated from it. Logs without either
but with the arm angles ``q`` replay the arm alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.kinematics.arm_model import ArmKinematics
from hapto_sim.session_log import SessionLog

#: Playback speeds offered (× real time).
REPLAY_SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass
class ReplayClock:
    """Play / pause / speed / seek over ``[start, end]`` [s] of a log."""

    start: float
    end: float
    t: float = 0.0
    """Log time shown [s]."""
    playing: bool = False
    speed: float = 1.0
    """× real time, within [0.25, 4]."""

    def __post_init__(self) -> None:
        self.t = self.start

    def play(self) -> None:
        """Play from the current time (from the start again if at the end)."""
        if self.t >= self.end:
            self.t = self.start
        self.playing = True

    def pause(self) -> None:
        self.playing = False

    def set_speed(self, speed: float) -> None:
        """Playback speed, clamped to [0.25, 4] × real time."""
        self.speed = min(max(float(speed), REPLAY_SPEEDS[0]), REPLAY_SPEEDS[-1])

    def seek(self, t: float) -> float:
        """Jump to ``t`` [s] (clamped); returns the new time."""
        self.t = min(max(float(t), self.start), self.end)
        return self.t

    def advance(self, wall_dt: float) -> float:
        """Move on by ``wall_dt`` [s] of wall time × speed if playing; pauses at the end."""
        if self.playing:
            self.t = min(self.t + self.speed * max(float(wall_dt), 0.0), self.end)
            if self.t >= self.end:
                self.playing = False
        return self.t


class LogReplay:
    """A session log bound to a model for posing.

    Args:
        path: The log file (a running session's log is readable too: it is crash-safe).
        model: The model the session ran on (same ``nq`` as the log's ``qpos``).

    Raises:
        InvalidInput: the log cannot be read, is empty, or does not fit the model.
    """

    def __init__(self, path: str | Path, model: mujoco.MjModel) -> None:
        self.log = SessionLog.read(path, on_corrupt="skip")
        self.model = model
        self.data = mujoco.MjData(model)
        if len(self.log) == 0:
            raise InvalidInput(f"{path}: the log holds no recorded steps")
        self.t = np.asarray(self.log.t)
        qpos = self.log.channels.get("qpos")
        state = self.log.channels.get("state")
        if qpos is None and state is not None:  # the runner's [qpos, qvel, act]
            layout = self.log.meta.get("state_layout") or {}
            nq = int(layout.get("qpos", model.nq))
            if nq != model.nq or state.shape[1] < nq:
                raise InvalidInput(
                    f"{path}: the log's state holds nq = {nq}, the model has nq = {model.nq} "
                    "(select the task the log was recorded with)"
                )
            qpos = state[:, :nq]
        if qpos is not None:
            if qpos.shape[1] != model.nq:
                raise InvalidInput(
                    f"{path}: qpos has {qpos.shape[1]} values, the model has nq = {model.nq} "
                    "(select the task the log was recorded with)"
                )
            self._qpos = np.asarray(qpos)
        elif "q" in self.log.channels:
            idx = ArmKinematics().mujoco_qpos_indices(model)
            self._qpos = np.tile(model.qpos0, (len(self.t), 1))
            self._qpos[:, idx] = self.log.channels["q"]
        else:
            raise InvalidInput(f"{path}: the log has neither a qpos nor a q channel")

    @property
    def start(self) -> float:
        """First recorded time [s]."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """Last recorded time [s]."""
        return float(self.t[-1])

    @property
    def duration(self) -> float:
        """Recorded span [s]."""
        return self.end - self.start

    def index_at(self, t: float) -> int:
        """Row of the last sample at or before time ``t`` [s] (clamped to the log)."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return min(max(i, 0), len(self.t) - 1)

    def sample(self, channel: str, t: float) -> np.ndarray | None:
        """Channel ``channel``'s row at time ``t`` [s] (None if the log lacks it)."""
        values = self.log.channels.get(channel)
        if values is None or len(values) != len(self.t):
            return None
        return np.asarray(values[self.index_at(t)], dtype=float)

    def pose_at(self, t: float) -> mujoco.MjData:
        """The private ``MjData`` posed at time ``t`` [s] (kinematics done)."""
        self.data.qpos[:] = self._qpos[self.index_at(t)]
        mujoco.mj_kinematics(self.model, self.data)
        return self.data
