"""Poses of a recorded session: pose a model from a session log at any recorded time.

A task session log (MCAP, :mod:`hapto_sim.logs.layout`) holds the arm's joint angles ``q`` in
``/slave`` and the live-line hardware's joints in ``/hardware`` at the observation rate (100 Hz),
and the full ``qpos`` in every key frame (1 Hz); a pose is the latest key frame's ``qpos`` with
the arm and hardware joints of the observation at (or just before) the time. The log is streamed
chunk by chunk and at most :data:`MAX_POSES` observations are kept (a longer log is thinned
evenly as it is read), so a one-hour log takes tens of MB. An old ``.hslog`` is converted to
MCAP first. :meth:`LogPoses.pose_at` sets a private ``MjData`` to the pose at a time and runs
the kinematics, for a renderer to draw.
"""

from __future__ import annotations

import math
import tempfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.kinematics.arm_model import ArmKinematics
from hapto_sim.logs.export import convert_hslog, is_hslog
from hapto_sim.logs.reader import LogStream

#: Most observations kept in memory (a scrubber needs no more).
MAX_POSES = 200_000
#: Samples kept (thinned like the poses) for drawing a replay, as (topic, field): the stylus,
#: its force (all of it, and the bilateral mode's felt part, not in older logs), the tool tip,
#: the hand target and the phase.
SAMPLED_CHANNELS: dict[str, tuple[str, str, int]] = {
    "master": ("master", "position", 3),
    "force": ("master", "force", 3),
    "felt_force": ("master", "felt_force", 3),
    "tip": ("slave", "tip", 3),
    "hand": ("inputs", "hand", 3),
    "phase": ("inputs", "phase", 1),
}
#: How far apart [s] an observation's time (rounded in the log) and its period's /inputs row's
#: (MuJoCo's exact clock) may be to be the same period (the control period is 1 ms).
INPUT_MATCH = 1e-6
_OBS = ("master", "slave", "hardware")
_ONE_VALUE = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)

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
    """Session logs (``*.mcap``) in ``log_dir``, newest first (empty if it does not exist)."""
    d = Path(log_dir)
    if not d.is_dir():
        return []
    return sorted(d.glob("*.mcap"), key=lambda p: p.stat().st_mtime, reverse=True)


class LogPoses:
    """A session log bound to a model for posing.

    Args:
        path: The log file (a running session's log is readable too: it is crash-safe).
        model: The model the session ran on (the log's arm and hardware joints, same ``nq``).

    Raises:
        InvalidInput: the log cannot be read, holds no observations, or does not fit the model.
    """

    def __init__(self, path: str | Path, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        if is_hslog(path):
            with tempfile.TemporaryDirectory(prefix="hapto-poses-") as tmp:
                converted = Path(tmp) / "converted.mcap"
                convert_hslog(path, converted, salvage=True)
                self._read(Path(path), converted)
        else:
            self._read(Path(path), Path(path))

    def _read(self, path: Path, src: Path) -> None:  # noqa: C901
        model = self.model
        with LogStream(src) as stream:
            self.meta = dict(stream.meta)
            if "slave" not in stream.topics:
                raise InvalidInput(f"{path}: the log has no /slave topic (not a task session)")
            # qpos columns: the arm's, then each one-value hardware joint's (by the log's names).
            columns = list(ArmKinematics().mujoco_qpos_indices(model))
            joints = [str(j) for j in self.meta.get("object_joints", [])]
            hw = []
            for i, name in enumerate(joints):
                jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
                if jid < 0:
                    raise InvalidInput(
                        f"{path}: the log's joint {name!r} is not in the model (select the task "
                        "the log was recorded with)"
                    )
                if model.jnt_type[jid] in _ONE_VALUE:
                    hw.append(i)
                    columns.append(int(model.jnt_qposadr[jid]))
            self._columns = np.array(columns, dtype=int)
            width = 1 + len(columns) + sum(w for _, _, w in SAMPLED_CHANNELS.values())
            rows = np.empty((min(1024, MAX_POSES), width))
            n, stride, group, group_t = 0, 1, -1, None
            kf_t: list[float] = []
            kf_qpos: list[np.ndarray] = []
            # /inputs rows not yet matched to an observation: a packed block's rows all come
            # before the observations taken in it (at most a batch of them).
            inputs: deque[tuple[float, dict]] = deque()
            row: np.ndarray | None = None
            for msg in stream.messages({"inputs", "keyframe", *_OBS}):
                topic, d = msg.topic, msg.data
                if topic == "inputs":
                    inputs.append((msg.t, d))
                    continue
                if topic == "keyframe":
                    q = np.array(d.get("qpos") or (), dtype=float)
                    if q.shape != (model.nq,):
                        raise InvalidInput(
                            f"{path}: the log holds nq = {q.size}, the model has nq = {model.nq} "
                            "(select the task the log was recorded with)"
                        )
                    kf_t.append(msg.t)
                    kf_qpos.append(q)
                    continue
                if msg.t != group_t:  # the first topic of a new observation
                    group, group_t, row = group + 1, msg.t, None
                    if group % stride == 0:
                        if n == rows.shape[0] and n >= MAX_POSES:  # keep every other row
                            kept = rows[0:n:2].copy()
                            n = len(kept)
                            rows[:n] = kept
                            stride *= 2
                        if group % stride == 0:
                            if n == rows.shape[0]:
                                grown = np.empty((min(2 * n, MAX_POSES), width))
                                grown[:n] = rows
                                rows = grown
                            row = rows[n]
                            row[:] = np.nan
                            row[0] = msg.t
                            n += 1
                            # the period's inputs: their time is MuJoCo's exact clock, the
                            # observation's is rounded (INPUT_MATCH)
                            while inputs and inputs[0][0] < msg.t - INPUT_MATCH:
                                inputs.popleft()
                            if inputs and inputs[0][0] <= msg.t + INPUT_MATCH:
                                self._put(row, "inputs", inputs[0][1])
                if row is None:
                    continue
                try:
                    if topic == "slave":
                        row[1:7] = d["q"]
                    elif topic == "hardware":
                        objects = d["objects"]
                        objects = objects if isinstance(objects, list) else [objects]
                        row[7 : 7 + len(hw)] = [objects[i] for i in hw]
                    self._put(row, topic, d)
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    raise InvalidInput(f"{path}: malformed /{topic} at t={msg.t} ({exc})") from None
        if n == 0:
            raise InvalidInput(f"{path}: the log holds no recorded steps")
        rows = rows[:n]
        self.t = rows[:, 0].copy()
        nq = len(columns)
        self._joints = rows[:, 1 : 1 + nq]
        self._kf_real = bool(kf_t)
        if not kf_t:  # a log without key frames: the model's reference pose under the joints
            kf_t, kf_qpos = [-math.inf], [model.qpos0.copy()]
        self._kf_t = np.array(kf_t)
        self._kf_qpos = np.array(kf_qpos)
        self._sampled: dict[str, np.ndarray] = {}
        col = 1 + nq
        for name, (_, _, w) in SAMPLED_CHANNELS.items():
            self._sampled[name] = rows[:, col : col + w]
            col += w

    def _put(self, row: np.ndarray, topic: str, d: dict) -> None:
        col = 1 + self._columns.size
        for t, f, w in SAMPLED_CHANNELS.values():
            if t == topic and (f in d or f != "felt_force"):  # older logs: no felt part
                row[col : col + w] = d[f]
            col += w

    @property
    def start(self) -> float:
        """First recorded time [s]."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """Last recorded time [s] (the final key frame's, when it is the last record)."""
        return max(float(self.t[-1]), float(self._kf_t[-1]))  # -inf without key frames

    @property
    def duration(self) -> float:
        """Recorded span [s]."""
        return self.end - self.start

    def index_at(self, t: float) -> int:
        """Row of the last pose at or before time ``t`` [s] (clamped to the log)."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return min(max(i, 0), len(self.t) - 1)

    def sample(self, channel: str, t: float) -> np.ndarray | None:
        """A :data:`SAMPLED_CHANNELS` value at time ``t`` [s] (None if unknown or not in the
        log)."""
        values = self._sampled.get(channel)
        if values is None:
            return None
        v = np.asarray(values[self.index_at(t)], dtype=float)
        return None if np.isnan(v).any() else v

    def qpos_at(self, t: float) -> np.ndarray:
        """The pose at time ``t`` [s]: the latest key frame's ``qpos`` at or before it (the first
        key frame before that), with the arm and hardware joints of the observation at or before
        it unless the key frame is the later record."""
        i = max(int(np.searchsorted(self._kf_t, t, side="right")) - 1, 0)
        qpos = self._kf_qpos[i].copy()
        row = self.index_at(t)
        if self._kf_t[i] <= t and self._kf_t[i] >= self.t[row]:
            return qpos  # the key frame is the later (and exact) record
        joints = self._joints[row]
        ok = np.isfinite(joints)
        qpos[self._columns[ok]] = joints[ok]
        return qpos

    def pose_at(self, t: float) -> mujoco.MjData:
        """The private ``MjData`` posed at time ``t`` [s] (kinematics done)."""
        self.data.qpos[:] = self.qpos_at(t)
        mujoco.mj_kinematics(self.model, self.data)
        return self.data
