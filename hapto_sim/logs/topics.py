"""Topics of a session log: named groups of fields, each an MCAP channel with a JSON Schema.

A :class:`Topic` is what a log records at one rate (e.g. the operator's inputs every control
step, the slave's state at 100 Hz). Each message of a topic is one JSON object
``{"t": <simulated time [s]>, <field>: <value>, ...}``; a field of width 1 is a scalar
(number, boolean or integer), a wider one an array of numbers. :func:`json_schema` turns a topic
into the JSON Schema MCAP stores with its channel, so Foxglove (or any JSON Schema reader) can
plot ``/slave.pressures[3]`` without a plugin; :func:`topic_from_schema` reads it back.

A **packed** topic (``Topic(packed=True)``, the session log's 1 kHz ``/inputs``) writes a block
of rows in one message instead: ``{"t": <first row's time>, "rows": n, "data": "<base64>"}``,
``data`` the rows as little-endian float64, each row the time [s] then the fields in order
(booleans 0/1, integers exact), :func:`pack_rows`. Its schema keeps the per-row schema under
``"rows_schema"``; :class:`~hapto_sim.logs.reader.LogStream` hands the rows out one by one, as
if each were a message of its own. Exact and about a hundred times cheaper to write than the
``repr`` of every double (a 1 kHz topic otherwise costs more than the physics).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pybase64

from hapto_sim.exceptions import InvalidInput

FieldKind = Literal["number", "boolean", "integer"]

#: JSON Schema dialect of the channel schemas.
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: Largest field width a log accepts [-] (bounds what a reader allocates per message).
MAX_WIDTH = 4096
#: Topic names a caller may not declare: the writer's own channels.
RESERVED_TOPICS = ("events", "keyframe")

#: One strict, compact JSON encoder for every message (NaN and Infinity are refused).
_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), ensure_ascii=False)


@dataclass(frozen=True)
class Field:
    """One field of a topic: a fixed-width vector (or a scalar when ``width == 1``)."""

    width: int = 1
    """Number of values [-], 1 to :data:`MAX_WIDTH`; width 1 is written as a scalar."""
    unit: str = ""
    """Unit of the values, e.g. ``"m"``, ``"Pa"``, ``"rad"``, ``"V"``; free text."""
    description: str = ""
    """What the field holds."""
    kind: FieldKind = "number"
    """``"number"`` (float64), ``"boolean"`` or ``"integer"``."""
    allow_nonfinite: bool = False
    """Accept NaN/±inf (written as JSON ``null``, read back as NaN); otherwise they raise."""
    decimals: int | None = None
    """Store numbers rounded to this many decimals (e.g. 6 for µm in [m]): fields for plots
    and analysis need not carry float64's 17 digits, which compress poorly. None: exact."""

    def __post_init__(self) -> None:
        if self.decimals is not None and (
            isinstance(self.decimals, bool)
            or not isinstance(self.decimals, int)
            or not -10 <= self.decimals <= 17
        ):
            raise InvalidInput(
                f"Field.decimals must be None or an int in -10..17, got {self.decimals!r}"
            )
        w = self.width
        if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or not 1 <= w <= MAX_WIDTH:
            raise InvalidInput(f"Field.width must be an int in 1..{MAX_WIDTH}, got {w!r}")
        object.__setattr__(self, "width", int(w))
        if self.kind not in ("number", "boolean", "integer"):
            raise InvalidInput(f"Field.kind must be number, boolean or integer, got {self.kind!r}")
        if not isinstance(self.unit, str) or not isinstance(self.description, str):
            raise InvalidInput("Field.unit and Field.description must be strings")


@dataclass(frozen=True)
class Topic:
    """A group of fields recorded together, one MCAP channel ``/<name>``."""

    fields: Mapping[str, Field]
    """Field name → declaration, in message order; names are identifiers, ``t`` is reserved."""
    description: str = ""
    """What the topic records and at what rate."""
    packed: bool = False
    """Write blocks of rows as one binary message each (module docstring); its fields may not
    be non-finite."""
    _order: tuple[str, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.fields, Mapping) or not self.fields:
            raise InvalidInput("Topic.fields must be a non-empty mapping name -> Field")
        for name, f in self.fields.items():
            if not isinstance(name, str) or not name.isidentifier() or name == "t":
                raise InvalidInput(f"field name {name!r} must be an identifier other than 't'")
            if not isinstance(f, Field):
                raise InvalidInput(f"field {name!r} must be a Field, got {f!r}")
            if self.packed and f.allow_nonfinite:
                raise InvalidInput(f"field {name!r} of a packed topic must be finite")
        object.__setattr__(self, "fields", dict(self.fields))
        object.__setattr__(self, "_order", tuple(self.fields))


def check_topic_name(name: object) -> str:
    """The topic name if it is an identifier (MCAP topic ``/<name>``), else InvalidInput."""
    if not isinstance(name, str) or not name.isidentifier():
        raise InvalidInput(f"topic name {name!r} must be a Python identifier")
    return name


def json_schema(name: str, topic: Topic) -> dict[str, Any]:
    """The JSON Schema of a topic's messages (``unit`` is an annotation keyword)."""
    props: dict[str, Any] = {"t": {"type": "number", "description": "simulated time [s]"}}
    for fname, f in topic.fields.items():
        scalar: dict[str, Any] = {"type": f.kind if not f.allow_nonfinite else [f.kind, "null"]}
        if f.width == 1:
            prop = dict(scalar)
        else:
            prop = {"type": "array", "items": scalar, "minItems": f.width, "maxItems": f.width}
        if f.description or f.unit:
            prop["description"] = f.description + (f" [{f.unit}]" if f.unit else "")
        if f.unit:
            prop["unit"] = f.unit
        if f.decimals is not None:
            prop["decimals"] = f.decimals
        props[fname] = prop
    rows = {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": f"hapto_sim.{name}",
        "description": topic.description,
        "type": "object",
        "properties": props,
        "required": ["t", *topic.fields],
    }
    if not topic.packed:
        return rows
    columns = ", ".join(f"{n}[{f.width}]" if f.width > 1 else n for n, f in topic.fields.items())
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": f"hapto_sim.{name}",
        "description": f"{topic.description} (packed: a block of rows per message)",
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "simulated time of the first row [s]"},
            "rows": {"type": "integer", "minimum": 1, "description": "rows in the message"},
            "data": {
                "type": "string",
                "contentEncoding": "base64",
                "contentMediaType": "application/octet-stream",
                "description": f"rows of little-endian float64: t, {columns} (rows_schema)",
            },
        },
        "required": ["t", "rows", "data"],
        "rows_schema": rows,
    }


def row_width(topic: Topic) -> int:
    """Doubles per row of a topic: the time and every field's values."""
    return 1 + sum(f.width for f in topic.fields.values())


def pack_rows(rows: np.ndarray) -> bytes:
    """The ``data`` text of a packed message: ``rows`` (n, :func:`row_width`) as base64 of
    little-endian float64 (pybase64: the same text as ``base64``, fifty times faster here)."""
    return pybase64.b64encode(np.ascontiguousarray(rows, dtype="<f8").tobytes())


def unpack_rows(topic: Topic, msg: Any) -> list[dict[str, Any]]:
    """The rows of a decoded packed message as the messages they stand for (``t`` and each
    field: a float, bool or int for width 1, else a list), checked.

    Raises:
        ValueError: the message is malformed (row count, width, non-finite values, booleans
            not 0/1, integers not integral, times not increasing).
    """
    try:
        raw = base64.b64decode(msg["data"], validate=True)
    except (binascii.Error, TypeError) as exc:
        raise ValueError(f"data is not base64 ({exc})") from None
    n, width = msg["rows"], row_width(topic)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1 or len(raw) != 8 * n * width:
        raise ValueError(f"{len(raw)} bytes are not rows={n!r} rows of {width} doubles")
    table = np.frombuffer(raw, dtype="<f8").reshape(n, width)
    if not np.isfinite(table).all():
        raise ValueError("non-finite values")
    times = table[:, 0]
    if times[0] != msg["t"] or (n > 1 and not (np.diff(times) > 0).all()):
        raise ValueError("row times do not start at t or do not increase")
    out: list[dict[str, Any]] = [{"t": t} for t in times.tolist()]
    col = 1
    for fname, f in topic.fields.items():
        block = table[:, col : col + f.width]
        col += f.width
        if f.kind == "boolean":
            if not ((block == 0.0) | (block == 1.0)).all():
                raise ValueError(f"{fname}: booleans must be 0 or 1")
            values: list[Any] = (block != 0.0).tolist()
        elif f.kind == "integer":
            if not (np.abs(block) < 2.0**53).all() or not (block == np.round(block)).all():
                raise ValueError(f"{fname}: not integers")
            values = block.astype(np.int64).tolist()
        else:
            values = block.tolist()
        if f.width == 1:
            for row, v in zip(out, values, strict=True):
                row[fname] = v[0]
        else:
            for row, v in zip(out, values, strict=True):
                row[fname] = v
    return out


def topic_from_schema(schema: Any) -> Topic:
    """Rebuild a :class:`Topic` from :func:`json_schema`'s output.

    Raises:
        InvalidInput: the schema is not one this module writes.
    """
    try:
        packed = "rows_schema" in schema
        if packed:
            schema = schema["rows_schema"]
        props = schema["properties"]
        fields: dict[str, Field] = {}
        for fname, prop in props.items():
            if fname == "t":
                continue
            if prop.get("type") == "array":
                width = int(prop["maxItems"])
                if int(prop["minItems"]) != width:
                    raise ValueError(f"{fname}: minItems != maxItems")
                scalar = prop["items"]
            else:
                width, scalar = 1, prop
            kind = scalar["type"]
            nonfinite = isinstance(kind, list)
            if nonfinite:
                kind = kind[0]
            unit = str(prop.get("unit", ""))
            desc = str(prop.get("description", ""))
            if unit and desc.endswith(f" [{unit}]"):
                desc = desc[: -len(unit) - 3]
            decimals = prop.get("decimals")
            fields[str(fname)] = Field(
                width,
                unit=unit,
                description=desc,
                kind=kind,
                allow_nonfinite=nonfinite,
                decimals=None if decimals is None else int(decimals),
            )
        return Topic(fields, description=str(schema.get("description", "")), packed=packed)
    except (TypeError, KeyError, ValueError, AttributeError, InvalidInput) as exc:
        raise InvalidInput(f"not a hapto_sim topic schema ({exc})") from None


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def to_json(obj: Any, what: str) -> str:
    """Strict compact JSON text of ``obj`` (numpy values become numbers/lists).

    Raises:
        InvalidInput: ``obj`` holds NaN/Infinity or something that is not JSON.
    """
    try:
        return json.dumps(obj, default=_plain, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{what} is not strict JSON ({exc})") from None


class TopicEncoder:
    """Turns ``(t, values)`` into the JSON bytes of one message of ``topic`` (validated)."""

    def __init__(self, name: str, topic: Topic) -> None:
        self.name = name
        self.topic = topic
        self._fields = list(topic.fields.items())

    def encode(self, t: float, values: Mapping[str, Any]) -> bytes:
        """JSON of one message.

        Raises:
            InvalidInput: a field is missing, unknown, of the wrong width or type, or non-finite
                where that is not allowed.
        """
        if len(values) != len(self._fields):
            self._missing_or_unknown(values)
        msg: dict[str, Any] = {"t": t}
        for fname, f in self._fields:
            try:
                v = values[fname]
            except KeyError:
                self._missing_or_unknown(values)
            msg[fname] = self._value(fname, f, v)
        try:
            return _ENCODER.encode(msg).encode("utf-8")
        except ValueError:
            bad = [
                n
                for n, f in self._fields
                if not f.allow_nonfinite and not np.isfinite(np.asarray(msg[n], dtype=float)).all()
            ]
            raise InvalidInput(
                f"topic {self.name!r}: non-finite values in {bad} at t={t} (declare the field "
                "with allow_nonfinite=True to permit them)"
            ) from None

    def _value(self, fname: str, f: Field, v: Any) -> Any:
        try:
            if f.width == 1:
                if isinstance(v, (np.ndarray, list, tuple)):
                    a = np.asarray(v)
                    if a.size != 1:
                        raise ValueError(f"shape {a.shape}")
                    v = a.reshape(()).item()
                if f.kind == "boolean":
                    return bool(v)
                if f.kind == "integer":
                    if isinstance(v, float) and not v.is_integer():
                        raise ValueError(f"{v!r} is not an integer")
                    return int(v)
                x = float(v)
                if f.allow_nonfinite and not math.isfinite(x):
                    return None
                return x if f.decimals is None else round(x, f.decimals)
            a = np.asarray(v, dtype=bool if f.kind == "boolean" else float)
            if a.shape != (f.width,):
                raise ValueError(f"shape {a.shape}")
            if f.kind == "integer":
                if not np.array_equal(a, np.round(a)):
                    raise ValueError("not integers")
                return a.astype(np.int64).tolist()
            if f.decimals is not None and f.kind == "number":
                a = np.round(a, f.decimals)
            out = a.tolist()
            if f.allow_nonfinite and not np.isfinite(a).all():
                return [x if math.isfinite(x) else None for x in out]
            return out
        except (TypeError, ValueError, OverflowError) as exc:
            raise InvalidInput(
                f"topic {self.name!r}: field {fname!r} needs {f.width} {f.kind} value(s), got "
                f"{v!r} ({exc})"
            ) from None

    def _missing_or_unknown(self, values: Mapping[str, Any]) -> None:
        names = [n for n, _ in self._fields]
        unknown = sorted(set(values) - set(names))
        missing = [n for n in names if n not in values]
        raise InvalidInput(
            f"topic {self.name!r}: "
            + "; ".join(
                ([f"unknown fields {unknown} (declared: {names})"] if unknown else [])
                + ([f"missing fields {missing}"] if missing else [])
            )
        )


class TopicColumns:
    """Accumulates decoded messages of one topic into float64 columns, chunk by chunk."""

    def __init__(self, name: str, topic: Topic) -> None:
        self.name = name
        self.topic = topic
        self._rows: list[list[float]] = []
        self._blocks: list[np.ndarray] = []
        self._width = 1 + sum(f.width for f in topic.fields.values())
        self._fields = list(topic.fields.items())

    def add(self, msg: Any) -> None:
        """Append one decoded message.

        Raises:
            ValueError: the message does not match the topic (the reader reports it).
        """
        if not isinstance(msg, dict):
            raise ValueError("message is not a JSON object")
        row = [_number(msg["t"], False)]
        for fname, f in self._fields:
            v = msg[fname]
            if f.width == 1:
                row.append(_number(v, f.allow_nonfinite))
            else:
                if not isinstance(v, list) or len(v) != f.width:
                    raise ValueError(f"field {fname!r} is not {f.width} values")
                row.extend(_number(x, f.allow_nonfinite) for x in v)
        self._rows.append(row)
        if len(self._rows) >= 4096:
            self._seal()

    def _seal(self) -> None:
        if self._rows:
            self._blocks.append(np.array(self._rows, dtype=np.float64).reshape(-1, self._width))
            self._rows = []

    def table(self) -> np.ndarray:
        """All rows so far, shape (N, 1 + Σ width): column 0 the time [s]."""
        self._seal()
        if not self._blocks:
            return np.zeros((0, self._width))
        if len(self._blocks) > 1:
            self._blocks = [np.concatenate(self._blocks)]
        return self._blocks[0]


def _number(v: Any, nonfinite_ok: bool) -> float:
    if v is None and nonfinite_ok:
        return math.nan
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if not isinstance(v, (int, float)):
        raise ValueError(f"{v!r} is not a number")
    return float(v)
