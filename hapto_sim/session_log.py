"""Crash-safe session logs: a header, fixed-width float64 channels at the control rate, sparse
events and a closing footer, in one append-only file (suggested suffix ``.hslog``).

A run writes::

    with SessionLogWriter(
        "run.hslog",
        {"hand_target": ChannelSpec(3, unit="m"), "pressures": ChannelSpec(12, unit="Pa"),
         "phase": 1},
        meta={"task": "insulator_swap", "seed": 7, "scene": "liveline", "tool": "gripper",
              "timestep": model.opt.timestep},
    ) as log:
        for k in range(n_steps):
            log.append(k * dt, hand_target=x, pressures=p, phase=phase)
            if clutch_pressed:
                log.event(k * dt, "clutch", {"engaged": True})
        log.close({"success": True, "time": k * dt})

and a replay reads ``SessionLog.read("run.hslog")`` → ``.meta``, ``.t`` (N,), ``.channels``
(name → (N, width) float64), ``.events``, ``.summary``, ``.truncated``, ``.complete``.

File layout (format version 1.1; the full specification is ``docs/session-log.md``)::

    preamble  16 B   b"\\x89HSL\\r\\n\\x1a\\n" | major u16 | minor u16 | reserved u32 (0)
    record*          magic b"HSLR" | kind u8 | flags u8 | reserved u16 | length u32 | crc32 u32
                     | payload (length bytes)

All integers are little-endian. ``crc32`` is ``zlib.crc32(payload, zlib.crc32(bytes 4..11 of the
record header))``, so a damaged kind, flag or length is caught as well as a damaged payload.
Flag bit 0 means the payload is zlib-compressed (the CRC covers the stored bytes). Record kinds:

``H`` header (exactly one, first): UTF-8 JSON ``{"meta": {...}, "channels": [{"name", "width",
    "unit", "description", "allow_nonfinite"}, ...]}``.
``E`` events: UTF-8 JSON ``{"events": [[t, kind, data], ...]}``, written just before the data
    chunk of the same flush.
``D`` data chunk: ``first_row u64 | n_rows u32 | reserved u32`` then ``n_rows × (1 + Σ width)``
    little-endian float64, row-major; column 0 is the time [s], then the channels in header order.
``F`` footer (last, written by :meth:`SessionLogWriter.close`): UTF-8 JSON ``{"summary", "aborted",
    "n_rows", "n_events", "n_chunks", "end_time"}``.

Crash safety: the file is written without user-space buffering, one ``write`` per record, and
the buffered rows and events are flushed whenever a chunk holds ``chunk_rows`` rows, spans
``flush_interval`` of simulated time, or ``flush_interval`` of wall-clock time has passed since
the last flush (checked on every call). A killed process therefore loses at most the last
``flush_interval`` (default 1 s) of data; with ``fsync=True`` the same holds for a power cut.

Reading: every record with a valid CRC is recovered. A damaged or incomplete record with no valid
record after it is a torn tail (a crash mid-write): it is ignored and ``truncated`` is set. A
damaged record *followed by* valid ones is corruption: by default :class:`InvalidInput` names the
file, the record index and the byte offset; with ``on_corrupt="skip"`` the reader resynchronises
on the next valid record and lists what it skipped in ``corrupt``. A file with a different major
version is refused; a newer minor version is read, and record kinds this reader does not know are
skipped (counted in ``unknown_records``).
"""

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
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.validation import (
    bounded_decompress,
    loads_strict_json,
    read_file_bytes,
)

#: File signature (PNG-style: a non-ASCII byte, then CR LF, ^Z and LF catch text-mode mangling).
SIGNATURE = b"\x89HSL\r\n\x1a\n"
#: Format version this module writes; it reads any ``(FORMAT_MAJOR, minor)``.
FORMAT_MAJOR = 1
FORMAT_MINOR = 1
#: Sync marker that opens every record.
RECORD_MAGIC = b"HSLR"

KIND_HEADER = ord("H")
KIND_DATA = ord("D")
KIND_EVENTS = ord("E")
KIND_FOOTER = ord("F")
FLAG_ZLIB = 0x01

_PREAMBLE = struct.Struct("<8sHHI")  # signature, major, minor, reserved
_RECORD = struct.Struct("<4sBBHII")  # magic, kind, flags, reserved, length, crc32
_CHUNK = struct.Struct("<QII")  # first_row, n_rows, reserved
#: Largest payload a reader accepts [bytes]; guards against allocating for a garbage length.
MAX_PAYLOAD = 1 << 30
#: Largest record once decompressed [bytes] (the writer's chunks of 1000 rows of 121 columns
#: are under 1 MB): a crafted record cannot make the reader allocate more.
MAX_RECORD_BYTES = 16 << 20
#: Largest session log file a reader opens [bytes], and largest table it assembles [bytes].
MAX_LOG_BYTES = 4 << 30
#: Widest channel and most columns (time included) a reader accepts [-].
MAX_CHANNEL_WIDTH = 4096
MAX_COLUMNS = 1 << 16

#: Meta keys the writer fills in itself; a caller may not set them.
AUTO_META_KEYS = (
    "start_time",
    "hapto_sim_version",
    "mujoco_version",
    "python_version",
    "numpy_version",
    "platform",
)


@dataclass(frozen=True)
class ChannelSpec:
    """Declaration of one channel: a fixed-width float64 vector sampled every control step."""

    width: int
    """Number of float64 values per row [-], >= 1."""
    unit: str = ""
    """Unit of the values, e.g. ``"m"``, ``"Pa"``, ``"rad"``; free text."""
    description: str = ""
    """What the channel holds, e.g. ``"chamber pressures p1, p2 per joint"``."""
    allow_nonfinite: bool = False
    """Accept NaN/±inf values (e.g. "no object tracked"); otherwise they raise on append."""

    def __post_init__(self) -> None:
        if isinstance(self.width, bool) or not isinstance(self.width, (int, np.integer)):
            raise InvalidInput(f"ChannelSpec.width must be an int, got {self.width!r}")
        if self.width < 1:
            raise InvalidInput(f"ChannelSpec.width must be >= 1, got {self.width}")
        object.__setattr__(self, "width", int(self.width))
        if not isinstance(self.unit, str) or not isinstance(self.description, str):
            raise InvalidInput("ChannelSpec.unit and .description must be strings")


@dataclass(frozen=True)
class Event:
    """One entry of the sparse event stream (button press, phase change, clutch, ...)."""

    t: float
    """Simulated time [s]."""
    kind: str
    """Short name of the event, e.g. ``"phase"``, ``"button"``, ``"clutch"``."""
    data: Any = None
    """JSON value with the details (as read back: dicts, lists, str, numbers, bool, None)."""


@dataclass(frozen=True)
class CorruptRecord:
    """A record the reader skipped with ``on_corrupt="skip"``."""

    index: int
    """Position of the record in the file, counting from 0 for the header."""
    offset: int
    """Byte offset of the record in the file."""
    skipped_bytes: int
    """Bytes skipped up to the next valid record."""
    reason: str
    """What was wrong, e.g. ``"CRC mismatch"``."""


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

    import hapto_sim

    return {
        "start_time": _dt.datetime.now(_dt.UTC).isoformat(),
        "hapto_sim_version": hapto_sim.__version__,
        "mujoco_version": mujoco.__version__,
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "platform": f"{sys.platform}-{platform.machine()}",
    }


#: Range of ``meta["seed"]`` [-] (numpy's seed words).
MAX_SEED = 2**32 - 1
#: Range of ``meta["timestep"]`` [s].
MAX_TIMESTEP = 1.0


def check_standard_meta(meta: Mapping[str, Any], path: Path | str) -> None:
    """Check the standard meta keys when present: ``task``, ``scene``, ``tool`` strings,
    ``seed`` an int in [0, 2³² − 1], ``timestep`` in (0, 1] s. Shared by the writer and the
    readers (any log format).

    Raises:
        InvalidInput: naming the file and the key.
    """
    for key in ("task", "scene", "tool"):
        if key in meta and meta[key] is not None and not isinstance(meta[key], str):
            raise InvalidInput(f"{path}: meta[{key!r}] must be a string, got {meta[key]!r}")
    seed = meta.get("seed")
    if seed is not None and (
        isinstance(seed, bool)
        or not isinstance(seed, (int, np.integer))
        or not 0 <= int(seed) <= MAX_SEED
    ):
        raise InvalidInput(
            f"{path}: meta['seed'] must be an int in [0, {MAX_SEED}], got {str(seed)[:40]!r}"
        )
    dt = meta.get("timestep")
    if dt is not None and (
        isinstance(dt, bool)
        or not isinstance(dt, (int, float, np.floating))
        or not (math.isfinite(dt) and 0.0 < dt <= MAX_TIMESTEP)
    ):
        raise InvalidInput(
            f"{path}: meta['timestep'] must be a positive number [s] up to {MAX_TIMESTEP:g}, "
            f"got {dt!r}"
        )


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


@dataclass
class SessionLog:
    """A session log as read back; build it with :meth:`read`."""

    path: Path
    """The file read."""
    format_version: tuple[int, int]
    """(major, minor) from the preamble."""
    meta: dict[str, Any]
    """Run metadata: the caller's keys plus :data:`AUTO_META_KEYS`."""
    channel_specs: dict[str, ChannelSpec]
    """Channel declarations, in column order."""
    table: np.ndarray
    """All rows, shape (N, 1 + Σ width): column 0 the time [s], then the channels."""
    t: np.ndarray
    """Time of every row [s], shape (N,) (a view into :attr:`table`)."""
    channels: dict[str, np.ndarray]
    """Name → (N, width) float64 (views into :attr:`table`)."""
    events: list[Event]
    """Sparse events in the order they were recorded."""
    summary: Any
    """The footer's summary; None if the run did not close (crashed) or passed none."""
    aborted: str | None
    """Reason the run ended with an exception (from the footer), else None."""
    truncated: bool
    """The file ends without a footer: the writer did not close (crash, kill, still running)."""
    tail_bytes: int
    """Bytes of a torn last record that were ignored."""
    corrupt: list[CorruptRecord] = field(default_factory=list)
    """Records skipped with ``on_corrupt="skip"``."""
    unknown_records: int = 0
    """Valid records of kinds this reader does not know (skipped)."""
    gaps: list[tuple[int, int]] = field(default_factory=list)
    """(first missing row, number of rows) of each run of rows lost in skipped records."""

    @property
    def contiguous_rows(self) -> int:
        """Rows readable from the start without a gap (what a salvaged replay can use)."""
        return self.gaps[0][0] if self.gaps else len(self)

    @property
    def complete(self) -> bool:
        """True when the footer was read and nothing was torn, corrupt or missing."""
        return not self.truncated and not self.corrupt and self.tail_bytes == 0

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def events_of(self, kind: str) -> list[Event]:
        """The events of one kind, in recorded order."""
        return [e for e in self.events if e.kind == kind]

    @classmethod
    def read(
        cls,
        path: str | os.PathLike[str],
        *,
        on_corrupt: Literal["raise", "skip"] = "raise",
    ) -> SessionLog:
        """Read a session log, recovering everything up to a torn tail.

        Args:
            path: The log file.
            on_corrupt: What to do with a damaged record that has valid records after it:
                ``"raise"`` (default) an :class:`InvalidInput`, or ``"skip"`` it and list it in
                :attr:`corrupt`.

        Returns:
            The log. Check :attr:`complete` / :attr:`truncated` before trusting it to be whole.

        Raises:
            InvalidInput: Not a session log, unsupported major version, damaged header,
                inconsistent records, or (``on_corrupt="raise"``) a corrupt record mid-file.
        """
        if on_corrupt not in ("raise", "skip"):
            raise InvalidInput(f"on_corrupt must be 'raise' or 'skip', got {on_corrupt!r}")
        return _Reader(Path(path), on_corrupt).read()


def read_log(
    path: str | os.PathLike[str], *, on_corrupt: Literal["raise", "skip"] = "raise"
) -> SessionLog:
    """Shorthand for :meth:`SessionLog.read`."""
    return SessionLog.read(path, on_corrupt=on_corrupt)


class _Reader:
    def __init__(self, path: Path, on_corrupt: str) -> None:
        self.path = path
        self.on_corrupt = on_corrupt

    def _fail(self, msg: str) -> InvalidInput:
        return InvalidInput(f"{self.path}: {msg}")

    def _record_at(self, pos: int) -> tuple[int, int, memoryview, int] | str:
        """(kind, flags, payload, end) of a valid record at ``pos``, else why it is not one."""
        data = self.data
        if len(data) - pos < _RECORD.size:
            return "incomplete record header"
        magic, kind, flags, _, length, crc = _RECORD.unpack_from(data, pos)
        if magic != RECORD_MAGIC:
            return "bad record magic"
        if length > MAX_PAYLOAD:
            return f"implausible length {length}"
        end = pos + _RECORD.size + length
        if end > len(data):
            return f"incomplete payload ({len(data) - pos - _RECORD.size} of {length} bytes)"
        payload = self.view[pos + _RECORD.size : end]
        if zlib.crc32(payload, zlib.crc32(self.view[pos + 4 : pos + 12])) != crc:
            return "CRC mismatch"
        return kind, flags, payload, end

    def _next_valid(self, pos: int) -> int | None:
        data = self.data
        find = data.find(RECORD_MAGIC, pos + 1)
        while find != -1:
            if not isinstance(self._record_at(find), str):
                return find
            find = data.find(RECORD_MAGIC, find + 1)
        return None

    def _json(self, payload: bytes, what: str, index: int) -> Any:
        return loads_strict_json(payload, f"{self.path}: {what} record #{index}")

    def read(self) -> SessionLog:
        try:
            self.data = read_file_bytes(self.path, max_bytes=MAX_LOG_BYTES, what="session log")
        except InvalidInput as exc:
            if "not found" in str(exc):
                raise self._fail("no such file") from None
            raise
        self.view = memoryview(self.data)
        if len(self.data) < _PREAMBLE.size or not self.data.startswith(SIGNATURE):
            raise self._fail("not a hapto_sim session log (bad or missing file signature)")
        _, major, minor, _ = _PREAMBLE.unpack_from(self.data, 0)
        if major != FORMAT_MAJOR:
            raise self._fail(
                f"session log format version {major}.{minor} is not supported "
                f"(this reader reads {FORMAT_MAJOR}.x)"
            )

        pos = _PREAMBLE.size
        index = 0
        header: dict[str, Any] | None = None
        footer: dict[str, Any] | None = None
        chunks: list[np.ndarray] = []
        events: list[Event] = []
        corrupt: list[CorruptRecord] = []
        gaps: list[tuple[int, int]] = []
        unknown = 0
        n_rows = 0
        n_cols = 0
        tail_bytes = 0
        while pos < len(self.data):
            rec = self._record_at(pos)
            if isinstance(rec, str):
                nxt = self._next_valid(pos)
                if nxt is None:  # torn tail: a crash while writing the last record
                    if header is None:
                        raise self._fail(f"header record is damaged or incomplete ({rec})")
                    tail_bytes = len(self.data) - pos
                    break
                if self.on_corrupt == "raise" or header is None:
                    raise self._fail(
                        f"record #{index} at byte {pos} is corrupt ({rec}); "
                        f"valid records follow at byte {nxt}. "
                        "Read with on_corrupt='skip' (hapto-sim replay --salvage) to recover "
                        "the rest"
                    )
                corrupt.append(CorruptRecord(index, pos, nxt - pos, rec))
                pos = nxt
                index += 1
                continue
            kind, flags, payload, end = rec
            if footer is not None:
                raise self._fail(f"record #{index} at byte {pos} follows the footer")
            if flags & FLAG_ZLIB:
                payload = memoryview(
                    bounded_decompress(payload, MAX_RECORD_BYTES, f"{self.path}: record #{index}")
                )
            if header is None:
                if kind != KIND_HEADER:
                    raise self._fail(f"first record is {chr(kind)!r}, expected the header 'H'")
                header = self._json(payload, "header", index)
                specs, n_cols = self._parse_header(header)
            elif kind == KIND_DATA:
                if len(payload) < _CHUNK.size:
                    raise self._fail(f"data chunk #{index} at byte {pos} is too short")
                first, n, _ = _CHUNK.unpack_from(payload, 0)
                if len(payload) != _CHUNK.size + 8 * n * n_cols:
                    raise self._fail(
                        f"data chunk #{index} at byte {pos}: {len(payload)} bytes do not hold "
                        f"{n} rows of {n_cols} float64"
                    )
                if first != n_rows and not (corrupt and first > n_rows):
                    raise self._fail(
                        f"data chunk #{index} at byte {pos} starts at row {first}, expected "
                        f"{n_rows}"
                    )
                if first > n_rows:
                    gaps.append((n_rows, first - n_rows))
                if 8 * (first + n) * n_cols > MAX_LOG_BYTES:
                    raise self._fail(
                        f"data chunk #{index} at byte {pos}: rows up to {first + n} of {n_cols} "
                        f"float64 exceed the {MAX_LOG_BYTES}-byte table limit"
                    )
                rows = np.frombuffer(payload, dtype="<f8", offset=_CHUNK.size)
                chunks.append(rows.reshape(n, n_cols))
                n_rows = first + n
            elif kind == KIND_EVENTS:
                body = self._json(payload, "events", index)
                try:
                    events.extend(Event(float(t), str(k), d) for t, k, d in body["events"])
                except (TypeError, ValueError, KeyError):
                    raise self._fail(f"events record #{index} is malformed") from None
            elif kind == KIND_FOOTER:
                footer = self._json(payload, "footer", index)
                if not isinstance(footer, dict):
                    raise self._fail(f"footer record #{index} is not a JSON object")
            elif kind == KIND_HEADER:
                raise self._fail(f"second header record #{index} at byte {pos}")
            else:
                unknown += 1
            pos = end
            index += 1
        if header is None:
            raise self._fail("file ends before the header record")

        table = np.concatenate(chunks) if chunks else np.zeros((0, n_cols), dtype="<f8")
        self._check_table(table, specs)
        meta = header.get("meta", {})
        check_standard_meta(meta, self.path)
        if not corrupt and footer is not None:
            if footer.get("n_rows") != len(table) or footer.get("n_events") != len(events):
                raise self._fail(
                    f"footer counts {footer.get('n_rows')} rows / {footer.get('n_events')} "
                    f"events but the file holds {len(table)} / {len(events)}"
                )
        channels: dict[str, np.ndarray] = {}
        col = 1
        for name, spec in specs.items():
            channels[name] = table[:, col : col + spec.width]
            col += spec.width
        return SessionLog(
            path=self.path,
            format_version=(major, minor),
            meta=meta,
            channel_specs=specs,
            table=table,
            t=table[:, 0],
            channels=channels,
            events=events,
            summary=None if footer is None else footer.get("summary"),
            aborted=None if footer is None else footer.get("aborted"),
            truncated=footer is None,
            tail_bytes=tail_bytes,
            corrupt=corrupt,
            unknown_records=unknown,
            gaps=gaps,
        )

    def _check_table(self, table: np.ndarray, specs: dict[str, ChannelSpec]) -> None:
        """The time column finite and strictly increasing, and channels not declared
        ``allow_nonfinite`` finite, as the writer guarantees."""
        t = table[:, 0]
        bad = ~np.isfinite(t)
        if len(t) > 1:
            bad[1:] |= ~(t[1:] > t[:-1])
        if bad.any():
            k = int(np.argmax(bad))
            raise self._fail(
                f"row {k}: the time column must be finite and strictly increasing, got "
                f"t = {t[k]!r}" + (f" after {t[k - 1]!r}" if k else "")
            )
        col = 1
        for name, spec in specs.items():
            block = table[:, col : col + spec.width]
            col += spec.width
            if not spec.allow_nonfinite and not np.isfinite(block).all():
                k = int(np.argmax(~np.isfinite(block).all(axis=1)))
                raise self._fail(f"row {k}: channel {name!r} has non-finite values")

    def _parse_header(self, header: Any) -> tuple[dict[str, ChannelSpec], int]:
        if not isinstance(header, dict) or not isinstance(header.get("channels"), list):
            raise self._fail("header has no channel list")
        if not isinstance(header.get("meta", {}), dict):
            raise self._fail("header meta is not a JSON object")
        specs: dict[str, ChannelSpec] = {}
        try:
            for ch in header["channels"]:
                name, width = ch["name"], ch["width"]
                if not isinstance(name, str) or not name.isidentifier() or name == "t":
                    raise ValueError(f"bad channel name {str(name)[:40]!r}")
                if name in specs:
                    raise ValueError(f"channel {name!r} declared twice")
                if isinstance(width, bool) or not isinstance(width, int):
                    raise ValueError(f"channel {name!r}: width must be an int")
                if not 1 <= width <= MAX_CHANNEL_WIDTH:
                    raise ValueError(f"channel {name!r}: width not in [1, {MAX_CHANNEL_WIDTH}]")
                specs[name] = ChannelSpec(
                    width,
                    unit=str(ch.get("unit", "")),
                    description=str(ch.get("description", "")),
                    allow_nonfinite=bool(ch.get("allow_nonfinite", False)),
                )
        except (TypeError, KeyError, ValueError, InvalidInput) as exc:
            raise self._fail(f"header has a malformed channel declaration ({exc})") from None
        n_cols = 1 + sum(s.width for s in specs.values())
        if n_cols > MAX_COLUMNS:
            raise self._fail(f"header declares {n_cols} columns, more than {MAX_COLUMNS}")
        return specs, n_cols


class LogStream:
    """A session log read chunk by chunk: memory stays bounded by one data chunk however long
    the log is (a one-hour log is about 3.5 GB of rows).

    Opening scans the file's record headers once (seeking over the data payloads), reading the
    header, the events and the footer; :meth:`chunks` then reads, checks and yields the data
    chunks one at a time. A torn tail (a crash mid-write) ends the log (``truncated``); a damaged
    record with valid records after it raises :class:`InvalidInput` naming the file and the
    byte offset.

    Args:
        path: The log file.
        salvage: A damaged record with valid records after it ends the log there (counted in
            :attr:`skipped_records`) instead of raising: the rows readable from the start up to
            the first lost one.

    Raises:
        InvalidInput: Not a session log, unsupported major version, damaged header.
    """

    def __init__(self, path: str | os.PathLike[str], *, salvage: bool = False) -> None:
        self.path = Path(path)
        self.salvage = salvage
        self.skipped_records = 0
        """Damaged records that ended a salvaged log."""
        try:
            size = self.path.stat().st_size
            self._file = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        except FileNotFoundError:
            raise InvalidInput(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise InvalidInput(f"{self.path}: is a directory, not a session log") from None
        try:
            self._scan(size)
        except BaseException:
            self._file.close()
            raise

    def _fail(self, msg: str) -> InvalidInput:
        return InvalidInput(f"{self.path}: {msg}")

    def _scan(self, size: int) -> None:
        f = self._file
        pre = f.read(_PREAMBLE.size)
        if len(pre) < _PREAMBLE.size or not pre.startswith(SIGNATURE):
            raise self._fail("not a hapto_sim session log (bad or missing file signature)")
        _, major, minor, _ = _PREAMBLE.unpack(pre)
        if major != FORMAT_MAJOR:
            raise self._fail(
                f"session log format version {major}.{minor} is not supported "
                f"(this reader reads {FORMAT_MAJOR}.x)"
            )
        self.format_version = (major, minor)
        self.events: list[Event] = []
        self.summary: Any = None
        self.aborted: str | None = None
        self.truncated = True
        self._data: list[tuple[int, int, int, int]] = []  # (offset, flags, length, crc)
        header: Any = None
        pos = _PREAMBLE.size
        index = 0
        while pos < size:
            f.seek(pos)
            head = f.read(_RECORD.size)
            if len(head) < _RECORD.size:
                break  # torn tail
            magic, kind, flags, _, length, crc = _RECORD.unpack(head)
            end = pos + _RECORD.size + length
            if magic != RECORD_MAGIC or length > MAX_PAYLOAD:
                if self.salvage and header is not None:
                    self.skipped_records += 1
                    break
                raise self._fail(f"record #{index} at byte {pos} is corrupt (bad record header)")
            if end > size:
                break  # torn tail
            if kind == KIND_DATA:
                self._data.append((pos + _RECORD.size, flags, length, crc))
                if header is None:
                    raise self._fail("first record is 'D', expected the header 'H'")
            else:
                payload = f.read(length)
                if zlib.crc32(payload, zlib.crc32(head[4:12])) != crc:
                    if end >= size:
                        break  # a torn last record
                    if self.salvage and header is not None:
                        self.skipped_records += 1
                        break
                    raise self._fail(
                        f"record #{index} at byte {pos} is corrupt (CRC mismatch); --salvage "
                        "replays the rows before it"
                    )
                if flags & FLAG_ZLIB:
                    where = f"{self.path}: record #{index}"
                    payload = bounded_decompress(payload, MAX_RECORD_BYTES, where)
                try:
                    body = loads_strict_json(payload, f"{self.path}: record #{index}")
                    if header is None:
                        if kind != KIND_HEADER:
                            raise self._fail(f"first record is {chr(kind)!r}, expected the header")
                        header = body
                    elif kind == KIND_EVENTS:
                        self.events.extend(Event(float(t), str(k), d) for t, k, d in body["events"])
                    elif kind == KIND_FOOTER:
                        self.summary = body.get("summary")
                        self.aborted = body.get("aborted")
                        self.truncated = False
                except InvalidInput:
                    raise
                except (ValueError, TypeError, KeyError, AttributeError):
                    raise self._fail(f"record #{index} at byte {pos} is malformed") from None
            pos = end
            index += 1
        if header is None:
            raise self._fail("file ends before the header record")
        self._reader = _Reader(self.path, "raise")
        self.channel_specs, self._n_cols = self._reader._parse_header(header)
        self.meta: dict[str, Any] = header.get("meta", {})

    def __len__(self) -> int:
        """Rows in the log (from the chunk headers; reads 16 bytes per chunk)."""
        n = 0
        for offset, flags, _, _ in self._data:
            if flags & FLAG_ZLIB:
                return sum(len(t) for t, _ in self.chunks())
            self._file.seek(offset)
            n += _CHUNK.unpack(self._file.read(_CHUNK.size))[1]
        return n

    def chunks(self) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray]]]:
        """Yield ``(t, channels)`` per data chunk: times (n,) [s] and name → (n, width); the
        time column is checked finite and strictly increasing, the channels finite (unless
        declared ``allow_nonfinite``)."""
        last_t, row0 = -math.inf, 0
        for offset, flags, length, crc in self._data:
            self._file.seek(offset - _RECORD.size)
            head = self._file.read(_RECORD.size)
            payload = self._file.read(length)
            if zlib.crc32(payload, zlib.crc32(head[4:12])) != crc:
                if self.salvage:
                    self.skipped_records += 1
                    return
                raise self._fail(
                    f"data chunk at byte {offset - _RECORD.size} is corrupt (CRC mismatch); "
                    "--salvage replays the rows before it"
                )
            if flags & FLAG_ZLIB:
                payload = bounded_decompress(payload, MAX_RECORD_BYTES, f"{self.path}: data chunk")
            _, n, _ = _CHUNK.unpack_from(payload, 0)
            if len(payload) != _CHUNK.size + 8 * n * self._n_cols:
                raise self._fail(f"data chunk at byte {offset - _RECORD.size} has a bad length")
            rows = np.frombuffer(payload, dtype="<f8", offset=_CHUNK.size).reshape(n, self._n_cols)
            t = rows[:, 0]
            if n and not t[0] > last_t:  # strictly increasing across chunks too
                raise self._fail(
                    f"row {row0}: the time column must be finite and strictly increasing, got "
                    f"t = {t[0]!r} after {last_t!r}"
                )
            try:
                self._reader._check_table(rows, self.channel_specs)
            except InvalidInput as exc:  # name the row in the whole log
                msg = str(exc).removeprefix(f"{self.path}: ")
                k, _, rest = msg.removeprefix("row ").partition(":")
                raise self._fail(f"row {row0 + int(k)}:{rest}") from None
            if n:
                last_t = float(t[-1])
            row0 += n
            out: dict[str, np.ndarray] = {}
            col = 1
            for name, spec in self.channel_specs.items():
                out[name] = rows[:, col : col + spec.width]
                col += spec.width
            yield rows[:, 0], out

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
