"""CPU cost of the live-line work scene's own ``mj_step``, interleaved against the same scene at
an earlier commit (its MJCF read from git), on the same states.

    python benchmarks/scene_speed.py [--json] [--core N] [--baseline ccdff85] [--tool hook]

The states are those of ``loop_speed.py``'s teleop run (``teleop_loop.py``'s scripted hand on
``scene_<tool>.xml``, one every 50 periods over 5 s): the tool in free space, the string seated
on its four seat contacts (and, since the scenes enable MuJoCo's island sleep, the hardware
asleep on them once it has settled: this checkout's scene starts each chunk from a whole copy of
the loop's ``MjData``, the baseline's from the state, all awake). For each state, in shuffled
order, each model runs ``--steps`` plain ``mj_step`` calls (hydraulic callbacks installed, valve
commands held) from that state; the figures are thread CPU time (``time.thread_time``) per step,
medians over the chunks, and ``ratio`` the median of the per-chunk ratios (robust to a loaded
machine).

* ``scene_us``: this checkout's scene, as ``hapto-sim check`` runs it (with the constant
  ``mjcb_time`` that ``hydraulics.callbacks.installed`` sets: MuJoCo's timers cost nothing);
* ``baseline_us``: the scene file as it was at ``--baseline`` (the mesh files it names must still
  be in ``models/``), with MuJoCo's own clock, as before the constant clock existed;
* ``scene_clock_us``: this scene with MuJoCo's own clock (what the constant clock saves).

Issue #14's first cut of the scene (collision bits, one visual mesh per body and material, the
constant clock) came after ``ccdff85``, the default baseline; a checkout without that commit
(a shallow clone) reports ``baseline_us`` null.
"""

from __future__ import annotations

import argparse
import copy
import random
import subprocess
import time

import mujoco
import numpy as np
from _common import add_common_args, emit, pin_core
from teleop_loop import hand_path, make_loop

from hapto_sim.hydraulics import HydraulicActuators, callbacks, compile_model, kernel
from hapto_sim.paths import MODELS_DIR
from hapto_sim.teleop import TeleopConfig

#: What a state holds (no per-body arrays: the models' body counts may differ).
STATE = (
    mujoco.mjtState.mjSTATE_FULLPHYSICS
    | mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_WARMSTART
)


def teleop_states(
    tool: str, seconds: float = 5.0, every: int = 50
) -> tuple[object, list, list[mujoco.MjData]]:
    """The loop (kept alive), its states along the benchmark hand path, and a whole copy of its
    ``MjData`` at each (what MuJoCo's island sleep keeps beside the state: a sleeping tree's
    counters and quantities, :mod:`hapto_sim.island_sleep`)."""
    cfg = TeleopConfig()
    steps = int(round(seconds / cfg.control_period))
    loop = make_loop(tool, cfg)
    hand = hand_path(cfg, steps)
    m, d = loop.model, loop.data
    states, copies = [], []
    for k in range(0, steps, every):
        loop.run(hand[k : k + every])
        s = np.empty(mujoco.mj_stateSize(m, STATE))
        mujoco.mj_getState(m, d, s, STATE)
        states.append(s)
        copies.append(copy.copy(d))
    return loop, states, copies


def baseline_model(rev: str, tool: str, loop: object) -> tuple[mujoco.MjModel, object] | None:
    """The scene at ``rev`` (None if git cannot show it), with the loop's hydraulics."""
    path = f"models/liveline/scene_{tool}.xml"
    try:
        xml = subprocess.run(
            ["git", "show", f"{rev}:{path}"],
            cwd=MODELS_DIR.parent,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    spec = mujoco.MjSpec.from_string(xml)
    spec.meshdir = str(MODELS_DIR / "liveline")
    model = compile_model(spec)
    hydraulics = loop.hydraulics  # type: ignore[attr-defined]
    return model, HydraulicActuators(
        model, dict(zip(hydraulics.names, hydraulics.params, strict=True))
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--baseline", default="ccdff85", help="git revision of the baseline")
    parser.add_argument("--tool", default="hook", help="tool head: hook, u_tool, socket_wrench")
    parser.add_argument("--steps", type=int, default=50, help="mj_step calls per chunk")
    parser.add_argument("--rounds", type=int, default=6, help="passes over the states")
    args = parser.parse_args()
    core = pin_core(args.core)
    clock = kernel.clock_pointer() if kernel.available() else None
    with callbacks.installed():
        loop, states, copies = teleop_states(args.tool)
        runs: dict[str, tuple[mujoco.MjModel, object | None]] = {
            "scene": (loop.model, clock),  # type: ignore[attr-defined]
            "scene_clock": (loop.model, None),  # type: ignore[attr-defined]
        }
        base = baseline_model(args.baseline, args.tool, loop)
        if base is not None:
            runs["baseline"] = (base[0], None)
        datas = {name: mujoco.MjData(m) for name, (m, _) in runs.items()}
        per_step: dict[str, list[float]] = {name: [] for name in runs}
        rng = random.Random(0)
        try:
            for _ in range(args.rounds):
                for s, whole in zip(states, copies, strict=True):
                    order = list(runs)
                    rng.shuffle(order)
                    for name in order:
                        m, timer = runs[name]
                        d = datas[name]
                        mujoco.set_mjcb_time(timer)
                        if m is loop.model:  # type: ignore[attr-defined]
                            mujoco.mj_copyData(d, m, whole)  # asleep where the loop's was
                        else:  # another model: its state (all trees awake)
                            mujoco.mj_setState(m, d, s, STATE)
                            mujoco.mj_forward(m, d)
                        c0 = time.thread_time()
                        for _ in range(args.steps):
                            mujoco.mj_step(m, d)
                        per_step[name].append(1e6 * (time.thread_time() - c0) / args.steps)
        finally:
            mujoco.set_mjcb_time(clock)  # installed() removes its own clock on exit
        loop.close()  # type: ignore[attr-defined]
    med = {name: float(np.median(v)) for name, v in per_step.items()}
    scene = np.array(per_step["scene"])
    result: dict[str, object] = {
        "scene_us": round(med["scene"], 2),
        "scene_clock_us": round(med["scene_clock"], 2),
        "baseline_us": round(med["baseline"], 2) if "baseline" in med else None,
        "ratio": (
            round(float(np.median(scene / np.array(per_step["baseline"]))), 3)
            if "baseline" in med
            else None
        ),
        "clock_ratio": round(float(np.median(scene / np.array(per_step["scene_clock"]))), 3),
        "ngeom": int(loop.model.ngeom),  # type: ignore[attr-defined]
        "baseline_ngeom": int(base[0].ngeom) if base is not None else None,
        "baseline": args.baseline,
        "states": len(states),
        "core": core,
    }
    emit(result, args.json)


if __name__ == "__main__":
    main()
