"""What a browser client may make the server read: files named by key, never by path.

``hapto-sim serve`` builds one :class:`AllowList` per kind of file at start-up (the task
directory and the ``--task`` file; the ``--log-dir``). A client picks an entry by its key (the
dropdown label: a file's name); the server looks the key up in the table it built itself by
listing the allowed directories, and checks again, by resolved path, that the file is a regular
file inside an allowed root (so a symlink planted in the log directory cannot lead outside it).
A key that is not in the table is refused without touching the file system.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

from hapto_sim.exceptions import InvalidInput


class AllowList:
    """Regular files under fixed roots, looked up by key.

    Args:
        roots: Directories whose matching files are allowed (resolved once, here).
        pattern: Glob(s) of the allowed files in each root, e.g. ``"*.toml"``.
        files: Single files allowed as well (e.g. the ``--task`` file).
        what: What the files are, for messages (``"task file"``, ``"session log"``).
        key: A file's key: its ``"stem"`` (``insert_pin``) or its ``"name"`` (``run.hslog``).
        newest_first: Order the keys by modification time, newest first (else by key).
    """

    def __init__(
        self,
        roots: Iterable[str | os.PathLike[str]],
        pattern: str | tuple[str, ...],
        *,
        files: Iterable[str | os.PathLike[str]] = (),
        what: str = "file",
        key: str = "stem",
        newest_first: bool = False,
    ) -> None:
        if key not in ("stem", "name"):
            raise ValueError(f"key must be 'stem' or 'name', got {key!r}")
        self.key = key
        self.roots: tuple[Path, ...] = tuple(Path(r).resolve() for r in roots)
        self.files: tuple[Path, ...] = tuple(Path(f).resolve() for f in files)
        self.patterns: tuple[str, ...] = (pattern,) if isinstance(pattern, str) else pattern
        self.what = what
        self.newest_first = newest_first
        self._table: dict[str, Path] = {}
        self.refresh()

    def refresh(self) -> list[str]:
        """Re-list the roots; returns the keys (the table a lookup uses)."""
        found: list[tuple[float, str, Path]] = []
        for root in self.roots:
            if not root.is_dir():
                continue
            for pattern in self.patterns:
                for p in root.glob(pattern):
                    r = self._confined(p)
                    if r is not None:
                        found.append((self._mtime(r), getattr(p, self.key), r))
        for f in self.files:
            if self._regular(f):
                found.append((self._mtime(f), getattr(f, self.key), f))
        if self.newest_first:
            found.sort(key=lambda e: (-e[0], e[1]))
        else:
            found.sort(key=lambda e: e[1])
        table: dict[str, Path] = {}
        for _, key, path in found:
            table.setdefault(key, path)
        self._table = table
        return list(table)

    @property
    def keys(self) -> list[str]:
        return list(self._table)

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key in self._table

    def resolve(self, key: object) -> Path:
        """The allowed file of ``key``.

        Raises:
            InvalidInput: ``key`` is not one of :attr:`keys`, or its file has since left the
                allow-list (replaced by a symlink outside the roots, or by a non-regular file).
        """
        if isinstance(key, str) and key not in self._table:
            self.refresh()  # a file added since the last listing (a new session log)
        if not isinstance(key, str) or key not in self._table:
            shown = key[:60] if isinstance(key, str) else type(key).__name__
            raise InvalidInput(f"no {self.what} named {shown!r} is offered")
        path = self._table[key]
        again = self._confined(path) if path not in self.files else path
        if again is None or again != path or not self._regular(path):
            raise InvalidInput(f"{self.what} {key!r} is no longer available")
        return path

    def allows(self, path: str | os.PathLike[str]) -> bool:
        """Whether ``path`` resolves to an allowed regular file (under a root, or listed)."""
        r = Path(path).resolve()
        return (r in self.files or self._under_root(r)) and self._regular(r)

    # -- internals ---------------------------------------------------------------------------
    def _under_root(self, resolved: Path) -> bool:
        return any(resolved.is_relative_to(root) for root in self.roots)

    def _confined(self, p: Path) -> Path | None:
        r = p.resolve()
        return r if self._under_root(r) and self._regular(r) else None

    @staticmethod
    def _regular(p: Path) -> bool:
        try:
            return stat.S_ISREG(p.stat().st_mode)
        except OSError:
            return False

    @staticmethod
    def _mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0


def require_allowed(allow: AllowList, path: str | os.PathLike[str]) -> Path:
    """``path`` resolved, if ``allow`` allows it.

    Raises:
        InvalidInput: the path is outside the allow-list.
    """
    if not allow.allows(path):
        raise InvalidInput(f"{allow.what} {Path(path).name!r} is outside what this server serves")
    return Path(path).resolve()
