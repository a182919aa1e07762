"""Reading task files: the input boundary between a file and a :class:`TaskSpec`.

A task file is read with bounded work before anything trusts it: a regular file only (no FIFO,
device such as ``/dev/zero``, or directory), at most :data:`MAX_TASK_BYTES`, UTF-8 text without
NUL bytes, valid TOML nested at most :data:`MAX_DEPTH` deep. Its content is then validated by
the pydantic schema of :mod:`hapto_sim.tasks.spec`; the first problem becomes one
:class:`TaskFileError` line naming the file, the key path and what was expected.

Composite tasks load each distinct step file once (a step named twice shares one spec), refuse
cycles, and expand to at most :data:`~hapto_sim.tasks.spec.MAX_STEPS` steps. With ``roots``
(the server's allow-list), scene, mesh, step and included paths must lie in those directories.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

from pydantic import ValidationError

from hapto_sim.exceptions import InvalidInput
from hapto_sim.paths import MODELS_DIR, TASKS_DIR
from hapto_sim.tasks.fields import got, suggest
from hapto_sim.tasks.includes import Provenance, apply_includes
from hapto_sim.tasks.spec import (
    FAILURE_KINDS,
    FIXTURE_KINDS,
    FORBIDDEN_KINDS,
    GUIDANCE_KINDS,
    MAX_STEPS,
    SUCCESS_KINDS,
    FileContext,
    FixtureType,
    TaskFile,
    TaskFileError,
    TaskSpec,
)
from hapto_sim.validation import nesting_depth, read_file_bytes

MAX_TASK_BYTES = 1024 * 1024
"""Largest task file read [bytes] (the shipped ones are below 20 kB)."""
MAX_DEPTH = 16
"""Deepest nesting of tables and arrays in a task file."""


# ---------------------------------------------------------------------------------------------
# Bytes → TOML
# ---------------------------------------------------------------------------------------------
def read_text(path: Path, *, what: str = "task file", limit: int = MAX_TASK_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``limit`` bytes.

    Raises:
        TaskFileError: If it cannot be read, is not a regular file (FIFO, device, directory: it
            is not opened for reading then), is too large, is not UTF-8 or holds NUL bytes.
    """
    try:
        raw = read_file_bytes(path, max_bytes=limit, what=what)
    except InvalidInput as exc:
        raise TaskFileError(path, None, str(exc).removeprefix(f"{path}: ")) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        where = f"byte 0x{raw[exc.start]:02x} at {exc.start}"
        raise TaskFileError(path, None, f"expected UTF-8 text, got {where}") from exc
    nul = text.find("\x00")
    if nul >= 0:
        raise TaskFileError(path, None, f"expected text, got a NUL byte at offset {nul} (binary)")
    return text


def parse_toml(path: Path, text: str) -> dict[str, Any]:
    """The TOML document ``text`` of ``path``.

    Raises:
        TaskFileError: On a syntax error (naming its line and column), a nesting deeper than
            :data:`MAX_DEPTH`, or an integer too long to convert.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        if m:
            reason = msg[: m.start()].strip()
            line, col = int(m.group(1)), int(m.group(2))
            raise TaskFileError(
                path, None, f"line {line}, column {col}: invalid TOML: {reason}", line=line
            ) from exc
        raise TaskFileError(path, None, f"invalid TOML: {msg}") from exc
    except RecursionError as exc:
        raise TaskFileError(
            path, None, f"invalid TOML: nested deeper than {MAX_DEPTH} levels"
        ) from exc
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise TaskFileError(path, None, f"invalid TOML: {str(exc).split(';')[0]}") from exc
    if nesting_depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise TaskFileError(path, None, f"tables and arrays nested deeper than {MAX_DEPTH} levels")
    return data


# ---------------------------------------------------------------------------------------------
# pydantic's errors → one line
# ---------------------------------------------------------------------------------------------
_UNION_LEVELS = {"fixtures": 2, "success": 1, "failure": 1}
_TAGS = frozenset(
    {t.value for t in FixtureType}
    | {k.value for k in FIXTURE_KINDS}
    | set(SUCCESS_KINDS)
    | set(FAILURE_KINDS)
)


def _key_path(keys: Sequence[str | int]) -> str:
    out = ""
    for k in keys:
        if isinstance(k, int):
            out += f"[{k}]"
        else:
            out += f".{k}" if out else str(k)
    return out


def _strip_tags(loc: Sequence[str | int]) -> tuple[list[str | int], list[str]]:
    """The key path without the union tags pydantic inserts, and the tags removed."""
    keys: list[str | int] = []
    tags: list[str] = []
    i = 0
    while i < len(loc):
        keys.append(loc[i])
        levels = _UNION_LEVELS.get(str(loc[i])) if i == 0 else None
        if levels and i + 1 < len(loc) and isinstance(loc[i + 1], int):
            keys.append(loc[i + 1])
            i += 2
            while levels and i < len(loc) and loc[i] in _TAGS:
                tags.append(str(loc[i]))
                levels -= 1
                i += 1
            continue
        i += 1
    return keys, tags


def _tag_options(section: str, discriminator: str, tags: list[str]) -> list[str]:
    if section == "fixtures" and discriminator == "type":
        return [t.value for t in FixtureType]
    if section == "fixtures":
        kinds = GUIDANCE_KINDS if tags and tags[0] == "guidance" else FORBIDDEN_KINDS
        return [k.value for k in FIXTURE_KINDS if k in kinds]
    return list(SUCCESS_KINDS if section == "success" else FAILURE_KINDS)


def task_file_error(
    path: Path, exc: ValidationError, provenance: Provenance | None = None
) -> TaskFileError:
    """The first error of a validation as one :class:`TaskFileError` line (naming the fragment
    the content came from, if it was included)."""
    err = exc.errors(include_url=False)[0]
    keys, tags = _strip_tags(err["loc"])
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    section = str(keys[0]) if keys else ""
    if kind == "task_file":
        keys.extend(ctx.get("sub", ()))
        message = str(ctx["message"])
    elif kind == "missing":
        name = str(keys[-1]) if keys else "?"
        message = (
            "missing required table [task]"
            if keys == ["task"]
            else f"missing required key {name!r}"
        )
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        disc = str(ctx.get("discriminator", "'kind'")).strip("'")
        options = _tag_options(section, disc, tags)
        keys.append(disc)
        shown = ", ".join(repr(o) for o in options)
        if kind == "union_tag_not_found":
            message = f"missing required key {disc!r} (one of {shown})"
        else:
            tag = ctx.get("tag")
            message = f"expected one of {shown}, got {got(tag)}{suggest(str(tag), options)}"
            other = FAILURE_KINDS if section == "success" else SUCCESS_KINDS
            if section in ("success", "failure") and tag in other:
                role = "failure" if section == "success" else "success"
                message = (
                    f"expected one of {shown}, got {tag!r} (a {role} kind: put it under [[{role}]])"
                )
            elif (
                section == "fixtures" and disc == "kind" and tag in {k.value for k in FIXTURE_KINDS}
            ):
                message += f" (a {'forbidden' if tags[:1] == ['guidance'] else 'guidance'} kind)"
    elif kind in ("model_attributes_type", "model_type", "dict_type"):
        message = f"expected a table, got {got(value)}"
    elif kind in ("tuple_type", "list_type"):
        message = f"expected an array, got {got(value)}"
    elif kind == "too_short":
        message = f"expected at least {ctx.get('min_length')} entries, got {got(value)}"
    elif kind == "too_long":
        message = (
            f"expected at most {ctx.get('max_length')} entries, got {ctx.get('actual_length')}"
        )
    elif kind == "string_type":
        message = f"expected a string, got {got(value)}"
    else:
        message = str(err["msg"]).replace("\n", " ")
    key = _key_path(keys) or None
    src = None if provenance is None else provenance.source(keys)
    if src is not None:
        key = f"{key} (from {src})"
    return TaskFileError(path, key, message)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------
def load_task(
    path: Path | str,
    *,
    models_dir: Path | str | None = None,
    roots: Iterable[Path | str] | None = None,
) -> TaskSpec:
    """Load and validate one task file.

    Args:
        path: The ``.toml`` task file.
        models_dir: Directory scene and mesh paths are relative to (default ``models/``).
        roots: Confinement (for a server): directories the scene, mesh files, included files
            and composite steps must lie in, compared by resolved path. ``None``: anywhere.
            The task file itself must lie in one of them too.

    Returns:
        The frozen :class:`TaskSpec`.

    Raises:
        TaskFileError: On any malformed content, naming file, key and what was expected.
    """
    models = Path(models_dir) if models_dir is not None else MODELS_DIR
    allowed = None if roots is None else tuple(Path(r).resolve() for r in roots)
    path = Path(path)
    if allowed is not None and not any(path.resolve().is_relative_to(r) for r in allowed):
        raise TaskFileError(path, None, "task file outside the allowed directories")
    return _Loader(models, allowed).load(path, ())


class _Loader:
    """One :func:`load_task` call: each distinct file is loaded once."""

    def __init__(self, models_dir: Path, roots: tuple[Path, ...] | None) -> None:
        self.models_dir = models_dir
        self.roots = roots
        self.done: dict[Path, TaskSpec] = {}

    def load(self, path: Path, stack: tuple[Path, ...]) -> TaskSpec:
        key = path.resolve()
        if key in self.done:
            return self.done[key]
        ctx = FileContext(path, self.models_dir, self.roots)
        data, provenance = apply_includes(
            ctx, parse_toml(path, read_text(path)), _fragment, (TASKS_DIR,)
        )
        try:
            doc = TaskFile.model_validate(data, context=ctx)
        except ValidationError as exc:
            raise task_file_error(path, exc, provenance) from None
        spec = self._composite(ctx, doc, (*stack, key)) if doc.task.steps else _simple(path, doc)
        self.done[key] = spec
        return spec

    def _composite(self, ctx: FileContext, doc: TaskFile, stack: tuple[Path, ...]) -> TaskSpec:
        t = doc.task
        steps: list[TaskSpec] = []
        for i, s in enumerate(t.steps or ()):
            where = f"task.steps[{i}]"
            p = (ctx.path.parent / (s if s.endswith(".toml") else s + ".toml")).resolve()
            if p in stack:
                raise TaskFileError(ctx.path, where, f"step {s!r} includes itself (cycle)")
            if not ctx.allows(p):
                raise TaskFileError(
                    ctx.path, where, f"step {s!r} is outside the allowed directories"
                )
            if not p.is_file():
                raise TaskFileError(
                    ctx.path, where, f"expected a task file or name, {s!r} not found"
                )
            step = self.load(p, stack)
            steps.extend(step.steps if step.is_composite else (step,))
            if len(steps) > MAX_STEPS:
                raise TaskFileError(
                    ctx.path, where, f"the composite task expands to more than {MAX_STEPS} steps"
                )
        # Steps may use different scenes (a different tool head on the stick, as linemen swap
        # heads between sub-tasks); the runner carries the live-line hardware's state across.
        scene_name, scene = steps[0].scene_name, steps[0].scene
        if t.scene is not None and t.scene_path is not None:
            scene_name, scene = t.scene, t.scene_path
        return TaskSpec(
            path=ctx.path,
            name=t.name,
            title=t.title if t.title is not None else t.name,
            description=t.description,
            scene=scene,
            scene_name=scene_name,
            tool=None,
            timeout=t.timeout if t.timeout is not None else sum(s.timeout for s in steps),
            control_rate=t.control_rate,
            seed=t.seed,
            steps=tuple(steps),
            score=doc.score,
            link=None if doc.link is None else doc.link.params(),
        )


def _fragment(path: Path) -> dict[str, Any]:
    return parse_toml(path, read_text(path, what="fragment file"))


def _simple(path: Path, doc: TaskFile) -> TaskSpec:
    t = doc.task
    return TaskSpec(
        path=path,
        name=t.name,
        title=t.title if t.title is not None else t.name,
        description=t.description,
        scene=t.scene_path if t.scene_path is not None else Path(str(t.scene)),
        scene_name=str(t.scene),
        tool=t.tool,
        timeout=float(t.timeout),  # type: ignore[arg-type]
        control_rate=t.control_rate,
        seed=t.seed,
        mapping=doc.mapping,
        groups=MappingProxyType(dict(doc.groups)),
        fixtures=tuple(doc.fixtures),
        phases=tuple(doc.phases),
        success=tuple(doc.success),
        failure=tuple(doc.failure),
        operator=doc.operator,
        initial_joints=MappingProxyType(dict(doc.initial)),
        score=doc.score,
        link=None if doc.link is None else doc.link.params(),
        bilateral=doc.bilateral,
    )


def load_tasks(
    paths_or_dirs: Path | str | Iterable[Path | str],
    *,
    models_dir: Path | str | None = None,
    roots: Iterable[Path | str] | None = None,
) -> list[TaskSpec]:
    """Load several task files; a directory means every ``*.toml`` in it, sorted by name.

    Raises:
        TaskFileError: On the first malformed file, a missing path or duplicate task names.
    """
    items = [paths_or_dirs] if isinstance(paths_or_dirs, (str, Path)) else list(paths_or_dirs)
    files: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            files.extend(sorted(p.glob("*.toml")))
        elif p.exists():
            files.append(p)  # read_text refuses what is not a regular file
        else:
            raise TaskFileError(p, None, "no such task file or directory")
    roots_list = None if roots is None else list(roots)
    tasks = [load_task(f, models_dir=models_dir, roots=roots_list) for f in files]
    seen: dict[str, Path] = {}
    for task in tasks:
        if task.name in seen:
            raise TaskFileError(
                task.path,
                "task.name",
                f"duplicate task name {task.name!r} (also in {seen[task.name]})",
            )
        seen[task.name] = task.path
    return tasks
