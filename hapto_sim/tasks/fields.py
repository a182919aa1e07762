"""Field types of task files: numbers in physical ranges, vectors, names, choices, flags.

Each is an ``Annotated`` pydantic type (``Ident``, ``Position``, ...) or a validator for one
(``Annotated[float, number(0.0, 0.5, unit="m")]``); the validators raise a
:class:`~pydantic_core.PydanticCustomError` of type ``task_file`` carrying one message in the
project's words ("expected a number in (0, 3600] [s], got 1e+300") and, in ``sub``, the key
path below the current location (e.g. the index of a bad vector element).
:func:`hapto_sim.tasks.loader.task_file_error` turns the first such error into one
:class:`~hapto_sim.tasks.spec.TaskFileError` line.

Every number of a task file has a stated physical range: a value outside it (a 1 km tremor, a
tolerance of 1e300 m, a control rate of 1e-6 Hz) is refused with the range named.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable
from enum import StrEnum
from typing import Annotated, Any, NoReturn

from pydantic import PlainValidator, WrapValidator
from pydantic_core import PydanticCustomError

IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
MAX_NAME = 200
"""Longest model name (site, body, joint, geom, actuator) or identifier [characters]."""
MAX_TEXT = 20_000
"""Longest free text (title, description, instructions) [characters]."""


def fail(message: str, *sub: str | int) -> NoReturn:
    """Refuse the value: ``message`` says what was expected; ``sub`` extends the key path."""
    raise PydanticCustomError("task_file", "{message}", {"message": message, "sub": sub})


def got(value: object) -> str:
    """A short description of a value found in a file, for "expected ..., got ..."."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        s = str(value)
        return s if len(s) <= 24 else f"an integer of {len(s.lstrip('-'))} digits"
    if isinstance(value, float):
        r = repr(value)
        return r if len(r) <= 10 else f"{value:.6g}"
    if isinstance(value, str):
        return repr(value) if len(value) <= 60 else f"a string of {len(value)} characters"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def suggest(word: str, options: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest option, or ``""``."""
    if not isinstance(word, str) or len(word) > MAX_NAME:
        return ""
    close = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def choices(options: Iterable[str]) -> str:
    """``'a', 'b', 'c'``."""
    return ", ".join(repr(str(o)) for o in options)


def _fmt(x: float) -> str:
    return f"{x:g}"


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_number(
    v: object,
    lo: float,
    hi: float,
    *,
    unit: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
    sub: tuple[str | int, ...] = (),
) -> float:
    """``v`` as a finite float in the range; refuses bools, strings, huge integers, NaN, inf."""
    u = f" [{unit}]" if unit else ""
    span = f"{'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}{u}"
    if not _is_number(v):
        fail(f"expected a number{u}, got {got(v)}", *sub)
    try:
        x = float(v)  # type: ignore[arg-type]
    except OverflowError:
        fail(f"expected a number in {span}, got {got(v)}", *sub)
    if not math.isfinite(x):
        fail(f"expected a finite number, got {v!r}", *sub)
    below = x <= lo if lo_open else x < lo
    above = x >= hi if hi_open else x > hi
    if below or above:
        fail(f"expected a number in {span}, got {got(v)}", *sub)
    return x


def number(
    lo: float, hi: float, *, unit: str = "", lo_open: bool = False, hi_open: bool = False
) -> PlainValidator:
    """Validator of a float in ``[lo, hi]`` of ``unit`` (``lo_open``, ``hi_open``: open ends)."""

    def check(v: object) -> float:
        return check_number(v, lo, hi, unit=unit, lo_open=lo_open, hi_open=hi_open)

    return PlainValidator(check)


def integer(lo: int, hi: int) -> PlainValidator:
    """Validator of an integer in ``[lo, hi]`` (no bools, no huge integers)."""

    def check(v: object) -> int:
        if not isinstance(v, int) or isinstance(v, bool):
            fail(f"expected an integer, got {got(v)}")
        if not lo <= v <= hi:
            fail(f"expected an integer in [{lo}, {hi}], got {got(v)}")
        return v

    return PlainValidator(check)


def _shape(n: int) -> str:
    return {2: "[lo, hi]", 3: "[x, y, z]", 4: "[w, x, y, z]"}.get(n, f"of {n}")


def check_vector(
    v: object,
    n: int,
    lo: float,
    hi: float,
    *,
    unit: str = "",
    nonzero: bool = False,
    sub: tuple[str | int, ...] = (),
) -> tuple[float, ...]:
    """``v`` as ``n`` floats in ``[lo, hi]`` each (``nonzero``: not the zero vector)."""
    if hasattr(v, "tolist"):
        v = v.tolist()  # numpy arrays given in code
    if not isinstance(v, (list, tuple)) or len(v) != n:
        fail(f"expected an array of {n} numbers {_shape(n)}, got {got(v)}", *sub)
    out = tuple(check_number(x, lo, hi, unit=unit, sub=(*sub, i)) for i, x in enumerate(v))
    if nonzero and math.hypot(*out) < 1e-9:
        fail("expected a non-zero vector", *sub)
    return out


def vector(
    n: int, lo: float, hi: float, *, unit: str = "", nonzero: bool = False
) -> PlainValidator:
    """Validator of ``n`` floats (an array, stored as a tuple), each in ``[lo, hi]``."""

    def check(v: object) -> tuple[float, ...]:
        return check_vector(v, n, lo, hi, unit=unit, nonzero=nonzero)

    return PlainValidator(check)


def _check_ident(v: object) -> str:
    if not isinstance(v, str):
        fail(f"expected a string, got {got(v)}")
    if len(v) > 64 or not IDENT_RE.match(v):
        fail(f"expected an identifier (letters, digits, '_'; at most 64), got {got(v)}")
    return v


def _check_name(v: object) -> str:
    if not isinstance(v, str):
        fail(f"expected a string, got {got(v)}")
    if not v or len(v) > MAX_NAME:
        fail(f"expected a name of 1 to {MAX_NAME} characters, got {got(v)}")
    return v


def _check_text(v: object) -> str:
    if not isinstance(v, str):
        fail(f"expected a string, got {got(v)}")
    if len(v) > MAX_TEXT:
        fail(f"expected at most {MAX_TEXT} characters, got {len(v)}")
    return v


def _check_flag(v: object) -> bool:
    if not isinstance(v, bool):
        fail(f"expected true or false, got {got(v)}")
    return v


Ident = Annotated[str, PlainValidator(_check_ident)]
"""A name defined by the task file (fixture, phase, predicate, group, task)."""
Name = Annotated[str, PlainValidator(_check_name)]
"""A name in the MuJoCo model (site, body, joint, geom, actuator) or a path as written."""
Text = Annotated[str, PlainValidator(_check_text)]
"""Free text shown to people."""
Flag = Annotated[bool, PlainValidator(_check_flag)]
"""``true`` or ``false`` (no 0/1, no strings)."""


def choice(enum: type[StrEnum]) -> PlainValidator:
    """Validator of a string taking one of ``enum``'s values (stored as the enum member)."""
    values = [e.value for e in enum]

    def check(v: object) -> StrEnum:
        if isinstance(v, enum):
            return v
        if not isinstance(v, str) or v not in values:
            hint = suggest(v, values) if isinstance(v, str) else ""
            fail(f"expected one of {choices(values)}, got {got(v)}{hint}")
        return enum(v)

    return PlainValidator(check)


def names(max_items: int) -> WrapValidator:
    """Validator of an array of at most ``max_items`` names (stored as a tuple)."""

    def check(v: Any, handler: Any) -> tuple[str, ...]:
        if not isinstance(v, (list, tuple)):
            fail(f"expected an array of strings, got {got(v)}")
        if len(v) > max_items:
            fail(f"expected at most {max_items} entries, got {len(v)}")
        return tuple(handler(list(v)))

    return WrapValidator(check)


# ---------------------------------------------------------------------------------------------
# Physical ranges of the task files' quantities (docs/task-files.md, "Ranges").
# ---------------------------------------------------------------------------------------------
WORLD = 100.0
"""|coordinate| of a slave (world) position or offset [m]: the work site is a few metres."""
MASTER = 1.0
"""|coordinate| of a master (stylus) position [m]: the device workspace is about 0.2 m."""
MAX_DURATION = 3600.0
"""Longest task, phase or time-out [s] (a composite task: the sum of its steps)."""

Position = Annotated[tuple[float, ...], vector(3, -WORLD, WORLD, unit="m")]
MasterPosition = Annotated[tuple[float, ...], vector(3, -MASTER, MASTER, unit="m")]
Direction = Annotated[tuple[float, ...], vector(3, -1e3, 1e3, nonzero=True)]
Length = Annotated[float, number(0.0, 10.0, unit="m", lo_open=True)]
"""A size on the work site (radius, half extent, segment) [m]."""
Distance = Annotated[float, number(0.0, WORLD, unit="m")]
Angle = Annotated[float, number(-4 * math.pi, 4 * math.pi, unit="rad")]
Duration = Annotated[float, number(0.0, MAX_DURATION, unit="s", lo_open=True)]
