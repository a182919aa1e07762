"""``hapto-sim run``: step any scene headless with its hydraulic actuators installed."""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from hapto_sim.cli.options import (
    MAX_DURATION,
    PROGRESS_AFTER,
    add_duration,
    add_seed,
    checked_duration,
    progress_printer,
)
from hapto_sim.exceptions import InvalidInput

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

Every step is checked for divergence (MuJoCo's instability warnings, and each hydraulic
actuator's stroke, speed and pressures): a diverged run fails with one line naming the joint or
actuator and the time (exit 1). --duration is capped at --max-duration (default 3600 s); runs
longer than 30 s print progress on stderr.

exit codes: 0 ran, 1 the simulation diverged, 2 bad input.
"""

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
    add_duration(p, 5.0, "simulated time")
    p.add_argument("--valves", choices=("hold", "random", "zero"), default="hold",
                   help="valve inputs (default: hold)")  # fmt: skip
    add_seed(p, 0, "seed of the random valve inputs (0)")
    p.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    p.set_defaults(func=run)


def simulate(
    scene: Scene,
    duration: float,
    valves: str = "hold",
    seed: int = 0,
    *,
    max_duration: float = MAX_DURATION,
    progress: Callable[[float], None] | None = None,
) -> dict[str, object]:
    """Step ``scene`` for ``duration`` [s] (at most ``max_duration``); returns the ``--json``
    summary.

    Raises:
        InvalidInput: a duration out of range, or a seed outside 0..2³²−1.
        SimulationDiverged: MuJoCo flagged an instability or an actuator left its bounds.
    """
    import mujoco
    import numpy as np

    from hapto_sim.divergence import DivergenceGuard
    from hapto_sim.hydraulics import installed

    if not (math.isfinite(duration) and 0.0 < duration <= max_duration):
        raise InvalidInput(f"--duration must be in (0, {max_duration:g}] s, got {duration}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise InvalidInput(f"--seed must be an integer in [0, {2**32 - 1}], got {seed!r}")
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
    guard = ha.guard(d) if ha is not None else DivergenceGuard(m, d)
    every = max(1, int(round(1.0 / m.opt.timestep)))
    wall0 = time.perf_counter()
    with installed():
        for k in range(n):
            if valves == "random" and k % hold_steps == 0 and hyd_ids.size:
                d.ctrl[hyd_ids] = rng.uniform(-10.0, 10.0, hyd_ids.size)
            if ha is not None:
                ha.step(d)  # checks the guard
            else:
                mujoco.mj_step(m, d)
                guard.check()
            if site is not None:
                drift = max(drift, float(np.linalg.norm(d.site_xpos[site] - start)))
            if progress is not None and k % every == 0:
                progress(k / n)
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)
    nan = not (
        np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.act))
    )
    return {
        "scene": str(scene.path),
        "duration": n * m.opt.timestep,
        "valves": valves,
        "seed": seed,
        "hydraulic_actuators": list(ha.names) if ha is not None else [],
        "warnings": int(sum(d.warning[i].number for i in range(len(d.warning)))),
        "nan": bool(nan),
        "tool_tip_drift": drift if site is not None and math.isfinite(drift) else None,
        "realtime_factor": n * m.opt.timestep / wall if wall > 0 else None,
    }


def run(args: argparse.Namespace) -> int:
    from hapto_sim.scenes import load_scene

    duration = checked_duration(args)
    scene = load_scene(args.scene)
    progress = progress_printer("  run", not args.json and duration > PROGRESS_AFTER)
    try:
        summary = simulate(
            scene,
            duration,
            args.valves,
            args.seed,
            max_duration=args.max_duration,
            progress=progress,
        )
    finally:
        scene.close()
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(f"scene              {summary['scene']}")
        print(f"hydraulic actuators {', '.join(summary['hydraulic_actuators']) or 'none'}")
        print(f"simulated          {summary['duration']:.3f} s, valves {args.valves}")
        print(f"MuJoCo warnings    {summary['warnings']}")
        print(f"non-finite state   {'YES' if summary['nan'] else 'no'}")
        if summary["tool_tip_drift"] is not None:
            print(f"tool-tip drift     {1e3 * summary['tool_tip_drift']:.4g} mm")
        print(f"real-time factor   {summary['realtime_factor'] or 0.0:.1f}x")
    return 1 if summary["nan"] else 0
