"""The layout of a task session's log: its topics, their rates, and what is attached.

Topics (MCAP channels, JSON with JSON Schemas):

* ``/inputs``, every control step (1 kHz): ``hand`` target [m, master coordinates], stylus
  ``button``, ``clutch_pressed`` (the stylus moves freely while pressed), ``phase`` (index of
  the phase the step ran in). Exact float64: with the key frames, all a replay needs. A packed
  topic (:mod:`hapto_sim.logs.topics`): one message holds the rows of up to a key frame's
  period (:meth:`SessionRecorder.steps` gathers them; one observation period when stepped
  period by period), binary; readers hand out the rows one by one.
* ``/master``, :data:`OBS_RATE`: stylus ``position`` [m], ``velocity`` [m/s], haptic ``force``
  [N] (all the device applied), and ``felt_force`` [N], the part of it that is the bilateral
  mode's felt environment force (zero when unilateral; the fixtures' part is
  ``force − felt_force``).
* ``/slave``, :data:`OBS_RATE`: slave ``target``, ``desired_tip``, tool ``tip`` [m];
  ``q_desired``, ``q`` [rad]; ``valve`` [V], ``valve_saturated``; chamber ``pressures`` p1, p2
  per joint [Pa].
* ``/hardware``, :data:`OBS_RATE`: ``objects``, the live-line hardware's joints [m or rad].
* ``/keyframe``, every :data:`KEYFRAME_INTERVAL` and after the last step: the full MuJoCo
  integration state (:mod:`hapto_sim.logs.keyframe`) and the engine's state
  (:mod:`hapto_sim.logs.engine_state`) after control step ``step``.
* ``/events``, sparse: phase changes, captures, failures, abort, ...
* ``/tool_poses``, :data:`POSES_RATE`: tool tip, desired tip and slave target as Foxglove's
  ``foxglove.PosesInFrame`` (0.1 mm), for its 3D panel.

The observation topics are rounded (:attr:`~hapto_sim.logs.topics.Field.decimals`: 0.1 µm,
1 µrad, 10 µV, 1 Pa, ...) far below what a plot or a score can resolve; inputs and key frames
are exact. With zstd this keeps a session under 6 MB per simulated minute
(``benchmarks/log_size.py``).

Attached: the task file (``task.toml``), the flattened model XML (``model.xml``, MuJoCo's
``MjSpec.to_xml``) and the actuator parameters (``hydraulics.toml``); their SHA-256 digests are
in the metadata (``attachments``), so a replay can say when the files on disk have changed.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
import orjson

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.engine_state import encode as encode_engine_state
from hapto_sim.logs.keyframe import capture
from hapto_sim.logs.reader import KeyFrame, LogStream
from hapto_sim.logs.splice import Splice
from hapto_sim.logs.topics import Field, Topic
from hapto_sim.logs.writer import SessionLogWriter, round_times, sha256

#: Rate of the observation topics ``/master``, ``/slave``, ``/hardware`` [Hz].
OBS_RATE = 100.0
#: Simulated time between key frames [s].
KEYFRAME_INTERVAL = 1.0
#: Rate of ``/tool_poses`` (Foxglove's 3D panel) [Hz].
POSES_RATE = 20.0
#: A chunk is closed at this many uncompressed bytes [B] (or after 1 s, see the writer).
CHUNK_SIZE = 256 * 1024
#: Longest wall-clock time :meth:`SessionRecorder.steps` keeps what it gathers [s]: a
#: headless run gathers a whole second of simulated time (it takes tens of ms), a real-time
#: one (serve) writes every 0.1 s, so that no wake of its physics thread carries a second's
#: encoding (its input latency), and a slow or paused run loses no more than before.
GATHER_WALL_TIME = 0.1

#: Foxglove's ``foxglove.PosesInFrame`` JSON Schema (the 3D panel draws it as arrows).
POSES_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PosesInFrame",
    "description": "tool tip, desired tool tip and slave target, world frame",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "frame_id": {"type": "string"},
        "poses": {
            "type": "array",
            "items": {
                "title": "foxglove.Pose",
                "type": "object",
                "properties": {
                    "position": {
                        "title": "foxglove.Vector3",
                        "type": "object",
                        "properties": {c: {"type": "number"} for c in "xyz"},
                        "required": list("xyz"),
                    },
                    "orientation": {
                        "title": "foxglove.Quaternion",
                        "type": "object",
                        "properties": {c: {"type": "number"} for c in "xyzw"},
                        "required": list("xyzw"),
                    },
                },
                "required": ["position", "orientation"],
            },
        },
    },
    "required": ["timestamp", "frame_id", "poses"],
}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
#: A ``/tool_poses`` message (what :meth:`SessionRecorder._poses` writes): sec, nsec, then the
#: tip, desired tip and target [m, 0.1 mm], each coordinate's JSON text.
_POSE_JSON = b'{"position":{"x":%s,"y":%s,"z":%s},"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}'
_POSES_JSON = (
    b'{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","poses":['
    + b",".join([_POSE_JSON] * 3)
    + b"]}"
)
#: The columns of ``/slave``'s target, desired tip and tip (9) in a pose message's order.
_POSE_ORDER = np.r_[6:9, 3:6, 0:3]


INPUTS = Topic(
    {
        "hand": Field(3, unit="m", description="hand target, master coordinates"),
        "button": Field(kind="boolean", description="stylus button pressed"),
        "clutch_pressed": Field(kind="boolean", description="clutch pressed: stylus moves freely"),
        "phase": Field(kind="integer", description="index of the task phase the step ran in"),
    },
    description="operator inputs, every control step (exact; what a replay feeds back)",
    packed=True,
)
MASTER = Topic(
    {
        "position": Field(3, unit="m", description="stylus position", decimals=7),
        "velocity": Field(3, unit="m/s", description="stylus velocity", decimals=6),
        "force": Field(3, unit="N", description="haptic force on the hand", decimals=5),
        "felt_force": Field(
            3, unit="N", description="felt environment force, part of force", decimals=5
        ),
    },
    description=f"haptic master, {OBS_RATE:g} Hz",
)
SLAVE = Topic(
    {
        "target": Field(3, unit="m", description="slave tool-tip command", decimals=7),
        "desired_tip": Field(3, unit="m", description="desired tool tip (after IK)", decimals=7),
        "tip": Field(3, unit="m", description="tool tip", decimals=7),
        "q_desired": Field(6, unit="rad", description="joint set-points", decimals=6),
        "q": Field(6, unit="rad", description="joint angles", decimals=6),
        "valve": Field(6, unit="V", description="valve signals", decimals=5),
        "valve_saturated": Field(6, kind="boolean", description="valve at its ±10 V limit"),
        "pressures": Field(
            12, unit="Pa", description="chamber pressures p1, p2 per joint", decimals=0
        ),
    },
    description=f"hydraulic slave arm, {OBS_RATE:g} Hz",
)


#: The observation topics, in the order of an observation vector's parts.
_OBSERVED = ("master", "slave", "hardware")
#: Doubles per ``/inputs`` row: t, hand (3), button, clutch_pressed, phase.
_INPUT_WIDTH = 7


def hardware_topic(object_joints: list[str]) -> Topic:
    """``/hardware`` for a scene with these live-line joints (one value when it has none)."""
    names = ", ".join(object_joints) or "none"
    return Topic(
        {
            "objects": Field(
                max(1, len(object_joints)),
                unit="m or rad",
                description=f"live-line hardware joints ({names})",
                decimals=7,
            )
        },
        description=f"live-line hardware, {OBS_RATE:g} Hz",
    )


def session_topics(object_joints: list[str]) -> dict[str, Topic]:
    """The topics of a task session's log (module docstring)."""
    return {
        "inputs": INPUTS,
        "master": MASTER,
        "slave": SLAVE,
        "hardware": hardware_topic(object_joints),
    }


def observations(
    rec: Any,
    *,
    master_velocity: Any,
    pressures: Any,
    objects: Any,
    felt_force: Any = (0.0, 0.0, 0.0),
) -> dict[str, dict[str, Any]]:
    """The observation topics' fields from a :class:`~hapto_sim.teleop.StepRecord` and the
    stylus velocity [m/s], chamber pressures [Pa], hardware joints [m or rad] and the felt
    part of the haptic force [N] (bilateral mode)."""
    return {
        "master": {
            "position": rec.master,
            "velocity": master_velocity,
            "force": rec.force,
            "felt_force": felt_force,
        },
        "slave": {
            "target": rec.slave_target,
            "desired_tip": rec.desired_tip,
            "tip": rec.tip,
            "q_desired": rec.q_desired,
            "q": rec.q,
            "valve": rec.valve,
            "valve_saturated": rec.valve_saturated,
            "pressures": pressures,
        },
        "hardware": {"objects": objects},
    }


#: Record-row columns (:data:`~hapto_sim.teleop.fast_step.RECORD_COLUMNS`) of ``/master``'s
#: position, velocity, force, and of ``/slave``'s target, desired tip, tip, q_desired, q, valve
#: and valve_saturated, in the topics' field order (:func:`observation_vector`).
_MASTER_COLUMNS = np.r_[4:7, 55:58, 10:13]
_SLAVE_COLUMNS = np.r_[13:22, 25:37, 43:55]
#: Both side by side (:func:`observation_matrix` takes them with one indexing).
_OBSERVED_COLUMNS = np.r_[_MASTER_COLUMNS, _SLAVE_COLUMNS]
_N_MASTER = len(_MASTER_COLUMNS)


def observation_vector(row: Any, *, pressures: Any, objects: Any, felt_force: Any) -> np.ndarray:
    """The observation topics' fields (``/master``, ``/slave``, ``/hardware``, each in its
    field order) as one flat vector, from a record row of the compiled step's layout
    (:data:`~hapto_sim.teleop.fast_step.RECORD_COLUMNS`) and the chamber pressures [Pa],
    hardware joints and felt force [N]: what :func:`observations` gives, for the recorder's
    fast path (:meth:`SessionRecorder.steps`)."""
    return observation_matrix(row, pressures=pressures, objects=objects, felt_force=felt_force)


def observation_matrix(
    rows: Any, *, pressures: Any, objects: Any, felt_force: Any, at: Any = None
) -> np.ndarray:
    """:func:`observation_vector` of several periods at once: record rows (m, width) and
    the chamber pressures (m, 12), hardware joints (m, k) and felt forces (m, 3), one row
    each; one observation vector per row (given one row and its parts, 1-D: its vector).
    ``at``: the indices (m,) of the periods' rows in a larger ``rows`` (taken with the columns
    in one indexing, as the recorder's fast path wants: few numpy calls)."""
    rows = np.asarray(rows)
    if at is None:
        taken = rows[..., _OBSERVED_COLUMNS]
    else:
        taken = rows[np.asarray(at)[:, None], _OBSERVED_COLUMNS]
    return np.concatenate(
        (taken[..., :_N_MASTER], felt_force, taken[..., _N_MASTER:], pressures, objects),
        axis=-1,
    )


def model_attachments(
    task_file: str | os.PathLike[str] | None,
    scene: str | os.PathLike[str],
    hydraulics: str | os.PathLike[str] | None,
) -> dict[str, tuple[str, bytes]]:
    """The files a session log carries: task file, flattened scene XML, actuator parameters.

    Raises:
        InvalidInput: a file cannot be read or the scene does not parse.
    """
    out: dict[str, tuple[str, bytes]] = {}
    try:
        if task_file is not None and Path(task_file).is_file():
            out["task.toml"] = ("application/toml", Path(task_file).read_bytes())
        xml = mujoco.MjSpec.from_file(str(scene)).to_xml()
        out["model.xml"] = ("application/xml", xml.encode())
        if hydraulics is not None:
            out["hydraulics.toml"] = ("application/toml", Path(hydraulics).read_bytes())
    except (OSError, ValueError) as exc:
        raise InvalidInput(f"cannot attach the session's files ({exc})") from None
    return out


class _MessageFormat:
    """The messages of one or more topics from rows of their values side by side (the
    recorder's fast path for the observation topics), with the numbers the JSON
    :class:`~hapto_sim.logs.topics.TopicEncoder` writes. All rows at once, without Python per
    value: one rounding, one orjson call that writes each field's rows (numbers, booleans),
    and one format string per message.

    A field rounded to ``d`` decimals holds ``rint(x·10^d) / 10^d``: one correctly rounded
    division, so the double nearest to the decimal m·10⁻ᵈ, which orjson writes as the shortest
    text that reads back as it (``-0.6975092``; a JSON reader makes the same double of it as
    of ``-6975092e-7``, the mantissa form of earlier logs). The time is written in nanoseconds
    (``9000000e-9``). Booleans are ``true`` where the value is not 0. Only for topics whose
    numbers are all rounded (:attr:`usable`)."""

    def __init__(self, topics: Mapping[str, Topic]) -> None:
        self.names = tuple(topics)
        self.parts: list[tuple[str, int, int]] = []
        """(topic, first and end column of its values)."""
        self.fields: dict[str, list[tuple[str, int, int]]] = {}
        self._columns: list[tuple[int, int, bool]] = []  # first and end column, boolean
        self._templates: list[tuple[bytes, list[int]]] = []  # per topic: its fields' columns
        scale = []
        col = 0
        usable = True
        for topic, spec in topics.items():
            parts, fields, index, start = [], [], [], col
            for name, f in spec.fields.items():
                s = 1.0
                if f.kind == "number":
                    if f.decimals is None or f.decimals < 0:
                        usable = False
                    else:
                        s = 10.0**f.decimals
                key = b'"%s":' % name.encode()
                parts.append(key + (b"%s" if f.width == 1 else b"[%s]"))
                fields.append((name, col - start, col - start + f.width))
                index.append(len(self._columns))
                self._columns.append((col, col + f.width, f.kind == "boolean"))
                scale += [s] * f.width
                col += f.width
            self._templates.append((b'{"t":%se-9,' + b",".join(parts) + b"}", index))
            self.parts.append((topic, start, col))
            self.fields[topic] = fields
        self.width = col
        self.usable = usable
        """Every number is rounded to decimals >= 0 (else :meth:`encode_rows` gives None)."""
        self.scale = np.array(scale)
        self._buf = np.empty(col)
        self.splice = Splice(
            [template for template, _ in self._templates],
            [index for _, index in self._templates],
            len(self._columns),
        )
        """The messages of :meth:`encode_text`'s text (and their MCAP records)."""

    def encode_text(self, ns: list[int], values: np.ndarray) -> bytes | None:
        """orjson's text of the rows ``values`` (m, :attr:`width`) at the times ``ns`` (m)
        [ns, the times rounded to 1 ns]: each field's rows (a block), then the times, which
        :attr:`splice` makes the messages of; None where a value is not finite or a mantissa
        is out of range (the caller then takes the validating path, which names the
        problem)."""
        if not self.usable:
            return None
        mantissas = np.rint(values * self.scale)
        if not float(np.abs(mantissas).max()) < 2.0**62:  # (not NaN either)
            return None
        numbers = mantissas / self.scale + 0.0  # (+ 0.0: never -0)
        arrays = [
            np.ascontiguousarray(values[:, a:b] != 0.0 if boolean else numbers[:, a:b])
            for a, b, boolean in self._columns
        ]
        arrays.append(np.array(ns, dtype=np.int64))
        # [[[row 0 of field 0],[row 1 ...]],[[row 0 of field 1] ...] ... ,[t0,t1,...]]
        return orjson.dumps(arrays, option=orjson.OPT_SERIALIZE_NUMPY)

    def encode_rows(self, ns: list[int], values: np.ndarray) -> list[bytes] | None:
        """The messages of ``values`` (m, :attr:`width`), row by row, each row's topics in
        order, at the times ``ns`` (m) [ns, the times rounded to 1 ns]; None where a value
        is not finite or a mantissa is out of range (:meth:`encode_text`)."""
        text = self.encode_text(ns, values)
        return None if text is None else self.splice.payloads(text)

    def encode(self, t: float, topic: str, values: Mapping[str, Any]) -> bytes | None:
        """One message of ``topic`` (this format's only topic) at ``t`` [s] (rounded to
        1 ns) from its fields, or None if a value is missing, of the wrong width or not
        finite."""
        buf = self._buf
        fields = self.fields[topic]
        try:
            for name, a, b in fields:
                buf[a:b] = values[name]
        except (KeyError, ValueError, TypeError):
            return None
        if len(values) != len(fields):
            return None
        rows = self.encode_rows([round(t * 1e9)], buf[None])
        return None if rows is None else rows[0]

    def split(self, flat: np.ndarray) -> dict[str, dict[str, Any]]:
        """The topic → fields mapping of a row ``flat`` (for the validating path)."""
        return {
            topic: {name: flat[a0 + a : a0 + b] for name, a, b in self.fields[topic]}
            for topic, a0, _ in self.parts
        }


class SessionRecorder:
    """Writes a task session's log at the rates of this layout.

    Per control step the engine calls :meth:`step` with the inputs of the step and two
    callables, evaluated only when their topic is due, so a step costs one ``/inputs`` message
    most of the time.

    Args:
        path: The ``.mcap`` file (replaced if it exists).
        model, data: The simulation (for key frames).
        control_rate: Control steps per second [Hz].
        object_joints: The live-line hardware's joints (width of ``/hardware``).
        meta: The run's metadata (task, seed, ...).
        attachments: Name → (media type, bytes), see :func:`model_attachments`; their digests
            go into ``meta["attachments"]``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        control_rate: float,
        object_joints: list[str],
        meta: Mapping[str, Any],
        attachments: Mapping[str, tuple[str, bytes]] | None = None,
    ) -> None:
        if not control_rate > 0:
            raise InvalidInput(f"control_rate must be > 0 [Hz], got {control_rate!r}")
        files = dict(attachments or {})
        meta = {
            **meta,
            "layout": "hapto_sim.task_session",
            "control_rate": float(control_rate),
            "obs_rate": OBS_RATE,
            "keyframe_interval": KEYFRAME_INTERVAL,
            "object_joints": list(object_joints),
            "attachments": {name: sha256(b) for name, (_, b) in files.items()},
        }
        self.model = model
        self.data = data
        self.control_period = 1.0 / float(control_rate)
        self.obs_every = max(1, round(control_rate / OBS_RATE))
        """Control steps per observation message."""
        self.keyframe_every = max(1, round(control_rate * KEYFRAME_INTERVAL))
        """Control steps per key frame."""
        self.poses_every = self.obs_every * max(1, round(OBS_RATE / POSES_RATE))
        """Control steps per ``/tool_poses`` message."""
        self.writer = SessionLogWriter(
            path,
            session_topics(object_joints),
            meta,
            attachments=files,
            overwrite=True,
            chunk_size=CHUNK_SIZE,
        )
        self.writer.add_channel("tool_poses", POSES_IN_FRAME_SCHEMA)
        topics = self.writer.topics
        self._formats = {n: _MessageFormat({n: t}) for n, t in topics.items() if not t.packed}
        self._flat = _MessageFormat({name: topics[name] for name in _OBSERVED})
        self._pose_cols = self._flat.parts[1][1] + _POSE_ORDER  # /slave's first: target, ...
        self._last_keyframe = -1
        self._last: tuple[int, float] | None = None
        # /inputs rows (t, hand, button, clutch_pressed, phase) wait in a preallocated buffer
        # and are written as one packed message (step(): at the next observation; steps():
        # at the key frame, or after GATHER_WALL_TIME; either: at an event or flush), and so
        # do steps()' observations (times, observation matrix, /tool_poses due), after the rows.
        self._rows = np.empty((max(self.obs_every, self.keyframe_every), _INPUT_WIDTH))
        self._n = 0
        self._drained = time.monotonic()
        self._pending: list[tuple[list[int], np.ndarray, list[bool]]] = []

    def step(
        self,
        k: int,
        t: float,
        *,
        hand: Any,
        button: bool,
        clutch_pressed: bool,
        phase: int,
        observe: Callable[[], Mapping[str, Mapping[str, Any]]],
        engine: Callable[[], Mapping[str, Any]] | None = None,
    ) -> None:
        """Record control step ``k`` that started at ``t`` [s]: its inputs; when due, the
        observations ``observe()`` (topic → fields, at ``t``) and a key frame of the state after
        the step (at ``t`` + one control period) with ``engine()``'s state.

        Raises:
            InvalidInput: the hand target is not 3 finite numbers (when its batch is written).
        """
        n = self._n
        if n == self._rows.shape[0]:
            self._drain()
            n = 0
        row = self._rows[n]
        row[0] = round(t, 9)  # the writer's resolution, as every message's t
        try:
            row[1:4] = hand
        except (ValueError, TypeError):
            raise InvalidInput(f"/inputs: hand must be 3 numbers [m], got {hand!r}") from None
        row[4:] = (bool(button), bool(clutch_pressed), int(phase))
        self._n = n + 1
        self._last = (k, t)
        if k % self.obs_every == 0:
            self._drain()
            self._observe(t, observe(), k % self.poses_every == 0)
        if (k + 1) % self.keyframe_every == 0:
            self.keyframe(engine)

    def steps(
        self,
        k0: int,
        t: Any,
        *,
        hand: Any,
        button: Any,
        clutch_pressed: Any,
        phase: int,
        observe: Callable[[], Any],
        engine: Callable[[], Mapping[str, Any]] | None = None,
    ) -> None:
        """Record a block of control steps ``k0`` … ``k0 + n − 1`` at once (the session
        engine's block step), their start times ``t`` [s] (n,), hand targets (n, 3), buttons
        and clutch (n,), all run in ``phase``. The state is the one after the block's last
        step, so the observations are those of an observation period's *last* step (the steps
        with ``(k + 1) % obs_every == 0``, each the end of a block): ``observe()`` gives the
        topics' fields of the last step, or them as one :func:`observation_vector`, or a
        matrix of such vectors, one row per observation period that ends in the block, in
        order (the recorder keeps the matrix until it writes it). Key frames fall where
        :meth:`step` puts them (at the block's end), with ``engine()``'s
        :func:`~hapto_sim.logs.engine_state.snapshot`.

        The rows and a matrix's observations are gathered until the next key frame (a key
        frame's worth of periods, or :data:`GATHER_WALL_TIME` of wall-clock time) and written
        together, just before it: the writer closes a chunk there anyway, so a crash loses no
        more than before. An event or :meth:`flush` writes them at once.

        Raises:
            InvalidInput: a hand target is not 3 finite numbers.
        """
        times = np.asarray(t, dtype=np.float64)
        n = times.shape[0]
        i = self._n
        cap = self._rows.shape[0]
        if i + n > cap:
            self._drain()
            i = 0
        # The rows wait in the buffer as given; _drain rounds the times to the writer's
        # resolution (1 ns, as every message's t) and the flags to 0/1.
        rows = self._rows[i : i + n] if n <= cap else np.empty((n, _INPUT_WIDTH))
        try:
            rows[:, 0] = times
            rows[:, 1:4] = hand
            rows[:, 4] = button
            rows[:, 5] = clutch_pressed
        except (ValueError, TypeError):
            raise InvalidInput(f"/inputs: hand targets must be (n, 3) [m], got {hand!r}") from None
        rows[:, 6] = int(phase)
        if n > cap or not math.isfinite(np.add.reduce(rows, axis=None)):  # (no wrapper)
            self._drain()
            rows[:, 0] = round_times(times)
            rows[:, 4:6] = rows[:, 4:6] != 0.0
            self.writer.append_rows("inputs", rows)  # validates: names what
            direct = True  # is wrong; a block larger than the buffer is written at once
        else:
            self._n = i + n
            direct = False
        k = k0 + n - 1
        self._last = (k, float(times[-1]))
        every = self.obs_every
        first = k0 + (-(k0 + 1)) % every  # the first step with (k + 1) % every == 0
        if first <= k:
            obs = observe()
            if isinstance(obs, np.ndarray) and obs.ndim == 2:
                ends = range(first, k + 1, every)
                if obs.shape[0] != len(ends):
                    raise InvalidInput(
                        f"observe() gave {obs.shape[0]} observations for {len(ends)} periods"
                    )
                at = range(first - k0, n, every)
                poses = [(e + 1) % self.poses_every == 0 for e in ends]
                if (
                    direct
                    or obs.shape[1] != self._flat.width
                    or not math.isfinite(np.add.reduce(obs, axis=None))
                ):  # at once (the validating path names what is wrong)
                    self._drain()
                    self._observe_many(round_times(times[list(at)]).tolist(), obs, poses)
                else:  # the rows of the buffer they were taken at (their times)
                    self._pending.append(([i + j for j in at], obs, poses))
            elif (k + 1) % every == 0:
                self._drain()
                self._observe(self._last[1], obs, (k + 1) % self.poses_every == 0)
        if (k + 1) % self.keyframe_every == 0:
            self.keyframe(engine)
        elif self._n == self._rows.shape[0] or time.monotonic() - self._drained >= GATHER_WALL_TIME:
            self._drain()

    def _observe(self, t: float, obs: Any, poses: bool) -> None:
        w = self.writer
        tr = round(t, 9)  # the writer's resolution
        if isinstance(obs, np.ndarray):  # one observation_vector
            if obs.shape == (self._flat.width,) and math.isfinite(float(obs.sum())):
                self._observe_many([tr], obs[None], [poses])
                return
            obs = self._flat.split(obs)
        for topic, values in obs.items():
            fmt = self._formats.get(topic)
            payload = None if fmt is None else fmt.encode(tr, topic, values)
            if payload is None:
                w.append(t, topic, values)  # validates: names what is wrong
            else:
                w.append_encoded(tr, topic, payload)
        if poses and "slave" in obs:
            self._poses(t, obs["slave"])

    def _observe_many(self, ts: list[float], obs: np.ndarray, poses: list[bool]) -> None:
        """The observation topics of several steps (rows of finite observation vectors at
        times ``ts``, rounded to 1 ns) and their ``/tool_poses`` where ``poses``, in one
        write each."""
        ns = [round(t * 1e9) for t in ts]  # exact: ts are rounded to 1 ns
        text = None if obs.shape[1] != self._flat.width else self._flat.encode_text(ns, obs)
        w = self.writer
        if text is None:  # the validating path: it names what is wrong
            for t, vec, pose in zip(ts, obs, poses, strict=True):
                obs_t = self._flat.split(vec)
                for topic, values in obs_t.items():
                    w.append(t, topic, values)
                if pose:
                    self._poses(t, obs_t["slave"])
            return
        w.append_spliced_rows(self._flat.names, ts, text, self._flat.splice)
        rows = [i for i, pose in enumerate(poses) if pose]
        if rows:  # tip, desired tip, target [m, 0.1 mm]: orjson's shortest text of each
            places = np.round(obs[np.array(rows)[:, None], self._pose_cols], 4)
            lines = orjson.dumps(places, option=orjson.OPT_SERIALIZE_NUMPY)[2:-2].split(b"],[")
            texts = []
            for i, line in zip(rows, lines, strict=True):
                t_ns = w.start_ns + ns[i]
                texts.append(_POSES_JSON % (t_ns // 10**9, t_ns % 10**9, *line.split(b",")))
            w.append_encoded_rows(("tool_poses",), [ts[i] for i in rows], texts)

    def _drain(self) -> None:
        """Write the gathered ``/inputs`` rows (exact float64) as one packed message, then the
        gathered observations."""
        n = self._n
        if not n:
            return
        self._n = 0
        self._drained = time.monotonic()
        rows = self._rows[:n]
        times = round_times(rows[:, 0])  # the writer's resolution
        rows[:, 0] = times
        rows[:, 4:6] = rows[:, 4:6] != 0.0
        self.writer.append_rows("inputs", rows)
        pending = self._pending
        if pending:
            self._pending = []
            if len(pending) == 1:
                at, obs, poses = pending[0]
            else:
                at = [j for p in pending for j in p[0]]
                obs = np.concatenate([p[1] for p in pending])
                poses = [x for p in pending for x in p[2]]
            self._observe_many(times[at].tolist(), obs, poses)

    def flush(self) -> None:
        """Write everything buffered and close the open chunk now (e.g. on pause)."""
        self._drain()
        self.writer.flush()

    def _poses(self, t: float, slave: Mapping[str, Any]) -> None:
        ns = self.writer.start_ns + int(round(t * 1e9))
        poses = [
            {
                "position": dict(zip("xyz", np.round(np.asarray(slave[k], float), 4).tolist(),
                                     strict=True)),
                "orientation": _IDENTITY,
            }
            for k in ("tip", "desired_tip", "target")
        ]  # fmt: skip
        msg = {
            "timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
            "frame_id": "world",
            "poses": poses,
        }
        self.writer.write(t, "tool_poses", msg)

    def keyframe(
        self, engine: Callable[[], Mapping[str, Any]] | None = None, *, final: bool = False
    ) -> None:
        """A key frame of the current state, after the last recorded step (once per step)."""
        if self._last is None or self._last[0] == self._last_keyframe:
            return
        k, t = self._last
        self._drain()
        self.writer.keyframe(
            t + self.control_period,
            capture(self.model, self.data),
            step=k,
            engine=None if engine is None else encode_engine_state(engine()),
            final=final,
        )
        self._last_keyframe = k

    def event(self, t: float, kind: str, data: Any = None) -> None:
        """Record an event (phase change, capture, ...)."""
        self._drain()
        self.writer.event(t, kind, data)

    def close(
        self,
        summary: Mapping[str, Any] | None = None,
        *,
        aborted: str | None = None,
        engine: Callable[[], Mapping[str, Any]] | None = None,
    ) -> None:
        """A final key frame, then the summary record and MCAP's footer."""
        if self.writer.closed:
            return
        try:
            self.keyframe(engine, final=True)
            self._drain()
        finally:
            self.writer.close(summary, aborted=aborted)


class StepInputs(NamedTuple):
    """The recorded inputs of one control step (a ``/inputs`` message)."""

    t: float
    """Start of the step [s]."""
    hand: np.ndarray
    """Hand target [m, master coordinates]."""
    button: bool
    clutch_pressed: bool
    phase: int
    """Index of the phase the step ran in."""


def replay_items(stream: LogStream) -> Iterator[StepInputs | KeyFrame]:
    """The inputs of every recorded step and the key frames, in recorded order (a key frame
    follows the inputs of the step it was taken after). Streams.

    Raises:
        InvalidInput: the log is not a task session's (no ``/inputs`` of this layout), or a
            message is malformed.
    """
    spec = stream.topics.get("inputs")
    if spec is None or set(spec.fields) != set(INPUTS.fields):
        raise InvalidInput(f"{stream.path}: not a task session log (no /inputs channel)")
    for msg in stream.messages({"inputs", "keyframe"}):
        d = msg.data
        if msg.topic == "keyframe":
            yield KeyFrame.from_message(d, stream.keyframe_components)
            continue
        try:
            hand = np.array(d["hand"], dtype=float)
            if hand.shape != (3,) or not np.isfinite(hand).all():
                raise ValueError("hand is not 3 finite numbers")
            button, clutch, phase = d["button"], d["clutch_pressed"], d["phase"]
            if not (isinstance(button, bool) and isinstance(clutch, bool)):
                raise ValueError("button and clutch_pressed must be true or false")
            if isinstance(phase, bool) or not isinstance(phase, int) or phase < 0:
                raise ValueError(f"phase {phase!r} is not an integer >= 0")
            yield StepInputs(msg.t, hand, button, clutch, phase)
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInput(f"{stream.path}: malformed /inputs at t={msg.t} ({exc})") from None


def state_difference(model: mujoco.MjModel, data: mujoco.MjData, frame: KeyFrame) -> float:
    """Largest |difference| between ``data``'s state and a key frame's, over the components
    the key frame holds [mixed units]; 0.0 means bit-identical (NaN where it is NaN)."""
    now = capture(model, data)
    worst = 0.0
    for name, recorded in frame.mujoco.items():
        mine = now.get(name)
        if mine is None or mine.shape != recorded.shape:
            return math.inf
        same = (mine == recorded) | (np.isnan(mine) & np.isnan(recorded))
        if not same.all():
            diff = np.abs(mine - recorded)[~same]
            worst = max(worst, float(np.where(np.isnan(diff), math.inf, diff).max()))
    return worst


def task_from_log(
    meta: Mapping[str, Any], attachments: Mapping[str, bytes], where: Path
) -> tuple[Path, str | None]:
    """The task file to replay a log with, and a note when it is not the file on disk.

    The log's own copy (``task.toml``) is used when the file named in the log is gone or differs
    from it; it is written to ``where`` under the original file name (the task's scene and
    steps are resolved as usual, relative to the models folder).

    Raises:
        InvalidInput: the log names no task file and carries none.
    """
    name = meta.get("task_file")
    copy = attachments.get("task.toml")
    if not isinstance(name, str) or not name:
        raise InvalidInput("the log names no task file")
    path = Path(name)
    on_disk = path.read_bytes() if path.is_file() else None
    if copy is None:
        if on_disk is None:
            raise InvalidInput(f"its task file {path} is missing and the log carries no copy")
        return path, None
    if on_disk == copy:
        return path, None
    target = where / path.name
    target.write_bytes(copy)
    why = "is gone" if on_disk is None else "has changed since the run"
    return target, f"task file {path} {why}: replaying the copy in the log"
