"""Writing a session log: an MCAP file of JSON messages with JSON Schemas, zstd-compressed.

A run writes::

    topics = {"inputs": Topic({"hand": Field(3, unit="m"), "button": Field(kind="boolean")})}
    with SessionLogWriter("run.mcap", topics, meta={"task": "c_pull_upper_pin", "seed": 7},
                          attachments={"task.toml": Path(task_file).read_bytes()}) as log:
        for k in range(n_steps):
            log.append(k * dt, "inputs", hand=x, button=pressed)
            if k % 1000 == 0:
                log.keyframe(k * dt, model, data)
            if phase_changed:
                log.event(k * dt, "phase", {"phase": "approach"})
        log.close({"completed": True})

File contents (see ``docs/session-log.md``):

* MCAP header, then a metadata record ``hapto_sim.session``: the caller's ``meta`` (one entry per
  key, each value JSON text), the software versions, the log format version and the wall-clock
  start [ns since the Unix epoch], with a CRC-32 over the entries (MCAP metadata has none).
* Attachments (the task file, the model XML, ...), each with MCAP's CRC-32.
* Chunks (zstd, CRC-32 of the uncompressed records) of messages on the channels ``/<topic>``,
  ``/events`` and ``/keyframe``, all ``json`` with a ``jsonschema`` schema. A message's
  ``log_time`` is the wall-clock start plus the simulated time, so Foxglove shows the session on
  the clock it ran; the simulated time is also the message's ``t`` [s].
* At :meth:`SessionLogWriter.close`, a metadata record ``hapto_sim.summary`` (the run's result,
  message counts) and MCAP's summary section and footer.

Chunks are zstd at :data:`CHUNK_LEVEL` (1): on these logs half the CPU of mcap's default level
(3) for a slightly smaller file (``docs/session-log.md``, "Compression").

Crash safety: a chunk is closed and handed to the kernel when it reaches ``chunk_size`` bytes, or
when it spans ``flush_interval`` of simulated time, or when ``flush_interval`` of wall-clock time
has passed since the last flush (checked on every call). A killed process keeps every complete
chunk, so it loses at most the last ``flush_interval`` (default 1 s); with ``fsync=True`` the
same holds for a power cut.
"""

from __future__ import annotations

import contextvars
import datetime as _dt
import hashlib
import io
import json
import math
import operator
import os
import platform
import struct
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from itertools import accumulate, chain, repeat
from pathlib import Path
from types import TracebackType
from typing import Any

import mcap
import mcap.writer as _mcap_writer
import mujoco
import numpy as np
import orjson
import zstandard
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.splice import Splice
from hapto_sim.logs.topics import (
    JSON_SCHEMA_DIALECT,
    RESERVED_TOPICS,
    Topic,
    TopicEncoder,
    check_topic_name,
    json_schema,
    pack_rows,
    row_width,
    to_json,
)

#: Log format written here, (major, minor); a reader refuses another major version.
FORMAT_VERSION = (2, 0)
#: Name of the metadata record with the run's metadata.
META_RECORD = "hapto_sim.session"
#: Name of the metadata record written by :meth:`SessionLogWriter.close`.
SUMMARY_RECORD = "hapto_sim.summary"
#: Fields of a ``/keyframe`` message besides the MuJoCo state components.
KEYFRAME_FIELDS = ("t", "step", "final", "engine")
#: Metadata entry holding the CRC-32 of the other entries.
CRC_KEY = "_crc32"
#: Meta keys the writer fills in itself; a caller may not set them.
AUTO_META_KEYS = (
    "format_version",
    "start_time",
    "start_time_ns",
    "hapto_sim_version",
    "mujoco_version",
    "mcap_version",
    "python_version",
    "numpy_version",
    "platform",
)
#: zstd level of a log's chunks [-] (``SessionLogWriter(compression_level=)``): zstd's fastest
#: regular level. Measured on a check's log (``docs/session-log.md``, "Compression"): 0.44 ms
#: against 0.79 ms per 190 kB chunk at mcap's default level 3, and 1.6 % smaller.
CHUNK_LEVEL = 1
#: An MCAP Message record's head: opcode, length, channel id, sequence, log and publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
#: An MCAP Message Index record's head: opcode, length, channel id, length of the entries.
_INDEX_HEAD = struct.Struct("<BQHI")

EVENTS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "hapto_sim.events",
    "description": "sparse events: phase changes, captures, clutch, abort, ...",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time [s]"},
        "kind": {"type": "string", "description": "what happened, e.g. phase, capture"},
        "data": {"description": "details (any JSON value)"},
    },
    "required": ["t", "kind", "data"],
}


#: The compressor of the :class:`SessionLogWriter` closing a chunk in this thread (None: none).
_COMPRESSOR: contextvars.ContextVar[zstandard.ZstdCompressor | None] = contextvars.ContextVar(
    "hapto_sim_chunk_compressor", default=None
)


class _LevelledZstd:
    """Stands in for the ``zstandard`` module inside ``mcap.writer``, whose ``Writer`` compresses
    a chunk with ``zstandard.compress(data)`` (zstd's default level) and has no level option:
    while a :class:`SessionLogWriter` closes a chunk (:data:`_COMPRESSOR` set, this thread
    only), with that writer's compressor; otherwise exactly as ``zstandard.compress``. Every
    other name is the module's."""

    def __getattr__(self, name: str) -> Any:
        return getattr(zstandard, name)

    @staticmethod
    def compress(data: Any, level: int = 3) -> bytes:
        own = _COMPRESSOR.get()
        return zstandard.compress(data, level) if own is None else own.compress(data)


def _levelled_chunks() -> bool:
    """Put :class:`_LevelledZstd` into ``mcap.writer`` (once); False if this ``mcap`` does not
    compress through its module global ``zstandard`` (then chunks get mcap's default level;
    tests/test_logs.py checks that this version does)."""
    mod = getattr(_mcap_writer, "zstandard", None)
    if isinstance(mod, _LevelledZstd):
        return True
    if mod is not zstandard:
        return False
    _mcap_writer.zstandard = _LevelledZstd()  # type: ignore[attr-defined]
    return True


#: Largest |t|·10⁹ :func:`round_times` rounds with numpy: ``t·1e9`` is then within 2⁻⁸ of the
#: exact product (about 9.8 hours; later times are rounded by ``round`` itself).
_ROUND_NS_LIMIT = 2.0**45
#: Nearest a product may come to a half-integer for its ``rint`` to be sure (2⁻⁸ from 0.5, and
#: another 2⁻⁸ to spare).
_ROUND_NS_SURE = 0.5 - 2.0**-7


def round_times(times: np.ndarray) -> np.ndarray:
    """``times`` [s] rounded to 1 ns, the resolution of MCAP's ``log_time`` (every message's
    ``t``): bit for bit ``[round(t, 9) for t in times]``, without Python per value (``round``
    with digits costs about 0.6 µs a value; a second of ``/inputs`` is a thousand).

    Python rounds the exact value of ``t`` to 9 decimals (half to even) and returns the double
    nearest to that decimal, N·10⁻⁹. Here ``p = t·1e9`` is a double within |p|·2⁻⁵³ ≤ 2⁻⁸ of
    the exact product (|p| < :data:`_ROUND_NS_LIMIT`), so where ``p`` is farther than
    :data:`_ROUND_NS_SURE` from its nearest integer, N is ``rint(p)``; and ``N / 1e9``, one
    correctly rounded division of two exact doubles, is the double nearest to N·10⁻⁹ (with
    the sign of ``t``: ``rint`` keeps it, as ``round(-1e-12, 9)`` is ``-0.0``). Times near a
    tie, larger, or not finite are rounded by ``round`` itself."""
    t = np.asarray(times, dtype=np.float64)
    if not float(np.abs(t).max(initial=0.0)) < _ROUND_NS_LIMIT / 1e9:  # (or NaN): by round
        return np.array([round(x, 9) for x in t.ravel().tolist()]).reshape(t.shape)
    p = t * 1e9
    n = np.rint(p)
    out = n / 1e9
    near = np.abs(p - n) >= _ROUND_NS_SURE
    if near.any():
        for i in np.flatnonzero(near).tolist():
            out.flat[i] = round(float(t.flat[i]), 9)
    return out


def _on_the_ns_grid(times: np.ndarray, p: np.ndarray, largest: float) -> bool:
    """Every one of ``times`` [s] is rounded to 1 ns (``round(t, 9) == t``), given ``p``,
    ``rint(times·1e9)``, and the largest |t|: where :func:`round_times` rounds with numpy, a
    time is its own rounding exactly when ``p / 1e9`` gives it back (a time on the grid is the
    double nearest to N·10⁻⁹, within far less than half a nanosecond of it); else by
    :func:`round_times` itself."""
    if largest < _ROUND_NS_LIMIT / 1e9:
        return bool((p / 1e9 == times).all())
    return bool((round_times(times) == times).all())


class _MessageIndex(MessageIndex):
    """mcap's ``MessageIndex`` of a chunk, written with two ``struct`` calls instead of two per
    entry (mcap's ``write``: a chunk's few hundred messages took about 0.3 ms); the same bytes
    (tests/test_log_encoding.py)."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * n, self.channel_id, 16 * n))
        stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))


def metadata_crc(entries: Mapping[str, str]) -> str:
    """CRC-32 (8 hex digits) of metadata entries, over ``key=value\\n`` in sorted key order."""
    crc = 0
    for key in sorted(k for k in entries if k != CRC_KEY):
        crc = zlib.crc32(f"{key}={entries[key]}\n".encode(), crc)
    return f"{crc:08x}"


def _sealed(entries: dict[str, str]) -> dict[str, str]:
    entries[CRC_KEY] = metadata_crc(entries)
    return entries


def _software_meta(start_ns: int) -> dict[str, Any]:
    import hapto_sim

    return {
        "format_version": f"{FORMAT_VERSION[0]}.{FORMAT_VERSION[1]}",
        "start_time": _dt.datetime.fromtimestamp(start_ns / 1e9, _dt.UTC).isoformat(),
        "start_time_ns": start_ns,
        "hapto_sim_version": hapto_sim.__version__,
        "mujoco_version": mujoco.__version__,
        "mcap_version": getattr(mcap, "__version__", "unknown"),
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "platform": f"{sys.platform}-{platform.machine()}",
    }


def _keyframe_schema(sizes: Mapping[str, int]) -> dict[str, Any]:
    """The ``/keyframe`` schema: one array per integration-state component (NaN as null), the
    step index and the engine's free-form state."""
    props: dict[str, Any] = {
        "t": {"type": "number", "description": "simulated time of the state [s]"},
        "step": {"type": "integer", "description": "control step the state follows"},
    }
    for name, n in sizes.items():
        props[name] = {
            "type": "array",
            "items": {"type": ["number", "null"]},
            "minItems": n,
            "maxItems": n,
            "description": f"MuJoCo mjSTATE_{name.upper()}",
        }
    props["final"] = {
        "type": "boolean",
        "description": "the state as the run ended (after it closed), not between two steps",
    }
    props["engine"] = {
        "type": ["object", "null"],
        "description": "state of the session engine beyond MuJoCo (controllers, phase, ...)",
    }
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "hapto_sim.keyframe",
        "description": "full MuJoCo integration state (mjSTATE_INTEGRATION) and the engine's",
        "type": "object",
        "properties": props,
        "required": list(props),
    }


Attachment = bytes | str | tuple[str, bytes | str]
"""An attachment's content (text is stored as UTF-8), optionally with its media type."""


class SessionLogWriter:
    """Append-only writer of a session log (module docstring); use it as a context manager.

    Not thread-safe: call it from the control loop only.

    Args:
        path: File to create (suffix ``.mcap``).
        topics: Topic name → :class:`Topic` (channels ``/<name>``); ``events`` and ``keyframe``
            are the writer's own.
        meta: JSON-serialisable run metadata (task, seed, ...). The writer adds
            :data:`AUTO_META_KEYS`.
        attachments: Name → content, or (media type, content), e.g. the task file and the
            model XML, so the log is self-contained.
        chunk_size: Close a chunk at this many uncompressed bytes [B].
        compression_level: zstd level of the chunks, -5 to 22 (:data:`CHUNK_LEVEL`).
        flush_interval: Longest span of simulated time in one chunk, and longest wall-clock
            time between flushes [s].
        fsync: Also ``os.fsync`` after every flush (survives power loss).
        overwrite: Replace an existing file instead of refusing.

    Raises:
        InvalidInput: bad topics, non-JSON or reserved meta, or the file exists.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        topics: Mapping[str, Topic],
        meta: Mapping[str, Any] | None = None,
        *,
        attachments: Mapping[str, Attachment] | None = None,
        chunk_size: int = 256 * 1024,
        compression_level: int = CHUNK_LEVEL,
        flush_interval: float = 1.0,
        fsync: bool = False,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        if not isinstance(topics, Mapping) or not topics:
            raise InvalidInput("topics must be a non-empty mapping name -> Topic")
        for name, topic in topics.items():
            check_topic_name(name)
            if name in RESERVED_TOPICS:
                raise InvalidInput(f"topic name {name!r} is reserved ({RESERVED_TOPICS})")
            if not isinstance(topic, Topic):
                raise InvalidInput(f"topic {name!r} must be a Topic, got {topic!r}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1024:
            raise InvalidInput(f"chunk_size must be an int >= 1024 [B], got {chunk_size!r}")
        level = compression_level
        if isinstance(level, bool) or not isinstance(level, int) or not -5 <= level <= 22:
            raise InvalidInput(f"compression_level must be an int in -5..22, got {level!r}")
        if not (isinstance(flush_interval, (int, float)) and 0 < flush_interval < math.inf):
            raise InvalidInput(f"flush_interval must be > 0 [s], got {flush_interval!r}")
        meta = dict(meta or {})
        clash = sorted(set(meta) & set(AUTO_META_KEYS))
        if clash:
            raise InvalidInput(f"{self.path}: meta keys {clash} are filled in by the writer")
        self.start_ns = time.time_ns()
        self.meta: dict[str, Any] = {**meta, **_software_meta(self.start_ns)}
        entries = {}
        for key, value in self.meta.items():
            if not isinstance(key, str) or not key or key == CRC_KEY:
                raise InvalidInput(f"{self.path}: meta key {key!r} must be a non-empty string")
            entries[key] = to_json(value, f"{self.path}: meta[{key!r}]")
        files = self._attachments(attachments or {})
        self.topics = dict(topics)
        self._encoders = {name: TopicEncoder(name, t) for name, t in topics.items()}
        self._flush_interval = float(flush_interval)
        self._fsync = bool(fsync)
        self._last_t: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        """Messages written per topic."""
        self.n_chunks = 0
        self.closed = False

        try:
            raw = open(self.path, "wb" if overwrite else "xb", buffering=0)
        except FileExistsError:
            raise InvalidInput(
                f"{self.path}: file exists (pass overwrite=True to replace it)"
            ) from None
        except OSError as exc:
            raise InvalidInput(f"{self.path}: cannot create the log ({exc.strerror})") from None
        self._raw = raw
        self._stream = io.BufferedWriter(raw, buffer_size=1 << 16)
        self.compression_level = level if _levelled_chunks() else 3
        """zstd level the chunks are written at (3, mcap's, if it cannot be chosen)."""
        self._zstd = zstandard.ZstdCompressor(level=self.compression_level)
        # Message indexes too (16 uncompressed bytes a message, a few hundred messages a
        # second): the TypeScript reader Foxglove uses (@mcap/core's McapIndexedReader) refuses
        # a chunk index without them ("Encountered a chunk index without message indexes").
        self._mcap = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
        )
        import hapto_sim

        self._mcap.start(profile="", library=f"hapto_sim {hapto_sim.__version__}")
        self._fast = self._fast_path()
        self._mcap.add_metadata(META_RECORD, _sealed(entries))
        for name, (media_type, data) in files.items():
            self._mcap.add_attachment(self.start_ns, self.start_ns, name, media_type, data)
        self._channels: dict[str, int] = {}
        for name, topic in topics.items():
            self._channel(name, json_schema(name, topic))
        self._channel("events", EVENTS_SCHEMA)
        self._free: set[str] = set()
        self._encoded_topics = {name for name, topic in topics.items() if not topic.packed}
        """Topics :meth:`append_encoded_rows` writes to (and :meth:`add_channel`'s)."""
        self._widths: dict[str, int] = {}
        self._keyframe_sizes: dict[str, int] | None = None
        self._stream.flush()
        self._sync()
        self._chunk_t0: float | None = None
        self._last_flush = time.monotonic()

    def _attachments(self, attachments: Mapping[str, Attachment]) -> dict[str, tuple[str, bytes]]:
        out: dict[str, tuple[str, bytes]] = {}
        for name, value in attachments.items():
            media_type = "application/octet-stream"
            if isinstance(value, tuple):
                media_type, value = value
            if isinstance(value, str):
                value = value.encode("utf-8")
                media_type = media_type if isinstance(attachments[name], tuple) else "text/plain"
            if not isinstance(name, str) or not name or not isinstance(value, bytes):
                raise InvalidInput(f"{self.path}: attachment {name!r} must be named bytes or text")
            out[name] = (media_type, value)
        return out

    def _channel(self, name: str, schema: Mapping[str, Any]) -> int:
        sid = self._mcap.register_schema(
            name=str(schema["title"]),
            encoding="jsonschema",
            data=json.dumps(schema, separators=(",", ":")).encode(),
        )
        cid = self._mcap.register_channel(topic=f"/{name}", message_encoding="json", schema_id=sid)
        self._channels[name] = cid
        self.counts[name] = 0
        return cid

    # -- recording ---------------------------------------------------------------------------

    def _time(self, t: Any, topic: str) -> float:
        if self.closed:
            raise InvalidInput(f"{self.path}: writing to a closed session log")
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise InvalidInput(f"{self.path}: time must be a number [s], got {t!r}") from None
        t = round(t, 9)  # the resolution of MCAP's log_time [ns]
        last = self._last_t.get(topic, -math.inf)
        strict = topic != "events"
        if not math.isfinite(t) or t < 0 or (t <= last if strict else t < last):
            raise InvalidInput(
                f"{self.path}: /{topic} time must be finite, >= 0 and increasing, got t={t!r} "
                f"after {last!r}"
            )
        return t

    def _fast_path(self) -> tuple[Any, Any, Any, int] | None:
        """The ``mcap`` writer's chunk builder, statistics and chunk finaliser, to add messages
        without building a ``Message`` object each (a control loop writes one per step); None
        when this ``mcap`` version is not laid out as expected (then ``add_message`` is used).
        tests/test_logs.py checks that both give the same file."""
        w = self._mcap
        cb = getattr(w, "_Writer__chunk_builder", None)
        stats = getattr(w, "_Writer__statistics", None)
        finish = getattr(w, "_Writer__maybe_finalize_chunk", None)
        size = getattr(w, "_Writer__chunk_size", None)
        buf = getattr(getattr(cb, "record_writer", None), "_buffer", None)
        needed = ("num_messages", "message_start_time", "message_end_time", "message_indices")
        if (
            not isinstance(buf, io.BytesIO)
            or not all(hasattr(cb, a) for a in needed)
            or not hasattr(stats, "channel_message_counts")
            or not callable(finish)
            or not isinstance(size, int)
        ):
            return None
        return cb, stats, finish, size

    def _add(self, cid: int, ns: int, payload: bytes, seq: int) -> None:
        """``Writer.add_message(cid, ns, payload, ns, seq)``, the same records and statistics."""
        self._add_columns([cid], [ns], [payload], [seq])

    def _add_columns(
        self,
        cids: list[int],
        ns: list[int],
        payloads: list[bytes],
        seqs: list[int],
        period: int = 0,
        span: tuple[int, int] | None = None,
    ) -> None:
        """``Writer.add_message(cid, t, payload, t, seq)`` for each message given by its
        channel id, time [ns], payload and sequence number (each channel's in increasing
        time), written with one buffer write: the same records and statistics. ``period``:
        the channel ids repeat with this period (rows of messages), so each channel's index
        entries are taken by one slice. ``span``: the least and the largest of ``ns``, if the
        caller knows them."""
        if self._fast is None:
            add = self._mcap.add_message
            each = zip(cids, ns, payloads, seqs, strict=True)
            self._chunks(lambda: [add(c, t, p, t, q) for c, t, p, q in each])
            return
        n = len(payloads)
        sizes = list(map(len, payloads))
        lengths = list(map(operator.add, sizes, repeat(22)))  # a record's, after its opcode
        buf = self._fast[0].record_writer._buffer
        offsets = list(accumulate(map(operator.add, sizes, repeat(31)), initial=buf.tell()))[:n]
        parts: list[bytes] = [b""] * (2 * n)
        parts[::2] = map(_MESSAGE_HEAD.pack, repeat(Opcode.MESSAGE, n), lengths, cids, seqs, ns, ns)
        parts[1::2] = payloads
        row = cids[:period] if period else cids
        self._add_records(row, ns, b"".join(parts), offsets, span)

    def _add_records(
        self,
        cids: list[int],
        ns: list[int],
        records: bytes,
        offsets: list[int],
        span: tuple[int, int] | None = None,
    ) -> None:
        """Message records (``records``, heads and payloads, starting at ``offsets`` in the
        chunk) of rows of messages of the channels ``cids`` (one message each a row) at the
        rows' times ``ns`` [ns]: into the open chunk, with their statistics and index
        entries (each channel's by one slice). ``span``: the least and the largest time, if
        the caller knows them."""
        cb, stats, finish, size = self._fast  # type: ignore[misc]
        lo, hi = (min(ns), max(ns)) if span is None else span
        n, k = len(offsets), len(cids)
        if stats.message_count == 0 or lo < stats.message_start_time:
            stats.message_start_time = lo
        if hi > stats.message_end_time:
            stats.message_end_time = hi
        if cb.num_messages == 0 or lo < cb.message_start_time:
            cb.message_start_time = lo
        if hi > cb.message_end_time:
            cb.message_end_time = hi
        stats.message_count += n
        cb.num_messages += n
        counts = stats.channel_message_counts
        indices = cb.message_indices  # each message's time and offset in the chunk, by channel
        each = len(ns) == n  # a time per message (else one per row)
        for j, cid in enumerate(cids):
            index = indices.get(cid)
            if index is None:
                index = indices[cid] = _MessageIndex(channel_id=cid, records=[])
            times = ns[j::k] if each else ns
            index.records += zip(times, offsets[j::k], strict=True)
            counts[cid] += n // k
        buf = cb.record_writer._buffer
        buf.write(records)
        if buf.tell() > size:
            self._chunks(finish)

    def _chunks(self, close: Callable[[], object]) -> None:
        """Call ``close`` (mcap's, which may close a chunk) with this writer's compressor."""
        token = _COMPRESSOR.set(self._zstd)
        try:
            close()
        finally:
            _COMPRESSOR.reset(token)

    def _write(self, topic: str, t: float, payload: bytes) -> None:
        ns = self.start_ns + int(round(t * 1e9))
        cid = self._channels[topic]
        self._add(cid, ns, payload, self.counts[topic])
        self.counts[topic] += 1
        self._last_t[topic] = t
        self._after_write(t, t)

    def _after_write(self, first: float, last: float) -> None:
        """Close the chunk when it spans the flush interval of simulated or wall time."""
        if self._chunk_t0 is None:
            self._chunk_t0 = first
        if (
            last - self._chunk_t0 >= self._flush_interval
            or time.monotonic() - self._last_flush >= self._flush_interval
        ):
            self.flush()

    def append(
        self, t: float, topic: str, values: Mapping[str, Any] | None = None, /, **fields: Any
    ) -> None:
        """Record one message of ``topic`` at simulated time ``t`` [s].

        Args:
            t: Simulated time [s]; finite, >= 0, strictly increasing per topic; stored rounded
                to 1 ns.
            topic: A declared topic.
            values: The field values as a dict (alternative to keyword arguments).
            **fields: One value per declared field: shape ``(width,)``, or a scalar for width 1.

        Raises:
            InvalidInput: unknown topic, missing/unknown/wrong-width/non-finite fields, bad time.
                Nothing is recorded then.
        """
        enc = self._encoders.get(topic)
        if enc is None:
            raise InvalidInput(
                f"{self.path}: unknown topic {topic!r} (declared: {list(self.topics)})"
            )
        if values is not None:
            if fields:
                raise InvalidInput("pass field values either as a dict or as keywords, not both")
            fields = dict(values)
        t = self._time(t, topic)
        payload = enc.encode(t, fields)
        spec = self.topics[topic]
        if spec.packed:  # one row: the validated values, packed
            data = json.loads(payload)
            row = [t]
            for name, f in spec.fields.items():
                v = data[name]
                row.extend([float(x) for x in v] if f.width > 1 else [float(v)])
            self._write_rows(topic, np.array([row]))
            return
        self._write(topic, t, payload)

    def append_rows(self, topic: str, rows: np.ndarray) -> None:
        """Record a block of rows of a packed ``topic`` as one message
        (:mod:`hapto_sim.logs.topics`): ``rows`` (n, 1 + Σ width) float64, column 0 each row's
        time [s] (stored as given; a session recorder rounds it to 1 ns, as every message's
        ``t``), then the fields in order (booleans 0/1, integers exact).

        Raises:
            InvalidInput: not a declared packed topic, wrong shape, non-finite values, or times
                not >= 0 and increasing.
        """
        spec = self.topics.get(topic)
        if spec is None or not spec.packed:
            raise InvalidInput(f"{self.path}: {topic!r} is not a declared packed topic")
        if self.closed:
            raise InvalidInput(f"{self.path}: writing to a closed session log")
        a = np.asarray(rows, dtype=np.float64)
        width = self._widths.get(topic) or self._widths.setdefault(topic, row_width(spec))
        if a.ndim != 2 or a.shape[1] != width or not a.shape[0]:
            raise InvalidInput(f"{self.path}: /{topic} rows must be (n, {width}), got {a.shape}")
        if not math.isfinite(float(a.sum())) and not np.isfinite(a).all():
            bad = int(np.argmax(~np.isfinite(a).all(axis=1)))
            raise InvalidInput(f"{self.path}: /{topic}: non-finite values {a[bad].tolist()}")
        self._write_rows(topic, a)

    def _write_rows(self, topic: str, a: np.ndarray) -> None:
        times = a[:, 0]  # (a second's rows in a check: numpy, not a list of a thousand)
        t0, t1 = float(times[0]), float(times[-1])
        last = self._last_t.get(topic, -math.inf)
        if not (t0 >= 0.0 and t0 > last and bool(np.greater(times[1:], times[:-1]).all())):
            raise InvalidInput(
                f"{self.path}: /{topic} times must be >= 0 and increasing, got "
                f"{times[:3].tolist()}... after {last!r}"
            )
        payload = b'{"t":%r,"rows":%d,"data":"%s"}' % (t0, a.shape[0], pack_rows(a))
        ns = self.start_ns + int(round(t0 * 1e9))
        seq = self.counts[topic]
        self._add(self._channels[topic], ns, payload, seq)
        self.counts[topic] = seq + a.shape[0]  # rows
        self._last_t[topic] = t1
        self._after_write(t0, t1)

    def append_encoded(self, t: float, topic: str, payload: bytes) -> None:
        """Record one message of a declared ``topic`` whose JSON body the caller has encoded
        (a recorder's fast path; :meth:`append` validates the fields, this checks only the time).

        Raises:
            InvalidInput: unknown topic or bad time.
        """
        if topic not in self._encoders or self.topics[topic].packed:
            raise InvalidInput(
                f"{self.path}: unknown or packed topic {topic!r} (declared: {list(self.topics)})"
            )
        self._write(topic, self._time(t, topic), payload)

    def append_encoded_rows(
        self, topics: Sequence[str], times: Sequence[float] | np.ndarray, payloads: list[bytes]
    ) -> None:
        """Rows of messages whose JSON bodies the caller has encoded (a recorder's fast
        path): at each of ``times`` [s] (increasing, each rounded to 1 ns, after every earlier
        message of these topics), one message of each of ``topics`` (declared and not packed,
        or channels of :meth:`add_channel`); ``payloads`` row by row, each row's in the order
        of ``topics``.

        Raises:
            InvalidInput: an unknown or packed topic, the wrong number of payloads, bad times
                or a closed log (nothing is written then).
        """
        checked = self._rows_checked(topics, times, len(payloads))
        if checked is None:
            return
        ns, first, last = checked
        m, k = ns.shape[0], len(topics)
        seqs = np.arange(m)[:, None] + np.array([self.counts[t] for t in topics])
        self._add_columns(
            [self._channels[t] for t in topics] * m,
            np.repeat(ns, k).tolist(),
            payloads,
            seqs.ravel().tolist(),
            period=k,
            span=(int(ns[0]), int(ns[-1])),
        )
        self._rows_written(topics, m, first, last)

    def append_spliced_rows(
        self, topics: Sequence[str], times: Sequence[float] | np.ndarray, text: bytes,
        splice: Splice,
    ) -> None:  # fmt: skip
        """:meth:`append_encoded_rows` of the payloads ``splice`` makes of ``text``
        (:class:`~hapto_sim.logs.splice.Splice`, the recorder's observation topics): their
        records built in one pass (compiled where built), the same bytes.

        Raises:
            InvalidInput: as :meth:`append_encoded_rows`, or ``text`` does not hold the rows.
        """
        if self._fast is None:  # (an mcap laid out otherwise: message by message)
            self.append_encoded_rows(topics, times, splice.payloads(text))
            return
        m = len(times)
        checked = self._rows_checked(topics, times, m * len(topics))
        if checked is None:
            return
        ns, first, last = checked
        cids = [self._channels[t] for t in topics]
        buf = self._fast[0].record_writer._buffer
        try:
            records, offsets = splice.records(
                text, m, cids, [self.counts[t] for t in topics], ns, buf.tell()
            )
        except ValueError as exc:
            raise InvalidInput(f"{self.path}: {list(topics)}: {exc}") from None
        self._add_records(cids, ns.tolist(), records, offsets, (int(ns[0]), int(ns[-1])))
        self._rows_written(topics, m, first, last)

    def _rows_checked(
        self, topics: Sequence[str], times: Sequence[float] | np.ndarray, n_payloads: int
    ) -> tuple[np.ndarray, float, float] | None:
        """The log times [ns] of rows of messages of ``topics`` at ``times`` [s], and the first
        and last time [s] (None: no rows), after the checks of :meth:`append_encoded_rows`."""
        if self.closed:
            raise InvalidInput(f"{self.path}: writing to a closed session log")
        # The rows of a key frame's period (a hundred; a batch's when serve writes): the
        # times' checks with numpy, the records' columns as lists.
        given = np.asarray(times, dtype=np.float64)
        if given.ndim != 1:
            raise InvalidInput(f"{self.path}: {list(topics)}: times must be a sequence [s]")
        ts = given.tolist()
        m, k = len(ts), len(topics)
        if not m:
            return None
        before = max(self._last_t.get(t, -math.inf) for t in topics)
        first, last = ts[0], ts[-1]
        p = np.rint(given * 1e9)  # round(t * 1e9) of each, exactly (times on the 1 ns grid)
        if (
            not all(t in self._encoded_topics for t in topics)
            or n_payloads != m * k
            or not (0.0 <= first and before < first and math.isfinite(last))
            or not all(map(operator.lt, ts, ts[1:]))
            or not _on_the_ns_grid(given, p, last)
        ):
            raise InvalidInput(
                f"{self.path}: {list(topics)}: unknown or packed topics, {n_payloads} "
                f"payloads for {m} times, or times {ts[:3]}... not >= 0, increasing, rounded "
                f"to 1 ns and after {before!r}"
            )
        ns = p.astype(np.int64)
        ns += self.start_ns
        return ns, first, last

    def _rows_written(self, topics: Sequence[str], m: int, first: float, last: float) -> None:
        for t in topics:
            self.counts[t] += m
            self._last_t[t] = last
        self._after_write(first, last)

    def add_channel(self, name: str, schema: Mapping[str, Any]) -> None:
        """Declare a channel ``/<name>`` of JSON messages with a schema of the caller's, e.g. one
        of Foxglove's well-known schemas (``"title": "foxglove.PosesInFrame"``), which its 3D
        panel draws. Write to it with :meth:`write`; readers of this package skip it.

        Raises:
            InvalidInput: the name is taken or the schema has no ``title``.
        """
        check_topic_name(name)
        if name in self._channels or name in RESERVED_TOPICS:
            raise InvalidInput(f"{self.path}: channel /{name} exists or is reserved")
        if not isinstance(schema.get("title"), str):
            raise InvalidInput(f"{self.path}: the schema of /{name} needs a title")
        self._channel(name, schema)
        self._free.add(name)
        self._encoded_topics.add(name)

    def write(self, t: float, name: str, message: Mapping[str, Any]) -> None:
        """Write one message, as given, to a channel declared with :meth:`add_channel`.

        Raises:
            InvalidInput: undeclared channel, bad time or non-JSON message.
        """
        if name not in self._free:
            raise InvalidInput(f"{self.path}: /{name} was not declared with add_channel()")
        t = self._time(t, name)
        self._write(name, t, to_json(message, f"{self.path}: /{name} message").encode())

    def event(self, t: float, kind: str, data: Any = None) -> None:
        """Record a sparse event (phase change, capture, clutch, ...) on ``/events``.

        Raises:
            InvalidInput: bad time, empty kind or non-JSON data.
        """
        t = self._time(t, "events")
        if not isinstance(kind, str) or not kind:
            raise InvalidInput(f"{self.path}: event kind must be a non-empty string, got {kind!r}")
        text = to_json({"t": t, "kind": kind, "data": data}, f"{self.path}: event {kind!r}")
        self._write("events", t, text.encode())

    def keyframe(
        self,
        t: float,
        state: Mapping[str, np.ndarray],
        *,
        step: int,
        engine: Mapping[str, Any] | bytes | None = None,
        final: bool = False,
    ) -> None:
        """Record a key frame on ``/keyframe``: the MuJoCo state by component (from
        :func:`hapto_sim.logs.keyframe.capture`) and the engine's own state.

        Args:
            t: Simulated time [s] of the state (after control step ``step``).
            state: Component name → values; every key frame of a log has the same components.
                Non-finite values are written as ``null``.
            step: Index of the control step the state follows.
            engine: JSON state of whatever drives MuJoCo (controllers, phase, ...), or the
                strict JSON text of such an object (a recorder's fast path,
                :func:`hapto_sim.logs.engine_state.encode`), or None.
            final: The state as the run ended (after it was closed), not between two steps.

        Raises:
            InvalidInput: other components than the first key frame's, or non-JSON engine state.
        """
        sizes = {str(k): int(np.size(v)) for k, v in state.items()}
        if self._keyframe_sizes is None:
            if not sizes or min(sizes.values()) < 1:
                raise InvalidInput(f"{self.path}: a key frame needs non-empty components")
            self._channel("keyframe", _keyframe_schema(sizes))
            self._keyframe_sizes = sizes
        elif sizes != self._keyframe_sizes:
            raise InvalidInput(
                f"{self.path}: key frame components {sizes} differ from the first key frame's "
                f"{self._keyframe_sizes}"
            )
        t = self._time(t, "keyframe")
        msg: dict[str, Any] = {"t": t, "step": int(step), "final": bool(final)}
        for name, values in state.items():  # orjson writes NaN and ±inf as null
            msg[name] = np.ascontiguousarray(values, dtype=np.float64).ravel()
        if engine is None:
            msg["engine"] = None
        elif isinstance(engine, bytes):
            msg["engine"] = orjson.Fragment(engine)
        else:
            msg["engine"] = orjson.Fragment(to_json(dict(engine), f"{self.path}: key frame"))
        self._write("keyframe", t, orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY))

    def flush(self) -> None:
        """Close the open chunk and hand it to the kernel now (and ``fsync`` if configured)."""
        if self.closed:
            return
        if self._chunk_t0 is not None:
            self._chunks(self._mcap.flush)
            self.n_chunks += 1
        self._stream.flush()
        self._sync()
        self._chunk_t0 = None
        self._last_flush = time.monotonic()

    def close(
        self, summary: Mapping[str, Any] | None = None, *, aborted: str | None = None
    ) -> None:
        """Write the summary record, MCAP's index and footer; a second call does nothing.

        Args:
            summary: JSON-serialisable result of the run, or None.
            aborted: Why the run ended early (set by ``__exit__`` on an exception), or None.

        Raises:
            InvalidInput: ``summary`` is not strict JSON (the log then stays open).
        """
        if self.closed:
            return
        entries = {
            "summary": to_json(summary, f"{self.path}: summary"),
            "aborted": to_json(aborted, f"{self.path}: aborted"),
            "counts": to_json(self.counts, "counts"),
            "end_time": json.dumps(_dt.datetime.now(_dt.UTC).isoformat()),
        }
        try:
            self.flush()
            self._mcap.add_metadata(SUMMARY_RECORD, _sealed(entries))
            self._chunks(self._mcap.finish)
            self._stream.flush()
            self._sync()
        finally:
            self.closed = True
            self._stream.close()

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

    def _sync(self) -> None:
        if self._fsync:
            os.fsync(self._raw.fileno())


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data`` (how logs name the versions of their attachments)."""
    return hashlib.sha256(data).hexdigest()
