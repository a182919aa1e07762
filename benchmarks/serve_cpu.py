"""CPU cost of ``hapto-sim serve``: idle, and with a session running (no browser attached).

    python benchmarks/serve_cpu.py [--json] [--core N] [--seconds 3] [--task b_insert_upper_pin]

Starts the browser trainer's server (viser, the physics pacer, the UI thread) on a free port,
then measures over ``--seconds`` each:

* ``idle_process_cpu``: the whole process' CPU time per wall-clock second with the task loaded
  but not started (target: almost nothing, < 0.02 of a core);
* ``running_physics_cpu``: the physics thread's own CPU share (its ``time.thread_time`` per
  wall-clock second, from ``Pacer.last_sample``) with the session running at 1 kHz, the hand
  held still;
* ``running_process_cpu``: the whole process, session running;
* ``running_realtime_factor``: the pacer's simulated / wall time while running (should be 1);
* ``running_dropped_periods``: periods the pacer dropped meanwhile (a backlog it could not
  catch up: should be 0);
* ``running_physics_cpu_per_sim_s``: the physics thread's CPU per simulated second (its share
  divided by the real-time factor: the cost at real time, also when a loaded machine starves it;
  target <= 0.10);
* ``dragging_physics_cpu_per_sim_s``, ``dragging_realtime_factor``: the same while the hand is
  dragged as a browser drags the gizmo, a new target every 1/60 s through
  ``ServeApp.on_hand_moved`` (a 2 cm circle at 0.5 Hz, world);
* ``drag_to_physics_median_ms``, ``drag_to_physics_p95_ms``, ``drag_to_physics_mean_ms``:
  over those drags (each one), from the input to the end of the physics block that used it
  (``ServeApp.drag_to_physics``; the physics takes an input within one frame, 20 ms, and the
  drags in the meantime with it: of two drags a wake takes, the first waited ~20 ms and the
  second ~3, so the median falls anywhere between the two and the mean says more).
"""

from __future__ import annotations

import argparse
import math
import socket
import tempfile
import threading
import time

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.paths import TASKS_DIR
from hapto_sim.ui.app import ServeApp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _process_cpu(seconds: float) -> float:
    c0, w0 = time.process_time(), time.perf_counter()
    time.sleep(seconds)
    return (time.process_time() - c0) / (time.perf_counter() - w0)


#: Hand targets per second of the dragging phase (a browser's gizmo events, ~60 Hz).
DRAG_RATE = 60.0


def _drag(app: ServeApp, seconds: float) -> tuple[float, float]:
    """Drag the hand for ``seconds`` from another thread; returns the physics thread's CPU
    per simulated second and the real-time factor over the drag."""
    pacer = app.pacer
    assert pacer is not None
    centre = app.hand_world_position()
    stop = threading.Event()

    def drags() -> None:
        t0 = next_t = time.perf_counter()
        while not stop.is_set():
            a = 2.0 * math.pi * 0.5 * (time.perf_counter() - t0)
            offset = np.array([0.02 * math.cos(a) - 0.02, 0.02 * math.sin(a), 0.0])
            app.on_hand_moved(app.controller_id, centre + offset)
            next_t += 1.0 / DRAG_RATE
            stop.wait(max(next_t - time.perf_counter(), 0.0))

    thread = threading.Thread(target=drags, name="bench-drag", daemon=True)
    thread.start()
    try:
        time.sleep(0.5)  # the drag under way
        app.drag_to_physics.reset()
        w0, n0, c0 = pacer.last_sample
        time.sleep(seconds)
        w1, n1, c1 = pacer.last_sample
    finally:
        stop.set()
        thread.join(2.0)
    if n1 <= n0 or w1 <= w0:
        return math.inf, 0.0
    return (c1 - c0) / ((n1 - n0) * pacer.period), (n1 - n0) * pacer.period / (w1 - w0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--task", default="b_insert_upper_pin")
    args = parser.parse_args()
    core = pin_core(args.core)
    with tempfile.TemporaryDirectory() as logs:
        app = ServeApp(TASKS_DIR / f"{args.task}.toml", port=_free_port(), log_dir=logs)
        app.start()
        try:
            time.sleep(1.0)  # start-up settles
            idle = _process_cpu(args.seconds)
            app.start_session(None)
            time.sleep(1.0)
            assert app.pacer is not None
            w0, n0, c0 = app.pacer.last_sample
            dropped = app.pacer.dropped
            running = _process_cpu(args.seconds)
            w1, n1, c1 = app.pacer.last_sample
            dropped = app.pacer.dropped - dropped
            # over the whole span (the pacer's own measures cover only its last second)
            physics = (c1 - c0) / (w1 - w0) if w1 > w0 else 0.0
            rtf = (n1 - n0) * app.pacer.period / (w1 - w0) if w1 > w0 else 0.0
            dragging, drag_rtf = _drag(app, args.seconds)
            latency = app.drag_to_physics
            drag_median, drag_p95, drag_mean = latency.median(), latency.p95(), latency.mean()
            app.pause_session(None)
            time.sleep(0.5)
            paused = _process_cpu(args.seconds)
        finally:
            app.stop()
    emit(
        {
            "idle_process_cpu": round(idle, 4),
            "paused_process_cpu": round(paused, 4),
            "running_physics_cpu": round(physics, 4),
            "running_process_cpu": round(running, 4),
            "running_realtime_factor": round(rtf, 3),
            "running_dropped_periods": dropped,
            # per simulated second: what the physics would take at real time (a starved
            # thread falls behind, and its share of wall time then understates the cost)
            "running_physics_cpu_per_sim_s": round(physics / rtf, 4) if rtf > 0 else None,
            "dragging_physics_cpu_per_sim_s": round(dragging, 4)
            if math.isfinite(dragging)
            else None,
            "dragging_realtime_factor": round(drag_rtf, 3),
            "drag_to_physics_median_ms": _ms(drag_median),
            "drag_to_physics_p95_ms": _ms(drag_p95),
            "drag_to_physics_mean_ms": _ms(drag_mean),
            "task": args.task,
            "core": core,
            "targets": {
                "idle_process_cpu": 0.02,
                "paused_process_cpu": 0.02,
                "running_physics_cpu_per_sim_s": 0.10,
                "dragging_physics_cpu_per_sim_s": 0.10,
            },
        },
        args.json,
    )


def _ms(seconds: float | None) -> float | None:
    return round(1e3 * seconds, 2) if seconds is not None else None


if __name__ == "__main__":
    main()
