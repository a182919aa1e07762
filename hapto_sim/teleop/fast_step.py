"""The compiled whole-step fast path of :class:`~hapto_sim.teleop.TeleopLoop` (``_fast_step.c``).

One ctypes call runs many control periods of the loop in C: the haptic device (3.1), the
impedance fixtures with their broad phase (Fig. 4.2), the workspace mapping, the command speed
limit, the closed-form IK (Section 3.1), the six NPI controllers, ``mj_step`` through MuJoCo's C
API (with the compiled hydraulic callback) and the divergence checks, writing one record row per
period into a preallocated ``(n, RECORD_WIDTH)`` array (:data:`RECORD_COLUMNS`). The Python step
stays the reference: the C code repeats its operations in the same order, and
tests/test_fast_step.py checks that both give bitwise the same records and states, step by
step, on real tasks.

**When it runs** (:meth:`FastStep.why_not` names the first reason it does not):

* the compiled library is built and loads, and the hydraulic callbacks in MuJoCo are the
  compiled kernel's (``callbacks.active_backend() == "c"``);
* every active fixture is an *impedance* :class:`~hapto_sim.virtual_fixtures.GuidanceFixture` on a
  line, circle or polyline, or an impedance
  :class:`~hapto_sim.virtual_fixtures.ForbiddenRegionFixture` on a sphere, capsule or box
  (admittance and projection fixtures, mesh regions and other shapes run in Python);
* no link (``TeleopConfig.link``, the ``link`` mode), no bilateral force feedback
  (:meth:`~hapto_sim.teleop.TeleopLoop.enable_bilateral`), no sensor noise;
* the closed-form IK is on.

The payload gain schedule (:mod:`hapto_sim.control.gain_schedule`, ``TeleopConfig.gain_schedule``)
runs in C too, inside the block: every ``period_steps`` periods the payload estimate and the
NPI gains are updated as :meth:`PayloadGainSchedule.observe` does, and its state (and its
estimator's friction model) is handed over to the Python objects when the call returns.

Otherwise the loop runs its Python step, unchanged. Within a call, a period that needs what C
does not do (a rising stylus-button edge, the clutch pressed or released, a target the closed
form declines so that Newton must run, a non-finite input) ends the call before that period
changes any state, and Python runs it; the loop then calls C again.

**Between calls** C keeps the loop's state (:attr:`FastStep.state`): after a call the state is
handed over to the Python objects (new objects each time), and before the next it is loaded
into C again only if one of those objects is no longer the one handed over
(:meth:`FastStep._current`: a Python period, an assignment from outside, a restore). The
verdict on the configuration is cached (:meth:`FastStep.ready`) until
:meth:`FastStep.invalidate`, which the loop calls when it changes its fixtures, mapping or
force feedback; the clutch is asked every call and the hydraulic callback by C itself.
"""

from __future__ import annotations

import ctypes
import math
import operator
import os
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hapto_sim import mujoco_capi, native
from hapto_sim.control.gain_schedule import GRAVITY, PayloadGainSchedule
from hapto_sim.hydraulics import callbacks, kernel
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    CirclePath,
    FixtureMode,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    PolylinePath,
    SphereRegion,
)

if TYPE_CHECKING:
    from hapto_sim.teleop.loop import TeleopLoop

FloatArray = NDArray[np.float64]

#: Columns of a record row: name → (first column, width). Booleans are stored as 0.0 / 1.0.
RECORD_COLUMNS: dict[str, tuple[int, int]] = {
    "time": (0, 1),
    "hand": (1, 3),
    "master": (4, 3),
    "force_requested": (7, 3),
    "force": (10, 3),
    "slave_target": (13, 3),
    "desired_tip": (16, 3),
    "tip": (19, 3),
    "tip_error": (22, 3),
    "q_desired": (25, 6),
    "q": (31, 6),
    "joint_error": (37, 6),
    "valve": (43, 6),
    "valve_saturated": (49, 6),
    "master_velocity": (55, 3),
    "button": (58, 1),
    "clutch_pressed": (59, 1),
    "force_saturated": (60, 1),
    "fixture_violated": (61, 1),
    "admittance_active": (62, 1),
    "command_rate_limited": (63, 1),
    "ik_reached": (64, 1),
    "ik_wrist_limited": (65, 1),
}


def record_slice(name: str) -> slice:
    """The columns of field ``name`` in a record row (:data:`RECORD_COLUMNS`)."""
    start, width = RECORD_COLUMNS[name]
    return slice(start, start + width)


#: Doubles per record row.
RECORD_WIDTH = 66

# Layout sizes of _fast_step.c (checked against the library when it loads).
_C_COUNT, _I_COUNT, _S_COUNT, _FIX_STRIDE, _N_NPI = 167, 38, 94, 32, 11
# hapto_fast_call's pointer block (the A_* enum) and the layout version of _fast_step.c.
_A_COUNT, _LAYOUT_VERSION = 17, 5
_A_MODEL, _A_DATA, _A_MJ_FNS, _A_PENDING, _A_SLEEP, _A_MJCB, _A_KERNEL_CB = 6, 7, 8, 9, 10, 11, 12
_A_HANDS = 13  # then buttons, clutch, rows
_P_COUNT = len(kernel.PARAM_NAMES)
# The gain schedule block (the G_* enum): configuration offsets, then the state.
_G_ON, _G_PERIOD_STEPS, _G_NJ, _G_JOINT, _G_MADR, _G_J_REF, _G_R_REF = 0, 1, 2, 3, 9, 15, 21
_G_NPI, _G_NPI_DT, _G_EXPONENT, _G_MIN_SCALE, _G_MAX_PAYLOAD = 27, 57, 58, 59, 60
_G_NOISE_FLOOR, _G_ATTACK, _G_RELEASE, _G_GRAV_CONST, _G_GRAVITY = 61, 62, 63, 64, 65
_G_MASS, _G_ROOT, _G_TIP, _G_DT_PHYS, _G_DADR, _G_ACT, _G_ACT_ADR = 68, 69, 70, 71, 72, 78, 84
_G_PARAMS = 90
_G_STATE = _G_PARAMS + 6 * _P_COUNT
_G_COUNT, _G_PAYLOAD, _G_MAX_SEEN, _G_SCALES = _G_STATE, _G_STATE + 1, _G_STATE + 2, _G_STATE + 3
_G_MIN_SCALES, _G_UPDATES = _G_SCALES + 6, _G_SCALES + 12
_G_HAS_TF, _G_T_FRICTION = _G_SCALES + 13, _G_SCALES + 14
_G_BRISTLE, _G_F_FR, _G_LEN_PREV = _G_SCALES + 15, _G_SCALES + 21, _G_SCALES + 27
_G_GAINS = _G_LEN_PREV + 6
_G_SIZE = _G_GAINS + 24
# Offsets of the configuration doubles (the C_* enum).
_C_DT, _C_DEV_P, _C_DEV_K, _C_DEV_LO, _C_DEV_HI = 0, 1, 5, 6, 9
_C_DEV_PEAK, _C_DEV_CONT, _C_DEV_CONT2, _C_DEV_PEAKDUR, _C_DEV_HEATCAP = 12, 13, 14, 15, 16
_C_MAP_SRT, _C_MAP_OFF, _C_MAX_STEP, _C_FS_MAX_FORCE = 17, 26, 29, 30
_C_IK_G, _C_IK_LO, _C_IK_HI, _C_IK_B, _C_ROLL, _C_NPI, _C_GUARD = 31, 43, 49, 55, 63, 64, 130
_C_RAMP_TIME = 166
# Offsets of the configuration ints (the I_* enum).
_I_PHYSICS_STEPS, _I_QADR, _I_CTRL, _I_TIP_SID, _I_NFIX = 0, 1, 7, 13, 14
_I_HAS_MAX_STEP, _I_HAS_MAX_FORCE, _I_NWARN, _I_WARN, _I_GUARD_ID, _I_GUARD_ADR = (
    15,
    16,
    17,
    18,
    26,
    32,
)
# Offsets of the state (the S_* enum).
_S_POS, _S_VEL, _S_HEAT, _S_DEV_TIME, _S_HELD, _S_COMMAND = 0, 3, 6, 7, 8, 11
_S_INTEGRAL, _S_Q_IK, _S_BUTTON, _S_RAMP_ACTIVE = 14, 20, 26, 27
_S_RAMP_START, _S_SLEEP_TIME, _S_FORCE, _S_SLEEP_CHANGED, _S_SCHED = 28, 29, 30, 33, 34
# Fixture kinds and fields (the K_* and F_* enums).
_K_LINE, _K_CIRCLE, _K_POLYLINE, _K_SPHERE, _K_CAPSULE, _K_BOX = 1, 2, 3, 4, 5, 6
_F_HAS_BOX, _F_BOX, _F_SPRING, _F_GEOM, _F_NEW, _F_DELTA = 1, 2, 8, 13, 28, 29
#: Return codes of hapto_fast_call (it returns 8 × periods done + the code). NEED_RESUME: MuJoCo's
#: state was set back to the sleep record's time (:meth:`SleepRecord.resume
#: <hapto_sim.island_sleep.SleepRecord.resume>` runs, then the call again); NOT_READY: the
#: hydraulic callback of the MuJoCo library that C steps is not the compiled kernel's.
DONE, NEED_PYTHON, DIVERGED, NEED_RESUME, NOT_READY = 0, 1, 2, 3, 4

_lib: ctypes.CDLL | None = None
_mj_fns: ctypes.Array[ctypes.c_void_p] | None = None
_load_error: str | None = None
_loaded = False


def _load() -> ctypes.CDLL | None:
    global _lib, _mj_fns, _load_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    try:
        expected = (
            _C_COUNT, _I_COUNT, _S_COUNT, _FIX_STRIDE, RECORD_WIDTH, _N_NPI, _G_STATE, _G_SIZE,
            _P_COUNT, _LAYOUT_VERSION, _A_COUNT, 1,
        )  # fmt: skip
        lib = native.load_extension(__file__, "_fast_step", "hapto_fast_layout", expected)
        lib.hapto_fast_call.restype = ctypes.c_int
        # No argtypes: the call passes the pointer block (a ctypes array: its address) and two
        # Python ints as they are, about 0.5 µs a call less than converting each argument.
        lib.hapto_fast_call.argtypes = None
        lib.hapto_record_measures.restype = None
        lib.hapto_record_measures.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        fns = mujoco_capi.function_pointers(("mj_step", "mj_jacSite", "mj_jacSubtreeCom"))
    except (OSError, AttributeError) as exc:
        _load_error = str(exc)
        warnings.warn(
            f"hapto_sim: compiled teleoperation step unavailable, using the Python step "
            f"({_load_error})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    _lib, _mj_fns = lib, fns
    return lib


def available() -> bool:
    """Whether the compiled step is loaded (warns once, with the reason, if it cannot be)."""
    return _load() is not None


def load_error() -> str | None:
    """Why the compiled step could not be loaded, or None."""
    _load()
    return _load_error


def record_measures(rows: FloatArray, most: float, total: float) -> tuple[float, float, int] | None:
    """The measures of record rows ``rows`` (C-contiguous, (n, RECORD_WIDTH)) that only
    accumulate, in one compiled call (``hapto_record_measures``; the session's
    ``TaskRun._measure_rows`` has the numpy reference): the larger of ``most`` and the
    largest haptic force norm [N], ``total`` plus each norm in period order [N], and how many
    rows have a valve saturated; None without the library (the caller computes them)."""
    lib = _load()
    if lib is None:
        return None
    if rows.dtype != np.float64 or rows.shape[1:] != (RECORD_WIDTH,) or not rows.flags.c_contiguous:
        raise ValueError(f"record_measures needs C-contiguous float64 rows (n, {RECORD_WIDTH})")
    out = (ctypes.c_double * 3)(most, total, 0.0)
    lib.hapto_record_measures(_address(rows), rows.shape[0], out)
    return out[0], out[1], int(out[2])


def _fixture_row(fixture: object, segments: list[float]) -> list[float] | None:
    """One fixture packed for C (the F_* layout), or None if C does not handle it."""
    row = [0.0] * _FIX_STRIDE
    if isinstance(fixture, GuidanceFixture):
        if fixture.mode != FixtureMode.IMPEDANCE:
            return None
        path = fixture.path
        if type(path) is LinePath:
            row[0] = _K_LINE
            geom = [*path.start.tolist(), *path._d.tolist(), *path._d_over_l2.tolist()]
        elif type(path) is CirclePath:
            row[0] = _K_CIRCLE
            geom = [*path.centre.tolist(), *path._e0.tolist(), *path._e1.tolist(), path.radius]
        elif type(path) is PolylinePath:
            row[0] = _K_POLYLINE
            geom = [float(len(segments)), float(path.n_segments)]
            for a, d, l2 in zip(path._a.tolist(), path._d.tolist(), path._l2.tolist(), strict=True):
                segments.extend([*a, *d, l2])
        else:
            return None
    elif isinstance(fixture, ForbiddenRegionFixture):
        if fixture.mode != FixtureMode.IMPEDANCE:
            return None
        region = fixture.region
        if type(region) is SphereRegion:
            row[0] = _K_SPHERE
            geom = [*region.centre.tolist(), region.radius]
        elif type(region) is CapsuleRegion:
            row[0] = _K_CAPSULE
            geom = [
                *region.start.tolist(),
                *region._d.tolist(),
                *region._d_over_l2.tolist(),
                *region._perp.tolist(),
                region.radius,
            ]
        elif type(region) is BoxRegion:
            row[0] = _K_BOX
            rot = np.ascontiguousarray(region.rotation)
            geom = [*region.centre.tolist(), *region.half_extents.tolist(), *rot.ravel().tolist()]
        else:
            return None
        lo, hi = region.bounds()
        row[_F_HAS_BOX] = 1.0
        row[_F_BOX : _F_BOX + 6] = [
            *np.asarray(lo, float).tolist(),
            *np.asarray(hi, float).tolist(),
        ]
    else:
        return None
    sp = fixture.spring
    row[_F_SPRING : _F_SPRING + 5] = [
        sp.stiffness,
        sp.tolerance,
        sp.damping,
        sp.max_force,
        sp.damping_ramp,
    ]
    row[_F_GEOM : _F_GEOM + len(geom)] = geom
    return row


def _address(array: np.ndarray) -> int:
    """Data address of an array (``ctypes.c_char.from_buffer`` is the cheapest way to ask, about
    0.5 µs against 2–3 µs for ``__array_interface__``; it needs a writable, non-empty,
    contiguous buffer, else the interface answers)."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(array))
    except (TypeError, ValueError, BufferError):
        return int(array.__array_interface__["data"][0])


_INTEGRAL, _SCALE = operator.attrgetter("_integral"), operator.attrgetter("scale")


class _Call:
    """hapto_fast_call and its pointer block (the A_* enum of ``_fast_step.c``): C addresses,
    not state. Without a ``__dict__``, a key frame's walk (:mod:`hapto_sim.logs.engine_state`)
    passes it by, so no address of one run is ever written into another."""

    __slots__ = ("args", "fn")

    def __init__(self) -> None:
        self.args = (ctypes.c_void_p * _A_COUNT)()
        self.fn: Callable[[ctypes.Array[ctypes.c_void_p], int, int], int] | None = None
        """hapto_fast_call, once the library has loaded (:meth:`FastStep._pack_static`):
        ``fn(args, start, stop)``, ``start`` and ``stop`` Python ints."""


class FastStep:
    """The packed configuration and state of one :class:`TeleopLoop` for ``hapto_fast_call``
    (built by the loop; module docstring for when it runs).

    It holds C addresses and C's copy of the loop's state, not state of its own: it has no
    ``__dict__``, so a key frame's walk (:mod:`hapto_sim.logs.engine_state`) passes it by and
    a run restored from one keeps its fresh compiled step, which loads the restored state
    before its next call (:meth:`_current`)."""

    __slots__ = (
        "loop", "_static_reason", "_fixture_reason", "_fixture_key", "cfg", "icfg", "state",
        "fix", "segs", "_hands", "_buttons", "_clutch", "_row", "_c", "_arrays", "_length",
        "_verdict", "_handed", "sched", "_schedule", "_updates", "_asleep", "_sleeps",
        "periods", "_model", "_data", "_held_back",
    )  # fmt: skip

    def __init__(self, loop: TeleopLoop) -> None:
        self.loop = loop
        self._static_reason: str | None = None
        self._fixture_reason: str | None = None
        self._fixture_key: tuple[int, int, int] | None = None
        self.cfg = np.zeros(_C_COUNT)
        self.icfg = np.zeros(_I_COUNT, dtype=np.intc)
        self.state = np.zeros(_S_COUNT)
        self.fix = np.zeros((1, _FIX_STRIDE))
        self.segs = np.zeros(1)
        self._hands = np.zeros((1, 3))
        self._buttons = np.zeros(1)
        self._clutch = np.zeros(1)
        self._row = np.zeros((1, RECORD_WIDTH))
        self._c = _Call()
        self._arrays: tuple[FloatArray, ...] = ()
        self._length = 0
        self._verdict: bool | None = None
        self._handed: tuple[object, ...] | None = None
        self.sched = np.zeros(_G_SIZE)
        self._schedule: PayloadGainSchedule | None = None
        self._updates = 0.0
        sleep = loop.hydraulics.sleep
        self._asleep = np.zeros(max(1, len(sleep.asleep)), dtype=np.intc)
        """The sleep record's ``tree_asleep`` as C keeps it (:mod:`hapto_sim.island_sleep`)."""
        self._sleeps = sleep.enabled
        self.periods = 0
        """Control periods run in C so far."""
        self._held_back = False
        """C's state is newer than the Python objects': a call with ``hold`` left it there
        (:meth:`run_span`) until :meth:`hand_over`."""
        self._static_reason = self._pack_static()
        if self._static_reason is None:
            self._static_reason = self._pack_schedule()
        self._pointers()

    # ------------------------------------------------------------------------ packing
    def _pack_static(self) -> str | None:
        loop, c, ic = self.loop, self.cfg, self.icfg
        if os.environ.get("HAPTO_SIM_COMPILED_STEP", "1") == "0":
            return "HAPTO_SIM_COMPILED_STEP=0"
        if not available():
            return f"compiled step unavailable ({load_error()})"
        if not kernel.available():
            return "compiled hydraulic kernel unavailable"
        consts = loop.ik.closed_form_constants()
        if consts is None:
            return "closed-form IK is off"
        cfg = loop.config
        dev = loop.device
        p = dev.params
        if p.control_period != cfg.control_period:
            return "device period differs from the control period"
        c[_C_DT] = cfg.control_period
        c[_C_DEV_P : _C_DEV_P + 4] = dev._transition(cfg.control_period)
        c[_C_DEV_K] = p.stiffness
        c[_C_DEV_LO : _C_DEV_LO + 3] = dev._lower_list
        c[_C_DEV_HI : _C_DEV_HI + 3] = dev._upper_list
        c[_C_DEV_PEAK] = p.peak_force
        c[_C_DEV_CONT] = p.continuous_force
        c[_C_DEV_CONT2] = p.continuous_force**2
        c[_C_DEV_PEAKDUR] = p.peak_duration
        c[_C_DEV_HEATCAP] = p.heat_capacity
        step_max = loop._max_command_step
        ic[_I_HAS_MAX_STEP] = step_max is not None
        c[_C_MAX_STEP] = 0.0 if step_max is None else step_max
        geometry, lo, hi, bounds = consts
        c[_C_IK_G : _C_IK_G + 12] = geometry
        c[_C_IK_LO : _C_IK_LO + 6] = lo
        c[_C_IK_HI : _C_IK_HI + 6] = hi
        c[_C_IK_B : _C_IK_B + 8] = bounds
        c[_C_ROLL] = loop.ik.clip_roll(cfg.roll)
        c[_C_RAMP_TIME] = cfg.fixture_ramp_time
        for j, ctl in enumerate(loop.controllers):
            c[_C_NPI + _N_NPI * j : _C_NPI + _N_NPI * (j + 1)] = ctl.constants()
        guard = loop.hydraulics.guard(loop.data)
        if len(guard.bounds) != 6 or len(guard.warning_codes) > 8:
            return "the guard does not watch exactly the arm's six actuators"
        for j, (i, a, lo_l, hi_l, vmax, pmin, pmax) in enumerate(guard.bounds):
            c[_C_GUARD + 6 * j : _C_GUARD + 6 * j + 5] = (lo_l, hi_l, vmax, pmin, pmax)
            ic[_I_GUARD_ID + j] = i
            ic[_I_GUARD_ADR + j] = a
        ic[_I_NWARN] = len(guard.warning_codes)
        ic[_I_WARN : _I_WARN + len(guard.warning_codes)] = guard.warning_codes
        ic[_I_PHYSICS_STEPS] = loop.physics_steps
        ic[_I_QADR : _I_QADR + 6] = loop._qidx
        ic[_I_CTRL : _I_CTRL + 6] = loop._act_ids
        ic[_I_TIP_SID] = loop._tip_sid
        self._model, self._data = loop.model, loop.data
        a = self._c.args
        a[_A_MODEL] = int(loop.model._address)
        a[_A_DATA] = int(loop.data._address)
        a[_A_MJ_FNS] = ctypes.addressof(_mj_fns)  # type: ignore[arg-type]
        pending = kernel.pending_flag()
        a[_A_PENDING] = None if pending is None else ctypes.addressof(pending)
        # C steps only while the library's mjcb_act_dyn holds the kernel's callback.
        try:
            lib_mj = mujoco_capi.library()
            a[_A_MJCB] = ctypes.addressof(ctypes.c_void_p.in_dll(lib_mj, "mjcb_act_dyn"))
            callback = kernel.callback_pointer()
            a[_A_KERNEL_CB] = ctypes.cast(callback, ctypes.c_void_p).value  # type: ignore[arg-type]
        except (OSError, ValueError, RuntimeError) as exc:
            return f"the MuJoCo library's hydraulic callback cannot be watched ({exc})"
        self._c.fn = _lib.hapto_fast_call  # type: ignore[union-attr]
        return None

    def refresh_gains(self) -> None:
        """Copy the NPI controllers' constants again (after a gain schedule changed them,
        :meth:`~hapto_sim.control.npi.NPIController.set_scale`)."""
        for j, ctl in enumerate(self.loop.controllers):
            self.cfg[_C_NPI + _N_NPI * j : _C_NPI + _N_NPI * (j + 1)] = ctl.constants()

    def _pack_schedule(self) -> str | None:
        """Pack the loop's gain schedule (its configuration; the state is loaded per call)."""
        sched = self.loop.schedule
        self._schedule = sched
        g = self.sched
        g[:] = 0.0
        self._handed = None
        if sched is None:
            return None
        est, p = sched.estimator, sched.params
        hyd = est.hydraulics
        if len(est._act) != 6 or len(hyd.act_adrs) != 6:
            return "the gain schedule's estimator does not drive exactly six actuators"
        idx = sched._idx.tolist()
        nj = len(idx)
        g[_G_ON] = 1.0
        g[_G_PERIOD_STEPS] = p.period_steps
        g[_G_NJ] = nj
        g[_G_JOINT : _G_JOINT + nj] = idx
        g[_G_MADR : _G_MADR + nj] = sched.mass_matrix_index
        g[_G_J_REF : _G_J_REF + nj] = sched.reference_inertia
        g[_G_R_REF : _G_R_REF + nj] = sched.reference_arm
        dts = {ctl.dt for ctl in sched._controllers}
        if len(dts) != 1:
            return "the scheduled controllers have different periods"
        for k, ctl in enumerate(sched._controllers):
            gg = ctl.gains
            g[_G_NPI + 5 * k : _G_NPI + 5 * k + 5] = (
                gg.kp_large,
                gg.kp_small - gg.kp_large,
                gg.kp_width,
                gg.ki_large,
                gg.ki_small - gg.ki_large,
            )
        g[_G_NPI_DT] = dts.pop()
        g[_G_EXPONENT] = p.inertia_exponent
        g[_G_MIN_SCALE] = p.min_scale
        g[_G_MAX_PAYLOAD] = p.max_payload
        g[_G_NOISE_FLOOR] = p.noise_floor
        g[_G_ATTACK] = sched._attack
        g[_G_RELEASE] = sched._release
        g[_G_GRAV_CONST] = GRAVITY
        g[_G_GRAVITY : _G_GRAVITY + 3] = est._gravity
        g[_G_MASS] = est._subtree_mass
        g[_G_ROOT] = est.arm_root
        g[_G_TIP] = est._tip
        g[_G_DT_PHYS] = est._dt
        g[_G_DADR : _G_DADR + 6] = est._dadr
        g[_G_ACT : _G_ACT + 6] = est._act
        g[_G_ACT_ADR : _G_ACT_ADR + 6] = hyd.act_adrs
        try:
            packed = [kernel.pack(ap) for ap in hyd.params]
        except ValueError as exc:
            return f"the gain schedule's friction model cannot be packed ({exc})"
        g[_G_PARAMS:_G_STATE] = np.ravel(packed)
        return None

    def _load_schedule(self) -> None:
        sched = self._schedule
        if sched is None:
            return
        est, g = sched.estimator, self.sched
        g[_G_COUNT] = sched._count
        g[_G_PAYLOAD] = sched.payload
        g[_G_MAX_SEEN] = sched.max_payload_seen
        nj = len(sched.scales)
        g[_G_SCALES : _G_SCALES + nj] = sched.scales
        g[_G_MIN_SCALES : _G_MIN_SCALES + nj] = sched.min_scales
        g[_G_HAS_TF] = est._t_friction is not None
        g[_G_T_FRICTION] = 0.0 if est._t_friction is None else est._t_friction
        g[_G_BRISTLE : _G_BRISTLE + 6] = est._bristle
        g[_G_F_FR : _G_F_FR + 6] = est._f_fr
        g[_G_LEN_PREV : _G_LEN_PREV + 6] = est._len_prev
        self._updates = g[_G_UPDATES]

    def _store_schedule(self, state: FloatArray, v: list[float]) -> None:
        """The gain schedule's state into its Python objects, from :meth:`_store_state`'s copy
        ``state`` of C's state array (``v``: as a list), which holds the schedule's state at
        ``_S_SCHED`` (``_fast_step.c`` copies it there at the end of a call)."""
        sched = self._schedule
        if sched is None:
            return
        o = _S_SCHED - _G_STATE  # a G_* state offset + o: its place in state
        sched._count = int(v[_G_COUNT + o])
        updates = v[_G_UPDATES + o]
        if updates == self._updates:
            return
        self._updates = updates
        nj = len(sched.scales)
        sched.payload = v[_G_PAYLOAD + o]
        sched.max_payload_seen = v[_G_MAX_SEEN + o]
        # The arrays handed over are views of the copy (the Python step replaces them, it
        # never writes into them; the estimator's friction writes into _f_fr in place, a part
        # of the copy C never reads).
        sched.scales = state[_G_SCALES + o : _G_SCALES + o + nj]
        sched.min_scales = state[_G_MIN_SCALES + o : _G_MIN_SCALES + o + nj]
        # The NPI constants C wrote into cfg (their G_GAINS copy) are NPIController.set_scale's
        # for these scales (the same operations, _fast_step.c's schedule_update).
        k = _G_SCALES + o
        j = _G_GAINS + o
        for ctl in sched._controllers:
            ctl.scale = v[k]
            ctl._kpl, ctl._dkp_ep, ctl._kil_dt, ctl._dki_dt = v[j : j + 4]
            k += 1
            j += 4
        est = sched.estimator
        est._t_friction = v[_G_T_FRICTION + o]
        est._bristle = v[_G_BRISTLE + o : _G_BRISTLE + o + 6]
        est._f_fr = state[_G_F_FR + o : _G_F_FR + o + 6]
        est._len_prev = state[_G_LEN_PREV + o : _G_LEN_PREV + o + 6]

    def _pointers(self) -> None:
        """The packed arrays' addresses in the pointer block (asked once: ``ndarray.ctypes``
        is slow to ask every period; again after a repack)."""
        a = self._c.args
        for i, array in enumerate(
            (self.cfg, self.icfg, self.fix, self.segs, self.state, self.sched)
        ):
            a[i] = _address(array)
        a[_A_SLEEP] = _address(self._asleep) if self._sleeps else None

    def _pack_fixtures(self) -> str | None:
        """(Re)pack the master-space fixtures and the mapping when they changed."""
        loop = self.loop
        key = (id(loop.master_fixtures), loop.clutched_mapping.revision, id(loop._ramp_new))
        if key == self._fixture_key:
            return self._fixture_reason
        self._fixture_key = key
        rows: list[list[float]] = []
        segments: list[float] = []
        reason = None
        fixtures = loop.master_fixtures
        ramp_new, ramp_delta = loop._ramp_new, loop._ramp_delta
        for i, f in enumerate(fixtures):
            row = _fixture_row(f, segments)
            if row is None:
                reason = f"fixture {getattr(f, 'name', '') or type(f).__name__} is not compiled"
                break
            if ramp_new is not None:
                row[_F_NEW] = float(ramp_new[i])
                row[_F_DELTA : _F_DELTA + 3] = ramp_delta[i].tolist()
            rows.append(row)
        if reason is None:
            self.fix = np.array(rows) if rows else np.zeros((1, _FIX_STRIDE))
            self.segs = np.array(segments) if segments else np.zeros(1)
            self.icfg[_I_NFIX] = len(rows)
            self.icfg[_I_HAS_MAX_FORCE] = fixtures.max_force is not None
            self.cfg[_C_FS_MAX_FORCE] = fixtures.max_force or 0.0
            mapping = loop.clutched_mapping.mapping
            self.cfg[_C_MAP_SRT : _C_MAP_SRT + 9] = mapping._sr_t.ravel()  # type: ignore[attr-defined]
            self.cfg[_C_MAP_OFF : _C_MAP_OFF + 3] = mapping.offset
            self._pointers()
        self._fixture_reason = reason
        return reason

    def why_not(self) -> str | None:
        """Why the next period cannot run in C (None: it can)."""
        reason = self._settled_reason()
        if reason is not None:
            return reason
        reason = self._live_reason()
        if reason is not None:
            return reason
        return self._pack_fixtures()

    def _settled_reason(self) -> str | None:
        """The reasons that change only through the loop's methods (:meth:`invalidate`)."""
        if self._static_reason is not None:
            return self._static_reason
        loop = self.loop
        if loop.link is not None:
            return "a link is configured"
        if loop.feedback is not None:
            return "bilateral force feedback is on"
        if loop.config.sensor_noise > 0.0:
            return "sensor noise is on"
        if loop._has_admittance or loop._force_guide is not None:
            return "an admittance fixture is active"
        return None

    def _live_reason(self) -> str | None:
        """The reasons that change outside the loop (the clutch's own methods, the hydraulic
        callbacks installed in MuJoCo): asked on every call."""
        loop = self.loop
        cm = loop.clutched_mapping
        if not cm._engaged or loop._revision != cm._revision:
            return "the clutch is open"
        if callbacks.active_backend() != "c":
            return "the compiled hydraulic callback is not installed"
        if not mujoco_capi.shares_callback():
            return "the MuJoCo library seen through ctypes is not the mujoco package's"
        return None

    def ready(self) -> bool:
        """Whether the next period may run in C: :meth:`why_not`'s verdict on the loop's
        configuration (link, feedback, sensor noise, the fixtures and their packing) cached
        until :meth:`invalidate`, and the clutch engaged at the packed mapping (asked every
        call). The hydraulic callbacks are C's own test: a call while the compiled kernel's is
        not installed does nothing and returns ``NOT_READY``."""
        verdict = self._verdict
        if verdict is None:
            verdict = self._settled_reason() is None and self._pack_fixtures() is None
            self._verdict = verdict
        if not verdict:
            return False
        loop = self.loop
        cm = loop.clutched_mapping
        return cm._engaged and loop._revision == cm._revision

    def invalidate(self) -> None:
        """Forget the cached verdict, the fixture packing and the handed-over state: the loop
        calls it whenever it changes its fixtures, the mapping or the force feedback, the
        session after a restore from a key frame (the next call packs and loads again)."""
        self.hand_over()  # (C's newer state first: the next call loads it back)
        self._verdict = None
        self._fixture_key = None
        self._handed = None

    # ------------------------------------------------------------------------ state
    def _replaced(self) -> bool:
        """Whether an object of :meth:`_current` is not the one handed over last (or nothing
        was): C's copy of the loop's state is then not the Python objects'."""
        handed = self._handed
        return handed is None or not all(map(operator.is_, self._current(), handed))

    def _current(self) -> tuple[object, ...]:
        """Everything of the loop's Python state that C reads (:meth:`_load_state`), as the
        objects that hold it. The Python step replaces these objects rather than writing into
        them, so while every one is the object :meth:`_store_state` or :meth:`_load_state`
        left there (identity, ``is``), C's copy is current; any other object (a Python
        period, a restore, an assignment from outside) makes the next call load again."""
        loop = self.loop
        dev = loop.device
        sleep = loop.hydraulics.sleep
        controllers = loop.controllers
        sched = loop.schedule
        if sched is None:
            tail: tuple[object, ...] = ()
        else:
            est = sched.estimator
            tail = (
                sched._count,
                sched.payload,
                sched.max_payload_seen,
                sched.scales,
                sched.min_scales,
                est._t_friction,
                est._bristle,
                est._f_fr,
                est._len_prev,
            )
        return (
            dev.position,
            dev.velocity,
            dev.heat,
            dev.time,
            dev.button,
            loop.clutched_mapping._held,
            loop._command,
            loop._q_ik,
            loop._ramp_new,
            loop._ramp_start,
            *map(_INTEGRAL, controllers),
            *map(_SCALE, controllers),  # NPIController.set_scale (constants: refresh_gains)
            sleep,
            sleep.asleep,
            sleep.time,
            sched,
            *tail,
        )

    def _load_state(self) -> None:
        """Python's state into C (the state array, the schedule's, the sleep record's, the NPI
        constants)."""
        loop = self.loop
        if loop.schedule is not self._schedule:  # replaced or removed since packed
            self._pack_schedule()
        self.refresh_gains()
        s = self.state
        dev = loop.device
        s[_S_POS : _S_POS + 3] = dev.position
        s[_S_VEL : _S_VEL + 3] = dev.velocity
        s[_S_HEAT] = dev.heat
        s[_S_DEV_TIME] = dev.time
        s[_S_HELD : _S_HELD + 3] = loop.clutched_mapping._held
        s[_S_COMMAND : _S_COMMAND + 3] = loop._command
        s[_S_INTEGRAL : _S_INTEGRAL + 6] = [c._integral for c in loop.controllers]
        s[_S_Q_IK : _S_Q_IK + 6] = loop._q_ik
        s[_S_BUTTON] = dev.button
        s[_S_RAMP_ACTIVE] = loop._ramp_new is not None
        s[_S_RAMP_START] = loop._ramp_start
        sleep = loop.hydraulics.sleep
        if self._sleeps:  # (a key frame may have stored the counters as an array)
            self._asleep[:] = [int(v) for v in sleep.asleep]
            s[_S_SLEEP_TIME] = sleep.time
        s[_S_SLEEP_CHANGED] = 0.0
        self._load_schedule()
        self._handed = self._current()

    def _store_sleep(self, changed: bool, time: float) -> None:
        """C's sleep record into the loop's :class:`~hapto_sim.island_sleep.SleepRecord` (what
        ``SleepRecord.record`` keeps after a step; the list only when it changed)."""
        sleep = self.loop.hydraulics.sleep
        if changed:
            sleep.asleep = self._asleep.tolist()
        sleep.time = time

    def _store_state(self) -> None:
        """C's state into the Python objects (new objects: :meth:`_current`)."""
        loop = self.loop
        dev = loop.device
        # One copy of the state; the vectors handed over are views of it (the Python step
        # replaces them, it never writes into them).
        s = self.state.copy()
        values = s.tolist()
        self.state[_S_SLEEP_CHANGED] = 0.0  # (C only sets it: changed since this hand-over)
        self._held_back = False
        dev.position = s[_S_POS : _S_POS + 3]
        dev.velocity = s[_S_VEL : _S_VEL + 3]
        dev.heat = values[_S_HEAT]
        dev.time = values[_S_DEV_TIME]
        dev.button = values[_S_BUTTON] != 0.0
        dev.applied_force = s[_S_FORCE : _S_FORCE + 3]  # (of a diverged period too)
        loop.clutched_mapping._held = s[_S_HELD : _S_HELD + 3]
        loop._command = values[_S_COMMAND : _S_COMMAND + 3]
        c0, c1, c2, c3, c4, c5 = loop.controllers
        (
            c0._integral,
            c1._integral,
            c2._integral,
            c3._integral,
            c4._integral,
            c5._integral,
        ) = values[_S_INTEGRAL : _S_INTEGRAL + 6]
        loop._q_ik = s[_S_Q_IK : _S_Q_IK + 6]
        loop.ik._last = None  # the closed form ran last: no cached Newton evaluation
        if values[_S_RAMP_ACTIVE] == 0.0:
            loop._ramp_new = None  # as fixture_weights() does once the ramp is over
        if self._sleeps:
            self._store_sleep(values[_S_SLEEP_CHANGED] != 0.0, values[_S_SLEEP_TIME])
        if self._schedule is not None:
            self._store_schedule(s, values)
        self._handed = self._current()

    def hand_over(self) -> None:
        """Hand C's state over to the Python objects if calls with ``hold`` left it newer
        (:meth:`run_span`); nothing otherwise.

        Raises:
            RuntimeError: one of the objects C's state replaces (:meth:`_current`) was
                replaced meanwhile: a write C's newer state would overwrite (a caller that
                holds the state back must not change the loop in between).
        """
        if not self._held_back:
            return
        if self._replaced():
            self._held_back = False  # (raised once: the next call loads the Python state)
            raise RuntimeError("the loop's state was changed while the compiled step held it back")
        self._store_state()

    # ------------------------------------------------------------------------ running
    def _bind(
        self, hands: FloatArray, buttons: FloatArray, clutch: FloatArray, out: FloatArray
    ) -> None:
        """Check the call's arrays and put their addresses in the pointer block (again only
        when other arrays come: the session hands the same batch arrays to each of its
        blocks). Holding them keeps their buffers in place."""
        arrays = (hands, buttons, clutch, out)
        for a, shape in zip(arrays, ((3,), (), (), (RECORD_WIDTH,)), strict=True):
            if a.dtype != np.float64 or a.shape[1:] != shape or not a.flags.c_contiguous:
                raise ValueError(
                    "FastStep needs C-contiguous float64 hands (n, 3), buttons and clutch (n,) "
                    f"and out (n, {RECORD_WIDTH})"
                )
        if not out.flags.writeable:
            raise ValueError("FastStep needs a writable out")
        for i, a in enumerate(arrays):
            self._c.args[_A_HANDS + i] = _address(a) or None
        self._arrays = arrays
        self._length = min(len(a) for a in arrays)

    def run_span(
        self,
        hands: FloatArray,
        buttons: FloatArray,
        clutch: FloatArray,
        out: FloatArray,
        start: int,
        stop: int,
        hold: bool = False,
    ) -> tuple[int, int]:
        """Run periods ``start`` … ``stop - 1`` of the inputs in C (the caller checked
        :meth:`ready`), each period's record row into the same row of ``out``: C-contiguous
        float64 ``hands`` (n, 3), ``buttons`` and ``clutch`` (n,) as 0.0 / 1.0, ``out``
        (n, RECORD_WIDTH). Returns (code, the first period not run: ``stop`` if code is
        DONE); NOT_READY (the compiled hydraulic callback is not installed) comes back as
        NEED_PYTHON.

        ``hold``: when every period ran (DONE), C keeps its newer state without handing it
        over to the Python objects (nor asking, before the next call, whether they changed)
        until :meth:`hand_over`, or a call without ``hold``, or one that returns another code
        (Python is to run a period next). The caller reads none of the loop's state in between
        and changes none of it (the session's block loop: :meth:`hand_over` checks)."""
        arrays = self._arrays
        if not (
            len(arrays) == 4
            and hands is arrays[0]
            and buttons is arrays[1]
            and clutch is arrays[2]
            and out is arrays[3]
        ):
            self._bind(hands, buttons, clutch, out)
        if not 0 <= start <= stop <= self._length:
            raise ValueError(f"periods {start}..{stop} outside the arrays (length {self._length})")
        if type(start) is not int or type(stop) is not int:  # (e.g. numpy integers)
            start, stop = int(start), int(stop)
        held_back = self._held_back
        if not held_back and self._replaced():
            self._load_state()
        c = self._c
        result = c.fn(c.args, start, stop)
        code = result & 7
        if code == DONE and hold and result:  # (result >> 3: periods done, > 0)
            self._held_back = True
            self.periods += result >> 3
            return DONE, stop
        return self._after_call(result, start, stop, held_back)

    def _after_call(self, result: int, start: int, stop: int, held_back: bool) -> tuple[int, int]:
        """:meth:`run_span` after a call on periods ``start`` … ``stop - 1`` that returned
        ``result`` and did not leave C's state held back (``held_back``: C held it before the
        call): resume and call again, hand over, as the code asks."""
        c = self._c
        code = result & 7
        if code == NEED_RESUME:  # MuJoCo's state was set back to a key frame's
            if held_back:  # (resume reads the Python sleep record)
                self._store_state()
                held_back = False
            loop = self.loop
            if not loop.hydraulics.sleep.resume(loop.model, loop.data):
                self.state[_S_SLEEP_TIME] = math.nan  # declined: C runs on without it
            result = c.fn(c.args, start, stop)
            code = result & 7
        if code == NOT_READY:
            if held_back:  # (Python runs the next period)
                self._store_state()
            return NEED_PYTHON, start
        done = result >> 3
        self.periods += done
        if done > 0 or code == DIVERGED or held_back:
            self._store_state()
        else:  # nothing ran: only the sleep record was taken again
            if self._sleeps:
                values = self.state.tolist()
                self.state[_S_SLEEP_CHANGED] = 0.0
                self._store_sleep(values[_S_SLEEP_CHANGED] != 0.0, values[_S_SLEEP_TIME])
            self._handed = None
        return code, start + done

    def held_runner(
        self,
        arrays: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
        rest: Callable[[int, int, int | None], None],
    ) -> Callable[[int, int], None]:
        """``run(start, stop)`` for a caller that runs consecutive ranges of the same
        ``arrays`` (hands, buttons, clutch, out) with ``hold`` (``TeleopLoop.rows_runner``):
        while C holds the state back from a call on them (hold: nothing changed since), the
        call alone, as :meth:`run_span` would make it; otherwise, and for what such a call
        leaves to Python, ``rest(start, stop, code)`` (the loop's run_rows from ``start``;
        ``code``: None, or that of the call that ended there, :meth:`run_span`'s)."""
        c = self._c
        hands, buttons, clutch, out = arrays

        def run(start: int, stop: int) -> None:
            bound = self._arrays
            if (
                self._held_back
                and hands is bound[0]
                and buttons is bound[1]
                and clutch is bound[2]
                and out is bound[3]
                and 0 <= start <= stop <= self._length
            ):
                result = c.fn(c.args, start, stop)
                if result & 7 == DONE and result:  # (result >> 3: periods done, > 0)
                    self.periods += result >> 3
                    return
                code, start = self._after_call(result, start, stop, True)
                if code == DONE:
                    return
                rest(start, stop, code)
            else:
                rest(start, stop, None)

        return run

    def run(
        self, hands: FloatArray, buttons: FloatArray, clutch: FloatArray, out: FloatArray
    ) -> tuple[int, int]:
        """Run up to ``len(hands)`` periods in C (the caller checked :meth:`ready`), rows into
        ``out`` (C-contiguous, (n, RECORD_WIDTH)). Returns (code, periods recorded)."""
        return self.run_span(hands, buttons, clutch, out, 0, hands.shape[0])

    def run_one(self, hand: FloatArray, button: bool, clutch: bool) -> FloatArray | None:
        """One period in C; its record row, or None if Python must run it (nothing changed).

        Raises:
            SimulationDiverged: the period failed the hydraulic or divergence checks.
        """
        self._hands[0] = hand
        self._buttons[0] = button
        self._clutch[0] = clutch
        code, done = self.run_span(self._hands, self._buttons, self._clutch, self._row, 0, 1)
        if code == DIVERGED:
            self.raise_divergence()
        return self._row[0] if done == 1 else None

    def raise_divergence(self) -> None:
        """Raise the error the Python step would have raised for the period C just ran."""
        loop = self.loop
        loop.hydraulics.check(loop.data)
        loop.hydraulics.guard(loop.data).check()
        raise AssertionError("the compiled step reported a divergence the checks do not see")
