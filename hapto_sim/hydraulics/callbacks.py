"""The one place where hapto_sim installs and removes MuJoCo's process-global callbacks.

MuJoCo has one ``mjcb_act_dyn`` per process, but a process may simulate several models. The
callback installed here looks the calling model up in a registry (a ``WeakKeyDictionary`` keyed
on the ``MjModel``) and hands the call to that model's :class:`HydraulicActuators`; a model that
is not registered gets zero activation derivatives, i.e. its user activations stay constant,
exactly as with no callback at all. Two models in one process therefore simulate independently.

Two backends serve the same registry:

* ``"python"``: the Python dispatcher :func:`_act_dyn` and :meth:`HydraulicActuators.act_dyn`,
  the reference;
* ``"c"``: the compiled ``hapto_act_dyn`` of :mod:`hapto_sim.hydraulics.kernel`, the same math
  in C, about 10× cheaper. Handlers that can use it (those with a ``kernel_register()`` method
  returning True) are mirrored into the C registry on :func:`register`; a C callback cannot
  raise inside ``mj_step``, so divergence is recorded and raised by :func:`check` /
  :func:`step` (or :meth:`HydraulicActuators.check`) after the step.

``installed(backend="auto")`` (the default, overridable with the environment variable
``HAPTO_SIM_HYDRAULICS_BACKEND``) picks ``"c"`` when the kernel is loaded and every registered
handler can use it, else ``"python"``; the choice is re-made whenever the registry changes.

While installed, ``mjcb_time`` is the kernel's constant clock too (when the kernel is loaded and
no other ``mjcb_time`` is set): MuJoCo 4 otherwise reads the clock about 30 times per ``mj_step``
for its profiling timers (``mjData.timer``, which then read 0), some 0.5 µs of the work scene's
20 µs step. Nothing in hapto_sim reads those timers, and the physics does not depend on them.

Compiling a model fails while a Python callback is installed (TOOLCHAIN.md); under the C callback
it works (tests/test_hydraulics_kernel.py), but :func:`compile_model` suspends the callback around
compilation either way. Use it (or :func:`suspended`) for every ``MjModel.from_xml_*`` /
``MjSpec.compile`` in a process that steps hydraulics.

Usage::

    model = compile_model(path)
    HydraulicActuators(model, params)          # registers itself
    with installed():
        step(model, data)                      # mj_step, then raise any recorded divergence
"""

from __future__ import annotations

import os
import threading
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal, Protocol

import mujoco

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import kernel

Backend = Literal["auto", "python", "c"]
#: Environment variable giving the default backend of :func:`installed`.
BACKEND_ENV = "HAPTO_SIM_HYDRAULICS_BACKEND"
_BACKENDS = ("auto", "python", "c")


class ActDynHandler(Protocol):
    """What the registry dispatches to: one object per model.

    A handler may also have ``kernel_register() -> bool`` (register itself with the C kernel,
    True on success) and ``check(data)`` (raise a divergence the C kernel recorded).
    """

    def act_dyn(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None: ...


_registry: weakref.WeakKeyDictionary[mujoco.MjModel, ActDynHandler] = weakref.WeakKeyDictionary()
#: Models whose handler is mirrored in the C registry (which forgets a freed model by itself).
_in_kernel: weakref.WeakKeyDictionary[mujoco.MjModel, bool] = weakref.WeakKeyDictionary()
_lock = threading.RLock()
_install_depth = 0
_suspend_depth = 0
_backend_stack: list[str] = []


def _act_dyn(model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> float:
    handler = _registry.get(model)
    if handler is not None:
        handler.act_dyn(model, data, actuator_id)
    return 0.0


def _kernel_drop(model: mujoco.MjModel) -> None:
    if _in_kernel.pop(model, False):
        kernel.unregister(model)


def _kernel_add(model: mujoco.MjModel, handler: ActDynHandler) -> bool:
    hook = getattr(handler, "kernel_register", None)
    if hook is None or not kernel.available() or not hook():
        return False
    _in_kernel[model] = True
    return True


def _c_usable() -> bool:
    """The kernel is loaded and serves every registered model."""
    return kernel.available() and all(m in _in_kernel for m in list(_registry.keys()))


def register(model: mujoco.MjModel, handler: ActDynHandler) -> None:
    """Dispatch ``model``'s user-activation callbacks to ``handler`` (replacing any earlier).

    The handler is mirrored into the C registry when it can use the kernel.

    Raises:
        InvalidInput: the ``"c"`` backend is installed and ``handler`` cannot use it.
    """
    with _lock:
        forced_c = _install_depth > 0 and bool(_backend_stack) and _backend_stack[-1] == "c"
        if forced_c and getattr(handler, "kernel_register", None) is None:
            raise InvalidInput(
                f"{type(handler).__name__} cannot use the compiled hydraulic kernel, but the "
                "'c' backend is installed"
            )
        _kernel_drop(model)
        _registry[model] = handler
        if not _kernel_add(model, handler) and forced_c:
            _registry.pop(model, None)
            raise InvalidInput(f"{type(handler).__name__} failed to register with the kernel")
        _apply()


def unregister(model: mujoco.MjModel) -> None:
    """Stop dispatching for ``model``; its user activations then stay constant."""
    with _lock:
        _registry.pop(model, None)
        _kernel_drop(model)
        _apply()


def handler_for(model: mujoco.MjModel) -> ActDynHandler | None:
    """The handler registered for ``model``, if any."""
    return _registry.get(model)


def _ours(callback: object) -> bool:
    return callback is _act_dyn or (kernel.available() and callback is kernel.callback_pointer())


def _apply() -> None:
    active = _install_depth > 0 and _suspend_depth == 0
    _apply_clock(active)
    if not active:
        mujoco.set_mjcb_act_dyn(None)
        return
    backend = _backend_stack[-1] if _backend_stack else "auto"
    use_c = backend == "c" or (backend == "auto" and _c_usable())
    mujoco.set_mjcb_act_dyn(kernel.callback_pointer() if use_c else _act_dyn)


def _apply_clock(active: bool) -> None:
    """The kernel's constant ``mjcb_time`` while installed (MuJoCo's profiling timers cost
    nothing then); another library's timer callback is left alone."""
    ours = kernel.clock_pointer() if kernel.available() else None
    if ours is None:
        return
    current = mujoco.get_mjcb_time()
    if active and current is None:
        mujoco.set_mjcb_time(ours)
    elif not active and current is ours:
        mujoco.set_mjcb_time(None)


def is_installed() -> bool:
    """Whether the dispatching callback (either backend) is currently set in MuJoCo."""
    return _ours(mujoco.get_mjcb_act_dyn())


def active_backend() -> Literal["python", "c"] | None:
    """Which backend is set in MuJoCo now: ``"python"``, ``"c"``, or None."""
    current = mujoco.get_mjcb_act_dyn()
    if current is _act_dyn:
        return "python"
    if current is not None and _ours(current):
        return "c"
    return None


def default_backend() -> Backend:
    """The backend :func:`installed` uses when none is given (``HAPTO_SIM_HYDRAULICS_BACKEND``,
    else ``"auto"``).

    Raises:
        InvalidInput: the environment variable names no backend.
    """
    value = os.environ.get(BACKEND_ENV, "auto").strip().lower() or "auto"
    if value not in _BACKENDS:
        raise InvalidInput(f"{BACKEND_ENV}={value!r}: expected one of {', '.join(_BACKENDS)}")
    return value  # type: ignore[return-value]


@contextmanager
def installed(backend: Backend | None = None) -> Iterator[None]:
    """Install the dispatching ``mjcb_act_dyn`` for the duration of the block (re-entrant).

    Args:
        backend: ``"auto"`` (C when the kernel serves every registered model, else Python),
            ``"python"`` or ``"c"``. None: the enclosing block's backend, else
            :func:`default_backend`.

    Raises:
        InvalidInput: another library's ``mjcb_act_dyn`` is already set, the backend is unknown,
            or ``"c"`` is asked for and the kernel is unavailable or cannot serve a registered
            model.
    """
    global _install_depth
    with _lock:
        if backend is None:
            backend = _backend_stack[-1] if _backend_stack else default_backend()  # type: ignore[assignment]
        if backend not in _BACKENDS:
            raise InvalidInput(f"unknown hydraulics backend {backend!r} ({', '.join(_BACKENDS)})")
        if backend == "c":
            if not kernel.available():
                raise InvalidInput(
                    f"the compiled hydraulic kernel is unavailable: {kernel.load_error()}"
                )
            if not _c_usable():
                raise InvalidInput("a registered handler cannot use the compiled kernel")
        current = mujoco.get_mjcb_act_dyn()
        if current is not None and not _ours(current):
            raise InvalidInput("another mjcb_act_dyn callback is installed in this process")
        _install_depth += 1
        _backend_stack.append(backend)
        _apply()
    try:
        yield
    finally:
        with _lock:
            _install_depth -= 1
            _backend_stack.pop()
            _apply()


@contextmanager
def suspended() -> Iterator[None]:
    """Remove the callback for the duration of the block (re-entrant), e.g. to compile."""
    global _suspend_depth
    with _lock:
        _suspend_depth += 1
        _apply()
    try:
        yield
    finally:
        with _lock:
            _suspend_depth -= 1
            _apply()


def check(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raise the divergence the C kernel recorded for ``model`` during the last steps, if any.

    A no-op on the Python backend (which raises inside ``mj_step``).

    Raises:
        SimulationDiverged: naming the actuator.
    """
    if model in _in_kernel:
        handler = _registry.get(model)
        checker = getattr(handler, "check", None)
        if checker is not None:
            checker(data)
        else:
            kernel.check(model)


def step(model: mujoco.MjModel, data: mujoco.MjData, nstep: int = 1) -> None:
    """``mujoco.mj_step(model, data, nstep)``, then :func:`check`: a divergence surfaces as
    :class:`~hapto_sim.exceptions.SimulationDiverged` naming the actuator on either backend.

    With nstep > 1 the check runs after the last step; the failure's time is that of the first
    non-finite step (the diverged actuator is frozen from then on).
    """
    mujoco.mj_step(model, data, nstep)
    if kernel.any_failure():
        check(model, data)


def compile_model(
    source: str | Path | mujoco.MjSpec, *, edit: Callable[[mujoco.MjSpec], None] | None = None
) -> mujoco.MjModel:
    """Compile an MJCF file (path), an XML string or an ``MjSpec``, whether or not the
    callbacks are installed.

    Args:
        source: A path to an MJCF file, an XML string, or an ``MjSpec``.
        edit: Optional function that edits the spec before compilation (parameter overrides).

    Raises:
        InvalidInput: the file is missing or MuJoCo rejects the model (the message names it).
    """
    with suspended():
        try:
            if isinstance(source, mujoco.MjSpec):
                spec = source
            elif isinstance(source, Path) or (
                isinstance(source, str) and not source.lstrip().startswith("<")
            ):
                path = Path(source)
                if not path.is_file():
                    raise InvalidInput(f"model file not found: {path}")
                spec = mujoco.MjSpec.from_file(str(path))
            else:
                spec = mujoco.MjSpec.from_string(source)
            if edit is not None:
                edit(spec)
            return spec.compile()
        except (ValueError, mujoco.FatalError) as exc:
            name = source if not isinstance(source, mujoco.MjSpec) else "spec"
            if isinstance(name, str) and name.lstrip().startswith("<"):
                name = "XML string"
            raise InvalidInput(f"cannot compile {name}: {exc}") from exc
