"""MuJoCo's island sleep across a key frame: a run restored from one sleeps as the recorded run did.

The work scenes enable MuJoCo's sleeping islands (``<flag sleep="enable"/>``,
``hapto_sim.assets.work_scene``): a kinematic tree whose velocities stay below
``opt.sleep_tolerance`` for ``mjMINAWAKE`` steps, in an island with no awake tree, is taken out of
the pipeline until something touches it. In the live-line scenes that is the hardware (string,
pins, yoke, nut: one tree without actuators) resting on its seats while the tool is away; the arm
has actuators and never sleeps. A resting step then skips the hardware's geoms and sites, its
seat contacts and their constraint rows, and its part of the mass matrix: ``mj_step`` costs about
0.65× (``benchmarks/scene_speed.py``, ``docs/performance.md``).

What a sleeping tree holds is more than MuJoCo's state (``mjSTATE_INTEGRATION``): the trees'
sleep counters (``mjData.tree_asleep``) and, for a sleeping tree, its position- and
velocity-dependent quantities computed when it fell asleep. A key frame holds the state only, so
a run set back to one would wake everything and continue differently. :class:`SleepRecord` keeps
``tree_asleep`` and the time it belongs to after every step (it lives in the
:class:`~hapto_sim.hydraulics.HydraulicActuators`, so a key frame's engine state holds it, see
:mod:`hapto_sim.logs.engine_state`), and :meth:`SleepRecord.resume`, called before the next
step, rebuilds the rest when MuJoCo's state was set back to the recorded time: every quantity is
recomputed from the state with all trees awake (``mj_forward``: a sleeping tree's qpos and qvel
are those it fell asleep with, so these are the values it kept), then the counters are put back,
and a sleeping tree's ``qacc`` is the one it fell asleep with, which ``qacc_warmstart`` holds. The
resumed run then continues bit for bit (tests/test_island_sleep.py).
"""

from __future__ import annotations

import ctypes

import mujoco

#: ``mjData.tree_asleep`` of a fully awake tree (MuJoCo's ``kAwake``).
AWAKE = -(1 + int(mujoco.mjMINAWAKE))

_update: ctypes._CFuncPtr | None = None  # type: ignore[name-defined]


def enabled(model: mujoco.MjModel) -> bool:
    """Whether ``model`` lets islands sleep (``opt.enableflags`` has ``mjENBL_SLEEP``)."""
    return bool(int(model.opt.enableflags) & int(mujoco.mjtEnableBit.mjENBL_SLEEP))


def update_sleep(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """MuJoCo's ``mj_updateSleep``: the per-body and per-dof sleep arrays from ``tree_asleep``
    (exported by libmujoco, not bound by the Python package)."""
    global _update
    if _update is None:
        from hapto_sim import mujoco_capi

        fn = mujoco_capi.library().mj_updateSleep
        fn.restype = None
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        _update = fn
    _update(model._address, data._address)


class SleepRecord:
    """``mjData.tree_asleep`` after the last step, and the simulation time it belongs to (module
    docstring)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.enabled = enabled(model)
        self.asleep: list[int] = [AWAKE] * model.ntree
        """``tree_asleep`` after the last recorded step (a list: cheaper to compare than an
        array, ~0.3 against ~3 µs, and this runs once per compiled call)."""
        self.time = -1.0
        """The simulation time after that step [s] (-1: none recorded)."""

    def record(self, data: mujoco.MjData) -> None:
        """After a step: keep ``data``'s sleep counters."""
        if self.enabled:
            self.asleep = data.tree_asleep.tolist()
            self.time = data.time

    def resume(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """Before a step: if ``data``'s state was set back to the recorded time (a key frame,
        into a run whose trees are all awake) while trees were asleep then, put them back to
        sleep as they were (module docstring). Returns whether it did.

        Only a restore gives that combination: stepping records the counters, and no code here
        wakes a tree between steps without stepping (which writing a sleeping tree's ``qpos``
        and calling ``mj_forward`` would)."""
        if not self.enabled or data.time != self.time:
            return False
        now = data.tree_asleep.tolist()
        asleep = [int(v) for v in self.asleep]  # also a key frame that stored an array
        if now == asleep or any(v != AWAKE for v in now):
            return False
        mujoco.mj_forward(model, data)  # every tree's quantities from the restored state
        data.tree_asleep[:] = asleep
        update_sleep(model, data)
        for tree, value in enumerate(asleep):
            if value >= 0:  # a sleeping tree's qacc is the one it fell asleep with
                adr = int(model.tree_dofadr[tree])
                dofs = slice(adr, adr + int(model.tree_dofnum[tree]))
                data.qacc[dofs] = data.qacc_warmstart[dofs]
        return True
