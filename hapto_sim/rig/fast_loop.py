"""The compiled closed loop of the bilateral rig (``_rig_loop.c``), the fast path of
:func:`~hapto_sim.rig.experiment.run_rig`.

One ctypes call runs a block of control periods in C: the plant state, F_l, the controller's
law (force mode (5.1), (5.2) with this step's exact ẍ_s from one ``mj_forward``, or the
displacement modes' (5.42)/(5.43) = (5.100)/(5.101)), ``mj_step`` with the compiled hydraulic
callback and the divergence checks, one record row per period. The Python loop in ``run_rig``
stays the reference; the C code repeats its operations in the same order, so both give bitwise
the same run (tests/test_rig_fast_loop.py).

It runs (:func:`why_not` names the first reason it does not) for the three thesis controllers as
built by :func:`~hapto_sim.control.make_controller`, exact measurements (the default
:class:`~hapto_sim.rig.experiment.MeasurementOptions`), no link, the compiled library and the
compiled hydraulic kernel installed, and ``HAPTO_SIM_COMPILED_STEP`` not ``0``.
"""

from __future__ import annotations

import ctypes
import os
import warnings

import numpy as np

from hapto_sim import mujoco_capi, native
from hapto_sim.control.bilateral import (
    BilateralController,
    CombinedController,
    ForceModeController,
    FreeMotionController,
)
from hapto_sim.exceptions import SimulationDiverged
from hapto_sim.hydraulics import callbacks, kernel
from hapto_sim.rig.sim import RigConfig, RigSim

#: Doubles per record row: t, xs, xs_dot, PL, xsp, xm, xm_dot, u, Fm, Fh, Fl.
ROW_WIDTH = 11
_RC_COUNT, _RI_COUNT = 34, 23
_RC_DT, _RC_MODE, _RC_EXACT_ACC, _RC_L, _RC_PS, _RC_K_LAW, _RC_K_ENV = 0, 1, 2, 3, 9, 10, 11
_RC_HAS_CONTACT, _RC_CONTACT_AT, _RC_GUARD = 12, 13, 14
_RI_STEPS, _RI_VALVE, _RI_FM, _RI_FH, _RI_ADR, _RI_NGUARD, _RI_GUARD_ID = 0, 1, 2, 3, 4, 5, 6
_RI_GUARD_ADR, _RI_NWARN, _RI_WARN = 10, 14, 15
#: Return codes of hapto_rig_run.
DONE, DIVERGED, NONFINITE = 0, 2, 3

_lib: ctypes.CDLL | None = None
_fns: ctypes.Array[ctypes.c_void_p] | None = None
_load_error: str | None = None
_loaded = False


def _load() -> ctypes.CDLL | None:
    global _lib, _fns, _load_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    try:
        expected = (_RC_COUNT, _RI_COUNT, ROW_WIDTH)
        lib = native.load_extension(__file__, "_rig_loop", "hapto_rig_layout", expected)
        lib.hapto_rig_run.restype = ctypes.c_int
        lib.hapto_rig_run.argtypes = (
            [ctypes.c_void_p] * 6 + [ctypes.c_int] * 3 + [ctypes.c_void_p] * 3
        )
        fns = mujoco_capi.function_pointers(("mj_step", "mj_forward"))
    except (OSError, AttributeError) as exc:
        _load_error = str(exc)
        warnings.warn(
            f"hapto_sim: compiled rig loop unavailable, using the Python loop ({_load_error})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    _lib, _fns = lib, fns
    return lib


def available() -> bool:
    """Whether the compiled rig loop is loaded (warns once, with the reason, if it cannot be)."""
    return _load() is not None


def why_not(controller: BilateralController, plain_measurement: bool, linked: bool) -> str | None:
    """Why a run cannot use the compiled loop (None: it can). Call with the callbacks
    installed."""
    if os.environ.get("HAPTO_SIM_COMPILED_STEP", "1") == "0":
        return "HAPTO_SIM_COMPILED_STEP=0"
    if linked:
        return "a link is configured"
    if not plain_measurement:
        return "estimated or regressed measurements"
    kind = type(controller)
    if kind not in (ForceModeController, FreeMotionController, CombinedController):
        return f"controller {kind.__name__} is not compiled"
    if kind.control is not BilateralController.control:
        return "the controller overrides control()"
    if not available():
        return f"compiled rig loop unavailable ({_load_error})"
    if not kernel.available() or callbacks.active_backend() != "c":
        return "the compiled hydraulic callback is not installed"
    if not mujoco_capi.shares_callback():
        return "the MuJoCo library seen through ctypes is not the mujoco package's"
    return None


class CompiledRigLoop:
    """The packed configuration of one rig run for ``hapto_rig_run`` (check :func:`why_not`
    first).

    Args:
        controller: The bilateral controller.
        sim: The rig.
        config: Its configuration.
        steps_per_control: Physics steps per control period.
        dt: Control period [s].
        exact_acceleration: The force mode's F_m sees this step's exact ẍ_s.
    """

    def __init__(
        self,
        controller: BilateralController,
        sim: RigSim,
        config: RigConfig,
        steps_per_control: int,
        dt: float,
        exact_acceleration: bool,
    ) -> None:
        self.sim = sim
        c, ic = np.zeros(_RC_COUNT), np.zeros(_RI_COUNT, dtype=np.intc)
        c[_RC_DT] = dt
        if isinstance(controller, ForceModeController):
            c[_RC_MODE] = 1.0
            c[_RC_EXACT_ACC] = exact_acceleration
            laws = [
                controller.gains.k_p,
                controller._c_fh,
                controller._c_fl,
                controller._c_xm,
                controller._c_xs,
                controller._c_acc,
            ]
        else:
            c[_RC_MODE] = 2.0
            g = controller.gains
            laws = [g.K_p1, g.K_p2, g.K_p3, g.K_p4]  # type: ignore[attr-defined]
        c[_RC_L : _RC_L + len(laws)] = laws
        c[_RC_PS] = controller._ps
        c[_RC_K_LAW] = c[_RC_K_ENV] = config.params.env_stiffness
        c[_RC_HAS_CONTACT] = config.contact_at is not None
        c[_RC_CONTACT_AT] = config.contact_at or 0.0
        guard = sim.hydraulics.guard(sim.data)
        if len(guard.bounds) > 4 or len(guard.warning_codes) > 8:
            raise ValueError("the rig's guard watches more than the compiled loop holds")
        for j, (i, a, lo, hi, vmax, pmin, pmax) in enumerate(guard.bounds):
            c[_RC_GUARD + 5 * j : _RC_GUARD + 5 * j + 5] = (lo, hi, vmax, pmin, pmax)
            ic[_RI_GUARD_ID + j] = i
            ic[_RI_GUARD_ADR + j] = a
        ic[_RI_NGUARD] = len(guard.bounds)
        ic[_RI_NWARN] = len(guard.warning_codes)
        ic[_RI_WARN : _RI_WARN + len(guard.warning_codes)] = guard.warning_codes
        ic[_RI_STEPS] = steps_per_control
        ic[_RI_VALVE], ic[_RI_FM], ic[_RI_FH] = sim._valve, sim._fm, sim._fh
        ic[_RI_ADR] = sim._adr
        self._c, self._ic = c, ic
        pending = kernel.pending_flag()
        self._args = (
            c.ctypes.data,
            ic.ctypes.data,
            int(sim.model._address),
            int(sim.data._address),
            _fns,
            0 if pending is None else ctypes.addressof(pending),
        )
        self._done = ctypes.c_int(0)

    def run(self, k0: int, k1: int, fh: np.ndarray, out: np.ndarray) -> int:
        """Periods [k0, k1) of a run of ``len(fh)`` periods, rows into ``out`` (n, ROW_WIDTH);
        F_h(k·dt) per period in ``fh``. Returns the next period to run.

        Raises:
            SimulationDiverged: as the Python loop raises it.
        """
        n = fh.shape[0]
        if not (fh.flags.c_contiguous and out.flags.c_contiguous and out.shape == (n, ROW_WIDTH)):
            raise ValueError("CompiledRigLoop.run needs C-contiguous fh (n,) and out (n, 11)")
        assert _lib is not None
        code = _lib.hapto_rig_run(
            *self._args, k0, k1, n, fh.ctypes.data, out.ctypes.data, ctypes.byref(self._done)
        )
        done = self._done.value
        if code == NONFINITE:
            t, xs, _, pl, _, _, _, u, f_m = out[done, :9].tolist()
            raise SimulationDiverged(
                f"rig state became non-finite at t = {t:.4f} s (xs={xs}, PL={pl}, u={u}, Fm={f_m})"
            )
        if code == DIVERGED:
            sim = self.sim
            sim.hydraulics.check(sim.data)
            sim.hydraulics.guard(sim.data).check()
            raise AssertionError("the compiled rig loop reported a divergence the checks miss")
        return done
