"""Key frames: the full MuJoCo integration state, by named component.

A key frame holds everything ``mj_step`` reads from ``MjData`` (MuJoCo's ``mjSTATE_INTEGRATION``:
time, qpos, qvel, act, warm start, ctrl, applied forces, equality activations, mocap poses, user
data, plugin state), so setting it back and stepping with the same inputs continues the run
bit for bit. Components are stored separately (``qpos``, ``qvel``, ``act``, ...), which is what
makes them plottable as fields of the log's ``/keyframe`` topic; components of size 0 in the
model are left out.
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from hapto_sim.exceptions import InvalidInput

#: ``mjSTATE_INTEGRATION``'s single-bit components in MuJoCo's order, as (name, bit).
COMPONENTS: tuple[tuple[str, int], ...] = tuple(
    sorted(
        (
            (name.removeprefix("mjSTATE_").lower(), int(getattr(mujoco.mjtState, name).value))
            for name in dir(mujoco.mjtState)
            if name.startswith("mjSTATE_")
            and (bit := int(getattr(mujoco.mjtState, name).value))
            and bit & (bit - 1) == 0
            and bit & int(mujoco.mjtState.mjSTATE_INTEGRATION.value)
        ),
        key=lambda c: c[1],
    )
)
INTEGRATION = int(mujoco.mjtState.mjSTATE_INTEGRATION.value)
"""MuJoCo's ``mjSTATE_INTEGRATION``: everything ``mj_step`` reads from ``MjData``."""


def component_sizes(model: mujoco.MjModel) -> dict[str, int]:
    """Component name → number of values in ``model`` (components of size 0 left out)."""
    sizes = {name: int(mujoco.mj_stateSize(model, bit)) for name, bit in COMPONENTS}
    return {k: v for k, v in sizes.items() if v}


def flat_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The integration state as one vector (``mj_getState``; components in :data:`COMPONENTS`
    order, as :func:`capture` splits them)."""
    full = np.empty(mujoco.mj_stateSize(model, INTEGRATION))
    mujoco.mj_getState(model, data, full, INTEGRATION)
    return full


def capture(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    """The integration state of ``data`` by component (copies)."""
    full = flat_state(model, data)
    out: dict[str, np.ndarray] = {}
    i = 0
    for name, bit in COMPONENTS:
        n = int(mujoco.mj_stateSize(model, bit))
        if n:
            out[name] = full[i : i + n].copy()
        i += n
    return out


def restore(
    model: mujoco.MjModel, data: mujoco.MjData, components: Mapping[str, np.ndarray]
) -> None:
    """Set ``data``'s integration state from :func:`capture`'s output (then ``mj_forward`` is
    not needed: the next ``mj_step`` recomputes everything from it).

    Raises:
        InvalidInput: a component is missing or has the wrong size for ``model``.
    """
    sizes = component_sizes(model)
    parts = []
    for name, n in sizes.items():
        v = np.asarray(components.get(name, ()), dtype=float).ravel()
        if v.size != n:
            raise InvalidInput(
                f"key frame component {name!r} has {v.size} values, the model needs {n}"
            )
        parts.append(v)
    unknown = sorted(set(components) - set(sizes))
    if unknown:
        raise InvalidInput(f"key frame has components {unknown} the model does not have")
    full = np.concatenate(parts) if parts else np.zeros(0)
    mujoco.mj_setState(model, data, full, INTEGRATION)
