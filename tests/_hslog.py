"""Old ``.hslog`` session logs (format 1.1) for the compatibility tests. Nothing in hapto_sim
writes this format any more (the engine writes MCAP; :mod:`hapto_sim.session_log` only reads it,
for the converter), so the format-1 writer lives here, with :func:`write_hslog`, which writes the
rows the engine wrote before MCAP for a real task run."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import struct
import sys
import time
import zlib
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

import hapto_sim
from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import installed
from hapto_sim.session import SESSION_FORMAT, TaskRun
from hapto_sim.session_log import (
    _CHUNK,
    _PREAMBLE,
    _RECORD,
    AUTO_META_KEYS,
    FLAG_ZLIB,
    FORMAT_MAJOR,
    FORMAT_MINOR,
    KIND_DATA,
    KIND_EVENTS,
    KIND_FOOTER,
    KIND_HEADER,
    RECORD_MAGIC,
    SIGNATURE,
    ChannelSpec,
    check_standard_meta,
)
from hapto_sim.tasks.spec import TaskSpec

#: The channels of a format-1.1 task-session log besides the time, name → width.
CHANNELS: dict[str, int] = {
    "hand": 3, "button": 1, "clutch_pressed": 1, "phase": 1, "master": 3, "master_velocity": 3,
    "fixture_force": 3, "slave_target": 3, "desired_tip": 3, "tip": 3, "q_desired": 6, "q": 6,
    "valve": 6, "valve_saturated": 6, "pressures": 12,
}  # fmt: skip


def write_hslog(
    path: Path, task: TaskSpec, steps: int, hand: np.ndarray | None = None, **writer: object
) -> Path:
    """Run ``task`` for ``steps`` control steps with a fixed hand target and write the
    ``.hslog`` the engine wrote before MCAP (``writer``: e.g. ``chunk_rows``), with every tree
    awake as the work scenes were then (a header without ``island_sleep`` replays awake)."""
    run = TaskRun(task, island_sleep=False)
    m = run.model
    channels = {**CHANNELS, "objects": max(1, len(run.object_joints)), "state": m.nq + m.nv + m.na}
    meta = {
        "session_format": SESSION_FORMAT, "task": task.name, "task_file": str(task.path),
        "seed": run.seed, "scene": task.scene_name, "tool": str(task.tool),
        "timestep": float(m.opt.timestep), "fixtures": True,
        "phases": [p.name for p in task.phases], "object_joints": run.object_joints,
        "initial_objects": run.initial_objects,
        "state_layout": {"qpos": m.nq, "qvel": m.nv, "act": m.na},
    }  # fmt: skip
    hand = np.zeros(3) if hand is None else hand
    pressure_idx = np.array([a + k for a in run.loop.hydraulics.act_adrs for k in (1, 2)])
    qadr = [int(m.jnt_qposadr[m.joint(n).id]) for n in run.object_joints]
    try:
        with SessionLogWriter(path, channels, meta, **writer) as log, installed():  # type: ignore[arg-type]
            for _ in range(steps):
                t = run.time
                run.step(hand)
                rec, d = run.last, run.data
                assert rec is not None
                log.append(
                    t, hand=hand, button=0.0, clutch_pressed=0.0, phase=float(run.phase_index),
                    master=rec.master, master_velocity=run.loop.device.velocity,
                    fixture_force=rec.force, slave_target=rec.slave_target,
                    desired_tip=rec.desired_tip, tip=rec.tip, q_desired=rec.q_desired, q=rec.q,
                    valve=rec.valve, valve_saturated=rec.valve_saturated.astype(float),
                    pressures=d.act[pressure_idx], objects=d.qpos[qadr] if qadr else np.zeros(1),
                    state=np.concatenate([d.qpos, d.qvel, d.act]),
                )  # fmt: skip
            log.close({"aborted": "closed"}, aborted="closed")
    finally:
        run.close()
    return path


def _json_default(obj: object) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _to_json(obj: object, what: str, path: Path) -> bytes:
    try:
        text = json.dumps(obj, default=_json_default, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{path}: {what} is not strict JSON ({exc})") from None
    return text.encode("utf-8")


def _normalise_channels(channels: Mapping[str, int | ChannelSpec]) -> dict[str, ChannelSpec]:
    if not isinstance(channels, Mapping) or not channels:
        raise InvalidInput("channels must be a non-empty mapping name -> width or ChannelSpec")
    specs: dict[str, ChannelSpec] = {}
    for name, spec in channels.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise InvalidInput(f"channel name {name!r} must be a Python identifier")
        if name == "t":
            raise InvalidInput("channel name 't' is reserved for the time column")
        specs[name] = spec if isinstance(spec, ChannelSpec) else ChannelSpec(spec)  # type: ignore[arg-type]
    return specs


def _software_meta() -> dict[str, str]:
    import mujoco

    return {
        "start_time": _dt.datetime.now(_dt.UTC).isoformat(),
        "hapto_sim_version": hapto_sim.__version__,
        "mujoco_version": mujoco.__version__,
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "platform": f"{sys.platform}-{platform.machine()}",
    }


class SessionLogWriter:
    """Append-only writer of a session log; use it as a context manager.

    Rows are copied into a preallocated ``(chunk_rows, 1 + Σ width)`` float64 buffer and written
    as one ``D`` record per flush. Not thread-safe: call it from the control loop only.

    Args:
        path: File to create.
        channels: Channel declarations, in column order: name → width or :class:`ChannelSpec`.
            Names are Python identifiers (so ``append(t, name=value)`` works); ``t`` is reserved.
        meta: JSON-serialisable run metadata. Standard keys (all optional, checked when present):
            ``task`` (str), ``seed`` (int), ``scene`` (str), ``tool`` (str), ``timestep``
            (the model's timestep [s]). Anything else is stored as given. The writer adds
            :data:`AUTO_META_KEYS` (start time [UTC ISO 8601] and software versions).
        chunk_rows: Capacity of the row buffer [rows]; a full buffer is flushed.
        flush_interval: Longest span of simulated time in one chunk, and longest wall-clock time
            between flushes [s]. It bounds the data a crash can lose.
        fsync: Also ``os.fsync`` after every flush (survives power loss, costs a disk sync per
            flush). Not needed to survive a killed process.
        compress: zlib-compress chunk payloads (level 1).
        overwrite: Replace an existing file instead of refusing.

    Raises:
        InvalidInput: Bad channel declarations, non-JSON or reserved meta, or the file exists.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        channels: Mapping[str, int | ChannelSpec],
        meta: Mapping[str, Any] | None = None,
        *,
        chunk_rows: int = 1000,
        flush_interval: float = 1.0,
        fsync: bool = False,
        compress: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        self.channels: dict[str, ChannelSpec] = _normalise_channels(channels)
        if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 1:
            raise InvalidInput(f"chunk_rows must be an int >= 1, got {chunk_rows!r}")
        if not (isinstance(flush_interval, (int, float)) and flush_interval > 0):
            raise InvalidInput(f"flush_interval must be > 0 [s], got {flush_interval!r}")
        meta = dict(meta or {})
        clash = sorted(set(meta) & set(AUTO_META_KEYS))
        if clash:
            raise InvalidInput(f"{self.path}: meta keys {clash} are filled in by the writer")
        check_standard_meta(meta, self.path)
        self.meta: dict[str, Any] = {**meta, **_software_meta()}
        header = {
            "meta": self.meta,
            "channels": [
                {
                    "name": name,
                    "width": s.width,
                    "unit": s.unit,
                    "description": s.description,
                    "allow_nonfinite": s.allow_nonfinite,
                }
                for name, s in self.channels.items()
            ],
        }
        header_bytes = _to_json(header, "meta", self.path)

        # Column slices; column 0 is the time.
        self._slices: dict[str, tuple[int, int, int]] = {}
        col = 1
        for name, s in self.channels.items():
            self._slices[name] = (col, col + s.width, s.width)
            col += s.width
        self._n_cols = col
        finite_cols = np.ones(col, dtype=bool)
        for name, s in self.channels.items():
            if s.allow_nonfinite:
                a, b, _ = self._slices[name]
                finite_cols[a:b] = False
        self._finite_cols: np.ndarray | None = None if finite_cols.all() else finite_cols
        self._buf = np.zeros((chunk_rows, col), dtype="<f8")
        self._chunk_rows = chunk_rows
        self._flush_interval = float(flush_interval)
        self._fsync = bool(fsync)
        self._compress = bool(compress)

        self._n_buf = 0
        self._chunk_t0 = 0.0
        self._last_t = -math.inf
        self._events: list[list[Any]] = []
        self.n_rows = 0
        """Rows appended so far."""
        self.n_events = 0
        """Events recorded so far."""
        self.n_chunks = 0
        """Data chunks written so far."""
        self.closed = False

        try:
            self._file = open(self.path, "wb" if overwrite else "xb", buffering=0)
        except FileExistsError:
            raise InvalidInput(
                f"{self.path}: file exists (pass overwrite=True to replace it)"
            ) from None
        self._write(_PREAMBLE.pack(SIGNATURE, FORMAT_MAJOR, FORMAT_MINOR, 0))
        self._write_record(KIND_HEADER, header_bytes)
        self._sync()
        self._last_flush = time.monotonic()

    # -- recording ---------------------------------------------------------------------------

    def append(self, t: float, row: Mapping[str, Any] | None = None, /, **channels: Any) -> None:
        """Record one control step.

        Args:
            t: Simulated time [s]; finite and strictly increasing.
            row: The channel values as a dict (alternative to keyword arguments).
            **channels: One value per declared channel: shape ``(width,)``, or a scalar for
                width 1.

        Raises:
            InvalidInput: Missing, unknown, wrong-width, non-numeric or (where not allowed)
                non-finite channel values, or a bad time. The row is then not recorded.
        """
        if self.closed:
            raise InvalidInput(f"{self.path}: append() on a closed session log")
        if row is not None:
            if channels:
                raise InvalidInput("pass channel values either as a dict or as keywords, not both")
            channels = row  # type: ignore[assignment]
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InvalidInput(f"{self.path}: time must be a number [s], got {t!r}") from None
        if not t > self._last_t or not math.isfinite(t):
            raise InvalidInput(
                f"{self.path}: time must be finite and strictly increasing, got t={t!r} after "
                f"{self._last_t!r}"
            )
        if len(channels) != len(self._slices):
            self._missing_or_unknown(channels)
        n = self._n_buf
        line = self._buf[n]
        slices = self._slices
        for name, value in channels.items():
            sl = slices.get(name)
            if sl is None:
                self._missing_or_unknown(channels)
            a, b, width = sl  # type: ignore[misc]
            v = np.asarray(value)
            if v.shape != (width,) and not (width == 1 and v.ndim == 0):
                raise InvalidInput(
                    f"{self.path}: channel {name!r} has width {width}, got shape {v.shape}"
                )
            try:
                line[a:b] = v
            except (TypeError, ValueError):
                raise InvalidInput(
                    f"{self.path}: channel {name!r} needs numbers, got {value!r}"
                ) from None
        line[0] = t
        if self._finite_cols is None:
            ok = np.isfinite(line).all()
        else:
            ok = np.isfinite(line[self._finite_cols]).all()
        if not ok:
            self._raise_nonfinite(line, t)
        if n == 0:
            self._chunk_t0 = t
        self._n_buf = n + 1
        self._last_t = t
        self.n_rows += 1
        if (
            self._n_buf == self._chunk_rows
            or t - self._chunk_t0 >= self._flush_interval
            or time.monotonic() - self._last_flush >= self._flush_interval
        ):
            self.flush()

    def event(self, t: float, kind: str, data: Any = None) -> None:
        """Record a sparse event (button press, phase change, clutch, ...).

        Events are kept in call order and written with the next flush.

        Args:
            t: Simulated time [s], finite.
            kind: Short non-empty event name.
            data: JSON-serialisable details (numpy scalars/arrays become numbers/lists).

        Raises:
            InvalidInput: Non-finite time, empty kind or non-JSON data.
        """
        if self.closed:
            raise InvalidInput(f"{self.path}: event() on a closed session log")
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InvalidInput(f"{self.path}: event time must be a number [s], got {t!r}") from None
        if not math.isfinite(t):
            raise InvalidInput(f"{self.path}: event time must be finite, got {t!r}")
        if not isinstance(kind, str) or not kind:
            raise InvalidInput(f"{self.path}: event kind must be a non-empty string, got {kind!r}")
        data = json.loads(_to_json(data, f"data of event {kind!r}", self.path))
        self._events.append([t, kind, data])
        self.n_events += 1
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write the buffered events and rows now (and ``fsync`` if configured)."""
        if self.closed:
            return
        if self._events:
            self._write_record(KIND_EVENTS, _to_json({"events": self._events}, "events", self.path))
            self._events = []
        n = self._n_buf
        if n:
            first = self.n_rows - n
            payload = _CHUNK.pack(first, n, 0) + self._buf[:n].tobytes()
            self._write_record(KIND_DATA, payload, compress=self._compress)
            self.n_chunks += 1
            self._n_buf = 0
        self._sync()
        self._last_flush = time.monotonic()

    def close(
        self, summary: Mapping[str, Any] | None = None, *, aborted: str | None = None
    ) -> None:
        """Flush and write the footer; a second call does nothing.

        Args:
            summary: JSON-serialisable result of the run (success, scores, ...), or None.
            aborted: Why the run ended early (set by ``__exit__`` on an exception), or None.

        Raises:
            InvalidInput: ``summary`` is not strict JSON (the log then stays open).
        """
        if self.closed:
            return
        footer = {
            "summary": None if summary is None else summary,
            "aborted": aborted,
            "n_rows": self.n_rows,
            "n_events": self.n_events,
            "n_chunks": self.n_chunks + (1 if self._n_buf else 0),
            "end_time": _dt.datetime.now(_dt.UTC).isoformat(),
        }
        footer_bytes = _to_json(footer, "summary", self.path)
        try:
            self.flush()
            self._write_record(KIND_FOOTER, footer_bytes)
            self._sync()
        finally:
            self.closed = True
            self._file.close()

    def __enter__(self) -> SessionLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        elif not self.closed:
            self.close(aborted=f"{exc_type.__name__}: {exc}")

    # -- internals ---------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            view = view[n:]

    def _write_record(self, kind: int, payload: bytes, *, compress: bool = False) -> None:
        flags = 0
        if compress:
            payload = zlib.compress(payload, 1)
            flags |= FLAG_ZLIB
        head = _RECORD.pack(RECORD_MAGIC, kind, flags, 0, len(payload), 0)
        crc = zlib.crc32(payload, zlib.crc32(head[4:12]))
        self._write(head[:12] + struct.pack("<I", crc) + payload)

    def _sync(self) -> None:
        if self._fsync:
            os.fsync(self._file.fileno())

    def _missing_or_unknown(self, channels: Mapping[str, Any]) -> None:
        unknown = sorted(set(channels) - set(self._slices))
        missing = [name for name in self._slices if name not in channels]
        parts = []
        if unknown:
            parts.append(f"unknown channels {unknown} (declared: {list(self._slices)})")
        if missing:
            parts.append(f"missing channels {missing}")
        raise InvalidInput(f"{self.path}: " + "; ".join(parts))

    def _raise_nonfinite(self, line: np.ndarray, t: float) -> None:
        for name, (a, b, _) in self._slices.items():
            if not self.channels[name].allow_nonfinite and not np.isfinite(line[a:b]).all():
                raise InvalidInput(
                    f"{self.path}: channel {name!r} has non-finite values {line[a:b].tolist()} "
                    f"at t={t} (declare it with allow_nonfinite=True to permit this)"
                )
        raise InvalidInput(f"{self.path}: non-finite values at t={t}")  # pragma: no cover
