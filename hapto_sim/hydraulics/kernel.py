"""ctypes loader of the compiled hydraulic callback (``_kernel.c``), the fast path.

The C library implements exactly the math of :func:`hapto_sim.hydraulics.step.actuator_step` and
:func:`~hapto_sim.hydraulics.step.actuator_derivatives` and the dispatch of the adapter's
``HydraulicActuators.act_dyn``, in the same operation order, so both paths produce identical
trajectories (tests/test_hydraulics_kernel.py). The Python path stays the reference.

The library keeps its own registry keyed by the ``mjModel*`` address; :mod:`callbacks` keeps it in
step with the Python registry (:func:`register` / :func:`unregister`) and installs
:func:`callback_pointer` as ``mjcb_act_dyn`` when every registered model can use it.

A C callback cannot raise inside ``mj_step``: a non-finite state or derivative is instead recorded
(the actuator keeps ``act_dot = 0``) and :func:`check` raises :class:`SimulationDiverged` after
the step, naming the actuator.

If the shared library is missing or fails to load, :func:`available` is False, the reason is
given once with :func:`warnings.warn`, and hapto_sim runs on the Python callbacks.
"""

from __future__ import annotations

import ctypes
import warnings
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import mujoco

from hapto_sim import native
from hapto_sim.exceptions import SimulationDiverged
from hapto_sim.hydraulics.cylinder import _MIN_VOLUME_FRACTION
from hapto_sim.hydraulics.params import ActuatorParams
from hapto_sim.hydraulics.valve import LAMINAR_PRESSURE


class RegisteredActuators(Protocol):
    """What :func:`register` reads from a handler (e.g.
    :class:`~hapto_sim.hydraulics.adapter.HydraulicActuators`), so this module needs no import
    of the adapter."""

    @property
    def model(self) -> mujoco.MjModel: ...

    actuator_ids: tuple[int, ...]
    act_adrs: tuple[int, ...]
    params: tuple[ActuatorParams, ...]


#: Order of the packed per-actuator parameters (the ``P_*`` enum of _kernel.c).
PARAM_NAMES: tuple[str, ...] = (
    "spool_gain",
    "time_constant",
    "max_voltage",
    "spool_travel_limit",
    "overlap",
    "flow_gain",
    "area_gradient",
    "supply_pressure",
    "tank_pressure",
    "p_min",
    "p_max",
    "area_a",
    "area_b",
    "stroke",
    "line_volume_a",
    "line_volume_b",
    "bulk_modulus",
    "origin",
    "friction_static",
    "friction_coulomb",
    "stribeck_velocity",
    "stick_stiffness",
    "stick_damping",
    "valve_natural_frequency",
    "valve_damping_ratio",
    "min_volume_fraction",
    "laminar_pressure",
)

#: Integration modes of a registered model.
MODE_AUTO, MODE_STEP, MODE_DERIV = 0, 1, 2
#: Failure kinds recorded by the C callback.
FAIL_NONE, FAIL_INPUT, FAIL_OUTPUT = 0, 1, 2

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
#: ``mjfAct``: mjtNum (*)(const mjModel*, const mjData*, int).
ACT_DYN_TYPE = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)
#: ``mjfTime``: mjtNum (*)(void).
TIME_TYPE = ctypes.CFUNCTYPE(ctypes.c_double)

_lib: ctypes.CDLL | None = None
#: One finalizer per registered model address: a freed model leaves the C registry (weakref
#: callbacks run before the MjModel's memory is released, so its address cannot be reused first).
_finalizers: dict[int, weakref.finalize] = {}
_pending: ctypes.c_int | None = None
_callback: object | None = None
_clock: object | None = None
_load_error: str | None = None
_loaded = False


def library_path() -> Path | None:
    """The built ``_kernel`` shared library next to this module, if there is one."""
    return native.extension_path(__file__, "_kernel")


def _load() -> ctypes.CDLL | None:
    global _lib, _callback, _clock, _pending, _load_error, _loaded
    if _loaded:
        return _lib
    _loaded = True
    path = library_path()
    try:
        lib = native.open_extension(path, "_kernel", __file__)
        lib.hapto_param_count.restype = ctypes.c_int
        lib.hapto_param_count.argtypes = []
        if lib.hapto_param_count() != len(PARAM_NAMES):
            raise OSError(
                f"{path.name} packs {lib.hapto_param_count()} parameters, kernel.py "
                f"{len(PARAM_NAMES)}: rebuild it"
            )
        lib.hapto_register.restype = ctypes.c_int
        lib.hapto_register.argtypes = [ctypes.c_void_p, ctypes.c_int, _I, _I, _D, ctypes.c_int]
        lib.hapto_unregister.restype = ctypes.c_int
        lib.hapto_unregister.argtypes = [ctypes.c_void_p]
        lib.hapto_is_registered.restype = ctypes.c_int
        lib.hapto_is_registered.argtypes = [ctypes.c_void_p]
        lib.hapto_registered_count.restype = ctypes.c_int
        lib.hapto_registered_count.argtypes = []
        lib.hapto_any_failure.restype = ctypes.c_int
        lib.hapto_any_failure.argtypes = []
        lib.hapto_take_failure.restype = ctypes.c_int
        lib.hapto_take_failure.argtypes = [
            ctypes.c_void_p,
            _I,
            _D,
            ctypes.POINTER(ctypes.c_void_p),
            _D,
        ]
        lib.hapto_actuator_step.restype = None
        lib.hapto_actuator_step.argtypes = [_D, _D] + [ctypes.c_double] * 4 + [_D]
        lib.hapto_actuator_derivatives.restype = None
        lib.hapto_actuator_derivatives.argtypes = [_D, _D] + [ctypes.c_double] * 3 + [_D]
        callback = ACT_DYN_TYPE(ctypes.cast(lib.hapto_act_dyn, ctypes.c_void_p).value)
        # Optional: a library built before it existed still serves the callbacks.
        no_clock = getattr(lib, "hapto_no_clock", None)
        clock = (
            None if no_clock is None else TIME_TYPE(ctypes.cast(no_clock, ctypes.c_void_p).value)
        )
        pending = ctypes.c_int.in_dll(lib, "hapto_failure_pending")
    except (OSError, AttributeError) as exc:
        _load_error = str(exc)
        warnings.warn(
            f"hapto_sim: compiled hydraulic kernel unavailable, using the Python callbacks "
            f"({_load_error})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    _lib, _callback, _clock, _pending = lib, callback, clock, pending
    return lib


def available() -> bool:
    """Whether the compiled kernel is loaded (warns once, with the reason, if it cannot be)."""
    return _load() is not None


def load_error() -> str | None:
    """Why the kernel could not be loaded, or None."""
    _load()
    return _load_error


def callback_pointer() -> object:
    """The C ``hapto_act_dyn`` as a ctypes function pointer, for ``mujoco.set_mjcb_act_dyn``.

    Always the same object, so ``mujoco.get_mjcb_act_dyn() is callback_pointer()`` tells whether
    it is installed.

    Raises:
        RuntimeError: the kernel is not available.
    """
    if _load() is None:
        raise RuntimeError(f"hydraulic kernel unavailable: {_load_error}")
    return _callback


def clock_pointer() -> object | None:
    """The C ``hapto_no_clock`` (a constant clock) as a ctypes function pointer, for
    ``mujoco.set_mjcb_time``: MuJoCo's profiling timers then cost nothing (see
    :mod:`hapto_sim.hydraulics.callbacks`). Always the same object; None from a library built
    before it existed (rebuild with ``python setup.py build_ext --inplace``).

    Raises:
        RuntimeError: the kernel is not available.
    """
    if _load() is None:
        raise RuntimeError(f"hydraulic kernel unavailable: {_load_error}")
    return _clock


def _require() -> ctypes.CDLL:
    lib = _load()
    if lib is None:
        raise RuntimeError(f"hydraulic kernel unavailable: {_load_error}")
    return lib


def pack(params: ActuatorParams) -> list[float]:
    """One actuator's parameters in :data:`PARAM_NAMES` order (derived values computed by the
    same properties the Python path uses, so they are bitwise equal). A first-order valve packs
    ω_v = 0; frictionless parameters pack σ0 = σ1 = 0.

    Raises:
        ValueError: the friction has F_S > 0 but no stick stiffness/damping yet
            (:meth:`FrictionParams.resolved`).
    """
    v, s, f = params.valve, params.supply, params.friction
    if not f.is_resolved:
        raise ValueError("pack: friction stick stiffness and damping are not resolved")
    frictionless = f.static == 0.0
    return [
        v.spool_gain,
        v.time_constant,
        v.max_voltage,
        v.spool_travel_limit,
        v.overlap,
        v.flow_gain,
        v.area_gradient,
        s.supply_pressure,
        s.tank_pressure,
        s.p_min,
        s.p_max,
        params.area_a,
        params.area_b,
        params.stroke,
        params.line_volume_a,
        params.line_volume_b,
        params.bulk_modulus,
        params.origin,
        f.static,
        f.coulomb,
        f.stribeck_velocity,
        0.0 if frictionless else f.stick_stiffness,  # type: ignore[list-item]
        0.0 if frictionless else f.stick_damping,  # type: ignore[list-item]
        0.0 if v.natural_frequency is None else v.natural_frequency,
        v.damping_ratio,
        _MIN_VOLUME_FRACTION,
        LAMINAR_PRESSURE,
    ]


def _address(obj: object) -> int:
    return int(obj._address)  # type: ignore[attr-defined]


def register_arrays(
    model: mujoco.MjModel,
    actuator_ids: Sequence[int],
    act_adrs: Sequence[int],
    params: Sequence[ActuatorParams],
    mode: int = MODE_AUTO,
) -> None:
    """Register ``model``'s hydraulic actuators with the C registry (replacing any earlier).

    The entry is removed by :func:`unregister`, or automatically when ``model`` is freed.

    Args:
        model: The model whose ``mjcb_act_dyn`` calls the kernel should serve.
        actuator_ids: Actuator ids, one per hydraulic actuator.
        act_adrs: Their activation addresses.
        params: Their parameters.
        mode: :data:`MODE_AUTO` (from ``opt.integrator``, as the Python path), :data:`MODE_STEP`
            or :data:`MODE_DERIV`.
    """
    lib = _require()
    n = len(actuator_ids)
    if not (n == len(act_adrs) == len(params)) or n == 0:
        raise ValueError("register_arrays: ids, addresses and params must have one equal length")
    ids = (ctypes.c_int * n)(*actuator_ids)
    adrs = (ctypes.c_int * n)(*act_adrs)
    flat = [x for p in params for x in pack(p)]
    packed = (ctypes.c_double * len(flat))(*flat)
    address = _address(model)
    rc = lib.hapto_register(address, n, ids, adrs, packed, mode)
    if rc != 0:
        raise RuntimeError(f"hapto_register failed ({rc})")
    fin = _finalizers.get(address)
    if fin is None or not fin.alive:
        _finalizers[address] = weakref.finalize(model, _forget, address)


def _forget(address: int) -> None:
    _finalizers.pop(address, None)
    if _lib is not None:
        _lib.hapto_unregister(address)


def register(handler: RegisteredActuators, mode: int = MODE_AUTO) -> None:
    """Register a handler's model, actuator ids, activation addresses and parameters."""
    register_arrays(handler.model, handler.actuator_ids, handler.act_adrs, handler.params, mode)


def unregister(model: mujoco.MjModel | int) -> bool:
    """Forget a model (or a raw ``mjModel*`` address); True if it was registered."""
    lib = _load()
    if lib is None:
        return False
    address = model if isinstance(model, int) else _address(model)
    fin = _finalizers.pop(address, None)
    if fin is not None:
        fin.detach()
    return bool(lib.hapto_unregister(address))


def is_registered(model: mujoco.MjModel) -> bool:
    """Whether the C registry serves ``model``."""
    lib = _load()
    return lib is not None and bool(lib.hapto_is_registered(_address(model)))


def registered_count() -> int:
    """Number of models in the C registry."""
    lib = _load()
    return 0 if lib is None else int(lib.hapto_registered_count())


def any_failure() -> bool:
    """Whether any registered model has an unread failure (cheap poll)."""
    return _load() is not None and bool(_pending.value)  # type: ignore[union-attr]


def pending_flag() -> ctypes.c_int | None:
    """The C counter of models with an unread failure, read in place (``flag.value``): the
    cheapest poll for a step loop. None if the kernel is unavailable."""
    _load()
    return _pending


def check(model: mujoco.MjModel, names: Sequence[str] | None = None) -> None:
    """Raise :class:`SimulationDiverged` if the C callback recorded a failure for ``model``
    (the record is cleared).

    Args:
        model: The model.
        names: Actuator names in registration order, for the message (default: actuator ids'
            names from the model).
    """
    lib = _load()
    if lib is None:
        return
    index = ctypes.c_int(0)
    time = ctypes.c_double(0.0)
    data_ptr = ctypes.c_void_p(None)
    values = (ctypes.c_double * 6)()
    kind = lib.hapto_take_failure(
        _address(model), ctypes.byref(index), ctypes.byref(time), ctypes.byref(data_ptr), values
    )
    if kind == FAIL_NONE:
        return
    k = index.value
    name = names[k] if names is not None else f"#{k}"
    v = list(values)
    if kind == FAIL_INPUT:
        detail = f"length={v[0]}, velocity={v[1]}, act={v[2:6]}"
    else:
        detail = f"act_dot={v[0:4]}, x_sp={v[4]}, velocity={v[5]}"
    raise SimulationDiverged(
        f"hydraulic actuator {name!r}: non-finite state at t = {time.value:.6g} s ({detail})"
    )


# ----------------------------------------------------------------------------- test entry points
def actuator_step(
    params: ActuatorParams | Sequence[float],
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    dt: float,
    z: float = 0.0,
    v_sp: float = 0.0,
) -> tuple[float, float, float, float, float, float]:
    """The C :func:`hapto_sim.hydraulics.step.actuator_step` (for tests):
    (x_sp', P1', P2', F', z', ẋ_sp')."""
    lib = _require()
    flat = pack(params) if isinstance(params, ActuatorParams) else list(params)
    p = (ctypes.c_double * len(PARAM_NAMES))(*flat)
    state = (ctypes.c_double * 5)(x_sp, p1, p2, z, v_sp)
    out = (ctypes.c_double * 6)()
    lib.hapto_actuator_step(p, state, u, y, velocity, dt, out)
    return out[0], out[1], out[2], out[3], out[4], out[5]


def actuator_derivatives(
    params: ActuatorParams | Sequence[float],
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    z: float = 0.0,
    v_sp: float = 0.0,
) -> tuple[float, float, float, float, float]:
    """The C :func:`hapto_sim.hydraulics.step.actuator_derivatives` (for tests)."""
    lib = _require()
    flat = pack(params) if isinstance(params, ActuatorParams) else list(params)
    p = (ctypes.c_double * len(PARAM_NAMES))(*flat)
    state = (ctypes.c_double * 5)(x_sp, p1, p2, z, v_sp)
    out = (ctypes.c_double * 5)()
    lib.hapto_actuator_derivatives(p, state, u, y, velocity, out)
    return out[0], out[1], out[2], out[3], out[4]


__all__ = [
    "ACT_DYN_TYPE",
    "PARAM_NAMES",
    "available",
    "callback_pointer",
    "check",
    "load_error",
    "pack",
    "register",
    "register_arrays",
    "unregister",
]
