"""Reading the old session log format 1 (``.hslog``), which the session engine wrote before its
logs became MCAP (:mod:`hapto_sim.logs`): :func:`read_log` is what
:func:`hapto_sim.logs.export.convert_hslog` converts (and ``hapto-sim replay`` converts an
``.hslog`` with it first). Nothing writes this format any more.

``read_log("run.hslog")`` → ``.meta``, ``.t`` (N,), ``.channels`` (name → (N, width) float64),
``.events``, ``.summary``, ``.truncated``, ``.complete``.

File layout (format version 1.1; the full specification is ``docs/session-log-hslog.md``)::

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
``F`` footer (last, written when the run closed): UTF-8 JSON ``{"summary", "aborted",
    "n_rows", "n_events", "n_chunks", "end_time"}``.

Reading: every record with a valid CRC is recovered. A damaged or incomplete record with no valid
record after it is a torn tail (a crash mid-write): it is ignored and ``truncated`` is set. A
damaged record *followed by* valid ones is corruption: by default :class:`InvalidInput` names the
file, the record index and the byte offset; with ``on_corrupt="skip"`` the reader resynchronises
on the next valid record and lists what it skipped in ``corrupt``. A file with a different major
version is refused; a newer minor version is read, and record kinds this reader does not know are
skipped (counted in ``unknown_records``).
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.reader import Event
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

#: Meta keys the format-1 writer filled in itself.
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


#: Range of ``meta["seed"]`` [-] (numpy's seed words).
MAX_SEED = 2**32 - 1
#: Range of ``meta["timestep"]`` [s].
MAX_TIMESTEP = 1.0


def check_standard_meta(meta: Mapping[str, Any], path: Path | str) -> None:
    """Check the standard meta keys when present: ``task``, ``scene``, ``tool`` strings,
    ``seed`` an int in [0, 2³² − 1], ``timestep`` in (0, 1] s.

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
