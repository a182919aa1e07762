"""The project's compiled extensions (``_kernel``, ``_fast_step``, ``_rig_loop``,
``_mesh_query``, ``_judge``, ``_splice``): where a built library sits and how it is opened.

They are plain C shared libraries without the CPython API, opened with :mod:`ctypes`; each
loader (:mod:`hapto_sim.hydraulics.kernel`, :mod:`hapto_sim.teleop.fast_step`,
:mod:`hapto_sim.rig.fast_loop`, :func:`hapto_sim.virtual_fixtures.mesh_region.compiled_query`,
:func:`hapto_sim.tasks.predicates.judge_kernels`, :func:`hapto_sim.logs.splice.compiled`) checks
its layout after opening (:func:`load_extension`) and falls back to its reference (Python,
numpy or coal), with the reason, when a library is missing or stale.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
from pathlib import Path


def extension_path(module_file: str, stem: str) -> Path | None:
    """The built ``stem`` library next to ``module_file`` (any of the interpreter's extension
    suffixes), or None."""
    here = Path(module_file).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def open_extension(path: Path | None, stem: str, module_file: str) -> ctypes.CDLL:
    """The library at ``path``; an :class:`OSError` that names the missing file and the fix
    when ``path`` is None."""
    if path is None:
        raise OSError(
            f"no {stem}{importlib.machinery.EXTENSION_SUFFIXES[0]} next to {module_file} "
            "(reinstall with `pip install -e .` and a C compiler)"
        )
    return ctypes.CDLL(str(path))


def load_extension(
    module_file: str, stem: str, layout: str, expected: int | tuple[int, ...]
) -> ctypes.CDLL:
    """The built ``stem`` library next to ``module_file`` (:func:`extension_path`), once its
    ``layout`` function gives ``expected``: an int its C function of no argument returns, or a
    tuple of what it returns for 0, 1, ... (the sizes the Python side was written for).

    Raises:
        OSError: Naming the file and the fix if it is missing or has another layout (a stale
            build).
        AttributeError: If the library has no ``layout`` function.
    """
    path = extension_path(module_file, stem)
    lib = open_extension(path, stem, module_file)
    assert path is not None
    fn = getattr(lib, layout)
    fn.restype = ctypes.c_int
    if isinstance(expected, int):
        fn.argtypes = []
        got: int | tuple[int, ...] = fn()
    else:
        fn.argtypes = [ctypes.c_int]
        got = tuple(fn(i) for i in range(len(expected)))
    if got != expected:
        here = Path(module_file).name
        raise OSError(f"{path.name} has layout {got}, {here} expects {expected}: rebuild it")
    return lib
