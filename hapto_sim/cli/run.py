"""``hapto-sim run``: step any scene headless with its hydraulic actuators installed."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import TYPE_CHECKING

from hapto_sim.exceptions import InvalidInput, SimulationDiverged

if TYPE_CHECKING:  # imported where used: ``hapto-sim --help`` must not load MuJoCo
    from hapto_sim.scenes import Scene

DESCRIPTION = """\
Run a MuJoCo scene of the project headless, with the hydraulic actuator model driving every
actuator declared hydraulic (parameters from the hydraulics.toml beside the scene or in
models/*/). The run starts from the scene's `home` keyframe if it has one.

valve modes:
  hold    every valve closed, starting from the pressures that hold the pose (hydraulic lock)
  zero    every valve closed, starting from zero actuator force (the arm settles onto its oil)
  random  seeded random valve voltages in [-10, 10] V, a new value every 0.1 s per valve
"""

#: MuJoCo warnings (``mjtWarning`` names) that mean the state went non-finite or blew up.
_DIVERGENCE_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL")

#: Hold time of one random valve voltage [s].
RANDOM_HOLD = 0.1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="step any scene headless with the hydraulic actuators installed",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", metavar="SCENE.xml", help="MJCF scene file")
    p.add_argument("--duration", type=float, default=5.0, help="simulated time [s] (5)")
    p.add_argument("--valves", choices=("hold", "random", "zero"), default="hold",
                   help="valve inputs (default: hold)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of the random valve inputs (0)")
    p.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    p.set_defaults(func=run)


def simulate(
    scene: Scene, duration: float, valves: str = "hold", seed: int = 0
) -> dict[str, object]:
    """Step ``scene`` for ``duration`` [s]; returns the ``--json`` summary."""
    import mujoco
    import numpy as np

    from hapto_sim.hydraulics import installed

    if not (math.isfinite(duration) and duration > 0.0):
        raise InvalidInput(f"--duration must be > 0 s, got {duration}")
    m, d = scene.model, scene.data
    scene.reset(hold=valves != "zero")
    ha = scene.hydraulics
    hyd_ids = np.array(ha.actuator_ids if ha is not None else [], dtype=int)
    rng = np.random.default_rng(seed)
    n = int(round(duration / m.opt.timestep))
    hold_steps = max(1, int(round(RANDOM_HOLD / m.opt.timestep)))
    site = scene.tool_tip_site
    start = d.site_xpos[site].copy() if site is not None else None
    drift = 0.0
    nan = False
    wall0 = time.perf_counter()
    with installed():
        for k in range(n):
            if valves == "random" and k % hold_steps == 0 and hyd_ids.size:
                d.ctrl[hyd_ids] = rng.uniform(-10.0, 10.0, hyd_ids.size)
            try:
                if ha is not None:
                    ha.step(d)
                else:
                    mujoco.mj_step(m, d)
            except SimulationDiverged:
                nan = True
                break
            if site is not None:
                drift = max(drift, float(np.linalg.norm(d.site_xpos[site] - start)))
    wall = time.perf_counter() - wall0
    nan = nan or not (
        np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.act))
    )
    bad = [int(getattr(mujoco.mjtWarning, w)) for w in _DIVERGENCE_WARNINGS]
    nan = nan or any(d.warning[w].number > 0 for w in bad)
    return {
        "scene": str(scene.path),
        "duration": n * m.opt.timestep,
        "valves": valves,
        "seed": seed,
        "hydraulic_actuators": list(ha.names) if ha is not None else [],
        "warnings": int(sum(d.warning[i].number for i in range(len(d.warning)))),
        "nan": bool(nan),
        "tool_tip_drift": drift if site is not None else None,
        "realtime_factor": n * m.opt.timestep / wall if wall > 0 else math.inf,
    }


def run(args: argparse.Namespace) -> int:
    from hapto_sim.scenes import load_scene

    scene = load_scene(args.scene)
    try:
        summary = simulate(scene, args.duration, args.valves, args.seed)
    finally:
        scene.close()
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"scene              {summary['scene']}")
        print(f"hydraulic actuators {', '.join(summary['hydraulic_actuators']) or 'none'}")
        print(f"simulated          {summary['duration']:.3f} s, valves {args.valves}")
        print(f"MuJoCo warnings    {summary['warnings']}")
        print(f"non-finite state   {'YES' if summary['nan'] else 'no'}")
        if summary["tool_tip_drift"] is not None:
            print(f"tool-tip drift     {1e3 * summary['tool_tip_drift']:.4g} mm")
        print(f"real-time factor   {summary['realtime_factor']:.1f}x")
    return 1 if summary["nan"] else 0
