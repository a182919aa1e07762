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
"""

from __future__ import annotations

import ctypes
import os
import warnings
from pathlib import Path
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
_C_COUNT, _I_COUNT, _S_COUNT, _FIX_STRIDE, _N_NPI = 167, 38, 29, 32, 11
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
_G_SIZE = _G_LEN_PREV + 6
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
_S_INTEGRAL, _S_Q_IK, _S_BUTTON, _S_RAMP_ACTIVE, _S_RAMP_START = 14, 20, 26, 27, 28
# Fixture kinds and fields (the K_* and F_* enums).
_K_LINE, _K_CIRCLE, _K_POLYLINE, _K_SPHERE, _K_CAPSULE, _K_BOX = 1, 2, 3, 4, 5, 6
_F_HAS_BOX, _F_BOX, _F_SPRING, _F_GEOM, _F_NEW, _F_DELTA = 1, 2, 8, 13, 28, 29
#: Return codes of hapto_fast_run.
DONE, NEED_PYTHON, DIVERGED = 0, 1, 2

_lib: ctypes.CDLL | None = None
_mj_fns: ctypes.Array[ctypes.c_void_p] | None = None
_load_error: str | None = None
_loaded = False


def library_path() -> Path | None:
    """The built ``_fast_step`` shared library next to this module, if there is one."""
    return native.extension_path(__file__, "_fast_step")


def _load() -> ctypes.CDLL | None:
    global _lib, _mj_fns, _load_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    try:
        path = library_path()
        lib = native.open_extension(path, "_fast_step", __file__)
        lib.hapto_fast_layout.restype = ctypes.c_int
        lib.hapto_fast_layout.argtypes = [ctypes.c_int]
        sizes = tuple(lib.hapto_fast_layout(i) for i in range(9))
        expected = (
            _C_COUNT, _I_COUNT, _S_COUNT, _FIX_STRIDE, RECORD_WIDTH, _N_NPI, _G_STATE, _G_SIZE,
            _P_COUNT,
        )  # fmt: skip
        if sizes != expected:
            raise OSError(f"{path.name} has layout {sizes}, fast_step.py {expected}: rebuild it")
        lib.hapto_fast_run.restype = ctypes.c_int
        lib.hapto_fast_run.argtypes = (
            [ctypes.c_void_p] * 10 + [ctypes.c_int] + [ctypes.c_void_p] * 5
        )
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


class FastStep:
    """The packed configuration and state of one :class:`TeleopLoop` for ``hapto_fast_run``
    (built by the loop; module docstring for when it runs)."""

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
        self._flags = np.zeros((2, 1))
        self._row = np.zeros((1, RECORD_WIDTH))
        self._done = ctypes.c_int(0)
        self._done_ptr = ctypes.addressof(self._done)
        self._synced: tuple[object, ...] | None = None
        self.sched = np.zeros(_G_SIZE)
        self._schedule: PayloadGainSchedule | None = None
        self._updates = 0.0
        self.periods = 0
        """Control periods run in C so far."""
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
        self._m = int(loop.model._address)
        self._d = int(loop.data._address)
        self._model, self._data = loop.model, loop.data
        pending = kernel.pending_flag()
        self._pending = 0 if pending is None else ctypes.addressof(pending)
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
        self._synced = None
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

    def _store_schedule(self) -> None:
        sched = self._schedule
        if sched is None:
            return
        g = self.sched
        sched._count = int(g[_G_COUNT])
        if g[_G_UPDATES] == self._updates:
            return
        self._updates = g[_G_UPDATES]
        values = g[_G_STATE:].tolist()
        nj = len(sched.scales)
        sched.payload = values[_G_PAYLOAD - _G_STATE]
        sched.max_payload_seen = values[_G_MAX_SEEN - _G_STATE]
        sched.scales = g[_G_SCALES : _G_SCALES + nj].copy()
        sched.min_scales = g[_G_MIN_SCALES : _G_MIN_SCALES + nj].copy()
        for ctl, k in zip(sched._controllers, sched.scales.tolist(), strict=True):
            ctl.set_scale(k)  # the same constants C wrote into cfg
        est = sched.estimator
        est._t_friction = values[_G_T_FRICTION - _G_STATE]
        est._bristle = values[_G_BRISTLE - _G_STATE : _G_BRISTLE - _G_STATE + 6]
        est._f_fr = g[_G_F_FR : _G_F_FR + 6].copy()
        est._len_prev = g[_G_LEN_PREV : _G_LEN_PREV + 6].copy()

    def _pointers(self) -> None:
        """Addresses of the packed arrays (``ndarray.ctypes`` is slow to ask every period)."""
        self._p = (
            _address(self.cfg),
            _address(self.icfg),
            _address(self.fix),
            _address(self.segs),
            _address(self.state),
            _address(self.sched),
        )
        self._one = (_address(self._hands), _address(self._flags[0]), _address(self._flags[1]))
        self._row_ptr = _address(self._row)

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
        if not loop.clutched_mapping.engaged or loop._revision != loop.clutched_mapping.revision:
            return "the clutch is open"
        if callbacks.active_backend() != "c":
            return "the compiled hydraulic callback is not installed"
        if not mujoco_capi.shares_callback():
            return "the MuJoCo library seen through ctypes is not the mujoco package's"
        return self._pack_fixtures()

    # ------------------------------------------------------------------------ state
    def _current(self) -> tuple[object, ...]:
        """What the state was last stored into: the objects the Python step replaces, and the
        scalars (if all are unchanged the state array is still current)."""
        loop = self.loop
        dev = loop.device
        return (
            dev.position,
            dev.velocity,
            loop.clutched_mapping._held,
            loop._command,
            loop._q_ik,
            loop._ramp_new,
            dev.heat,
            dev.time,
            dev.button,
            loop._ramp_start,
            *(c._integral for c in loop.controllers),
            *self._schedule_key(),
        )

    def _schedule_key(self) -> tuple[object, ...]:
        """The gain schedule's scalars that change whenever its state does."""
        sched = self._schedule
        if sched is None:
            return ()
        return (sched._count, sched.payload, sched.estimator._t_friction)

    def _load_state(self) -> None:
        if self.loop.schedule is not self._schedule:  # replaced or removed since packed
            self._pack_schedule()
            self.refresh_gains()
        synced = self._synced
        if synced is not None:
            now = self._current()
            if all(a is b for a, b in zip(now[:6], synced[:6], strict=True)) and (
                now[6:] == synced[6:]
            ):
                return
        loop, s = self.loop, self.state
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
        self._load_schedule()

    def _store_state(self, last_row: FloatArray | None) -> None:
        loop = self.loop
        dev = loop.device
        # One copy of the state; the vectors handed over are views of it (the Python step
        # replaces them, it never writes into them).
        s = self.state.copy()
        values = s.tolist()
        dev.position = s[_S_POS : _S_POS + 3]
        dev.velocity = s[_S_VEL : _S_VEL + 3]
        dev.heat = values[_S_HEAT]
        dev.time = values[_S_DEV_TIME]
        dev.button = values[_S_BUTTON] != 0.0
        loop.clutched_mapping._held = s[_S_HELD : _S_HELD + 3]
        loop._command = values[_S_COMMAND : _S_COMMAND + 3]
        for c, value in zip(loop.controllers, values[_S_INTEGRAL : _S_INTEGRAL + 6], strict=True):
            c._integral = value
        loop._q_ik = s[_S_Q_IK : _S_Q_IK + 6]
        loop.ik._last = None  # the closed form ran last: no cached Newton evaluation
        if values[_S_RAMP_ACTIVE] == 0.0:
            loop._ramp_new = None  # as fixture_weights() does once the ramp is over
        if last_row is not None:
            dev.applied_force = last_row[10:13].copy()
        self._store_schedule()
        self._synced = self._current()

    # ------------------------------------------------------------------------ running
    def run(
        self, hands: FloatArray, buttons: FloatArray, clutch: FloatArray, out: FloatArray
    ) -> tuple[int, int]:
        """Run up to ``len(hands)`` periods in C (the caller checked :meth:`why_not`), rows into
        ``out`` (C-contiguous, (n, RECORD_WIDTH)). Returns (code, periods recorded)."""
        n = hands.shape[0]
        if not (hands.flags.c_contiguous and out.flags.c_contiguous):
            raise ValueError("FastStep.run needs C-contiguous hands and out")
        if not (buttons.flags.c_contiguous and clutch.flags.c_contiguous):
            raise ValueError("FastStep.run needs C-contiguous buttons and clutch")
        return self._run(
            n, (_address(hands), _address(buttons), _address(clutch)), _address(out), out
        )

    def _run(
        self, n: int, inputs: tuple[int, int, int], out_ptr: int, out: FloatArray
    ) -> tuple[int, int]:
        self._load_state()
        lib = _lib
        assert lib is not None
        sleep = self.loop.hydraulics.sleep  # (restored in place or anew from a key frame)
        if sleep.enabled:  # MuJoCo's island sleep across a key frame (hapto_sim.island_sleep)
            sleep.resume(self._model, self._data)
        code = lib.hapto_fast_run(
            *self._p,
            self._m,
            self._d,
            _mj_fns,
            self._pending,
            n,
            *inputs,
            out_ptr,
            self._done_ptr,
        )
        done = self._done.value
        if sleep.enabled:
            sleep.record(self._data)
        self.periods += done
        if done > 0 or code == DIVERGED:
            self._store_state(out[done - 1] if done > 0 else None)
        return code, done

    def run_one(self, hand: FloatArray, button: bool, clutch: bool) -> FloatArray | None:
        """One period in C; its record row, or None if Python must run it (nothing changed).

        Raises:
            SimulationDiverged: the period failed the hydraulic or divergence checks.
        """
        self._hands[0] = hand
        self._flags[0, 0] = button
        self._flags[1, 0] = clutch
        code, done = self._run(1, self._one, self._row_ptr, self._row)
        if code == DIVERGED:
            self.raise_divergence()
        return self._row[0] if done == 1 else None

    def raise_divergence(self) -> None:
        """Raise the error the Python step would have raised for the period C just ran."""
        loop = self.loop
        loop.hydraulics.check(loop.data)
        loop.hydraulics.guard(loop.data).check()
        raise AssertionError("the compiled step reported a divergence the checks do not see")
