"""Checks at the input boundaries: numbers in their physical range, input files that are regular
and bounded, output paths that can be written.

Every check raises :class:`~hapto_sim.exceptions.InvalidInput` with one line naming the input,
the value and what was expected, so that the CLI (and the server) report it without a traceback.
The CLI options, the session-log readers and the server's start-up use these; a new boundary
should too (docs/security.md lists the limits).
"""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
import zlib
from collections.abc import Iterable
from pathlib import Path

from hapto_sim.exceptions import InvalidInput

#: Largest input file read into memory whole (task files, scene includes) [bytes]. Session logs
#: have their own, larger limit (:data:`hapto_sim.session_log.MAX_LOG_BYTES`).
MAX_INPUT_BYTES: int = 16 * 1024 * 1024


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def check_number(
    name: str,
    value: object,
    lo: float,
    hi: float,
    unit: str = "",
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a finite float in [lo, hi] (an open end with ``lo_open``/``hi_open``).

    Args:
        name: What the value is, as the user wrote it (``"--duration"``, ``"meta.seed"``).
        value: The value to check (int, float or a numeric string).
        lo: Lower bound (may be ``-inf``).
        hi: Upper bound (may be ``inf``).
        unit: Unit shown in the message, e.g. ``"s"``, ``"N/m"``.

    Raises:
        InvalidInput: not a number, NaN or infinite, or outside the range.
    """
    if isinstance(value, bool):
        raise InvalidInput(f"{name} must be a number, got {value!r}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise InvalidInput(f"{name} must be a number, got {value!r}") from None
    below = x <= lo if lo_open else x < lo
    above = x >= hi if hi_open else x > hi
    if not math.isfinite(x) or below or above:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise InvalidInput(
            f"{name} must be a finite number in {left}{lo:g}, {hi:g}{right}{_unit(unit)}, "
            f"got {value!r}"
        )
    return x


def check_int(name: str, value: object, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi] (bools and non-integral floats are refused).

    Raises:
        InvalidInput: not an integer, or outside the range.
    """
    if isinstance(value, bool):
        raise InvalidInput(f"{name} must be an integer, got {value!r}")
    if isinstance(value, float):
        if not (math.isfinite(value) and value.is_integer()):
            raise InvalidInput(f"{name} must be an integer, got {value!r}")
        value = int(value)
    if isinstance(value, str):
        try:
            value = int(value.strip()) if len(value) <= 40 else None
        except ValueError:
            value = None
    if not isinstance(value, int) or not lo <= value <= hi:
        raise InvalidInput(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def regular_file(path: str | os.PathLike[str], what: str = "file") -> Path:
    """``path`` if it names an existing regular file (following symlinks).

    FIFOs, devices (``/dev/zero``), sockets and directories are refused without opening them,
    so nothing blocks or reads forever.

    Raises:
        InvalidInput: missing, not a regular file, or not accessible.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InvalidInput(f"{p}: {what} not found") from None
    except OSError as exc:
        raise InvalidInput(f"{p}: cannot read the {what} ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InvalidInput(f"{p}: is a directory, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise InvalidInput(f"{p}: not a regular file (a FIFO, device or socket), not a {what}")
    return p


def read_file_bytes(
    path: str | os.PathLike[str], *, max_bytes: int = MAX_INPUT_BYTES, what: str = "file"
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``.

    The file is opened non-blocking and checked with ``fstat`` on the open descriptor, so a
    FIFO or device swapped in after a check is still refused, and nothing larger than the limit
    is allocated.

    Raises:
        InvalidInput: missing, not a regular file, larger than ``max_bytes``, or unreadable.
    """
    p = regular_file(path, what)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InvalidInput(f"{p}: cannot open the {what} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InvalidInput(f"{p}: not a regular file, not a {what}")
        if st.st_size > max_bytes:
            raise InvalidInput(
                f"{p}: {st.st_size} bytes is larger than the {max_bytes}-byte limit of a {what}"
            )
        with os.fdopen(fd, "rb", closefd=True) as f:
            fd = -1
            data = f.read(min(st.st_size, max_bytes) + 1)  # allocates what the file holds
    except OSError as exc:
        raise InvalidInput(f"{p}: cannot read the {what} ({exc.strerror or exc})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > max_bytes or len(data) > st.st_size:
        raise InvalidInput(f"{p}: the {what} grew while being read; try again")
    return data


def output_file(
    path: str | os.PathLike[str], suffixes: Iterable[str], what: str = "output file"
) -> Path:
    """``path`` if a file of one of ``suffixes`` (e.g. ``(".png", ".pdf")``) can be written there.

    The suffix must be given explicitly (nothing is appended behind the user's back), an
    existing target must be a regular file, and its directory must exist and accept a new file.

    Raises:
        InvalidInput: unknown or missing suffix, a non-regular target (``/dev/full``), or a
            directory that does not exist or cannot be written.
    """
    p = Path(path)
    allowed = tuple(s.lower() for s in suffixes)
    if p.suffix.lower() not in allowed:
        raise InvalidInput(
            f"{p}: unknown extension {p.suffix or '(none)'!r} for the {what} "
            f"(expected {', '.join(allowed)})"
        )
    try:
        st = p.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InvalidInput(f"{p}: cannot write the {what} ({exc.strerror or exc})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InvalidInput(f"{p}: not a regular file; cannot write the {what} there")
    writable_dir(p.parent if str(p.parent) else Path("."), f"directory of the {what}", create=False)
    return p


def writable_dir(
    path: str | os.PathLike[str], what: str = "directory", *, create: bool = True
) -> Path:
    """``path`` as a directory a file can be created in (made, with parents, if ``create``).

    Writability is probed by creating and removing a temporary file, which is right for every
    user (root bypasses permission bits), read-only mounts and full quotas alike.

    Raises:
        InvalidInput: not a directory, cannot be created, or a file cannot be created in it.
    """
    p = Path(path)
    try:
        if create:
            p.mkdir(parents=True, exist_ok=True)
        if not p.is_dir():
            raise InvalidInput(f"{p}: the {what} does not exist or is not a directory")
        with tempfile.TemporaryFile(dir=p, prefix=".hapto_sim_probe_"):
            pass
    except InvalidInput:
        raise
    except OSError as exc:
        raise InvalidInput(f"{p}: the {what} is not writable ({exc.strerror or exc})") from None
    return p


def write_error(path: str | os.PathLike[str], what: str, exc: OSError) -> InvalidInput:
    """The one-line error for an output that failed while being written (disk full, ...)."""
    return InvalidInput(f"{path}: cannot write the {what} ({exc.strerror or exc})")


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not strict JSON")


#: Deepest nesting accepted in a JSON document read from a file [levels].
MAX_JSON_DEPTH: int = 64


def nesting_depth(obj: object, limit: int) -> int:
    """Nesting depth of parsed JSON or TOML (dicts and lists), stopping once it exceeds
    ``limit`` (iterative: no recursion on hostile input)."""
    depth, level = 0, [obj]
    while level:
        depth += 1
        if depth > limit:
            return depth
        nxt: list[object] = []
        for v in level:
            if isinstance(v, dict):
                nxt.extend(v.values())
            elif isinstance(v, list):
                nxt.extend(v)
        level = nxt
    return depth - 1


def loads_strict_json(data: bytes | bytearray | memoryview, what: str) -> object:
    """Parse UTF-8 strict JSON (no NaN or Infinity) nested at most :data:`MAX_JSON_DEPTH` deep.

    Raises:
        InvalidInput: not UTF-8, not JSON, a non-finite constant, or nested too deep.
    """
    try:
        obj = json.loads(bytes(data).decode("utf-8"), parse_constant=_refuse_constant)
    except RecursionError:
        raise InvalidInput(f"{what} is nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise InvalidInput(f"{what} is not valid strict JSON ({exc})") from None
    if nesting_depth(obj, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
        raise InvalidInput(f"{what} is nested deeper than {MAX_JSON_DEPTH} levels")
    return obj


def bounded_decompress(payload: bytes | memoryview, max_bytes: int, what: str) -> bytes:
    """zlib-decompress ``payload`` without ever producing more than ``max_bytes`` (a crafted
    record cannot make the reader allocate more than that).

    Raises:
        InvalidInput: bad zlib data, or more than ``max_bytes`` once decompressed.
    """
    d = zlib.decompressobj()
    try:
        out = d.decompress(payload, max_bytes)
        if d.unconsumed_tail:
            raise InvalidInput(f"{what} decompresses to more than {max_bytes} bytes")
        out += d.flush(max_bytes - len(out) + 1)
    except zlib.error as exc:
        raise InvalidInput(f"{what}: bad zlib payload ({exc})") from None
    if len(out) > max_bytes:
        raise InvalidInput(f"{what} decompresses to more than {max_bytes} bytes")
    return out


#: Longest wait for resolving a ``--host`` name [s].
RESOLVE_TIMEOUT: float = 5.0


def check_bindable(host: str, port: int, *, timeout: float = RESOLVE_TIMEOUT) -> None:
    """Fail fast unless a TCP server can listen on ``host``:``port`` on this machine.

    The name is resolved in a helper thread given ``timeout`` seconds, then every address it
    resolves to is bound (and released) at once, so an address this machine does not have, a
    port in use or a name that does not resolve is refused before a server starts.

    Raises:
        InvalidInput: the port is out of range, the name does not resolve in time, or no
            resolved address can be bound.
    """
    import concurrent.futures
    import socket

    check_int("--port", port, 0, 65535)
    if not isinstance(host, str) or not host or len(host) > 253:
        raise InvalidInput(f"--host must be an interface address or name, got {host!r}")
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    try:
        future = pool.submit(socket.getaddrinfo, host, port, 0, socket.SOCK_STREAM)
        infos = future.result(timeout=timeout)
    except concurrent.futures.TimeoutError:
        raise InvalidInput(f"--host {host}: name did not resolve within {timeout:g} s") from None
    except (OSError, UnicodeError) as exc:
        raise InvalidInput(f"--host {host}: cannot resolve ({exc})") from None
    finally:
        pool.shutdown(wait=False)
    errors = []
    for family, type_, proto, _, addr in infos:
        try:
            with socket.socket(family, type_, proto) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(addr)
            return
        except OSError as exc:
            errors.append(f"{addr[0]}: {exc.strerror or exc}")
    raise InvalidInput(f"cannot listen on {host}:{port} ({'; '.join(errors) or 'no address'})")
