"""The one place where hapto_sim installs and removes MuJoCo's process-global callbacks.

MuJoCo has one ``mjcb_act_dyn`` per process, but a process may simulate several models. The
callback installed here looks the calling model up in a registry (a ``WeakKeyDictionary`` keyed
on the ``MjModel``) and hands the call to that model's :class:`HydraulicActuators`; a model that
is not registered gets zero activation derivatives, i.e. its user activations stay constant,
exactly as with no callback at all. Two models in one process therefore simulate independently.

Compiling a model fails while a Python callback is installed (TOOLCHAIN.md), so
:func:`compile_model` suspends the callback around compilation. Use it (or :func:`suspended`)
for every ``MjModel.from_xml_*`` / ``MjSpec.compile`` in a process that steps hydraulics.

Usage::

    model = compile_model(path)
    HydraulicActuators(model, params)          # registers itself
    with installed():
        mujoco.mj_step(model, data)
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

import mujoco

from hapto_sim.exceptions import InvalidInput


class ActDynHandler(Protocol):
    """What the registry dispatches to: one object per model."""

    def act_dyn(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None: ...


_registry: weakref.WeakKeyDictionary[mujoco.MjModel, ActDynHandler] = weakref.WeakKeyDictionary()
_lock = threading.RLock()
_install_depth = 0
_suspend_depth = 0


def _act_dyn(model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> float:
    handler = _registry.get(model)
    if handler is not None:
        handler.act_dyn(model, data, actuator_id)
    return 0.0


def register(model: mujoco.MjModel, handler: ActDynHandler) -> None:
    """Dispatch ``model``'s user-activation callbacks to ``handler`` (replacing any earlier)."""
    with _lock:
        _registry[model] = handler


def unregister(model: mujoco.MjModel) -> None:
    """Stop dispatching for ``model``; its user activations then stay constant."""
    with _lock:
        _registry.pop(model, None)


def handler_for(model: mujoco.MjModel) -> ActDynHandler | None:
    """The handler registered for ``model``, if any."""
    return _registry.get(model)


def _apply() -> None:
    active = _install_depth > 0 and _suspend_depth == 0
    mujoco.set_mjcb_act_dyn(_act_dyn if active else None)


def is_installed() -> bool:
    """Whether the dispatching callback is currently set in MuJoCo."""
    return mujoco.get_mjcb_act_dyn() is _act_dyn


@contextmanager
def installed() -> Iterator[None]:
    """Install the dispatching ``mjcb_act_dyn`` for the duration of the block (re-entrant).

    Raises:
        InvalidInput: another library's ``mjcb_act_dyn`` is already set.
    """
    global _install_depth
    with _lock:
        current = mujoco.get_mjcb_act_dyn()
        if current is not None and current is not _act_dyn:
            raise InvalidInput("another mjcb_act_dyn callback is installed in this process")
        _install_depth += 1
        _apply()
    try:
        yield
    finally:
        with _lock:
            _install_depth -= 1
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
