"""Real-time factor of the 1 kHz teleoperation loop (Fig. 4.1) on the live-line work scene.

    python benchmarks/teleop_loop.py [--json] [--seconds 5] [--tool hook] [--repeats 3]

Scene: ``models/liveline/scene_<tool>.xml`` (the arm with the hot stick and a tool head in front
of the live-line structures; contacts on). A scripted hand moves the tool tip along a guidance
line fixture (0.25 m ahead, 0.15 m aside, in 3 s, then holds), so every stage of the loop runs:
haptic device (3.1), fixture force, clutched mapping, IK, six NPI controllers, hydraulic MuJoCo
step, recording. Pinned to one core (the least-loaded, or ``--core``); the loop is rebuilt and
re-run ``--repeats`` times and the fastest run counts (the least disturbed by other load).

Prints {realtime_factor, us_per_step, ...}: ``realtime_factor`` = simulated / wall time of the
whole loop (target >= 10 on one core); ``realtime_factor_cpu`` uses this thread's CPU time
instead of wall time; the per-stage figures come from separate timing loops of each stage
(same scene and state) and show where the time goes; the tracking figures are those of the
timed run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import callbacks
from hapto_sim.teleop import TeleopConfig, TeleopLoop, compile_work_scene
from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath

LINE_VECTOR = np.array([0.25, -0.15, 0.0])


def hand_path(cfg: TeleopConfig, steps: int) -> np.ndarray:
    """Master hand targets (steps, 3): along the line in 3 s after 0.5 s, then hold."""
    start = np.array(cfg.start_tip)
    t = np.arange(steps) * cfg.control_period
    s = np.clip((t - 0.5) / 3.0, 0.0, 1.0)
    return cfg.mapping.to_master(start + np.outer(s, LINE_VECTOR))


def make_loop(tool: str, cfg: TeleopConfig) -> TeleopLoop:
    start = np.array(cfg.start_tip)
    fixture = GuidanceFixture(LinePath(start, start + LINE_VECTOR))
    return TeleopLoop(compile_work_scene(tool), fixture, config=cfg)


def stage_timings(loop: TeleopLoop, n: int = 2000) -> tuple[dict[str, float], str | None]:
    """Mean cost [µs] of each stage, timed alone at the loop's current state, and the hydraulic
    callback backend in use ("c" or "python")."""
    dev = loop.device
    hand = dev.position.copy()
    q = loop._q_ik.copy()
    target = loop.ik.tip_position(q) + np.array([1e-4, 0.0, 0.0])
    stages = {
        "device_us": lambda: dev.step(hand, np.zeros(3)),
        "fixture_us": lambda: loop.master_fixtures.evaluate(dev.position, dev.velocity),
        "mapping_us": lambda: loop.clutched_mapping.slave_target(dev.position),
        "ik_us": lambda: loop.ik.solve(target, q),
        "npi_6_joints_us": lambda: [c.update(0.0, 0.0) for c in loop.controllers],
        "mj_step_us": lambda: loop.hydraulics.step(loop.data),
    }
    out = {}
    with callbacks.installed():
        backend = callbacks.active_backend()
        for name, fn in stages.items():
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            out[name] = (time.perf_counter() - t0) / n * 1e6
    return out, backend


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated time [s]")
    parser.add_argument("--tool", default="hook", help="tool head: hook, u_tool, socket_wrench")
    parser.add_argument("--repeats", type=int, default=3, help="runs; the fastest counts")
    args = parser.parse_args()
    core = pin_core(args.core)
    cfg = TeleopConfig()
    steps = int(round(args.seconds / cfg.control_period))
    hand = hand_path(cfg, steps)
    best_wall, best_cpu, rec, last = float("inf"), float("inf"), None, None
    for _ in range(max(1, args.repeats)):
        loop = make_loop(args.tool, cfg)
        w0, c0 = time.perf_counter(), time.thread_time()
        run = loop.run(hand)
        wall, cpu = time.perf_counter() - w0, time.thread_time() - c0
        if wall < best_wall:
            best_wall, rec = wall, run
        best_cpu = min(best_cpu, cpu)
        if last is not None:
            last.close()
        last = loop
    assert rec is not None and last is not None
    sim = steps * cfg.control_period
    err = np.linalg.norm(rec.tip_error, axis=1)
    settle = int(round(0.5 / cfg.control_period))
    result: dict[str, object] = {
        "realtime_factor": sim / best_wall,
        "realtime_factor_cpu": sim / best_cpu,
        "us_per_step": best_wall / steps * 1e6,
        "steps": steps,
        "simulated_s": sim,
        "tool": args.tool,
        "core": core,
        "max_tip_error_mm": float(err[settle:].max() * 1e3),
        "mean_tip_error_mm": float(err[settle:].mean() * 1e3),
        "max_valve_V": float(np.abs(rec.valve).max()),
        "valve_saturated": bool(rec.valve_saturated.any()),
        "ik_reached_all": bool(rec.ik_reached.all()),
    }
    stages, backend = stage_timings(last)
    result["backend"] = backend
    result.update({k: round(v, 2) for k, v in stages.items()})
    last.close()
    emit(result, args.json)


if __name__ == "__main__":
    main()
