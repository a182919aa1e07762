"""The Python side of a key frame: the mutable state of a session engine as strict JSON.

MuJoCo's state is only part of a run: the haptic device, the clutched mapping, the IK's warm
start, the NPI integrators, the noise generator, the phase machine and the predicates hold the
rest. :func:`snapshot` walks an engine's objects (their ``__dict__``, lists, tuples, dicts,
numpy arrays and generators) and writes every value as JSON; :func:`restore` writes those values
back into a freshly built engine for the same task and seed, in place where it can (arrays keep
their identity, so aliases stay aliases). Objects of other libraries (MuJoCo's model and data,
Pinocchio, trimesh, coal), functions and classes are taken as configuration and skipped: the
fresh engine already has them. Objects created during the run are rebuilt from their class
(looked up only inside :mod:`hapto_sim`) and their recorded attributes; a class with a
``__setstate__`` (pickle's) is given them through it, so that it can rebuild what it derives
from them (a region's plain-float tuple, which older key frames do not hold).

The encoding is tagged JSON: ``{"$a": dtype, "s": shape, "v": [...]}`` for arrays, ``{"$f":
"nan"}`` for non-finite floats, ``{"$t": [...]}`` tuples, ``{"$o": "module:Class", "v": {...}}``
objects, ``{"$e": "module:Class", "v": value}`` enums, ``{"$rng": state}`` numpy generators,
``{"$skip": 1}`` skipped values; containers and objects carry an ``"id"``, and a second
reference to one is ``{"$ref": id}`` (shared objects stay shared).

:func:`encode` writes a snapshot as strict JSON text (orjson, about ten times the speed of the
``json`` module on this nesting of small dicts). A walk keeps, per attribute path, the plan of
an object's attributes (which the ``skip`` rule leaves out; scalars are written inline) in its
:class:`SnapshotCache`, so the next snapshot of the same engine asks ``skip`` nothing again.
"""

from __future__ import annotations

import enum
import importlib
import json
import math
import types
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np
import orjson

from hapto_sim.exceptions import InvalidInput

#: Largest number of values a snapshot may hold (guards against walking a mesh) [-].
MAX_VALUES = 200_000
_PACKAGE = "hapto_sim."


class EngineStateError(InvalidInput):
    """A snapshot does not fit the engine it is restored into."""


_CLASS_NAMES: dict[type, str] = {}


def _class_name(cls: type) -> str:
    name = _CLASS_NAMES.get(cls)
    if name is None:
        name = _CLASS_NAMES[cls] = f"{cls.__module__}:{cls.__qualname__}"
    return name


def _lookup(name: str) -> type:
    module, _, qual = name.partition(":")
    if not module.startswith(_PACKAGE) and module != "hapto_sim":
        raise EngineStateError(f"engine state names a class outside hapto_sim: {name!r}")
    try:
        obj: Any = importlib.import_module(module)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        raise EngineStateError(f"engine state names an unknown class {name!r}") from None
    if not isinstance(obj, type):
        raise EngineStateError(f"engine state names {name!r}, which is not a class")
    return obj


def _float(x: float) -> Any:
    if math.isfinite(x):
        return x
    return {"$f": "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")}


def _unfloat(v: Any) -> float:
    if isinstance(v, dict):
        return float(v["$f"])
    return float(v)


def _own(obj: object) -> bool:
    mod = type(obj).__module__ or ""
    return mod == "hapto_sim" or mod.startswith(_PACKAGE)


#: Item types a list or tuple is written with as they are (floats through _float), without
#: asking ``skip`` about each item.
_PLAIN = frozenset({float, int, str, type(None)})
#: Attribute value types written inline (as :meth:`_Walker.enc` writes them) by an object's plan.
_INLINE = frozenset({int, bool, str, type(None)})
#: A value left out (shared: encodings are only read).
_SKIP: dict[str, int] = {"$skip": 1}


class _Verbatim(dict):  # type: ignore[type-arg]
    """A JSON object :func:`encode` writes through the ``json`` module (a generator's state:
    its integers exceed the 64 bits orjson takes)."""


class _Encoded(dict):  # type: ignore[type-arg]
    """The encoding of an immutable object with its JSON text, which :func:`encode` writes as
    it is (a cached encoding is written once, not at every key frame)."""

    __slots__ = ("text",)
    text: bytes


def _encoded(out: dict[str, Any]) -> dict[str, Any]:
    """``out`` as an :class:`_Encoded` with its text (as it is if orjson cannot write it)."""
    try:
        text = orjson.dumps(out, option=_ORJSON, default=_verbatim)
    except orjson.JSONEncodeError:
        return out
    enc = _Encoded(out)
    enc.text = text
    return enc


_FROZEN: dict[type, bool] = {}
#: An array dtype's kind and its ``str`` (which numpy builds anew on every access).
_DTYPES: dict[np.dtype[Any], tuple[str, str]] = {}


def _frozen(cls: type) -> bool:
    """A frozen dataclass (its attributes cannot be reassigned)."""
    hit = _FROZEN.get(cls)
    if hit is None:
        params = getattr(cls, "__dataclass_params__", None)
        hit = _FROZEN[cls] = bool(params is not None and params.frozen)
    return hit


def _immutable(v: Any) -> bool:
    """``v`` can never change: a scalar, a string, an enum, or a tuple or frozen dataclass of
    such values (its encoding can be reused as long as the object lives)."""
    if v is None or isinstance(v, (bool, int, float, str, enum.Enum)):
        return True
    if type(v) is tuple:
        return all(_immutable(x) for x in v)
    if _frozen(type(v)) and hasattr(v, "__dict__"):
        return all(_immutable(x) for x in vars(v).values())
    return False


# What the walker makes of a value, by its type (:func:`_kind`).
_SCALAR, _FLOAT, _ARRAY, _ENUM, _GENERIC, _RNG, _SKIPPED = range(7)
_DICT, _SEQUENCE, _OBJECT, _FROZEN_OBJECT = range(7, 11)
_KINDS: dict[type, int] = {}


def _kind(v: Any) -> int:
    """How :meth:`_Walker.enc` writes values of ``type(v)`` (in the order of its tests: an enum
    before a string, a float before a numpy scalar, ...); kept per type."""
    if isinstance(v, enum.Enum):  # before str: a StrEnum is a str too
        kind = _ENUM if _own(v) else _SKIPPED
    elif v is None or isinstance(v, (bool, str, int)):
        kind = _SCALAR
    elif isinstance(v, float):
        kind = _FLOAT
    elif isinstance(v, np.ndarray):
        kind = _ARRAY
    elif isinstance(v, np.generic):
        kind = _GENERIC
    elif isinstance(v, np.random.Generator):
        kind = _RNG
    elif (
        isinstance(v, (types.FunctionType, types.MethodType, types.ModuleType, type, weakref.ref))
        or callable(v)
        and not hasattr(v, "__dict__")
    ):
        kind = _SKIPPED
    elif isinstance(v, dict):
        kind = _DICT
    elif isinstance(v, (list, tuple)):
        foreign = isinstance(v, tuple) and type(v) is not tuple and not _own(v)
        kind = _SKIPPED if foreign else _SEQUENCE
    elif not _own(v) or not hasattr(v, "__dict__"):
        kind = _SKIPPED
    else:
        kind = _FROZEN_OBJECT if _frozen(type(v)) else _OBJECT
    _KINDS[type(v)] = kind
    return kind


class SnapshotCache:
    """Encodings of the immutable objects (frozen dataclasses of scalars, e.g. parameters)
    of one engine's last snapshot, reused by its next (:func:`snapshot`'s ``cache``), and the
    attribute plans of its objects by path; holds only what that snapshot walked, so it does
    not grow."""

    def __init__(self) -> None:
        self.entries: dict[tuple[int, str], tuple[object, Any, int]] = {}
        self.plans: dict[str, tuple[tuple[str, ...], list[tuple[str, str, bool]]]] = {}
        self.items: dict[str, list[tuple[str, bool]]] = {}
        """Per path of a list or tuple: its items' paths and whether ``skip`` leaves them out
        (as long as the sequence it was made for)."""


class _Walker:
    def __init__(self, skip: Callable[[str], bool], cache: SnapshotCache | None = None) -> None:
        self.skip = skip
        self.seen: dict[int, int] = {}  # id(obj) -> reference number
        self.keep: list[object] = []  # keeps the walked objects alive (ids stay unique)
        self.values = 0
        self.cache = cache
        self.fresh: dict[tuple[int, str], tuple[object, Any, int]] = {}
        self.plans = {} if cache is None else cache.plans
        self.fresh_plans: dict[str, tuple[tuple[str, ...], list[tuple[str, str, bool]]]] = {}
        self.items = {} if cache is None else cache.items
        self.fresh_items: dict[str, list[tuple[str, bool]]] = {}
        self.inside_immutable = 0
        """Depth in immutable objects being encoded for the cache: their tuples get no id and
        are not shared by reference (their encoding is reused by later walks, whose ids are
        others), so ids stay unique in every snapshot."""

    def _ref(self, v: object) -> int:
        n = len(self.seen)
        self.seen[id(v)] = n
        self.keep.append(v)
        return n

    def enc(self, v: Any, path: str) -> Any:
        if self.skip(path):
            return {"$skip": 1}
        return self._enc(v, path)

    def _enc(self, v: Any, path: str) -> Any:  # noqa: C901
        """:meth:`enc` of a value whose path ``skip`` keeps."""
        kind = _KINDS.get(type(v))
        if kind is None:
            kind = _kind(v)
        if kind is _ARRAY:
            dtype = v.dtype
            code = _DTYPES.get(dtype)
            if code is None:
                code = _DTYPES[dtype] = (dtype.kind, dtype.str)
            if code[0] not in "biuf":
                return {"$skip": 1}
            self.values += v.size
            if self.values > MAX_VALUES:
                self._count(0, path)
            flat = v.tolist() if v.ndim == 1 else v.ravel().tolist()
            # A sum that is not finite: a value is not (or the sum overflowed; then nothing
            # changes). Cheaper than numpy's test for the small arrays of an engine.
            if code[0] == "f" and not math.isfinite(sum(flat)):
                flat = [_float(x) for x in flat]
            return {"$a": code[1], "s": list(v.shape), "v": flat}
        if kind is _SCALAR:
            return v
        if kind is _FLOAT:
            return _float(v)
        if kind is _SKIPPED:
            return {"$skip": 1}
        if kind is _ENUM:
            return {"$e": _class_name(type(v)), "v": self._enc(v.value, path)}
        if kind is _GENERIC:
            return self._enc(v.item(), path)
        if kind is _RNG:
            return {"$rng": _Verbatim(v.bit_generator.state)}
        if id(v) in self.seen and not self.inside_immutable:
            return {"$ref": self.seen[id(v)]}  # a second reference: the same object again
        if kind is _DICT:
            self._count(len(v), path)
            if not all(isinstance(k, str) for k in v):
                return {"$skip": 1}
            n = self._ref(v)
            return {"$d": {k: self.enc(x, f"{path}.{k}") for k, x in v.items()}, "id": n}
        if kind is _SEQUENCE:
            self._count(len(v), path)
            n = None if self.inside_immutable else self._ref(v)
            if _PLAIN.issuperset(map(type, v)):  # numbers, strings: as enc() writes them
                items = [_float(x) if type(x) is float else x for x in v]
            else:
                plan = self.items.get(path)
                if plan is None or len(plan) != len(v):
                    plan = [(p, self.skip(p)) for i in range(len(v)) for p in (f"{path}[{i}]",)]
                self.fresh_items[path] = plan
                enc = self._enc
                pairs = zip(v, plan, strict=True)
                items = [_SKIP if skipped else enc(x, p) for x, (p, skipped) in pairs]
            if isinstance(v, list):
                out = {"$l": items, "id": n}
            elif type(v) is not tuple:
                out = {"$nt": _class_name(type(v)), "v": items, "id": n}
            else:
                out = {"$t": items, "id": n}
            if n is None:
                del out["id"]
            return out
        if kind is _FROZEN_OBJECT and self.cache is not None:
            # An immutable object is encoded without an id (a second reference to it is
            # encoded again, not as a $ref), so that its encoding can be reused; a frozen
            # object that holds a mutable value is remembered as such (None) and walked.
            key = (id(v), path)
            hit = self.cache.entries.get(key)
            if hit is None or hit[0] is not v:
                out = None
                before = self.values
                if _immutable(v):
                    self.inside_immutable += 1
                    try:
                        out = _encoded({"$o": _class_name(type(v)), "v": self._attrs(v, path)})
                    finally:
                        self.inside_immutable -= 1
                hit = (v, out, self.values - before)
            self.fresh[key] = hit
            if hit[1] is not None:
                self.values += hit[2]
                return hit[1]
        n = self._ref(v)
        return {"$o": _class_name(type(v)), "v": self._attrs(v, path), "id": n}

    def _attrs(self, v: object, path: str) -> dict[str, Any]:
        """An object's attributes, by its plan for ``path`` (which attributes ``skip`` leaves
        out, made once per path and attribute names); ints, bools, strings, None and finite
        floats written inline, as :meth:`enc` would."""
        d = vars(v)
        keys = tuple(d)
        plan = self.plans.get(path)
        if plan is None or plan[0] != keys:
            plan = (keys, [(k, p, self.skip(p)) for k in keys for p in (f"{path}.{k}",)])
        self.fresh_plans[path] = plan
        out: dict[str, Any] = {}
        inline = _INLINE
        for k, p, skipped in plan[1]:
            x = d[k]
            t = type(x)
            if skipped:
                out[k] = _SKIP
            elif t is float:
                out[k] = x if x - x == 0.0 else _float(x)
            elif t in inline:
                out[k] = x
            else:
                out[k] = self._enc(x, p)
        return out

    def _count(self, n: int, path: str) -> None:
        self.values += n
        if self.values > MAX_VALUES:
            raise InvalidInput(
                f"engine state is larger than {MAX_VALUES} values (at {path}); skip that part"
            )


def snapshot(
    root: object,
    *,
    skip: Callable[[str], bool] | None = None,
    cache: SnapshotCache | None = None,
) -> dict[str, Any]:
    """The mutable state of ``root`` (an engine object) as strict-JSON-ready data.

    Args:
        root: The object to walk.
        skip: Called with each attribute path (``"loop.device.position"``); True leaves it out
            (the items of a list or tuple of plain numbers and strings are not asked about).
        cache: The same engine's cache of immutable objects' encodings (an engine snapshots
            every key frame; its parameters do not change): reused where the same object is
            at the same path, then refreshed. The result is equal to the walk without it,
            except that immutable objects carry no ``id``.

    Raises:
        InvalidInput: the state holds more than :data:`MAX_VALUES` values.
    """
    walker = _Walker(skip or (lambda _p: False), cache)
    out = walker.enc(root, "root")
    if "$o" not in out:
        raise InvalidInput(f"cannot snapshot a {type(root).__name__}")
    if cache is not None:
        cache.entries = walker.fresh
        cache.plans = walker.fresh_plans
        cache.items = walker.fresh_items
    return out


def encode(state: Any) -> bytes:
    """The strict JSON text of a :func:`snapshot` (for a session log's key frame).

    The snapshot is strict by construction (non-finite floats are tagged); orjson writes it,
    a generator's state through the ``json`` module, and a value orjson refuses (an integer
    beyond 64 bits) sends the whole through the ``json`` module.

    Raises:
        InvalidInput: ``state`` is not JSON.
    """
    try:
        return orjson.dumps(state, option=_ORJSON, default=_verbatim)
    except orjson.JSONEncodeError:
        pass
    try:
        return json.dumps(state, allow_nan=False, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"engine state is not strict JSON ({exc})") from None


_ORJSON = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_PASSTHROUGH_SUBCLASS


def _verbatim(obj: Any) -> Any:
    """orjson's hook for what it does not write itself: a :class:`_Verbatim` object as the
    ``json`` module's text, other subclasses of builtins as their base (an enum is tagged by
    the walker, so this is a plain value of another kind)."""
    if type(obj) is _Encoded:
        return orjson.Fragment(obj.text)
    if isinstance(obj, _Verbatim):
        return orjson.Fragment(json.dumps(obj, allow_nan=False, separators=(",", ":")))
    for base in (bool, int, float, str):
        if isinstance(obj, base):
            return base(obj)
    if isinstance(obj, dict):
        return dict(obj)
    if isinstance(obj, (list, tuple)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON")


def restore(
    root: object, state: dict[str, Any], *, skip: Callable[[str], bool] | None = None
) -> None:
    """Write a :func:`snapshot` back into ``root``, a fresh engine of the same kind.

    Args:
        root: The fresh engine.
        state: The snapshot.
        skip: Called with each attribute path; True keeps the fresh engine's value there
            (whatever the snapshot holds).

    Raises:
        EngineStateError: the snapshot does not fit ``root`` (other classes, shapes, ...).
    """
    _Restorer(skip or (lambda _p: False)).dec(root, state, "root")


class _Restorer:
    def __init__(self, skip: Callable[[str], bool]) -> None:
        self.memo: dict[int, Any] = {}
        self.skip = skip

    def dec(self, fresh: Any, e: Any, path: str) -> Any:
        if self.skip(path):
            return fresh
        try:
            out = _decode(self, fresh, e, path)
        except EngineStateError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise EngineStateError(f"engine state at {path} does not fit ({exc})") from None
        if isinstance(e, dict) and "id" in e and isinstance(e["id"], int):
            self.memo.setdefault(e["id"], out)
        return out

    def early(self, e: dict[str, Any], obj: object) -> None:
        """Register a container before its contents are decoded (they may refer to it)."""
        if isinstance(e.get("id"), int):
            self.memo[e["id"]] = obj


def _decode(r: _Restorer, fresh: Any, e: Any, path: str) -> Any:  # noqa: C901
    _dec = r.dec
    if e is None or isinstance(e, (bool, str, int, float)):
        return e
    if not isinstance(e, dict):
        raise EngineStateError(f"engine state at {path}: unexpected {type(e).__name__}")
    if "$skip" in e:
        return fresh
    if "$ref" in e:
        if e["$ref"] not in r.memo:
            raise EngineStateError(f"engine state at {path}: dangling reference")
        return r.memo[e["$ref"]]
    if "$f" in e:
        return _unfloat(e)
    if "$e" in e:
        return _lookup(e["$e"])(_dec(None, e["v"], path))
    if "$a" in e:
        dtype = np.dtype(e["$a"])
        flat = [_unfloat(x) for x in e["v"]] if dtype.kind == "f" else e["v"]
        arr = np.array(flat, dtype=dtype).reshape(e["s"])
        if isinstance(fresh, np.ndarray) and fresh.shape == arr.shape and fresh.dtype == dtype:
            if fresh.flags.writeable:
                fresh[...] = arr
                return fresh
        return arr
    if "$rng" in e:
        gen = fresh if isinstance(fresh, np.random.Generator) else np.random.default_rng()
        gen.bit_generator.state = e["$rng"]
        return gen
    if "$l" in e:
        items = e["$l"]
        target: list[Any] = fresh if isinstance(fresh, list) else []
        r.early(e, target)
        old = list(target)
        target[:] = [
            _dec(old[i] if i < len(old) else None, x, f"{path}[{i}]") for i, x in enumerate(items)
        ]
        return target
    if "$t" in e or "$nt" in e:
        items = e.get("$t", e.get("v"))
        old = fresh if isinstance(fresh, tuple) else ()
        new = [
            _dec(old[i] if i < len(old) else None, x, f"{path}[{i}]") for i, x in enumerate(items)
        ]
        if "$t" in e:
            return tuple(new)
        cls = _lookup(e["$nt"])
        return cls(*new)
    if "$d" in e:
        items = e["$d"]
        table: dict[str, Any] = fresh if isinstance(fresh, dict) else {}
        r.early(e, table)
        old_items = dict(table)
        table.clear()
        table.update({k: _dec(old_items.get(k), x, f"{path}.{k}") for k, x in items.items()})
        return table
    if "$o" in e:
        cls = _lookup(e["$o"])
        obj = fresh if type(fresh) is cls else cls.__new__(cls)
        r.early(e, obj)
        setstate = getattr(cls, "__setstate__", None)
        if setstate is not None:  # the class sets its state itself (and what it derives)
            state = dict(vars(obj))
            for k, x in e["v"].items():
                state[k] = _dec(state.get(k), x, f"{path}.{k}")
            setstate(obj, state)
            return obj
        for k, x in e["v"].items():
            current = vars(obj).get(k)
            object.__setattr__(obj, k, _dec(current, x, f"{path}.{k}"))
        return obj
    raise EngineStateError(f"engine state at {path}: unknown tag {sorted(e)[:3]}")
