"""Shared pieces of task files: ``include = ["shared/liveline.toml"]`` merges fragments.

A *fragment* is a TOML file with any of a task file's tables except ``[task]`` (the operator's
mapping, the link groups, the standard failure predicates, a keep-out fixture, ...). A task file
lists fragments in a top-level ``include`` array (paths relative to its own directory, else to
the project's ``tasks/``); they are merged in order, then the task file's own content on top:

* tables (``[mapping]``, ``[groups]``, ``[initial]``, ``[operator]``) merge key by key, the later
  source winning (``[initial] joints`` too);
* arrays of tables (``[[fixtures]]``, ``[[phases]]``, ``[[success]]``, ``[[failure]]``,
  ``[[operator.waypoints]]``) are concatenated, included entries first; an entry whose ``name``
  equals an earlier entry's is merged into that entry instead (its keys win), so a task can
  adjust a shared fixture (``name = "conductor_keepout"``, ``radius = 0.08``).

Fragments do not include other fragments. An error in content that came from a fragment names
the fragment too (``tasks/a.toml: failure[1].min (from tasks/shared/liveline.toml): ...``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hapto_sim.tasks.spec import FileContext, TaskFileError

MAX_INCLUDES = 16
"""Most fragments one task file includes."""
ARRAYS = ("fixtures", "phases", "success", "failure")
TABLES = ("mapping", "groups", "initial", "operator")


class Provenance:
    """Where merged content came from: ``(section, index)`` or ``(table, key)`` → fragment."""

    def __init__(self) -> None:
        self.sources: dict[tuple[str, str | int], Path] = {}

    def note(self, where: tuple[str, str | int], src: Path | None) -> None:
        """``where`` now holds content of ``src`` (``None``: of the task file itself)."""
        if src is None:
            self.sources.pop(where, None)
        else:
            self.sources[where] = src

    def source(self, keys: list[str | int]) -> Path | None:
        """The fragment that gave the content at ``keys`` (``None``: the task file itself)."""
        if len(keys) >= 3 and keys[:2] == ["operator", "waypoints"]:
            return self.sources.get(("operator.waypoints", keys[2]))
        if len(keys) >= 2:
            return self.sources.get((str(keys[0]), keys[1]))
        return None


def _merge_array(
    out: list[Any], entries: list[Any], src: Path | None, section: str, prov: Provenance
) -> None:
    for entry in entries:
        name = entry.get("name") if isinstance(entry, dict) else None
        same = [
            i
            for i, old in enumerate(out)
            if name is not None and isinstance(old, dict) and old.get("name") == name
        ]
        if same:
            out[same[0]] = {**out[same[0]], **entry}
            prov.note((section, same[0]), src)
        else:
            prov.note((section, len(out)), src)
            out.append(entry)


def _merge_table(
    key: str, old: dict[str, Any], new: dict[str, Any], src: Path | None, prov: Provenance
) -> dict[str, Any]:
    table = dict(old)
    for k, v in new.items():
        prev = table.get(k)
        if key == "operator" and k == "waypoints" and isinstance(v, list):
            base = prev if isinstance(prev, list) else []
            for j in range(len(v)):
                prov.note(("operator.waypoints", len(base) + j), src)
            table[k] = [*base, *v]
        elif key == "initial" and k == "joints" and isinstance(v, dict) and isinstance(prev, dict):
            table[k] = {**prev, **v}
        else:
            table[k] = v
            prov.note((key, k), src)
    return table


def _merge(doc: dict[str, Any], part: dict[str, Any], src: Path | None, prov: Provenance) -> None:
    for key, value in part.items():
        old = doc.get(key)
        if key in ARRAYS and isinstance(value, list):
            target = old if isinstance(old, list) else []
            _merge_array(target, value, src, key, prov)
            doc[key] = target
        elif key in TABLES and isinstance(value, dict):
            doc[key] = _merge_table(key, old if isinstance(old, dict) else {}, value, src, prov)
        else:
            doc[key] = value


def apply_includes(
    ctx: FileContext,
    data: dict[str, Any],
    read: Callable[[Path], dict[str, Any]],
    search: Sequence[Path] = (),
) -> tuple[dict[str, Any], Provenance]:
    """``data`` with its ``include`` fragments merged in (see the module docstring).

    Args:
        ctx: The task file's context (its path and the allowed roots).
        data: The task file's parsed TOML.
        read: Reads and parses a fragment (bounded like a task file).
        search: Directories tried after the task file's own (the project's ``tasks/``, so that
            a copy of a task file elsewhere, e.g. a session log's, still finds its fragments).

    Raises:
        TaskFileError: On a bad ``include`` value, a missing or confined-out fragment, or a
            fragment with a ``[task]`` table or an ``include`` of its own.
    """
    prov = Provenance()
    if "include" not in data:
        return data, prov
    raw = data["include"]
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(x, str) and x for x in raw):
        raise TaskFileError(ctx.path, "include", "expected an array of fragment file names")
    if len(raw) > MAX_INCLUDES:
        raise TaskFileError(ctx.path, "include", f"expected at most {MAX_INCLUDES} fragments")
    if isinstance(data.get("task"), dict) and "steps" in data["task"]:
        raise TaskFileError(ctx.path, "include", "a composite task cannot include fragments")
    doc: dict[str, Any] = {}
    for i, name in enumerate(raw):
        key = f"include[{i}]"
        found = [(d / name).resolve() for d in (ctx.path.parent, *search)]
        path = next((p for p in found if p.is_file()), found[0])
        if not ctx.allows(path):
            raise TaskFileError(
                ctx.path, key, f"fragment {name!r} is outside the allowed directories"
            )
        if not path.is_file():
            raise TaskFileError(ctx.path, key, f"expected a fragment file, {name!r} not found")
        part = read(path)
        for bad in ("task", "include"):
            if bad in part:
                raise TaskFileError(path, bad, f"a fragment cannot have {bad!r} (it is included)")
        _merge(doc, part, path, prov)
    own = {k: v for k, v in data.items() if k != "include"}
    _merge(doc, own, None, prov)
    return doc, prov
