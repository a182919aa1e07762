"""Poses of a recorded session: pose a model from a session log at any recorded time.

A task session log holds ``state`` = [qpos, qvel, act] every control step (``meta["state_layout"]``
gives the widths); a ``qpos`` channel is read too; logs with only the arm angles ``q`` pose the
arm alone. The log is streamed chunk by chunk and only ``qpos`` is kept, at most
:data:`MAX_POSES` rows (longer logs are decimated evenly), so a one-hour log takes tens of MB.
:meth:`LogPoses.pose_at` sets a private ``MjData`` to the row at (or just before) a time and runs
the kinematics, for a renderer to draw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.kinematics.arm_model import ArmKinematics
from hapto_sim.session_log import LogStream

#: Most rows of poses kept in memory (a scrubber needs no more).
MAX_POSES = 200_000
#: Channels kept (decimated like the poses) for drawing a replay: the stylus, its force, the
#: tool tip, the hand target and the phase.
SAMPLED_CHANNELS = ("master", "fixture_force", "tip", "hand", "phase")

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


def list_logs(log_dir: str | Path) -> list[Path]:
    """Session logs (``*.hslog``) in ``log_dir``, newest first (empty if it does not exist)."""
    d = Path(log_dir)
    if not d.is_dir():
        return []
    return sorted(d.glob("*.hslog"), key=lambda p: p.stat().st_mtime, reverse=True)


class LogPoses:
    """A session log bound to a model for posing.

    Args:
        path: The log file (a running session's log is readable too: it is crash-safe).
        model: The model the session ran on (same ``nq`` as the log's ``qpos``).

    Raises:
        InvalidInput: the log cannot be read, is empty, or does not fit the model.
    """

    def __init__(self, path: str | Path, model: mujoco.MjModel) -> None:
        with LogStream(path) as stream:
            self.meta = dict(stream.meta)
            n = len(stream)
            if n == 0:
                raise InvalidInput(f"{path}: the log holds no recorded steps")
            every = max(1, -(-n // MAX_POSES))
            names = stream.channel_specs
            layout = self.meta.get("state_layout") or {}
            if "qpos" in names:
                width = names["qpos"].width
            elif "state" in names:
                width = int(layout.get("qpos", model.nq))
            elif "q" in names:
                width = 6
            else:
                raise InvalidInput(f"{path}: the log has neither a qpos nor a q channel")
            if "q" not in names or "qpos" in names or "state" in names:
                if width != model.nq:
                    raise InvalidInput(
                        f"{path}: the log holds nq = {width}, the model has nq = {model.nq} "
                        "(select the task the log was recorded with)"
                    )
            m = -(-n // every)
            self.t = np.empty(m)
            qpos = np.empty((m, width))
            kept = [c for c in SAMPLED_CHANNELS if c in names]
            self._sampled = {c: np.empty((m, names[c].width)) for c in kept}
            row = 0
            offset = 0
            for t, ch in stream.chunks():
                if "qpos" in ch:
                    src = ch["qpos"]
                elif "state" in ch:
                    src = ch["state"][:, :width]
                else:
                    src = ch["q"]
                pick = np.arange((-offset) % every, len(t), every)
                k = len(pick)
                self.t[row : row + k] = t[pick]
                qpos[row : row + k] = src[pick]
                for c, out in self._sampled.items():
                    out[row : row + k] = ch[c][pick]
                row += k
                offset += len(t)
            self.t, qpos = self.t[:row], qpos[:row]
            self._sampled = {c: v[:row] for c, v in self._sampled.items()}
        self.model = model
        self.data = mujoco.MjData(model)
        if width == model.nq:
            self._qpos = qpos
        else:  # the arm angles only
            idx = ArmKinematics().mujoco_qpos_indices(model)
            self._qpos = np.tile(model.qpos0, (len(self.t), 1))
            self._qpos[:, idx] = qpos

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
        """Row of the last pose at or before time ``t`` [s] (clamped to the log)."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return min(max(i, 0), len(self.t) - 1)

    def sample(self, channel: str, t: float) -> np.ndarray | None:
        """Channel ``channel``'s row at time ``t`` [s] (None if not kept or not in the log)."""
        values = self._sampled.get(channel)
        if values is None:
            return None
        return np.asarray(values[self.index_at(t)], dtype=float)

    def pose_at(self, t: float) -> mujoco.MjData:
        """The private ``MjData`` posed at time ``t`` [s] (kinematics done)."""
        self.data.qpos[:] = self._qpos[self.index_at(t)]
        mujoco.mj_kinematics(self.model, self.data)
        return self.data
