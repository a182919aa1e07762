"""MuJoCo's C API through ctypes, for the compiled fast paths (``teleop/_fast_step.c``,
``rig/_rig_loop.c``): they call ``mj_step`` and friends through pointers handed over from here,
so they need no link against libmujoco.

The pointers come from the shared library the ``mujoco`` package has loaded (the same file, so
the same instance: one ``mjcb_act_dyn``, the hydraulic kernel's callback installed through the
package); :func:`shares_callback` checks that once.
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Sequence
from pathlib import Path

import mujoco

from hapto_sim.hydraulics import kernel

_lib: ctypes.CDLL | None = None
_same: bool | None = None


def library() -> ctypes.CDLL:
    """The MuJoCo shared library the ``mujoco`` package has loaded.

    Raises:
        OSError: it is not where the package keeps it.
    """
    global _lib
    if _lib is None:
        folder = Path(mujoco.__file__).resolve().parent
        patterns = {"win32": "mujoco*.dll", "darwin": "libmujoco*.dylib"}
        found = sorted(folder.glob(patterns.get(sys.platform, "libmujoco.so*")))
        if not found:
            raise OSError(f"no MuJoCo shared library in {folder}")
        _lib = ctypes.CDLL(str(found[0]))
    return _lib


def function_pointers(names: Sequence[str]) -> ctypes.Array[ctypes.c_void_p]:
    """The addresses of MuJoCo's C functions ``names``, as a ``void*`` array.

    Raises:
        OSError: the library or one of the functions is missing.
    """
    lib = library()
    pointers = [ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in names]
    if not all(pointers):
        raise OSError(f"{list(names)} not all found in the MuJoCo library")
    return (ctypes.c_void_p * len(names))(*pointers)


def shares_callback() -> bool:
    """Whether the library reached through ctypes is the one the ``mujoco`` package uses (its
    ``mjcb_act_dyn`` is the kernel callback installed through the package). Checked once, while
    the compiled callback is installed."""
    global _same
    if _same is None:
        try:
            installed = ctypes.c_void_p.in_dll(library(), "mjcb_act_dyn").value
            ours = ctypes.cast(kernel.callback_pointer(), ctypes.c_void_p).value  # type: ignore[arg-type]
            _same = installed is not None and installed == ours
        except (OSError, ValueError, RuntimeError):
            _same = False
    return _same
