"""CPU cost of ``hapto-sim serve``: idle, and with a session running (no browser attached).

    python benchmarks/serve_cpu.py [--json] [--core N] [--seconds 3] [--task b_insert_upper_pin]

Starts the browser trainer's server (viser, the physics pacer, the UI thread) on a free port,
then measures over ``--seconds`` each:

* ``idle_process_cpu``: the whole process' CPU time per wall-clock second with the task loaded
  but not started (target: almost nothing, < 0.02 of a core);
* ``running_physics_cpu``: the physics thread's own CPU share (``Pacer.cpu_fraction``) with the
  session running at 1 kHz, the hand held still (target <= 0.10 of a core);
* ``running_process_cpu``: the whole process, session running;
* ``running_realtime_factor``: the pacer's simulated / wall time while running (should be 1);
* ``running_physics_cpu_per_sim_s``: the physics thread's CPU per simulated second (its share
  divided by the real-time factor: the cost at real time, also when a loaded machine starves it).
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import time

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
            running = _process_cpu(args.seconds)
            assert app.pacer is not None
            physics = app.pacer.cpu_fraction
            rtf = app.pacer.realtime_factor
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
            # per simulated second: what the physics would take at real time (a starved
            # thread falls behind, and its share of wall time then understates the cost)
            "running_physics_cpu_per_sim_s": round(physics / rtf, 4) if rtf > 0 else None,
            "task": args.task,
            "core": core,
            "targets": {"idle_process_cpu": 0.02, "running_physics_cpu": 0.10},
        },
        args.json,
    )


if __name__ == "__main__":
    main()
