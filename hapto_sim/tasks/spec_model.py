"""The base of the task-file schema: the error, the validation context, the model base class,
points and rotations."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    ValidationInfo,
    model_validator,
)

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.master import as_rotation_matrix
from hapto_sim.tasks.fields import (
    Name,
    Position,
    check_vector,
    fail,
    got,
    suggest,
)

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
ResolveSite = Callable[[str], FloatArray]
Rotation = tuple[Vec3, Vec3, Vec3]


class TaskFileError(InvalidInput):
    """A task file is malformed: names the file, the key path (or line) and what was expected."""

    def __init__(
        self, path: Path | str | None, key: str | None, message: str, *, line: int | None = None
    ) -> None:
        """Create the error.

        Args:
            path: The task file (``None`` if unknown).
            key: Key path inside the file, e.g. ``fixtures[1].tolerance`` (``None`` for the file).
            message: What was expected / what is wrong.
            line: Line number for TOML syntax errors.
        """
        self.path = None if path is None else Path(path)
        self.key = key
        self.line = line
        self.message = message
        parts = [str(self.path) if self.path is not None else "<task>"]
        if key:
            parts.append(key)
        parts.append(message)
        super().__init__(": ".join(parts))


# ---------------------------------------------------------------------------------------------
# Common model machinery
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FileContext:
    """What validating a file needs besides its content (pydantic validation context)."""

    path: Path
    """The task file."""
    models_dir: Path
    """Scene and mesh paths are relative to this directory."""
    roots: tuple[Path, ...] | None = None
    """Resolved directories scene, mesh and step paths must lie in (``None``: anywhere)."""

    def resolve(self, rel: str, what: str, *sub: str | int, base: Path | None = None) -> Path:
        """``rel`` resolved against ``base`` (default: the models directory), confined to
        :attr:`roots` (refused naming ``what``; ``sub``: the key path of the error)."""
        path = ((self.models_dir if base is None else base) / rel).resolve()
        if not self.allows(path):
            allowed = ", ".join(str(r) for r in self.roots or ())
            fail(f"{what} {rel!r} is outside the allowed directories ({allowed})", *sub)
        return path

    def allows(self, path: Path) -> bool:
        """True if the resolved ``path`` lies in one of :attr:`roots` (or there are none)."""
        return self.roots is None or any(path.is_relative_to(r) for r in self.roots)


def file_context(info: ValidationInfo) -> FileContext | None:
    """The :class:`FileContext` of a validation from a file (``None`` in code)."""
    ctx = info.context
    return ctx if isinstance(ctx, FileContext) else None


class SpecModel(BaseModel):
    """Base of the task-file models: frozen, and strict about keys when read from a file.

    A key the model does not know is refused with a suggestion; ``INTERNAL`` fields are set by
    the loader and are not file keys.
    """

    model_config = ConfigDict(
        extra="forbid", frozen=True, arbitrary_types_allowed=True, populate_by_name=True
    )
    INTERNAL: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def file_keys(cls) -> list[str]:
        """The keys a file may use in this table."""
        return [f.alias or name for name, f in cls.model_fields.items() if name not in cls.INTERNAL]

    @classmethod
    def unknown_key(cls, key: str) -> str:
        """The message for an unknown key."""
        return f"unknown key {key!r}{suggest(key, cls.file_keys())}"

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any, info: ValidationInfo) -> Any:
        if file_context(info) is None:
            return data
        if not isinstance(data, dict):
            fail(f"expected a table, got {got(data)}")
        allowed = set(cls.file_keys())
        for k in data:
            if k not in allowed:
                fail(cls.unknown_key(k), k)
        return data


class PointRef(SpecModel):
    """A point in slave (world) coordinates: literal, or a site's position plus an offset."""

    position: Position | None = None
    """Literal position [m]."""
    site: Name | None = None
    """Site name whose position (at the start of the run) is used."""
    offset: Position = (0.0, 0.0, 0.0)
    """Added to the site position [m] (world axes)."""

    def resolve(self, resolve_site: ResolveSite | None = None) -> FloatArray:
        """The point [m]; ``resolve_site(name)`` gives a site's world position."""
        if self.site is None:
            return np.array(self.position, dtype=np.float64)
        if resolve_site is None:
            raise InvalidInput(f"site {self.site!r} needs a resolve_site function")
        base = np.asarray(resolve_site(self.site), dtype=np.float64).reshape(3)
        return base + np.array(self.offset)


IDENTITY: Rotation = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def check_rotation(v: object) -> Rotation:
    """A rotation given as a quaternion [w, x, y, z] or 3×3 rows, as a 3×3 tuple."""
    what = "a quaternion [w, x, y, z] or a 3x3 array of rows"
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, (list, tuple)) and len(v) == 4:
        arr = np.array(check_vector(v, 4, -1e3, 1e3))
    elif (
        isinstance(v, (list, tuple))
        and len(v) == 3
        and all(isinstance(r, (list, tuple)) for r in v)
    ):
        arr = np.array([check_vector(r, 3, -1e3, 1e3, sub=(i,)) for i, r in enumerate(v)])
    else:
        fail(f"expected {what}, got {got(v)}")
    try:
        mat = as_rotation_matrix(arr, "rotation")
    except InvalidParameter as exc:
        fail(f"expected {what}: {str(exc).removeprefix('rotation: ')}")
    return tuple(tuple(float(x) for x in row) for row in mat)  # type: ignore[return-value]
