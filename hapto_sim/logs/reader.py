"""Reading a session log: a streaming, validating MCAP reader that survives crashes and damage.

:class:`LogStream` reads the file front to back, one record at a time, so memory does not grow
with the length of the log (MCAP's seeking reader needs the summary at the end of the file, which
a killed writer never wrote). Every record's length is checked against the bytes left in the file
and :data:`MAX_RECORD` before anything is allocated; chunks are decompressed into at most their
declared size (itself bounded by :data:`MAX_CHUNK`) and checked against their CRC-32; the
metadata records are checked against the writer's own CRC-32 and attachments against MCAP's.
The records are parsed with the ``mcap`` package's record classes.

The first damaged or incomplete record ends the read: everything before it is delivered, and
:attr:`LogStream.damage` says what was wrong, where, and up to which simulated time the log was
read. A file cut off by a crash (no MCAP footer) sets :attr:`LogStream.truncated`. A file whose
start is damaged (MCAP magic, header, the ``hapto_sim.session`` metadata) raises
:class:`~hapto_sim.exceptions.InvalidInput` naming the file.

:func:`read_log` materialises a whole log as arrays (:class:`SessionLog`).
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.topics import Topic, TopicColumns, topic_from_schema, unpack_rows
from hapto_sim.logs.writer import (
    CRC_KEY,
    FORMAT_VERSION,
    KEYFRAME_FIELDS,
    META_RECORD,
    SUMMARY_RECORD,
    metadata_crc,
)

MAGIC = b"\x89MCAP0\r\n"
#: Largest record the reader loads [B] (the writer's chunks are about 256 KiB uncompressed).
MAX_RECORD = 256 << 20
#: Largest uncompressed chunk the reader inflates [B].
MAX_CHUNK = 256 << 20
_PARSE_ERRORS = (
    struct.error,
    ValueError,
    McapError,
    IndexError,
    KeyError,
    OverflowError,
    TypeError,
    RecursionError,
)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not strict JSON")


def _loads(text: bytes | str) -> Any:
    """Strict JSON (NaN and Infinity refused, as the writer never writes them)."""
    return json.loads(text, parse_constant=_refuse_constant)


class _Damage(Exception):
    def __init__(self, reason: str, offset: int, torn: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.offset = offset
        self.torn = torn


class _Strict(ReadDataStream):
    """ReadDataStream that refuses short reads (a length field pointing past the record)."""

    def read(self, length: int) -> bytes:
        if length < 0:
            raise ValueError("negative length")
        data = super().read(length) if length else b""
        if len(data) != length:
            raise ValueError(f"field of {length} bytes runs past the end of its record")
        return data


def _stream(data: bytes) -> _Strict:
    return _Strict(io.BytesIO(data))


class LogMessage(NamedTuple):
    """One message as read: its topic (without the ``/``), simulated time [s] and JSON body."""

    topic: str
    t: float
    data: dict[str, Any]


@dataclass(frozen=True)
class Event:
    """One entry of ``/events``."""

    t: float
    """Simulated time [s]."""
    kind: str
    """What happened, e.g. ``"phase"``, ``"capture"``."""
    data: Any = None
    """Details (a JSON value)."""


@dataclass(frozen=True)
class KeyFrame:
    """One ``/keyframe`` message: the full MuJoCo state after control step :attr:`step`."""

    t: float
    """Simulated time [s]."""
    step: int
    """Index of the control step the state follows."""
    mujoco: dict[str, np.ndarray]
    """Integration-state component → values (see :mod:`hapto_sim.logs.keyframe`)."""
    engine: Any
    """The engine's own state (JSON), or None."""
    final: bool = False
    """The state as the run ended (after it was closed), not between two steps."""

    @classmethod
    def from_message(cls, data: dict[str, Any], components: tuple[str, ...]) -> KeyFrame:
        """Parse a ``/keyframe`` message body.

        Raises:
            InvalidInput: a component or the step is missing or malformed.
        """
        try:
            state = {
                n: np.array([math.nan if x is None else float(x) for x in data[n]])
                for n in components
            }
            return cls(
                float(data["t"]),
                int(data["step"]),
                state,
                data.get("engine"),
                bool(data.get("final", False)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInput(f"malformed key frame ({exc})") from None


def _decode_entries(meta: Metadata, what: str) -> dict[str, Any]:
    entries = dict(meta.metadata)
    crc = entries.pop(CRC_KEY, None)
    if crc != metadata_crc(entries):
        raise ValueError(f"{what} metadata fails its CRC check")
    return {k: _loads(v) for k, v in entries.items()}


class LogStream:
    """A session log opened for streaming (use it as a context manager).

    On opening, everything before the first message is read: :attr:`meta`, :attr:`attachments`
    and :attr:`topics` are then known. :meth:`messages` delivers the messages in file order;
    after it is exhausted, :attr:`summary`, :attr:`complete`, :attr:`truncated` and
    :attr:`damage` describe how the log ended.

    Args:
        path: The ``.mcap`` file.

    Raises:
        InvalidInput: not a regular file, not MCAP, not a hapto_sim session log (or of another
            major format version), or damaged before its first message.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            raise InvalidInput(f"{self.path}: no such file") from None
        except OSError as exc:
            raise InvalidInput(f"{self.path}: cannot read ({exc.strerror})") from None
        if not stat.S_ISREG(st.st_mode):
            raise InvalidInput(f"{self.path}: not a regular file")
        self.size = st.st_size
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise InvalidInput(f"{self.path}: cannot read ({exc.strerror})") from None
        self.meta: dict[str, Any] = {}
        """The run's metadata (the writer's ``meta`` plus versions and start time)."""
        self.attachments: dict[str, bytes] = {}
        """Attachment name → content (task file, model XML, ...)."""
        self.media_types: dict[str, str] = {}
        self.topics: dict[str, Topic] = {}
        """Topic name → declaration, from the channels' JSON Schemas (``events`` and
        ``keyframe`` excluded)."""
        self.keyframe_components: tuple[str, ...] = ()
        self.summary: Any = None
        """The run's result from the summary record; None if the run did not close."""
        self.aborted: str | None = None
        self.counts: dict[str, int] | None = None
        self.truncated = False
        """The file ends before MCAP's footer (the writer was killed or is still writing)."""
        self.damage: str | None = None
        """What stopped the read early (one line), or None."""
        self.corrupt = False
        """The read stopped at a damaged record or message, not at a torn end (a crash)."""
        self.last_t: float | None = None
        """Simulated time of the last message delivered [s]."""
        self.n_messages = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, tuple[str, str]] = {}  # id -> (topic, kind)
        self._footer = False
        self._topic_t: dict[str, float] = {}
        self._pending: list[Message] = []
        self._records = self._scan()
        try:
            self._prefetch()
        except InvalidInput:
            self.close()
            raise

    # -- lifetime -------------------------------------------------------------------------------
    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogStream:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def file_position(self) -> int:
        """Bytes of the file read so far [B]."""
        return self._file.tell()

    @property
    def complete(self) -> bool:
        """The footer and the summary record were read and nothing was damaged."""
        return self._footer and self.damage is None and self.counts is not None

    # -- records --------------------------------------------------------------------------------
    def _fail(self, msg: str) -> InvalidInput:
        return InvalidInput(f"{self.path}: {msg}")

    def _scan(self) -> Iterator[tuple[int, int, bytes]]:
        """(opcode, offset, body) of every top-level record, lengths bounded before reading."""
        f = self._file
        if f.read(len(MAGIC)) != MAGIC:
            raise _Damage("not an MCAP file (bad magic)", 0)
        pos = len(MAGIC)
        while True:
            head = f.read(9)
            if not head:
                raise _Damage("the file ends without MCAP's footer", pos, torn=True)
            if len(head) < 9:
                raise _Damage("incomplete record header", pos, torn=True)
            opcode, length = struct.unpack("<BQ", head)
            left = self.size - pos - 9
            if length > left:
                raise _Damage(
                    f"record (opcode 0x{opcode:02x}) declares {length} bytes, {left} are left",
                    pos,
                    torn=True,
                )
            if length > MAX_RECORD:
                raise _Damage(f"implausible record length {length}", pos)
            body = f.read(length)
            if len(body) != length:
                raise _Damage("the file shrank while being read", pos, torn=True)
            yield opcode, pos, body
            pos += 9 + length
            if opcode == Opcode.FOOTER:
                if f.read(len(MAGIC)) != MAGIC:
                    raise _Damage("no MCAP magic after the footer", pos, torn=True)
                self._footer = True
                return

    def _next(self) -> tuple[int, int, bytes] | None:
        try:
            return next(self._records)
        except StopIteration:
            return None

    def _handle(self, opcode: int, pos: int, body: bytes) -> None:
        """Parse one top-level record (messages go to :attr:`_pending`; none of a damaged
        record's)."""
        n_pending = len(self._pending)
        try:
            if opcode == Opcode.CHUNK:
                self._chunk(_stream(body), pos)
            elif opcode == Opcode.SCHEMA:
                self._schema(Schema.read(_stream(body)))
            elif opcode == Opcode.CHANNEL:
                self._channel(Channel.read(_stream(body)))
            elif opcode == Opcode.MESSAGE:
                self._message(body, len(body))
            elif opcode == Opcode.METADATA:
                self._metadata(Metadata.read(_stream(body)))
            elif opcode == Opcode.ATTACHMENT:
                if len(body) < 4 or (
                    int.from_bytes(body[-4:], "little") not in (0, zlib.crc32(body[:-4]))
                ):
                    raise ValueError("attachment fails its CRC check")
                att = Attachment.read(_stream(body))
                self.attachments[att.name] = att.data
                self.media_types[att.name] = att.media_type
        except _PARSE_ERRORS as exc:
            del self._pending[n_pending:]
            raise _Damage(f"damaged record (opcode 0x{opcode:02x}): {exc}", pos) from None

    def _chunk(self, s: _Strict, pos: int) -> None:
        chunk = Chunk.read(s)
        size = chunk.uncompressed_size
        if size > MAX_CHUNK:
            raise ValueError(f"chunk declares {size} uncompressed bytes")
        if chunk.compression == "zstd":
            import zstandard

            reader = zstandard.ZstdDecompressor().stream_reader(chunk.data)
            try:
                data = reader.read(size + 1)
            except zstandard.ZstdError as exc:
                raise ValueError(f"zstd: {exc}") from None
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise ValueError(f"unknown compression {chunk.compression[:20]!r}")
        if len(data) != size:
            raise ValueError(f"chunk inflates to {len(data)} bytes, {size} declared")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise ValueError("chunk fails its CRC check")
        inner = _stream(data)
        while inner.count < size:
            opcode = inner.read1()
            length = inner.read8()
            if length > size - inner.count:
                raise ValueError(f"chunk record declares {length} bytes past the chunk's end")
            body = inner.read(length)
            if opcode == Opcode.MESSAGE:
                self._message(body, length)
            elif opcode == Opcode.CHANNEL:
                self._channel(Channel.read(_stream(body)))
            elif opcode == Opcode.SCHEMA:
                self._schema(Schema.read(_stream(body)))

    def _schema(self, schema: Schema) -> None:
        self._schemas[schema.id] = schema

    def _channel(self, ch: Channel) -> None:
        name = ch.topic.removeprefix("/")
        if name == "events":
            self._channels[ch.id] = (name, "events")
            return
        schema = self._schemas.get(ch.schema_id)
        if ch.message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
            self._channels[ch.id] = (name, "foreign")  # another tool's channel: skipped
            return
        parsed = _loads(schema.data)
        if name == "keyframe":
            props = parsed["properties"]
            self.keyframe_components = tuple(k for k in props if k not in KEYFRAME_FIELDS)
            self._channels[ch.id] = (name, "keyframe")
            return
        try:
            topic = self.topics[name] = topic_from_schema(parsed)
        except InvalidInput:
            self._channels[ch.id] = (name, "foreign")  # not one of ours: skipped
            return
        self._channels[ch.id] = (name, "packed" if topic.packed else "topic")

    def _message(self, body: bytes, length: int) -> None:
        if length < 22:
            raise ValueError("message record too short")
        msg = Message.read(_stream(body), length)
        if msg.channel_id not in self._channels:
            raise ValueError(f"message on unknown channel {msg.channel_id}")
        self._pending.append(msg)

    def _metadata(self, meta: Metadata) -> None:
        if meta.name == META_RECORD:
            self.meta = _decode_entries(meta, META_RECORD)
        elif meta.name == SUMMARY_RECORD:
            entries = _decode_entries(meta, SUMMARY_RECORD)
            self.summary = entries.get("summary")
            aborted = entries.get("aborted")
            self.aborted = None if aborted is None else str(aborted)
            counts = entries.get("counts")
            if not isinstance(counts, dict):
                raise ValueError("summary counts are not an object")
            self.counts = {str(k): int(v) for k, v in counts.items()}

    def _prefetch(self) -> None:
        """Read up to the first message; the session metadata must be intact by then."""
        while not self._pending:
            try:
                rec = self._next()
            except _Damage as d:
                if d.offset == 0 or not self.meta:
                    where = (
                        "" if d.offset == 0 else f" at byte {d.offset}, before the session metadata"
                    )
                    raise self._fail(f"{d.reason}{where}") from None
                self._record_damage(d)
                break
            if rec is None:
                break
            opcode, pos, body = rec
            if opcode == Opcode.HEADER and pos == len(MAGIC):
                try:
                    Header.read(_stream(body))
                except _PARSE_ERRORS:
                    raise self._fail("damaged MCAP header record") from None
                continue
            if pos == len(MAGIC):
                raise self._fail("MCAP file does not start with a header record")
            try:
                self._handle(opcode, pos, body)
            except _Damage as d:
                if not self.meta:
                    raise self._fail(f"{d.reason} at byte {d.offset}") from None
                self._record_damage(d)
                break
        if not self.meta:
            raise self._fail(
                f"not a hapto_sim session log (no intact {META_RECORD!r} metadata record)"
            )
        version = str(self.meta.get("format_version", ""))
        major = version.split(".")[0]
        if major != str(FORMAT_VERSION[0]):
            raise self._fail(
                f"session log format version {version!r} is not supported (this reader reads "
                f"{FORMAT_VERSION[0]}.x)"
            )

    def _record_damage(self, d: _Damage) -> None:
        self.truncated = not self._footer
        self.corrupt = not d.torn
        upto = "nothing" if self.last_t is None else f"up to t={self.last_t:.3f} s"
        where = "torn at" if d.torn else "damaged at"
        self.damage = f"{self.path}: {where} byte {d.offset} ({d.reason}); read {upto}" + (
            " (the last complete chunk)" if self.last_t is not None else ""
        )

    # -- messages -------------------------------------------------------------------------------
    def messages(self, topics: set[str] | None = None) -> Iterator[LogMessage]:
        """The messages in file order (only those of ``topics`` if given: names without ``/``;
        ``events`` and ``keyframe`` included). Damage ends the iteration (see :attr:`damage`); so
        does a message whose time is not after the previous one of its topic."""
        last = self._topic_t
        while True:
            pending, self._pending = self._pending, []
            for msg in pending:
                name, kind = self._channels[msg.channel_id]
                if kind == "foreign" or (topics is not None and name not in topics):
                    continue
                try:
                    data = _loads(msg.data)
                    t = float(data["t"])
                    if not math.isfinite(t) or t < 0:
                        raise ValueError("bad time")
                    before = last.get(name, -math.inf)
                    if t < before or (t == before and kind != "events"):
                        raise ValueError("time goes backwards")
                    rows = None if kind != "packed" else unpack_rows(self.topics[name], data)
                except (ValueError, TypeError, KeyError, RecursionError):
                    self.corrupt = True
                    self.damage = f"{self.path}: malformed message on /{name}; read up to " + (
                        f"t={self.last_t:.3f} s" if self.last_t is not None else "nothing"
                    )
                    return
                if rows is not None:  # a packed block: its rows, each as a message
                    for row in rows:
                        t = row["t"]
                        self.n_messages += 1
                        yield LogMessage(name, t, row)
                    last[name] = self.last_t = t
                    continue
                last[name] = t
                self.last_t = t
                self.n_messages += 1
                yield LogMessage(name, t, data)
            if self.damage is not None:
                return
            try:
                rec = self._next()
                if rec is None:
                    return
                self._handle(*rec)
            except _Damage as d:
                self._record_damage(d)
                return


@dataclass
class TopicData:
    """The messages of one topic as columns: ``t`` and one (N, width) array per field."""

    topic: Topic
    table: np.ndarray
    """All rows, shape (N, 1 + Σ width): column 0 the time [s], then the fields in order."""
    t: np.ndarray = field(init=False)
    fields: dict[str, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        self.t = self.table[:, 0]
        self.fields = {}
        col = 1
        for name, f in self.topic.fields.items():
            self.fields[name] = self.table[:, col : col + f.width]
            col += f.width

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class SessionLog:
    """A whole session log in memory; build it with :func:`read_log`."""

    path: Path
    meta: dict[str, Any]
    topics: dict[str, TopicData]
    """Topic name → its messages as columns."""
    events: list[Event]
    keyframes: list[KeyFrame]
    attachments: dict[str, bytes]
    summary: Any
    aborted: str | None
    truncated: bool
    """No MCAP footer: the writer did not close (crash, kill, still running)."""
    damage: str | None
    """Why the read stopped early, or None."""
    complete: bool
    """Footer and summary read, nothing damaged."""

    def __getitem__(self, topic: str) -> TopicData:
        try:
            return self.topics[topic]
        except KeyError:
            raise InvalidInput(
                f"{self.path}: no topic {topic!r} (topics: {', '.join(self.topics)})"
            ) from None

    def events_of(self, kind: str) -> list[Event]:
        """The events of one kind, in recorded order."""
        return [e for e in self.events if e.kind == kind]


def read_log(path: str | os.PathLike[str]) -> SessionLog:
    """Read a whole session log, recovering everything up to a torn or damaged chunk.

    Raises:
        InvalidInput: see :class:`LogStream`; also a message that does not match its topic.
    """
    with LogStream(path) as stream:
        columns = {name: TopicColumns(name, t) for name, t in stream.topics.items()}
        events: list[Event] = []
        keyframes: list[KeyFrame] = []
        for msg in stream.messages():
            if msg.topic == "events":
                events.append(Event(msg.t, str(msg.data.get("kind", "")), msg.data.get("data")))
            elif msg.topic == "keyframe":
                keyframes.append(KeyFrame.from_message(msg.data, stream.keyframe_components))
            else:
                col = columns.get(msg.topic)
                if col is None:
                    col = columns[msg.topic] = TopicColumns(msg.topic, stream.topics[msg.topic])
                try:
                    col.add(msg.data)
                except (KeyError, ValueError) as exc:
                    raise InvalidInput(
                        f"{stream.path}: message at t={msg.t} on /{msg.topic} does not match "
                        f"its schema ({exc})"
                    ) from None
        return SessionLog(
            path=stream.path,
            meta=stream.meta,
            topics={n: TopicData(stream.topics[n], c.table()) for n, c in columns.items()},
            events=events,
            keyframes=keyframes,
            attachments=dict(stream.attachments),
            summary=stream.summary,
            aborted=stream.aborted,
            truncated=stream.truncated,
            damage=stream.damage,
            complete=stream.complete,
        )
