"""CPU cost of the 1 kHz teleoperation loop and of a headless check step, each interleaved
against bare ``mj_step`` on the same live-line scene in one run.

    python benchmarks/loop_speed.py [--json] [--core N] [--seconds 5] [--task b_insert_upper_pin]

* **teleop**: :class:`~hapto_sim.teleop.TeleopLoop` on ``models/liveline/scene_hook.xml`` with a
  guidance line fixture, the scripted hand of ``teleop_loop.py`` (along the line in 3 s, then
  held), ``--seconds`` simulated, driven as the headless tools drive it: one
  :meth:`~hapto_sim.teleop.TeleopLoop.run` call per chunk of hand targets, which runs the
  compiled whole step (:mod:`hapto_sim.teleop.fast_step`) and returns the chunk's recording.
  Beside it, on fresh loops over the same hand path: ``teleop_step_call_us``, one
  :meth:`~hapto_sim.teleop.TeleopLoop.step` call per period (the compiled step too, plus a
  Python call, the state hand-over and a :class:`~hapto_sim.teleop.StepRecord` each period:
  what ``serve`` and the session engine pay), and ``teleop_python_us``, the Python reference
  step (``TeleopConfig.compiled_step = False``).
* **check**: one task of ``tasks/`` with its scripted operator, scoring and the session log (to a
  temporary file), as ``hapto-sim check`` runs it: the session engine's block step
  (:meth:`~hapto_sim.session.Session.step_block`, ``--block`` periods, default
  :data:`~hapto_sim.session.run.BLOCK_PERIODS`, driven by ``headless.step_source`` in batches of
  up to :data:`~hapto_sim.session.run.BATCH_PERIODS`; ``--block 1``: period by period, the
  reference engine).
  Its chunks are ``--check-chunk`` periods, by default the log's key-frame interval (1 s): the
  session log does most of its encoding once a second (the key frame, the gathered rows, the
  chunk's compression), so a shorter chunk would leave that work out of the median.
* **bare**: after every chunk of loop steps, the same number of plain ``mj_step``
  calls (hydraulic callbacks installed, valve commands held) on a copy of the loop's state, so
  both see the same states.

All figures are thread CPU time (``time.thread_time``) per 1 ms control step; the chunks are
interleaved so machine load hits both sides alike. The ``*_us`` figures are medians over the
chunks and ``overhead_ratio`` the median of the per-chunk ratios (robust to a loaded machine);
``*_mean_us`` are the plain means. Prints {bare_mj_step_us, teleop_step_us,
check_step_us, teleop_rtf_cpu, check_rtf_cpu, overhead_ratio, ...}; targets: teleop_rtf_cpu >=
50, check_rtf_cpu >= 30, overhead_ratio (teleop / bare on the teleop scene) <= 1.5.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from _common import add_common_args, emit, pin_core
from teleop_loop import hand_path, make_loop

from hapto_sim.hydraulics import callbacks
from hapto_sim.logs.layout import KEYFRAME_INTERVAL
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import Command, Inputs, ScriptedInputs, Session, SessionState
from hapto_sim.session.headless import step_source
from hapto_sim.session.run import BLOCK_PERIODS
from hapto_sim.tasks import load_task
from hapto_sim.teleop import TeleopConfig


class Interleaved:
    """Accumulates thread CPU time of loop chunks and of bare ``mj_step`` chunks."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, physics_steps: int) -> None:
        self.model, self.data = model, data
        self.scratch = mujoco.MjData(model)
        self.physics_steps = physics_steps
        self.loop_cpu = self.bare_cpu = 0.0
        self.loop_steps = self.bare_steps = 0
        self.loop_chunks: list[float] = []
        self.bare_chunks: list[float] = []

    def chunk(
        self, step: Callable[[int], None], start: int, n: int, *, block: bool = False
    ) -> None:
        """Run ``step(k)`` for k in [start, start + n) (``block``: one ``step(start)`` call
        runs the whole chunk), then n bare control periods."""
        c0 = time.thread_time()
        if block:
            step(start)
        else:
            for k in range(start, start + n):
                step(k)
        dt_loop = time.thread_time() - c0
        self.loop_cpu += dt_loop
        self.loop_steps += n
        m, s = self.model, self.scratch
        mujoco.mj_copyData(s, m, self.data)
        mj_step = mujoco.mj_step
        reps = n * self.physics_steps
        c0 = time.thread_time()
        for _ in range(reps):
            mj_step(m, s)
        dt_bare = time.thread_time() - c0
        self.bare_cpu += dt_bare
        self.bare_steps += n
        self.loop_chunks.append(1e6 * dt_loop / n)
        self.bare_chunks.append(1e6 * dt_bare / n)

    @property
    def loop_us(self) -> float:
        """Median over the chunks of the loop's CPU time per step [µs]."""
        return float(np.median(self.loop_chunks))

    @property
    def bare_us(self) -> float:
        """Median over the chunks of bare mj_step's CPU time per control period [µs]."""
        return float(np.median(self.bare_chunks))

    @property
    def ratio(self) -> float:
        """Median over the chunks of loop / bare (each pair measured back to back)."""
        return float(np.median(np.array(self.loop_chunks) / np.array(self.bare_chunks)))

    @property
    def loop_mean_us(self) -> float:
        return 1e6 * self.loop_cpu / max(self.loop_steps, 1)


def measure_teleop(seconds: float, chunk: int) -> dict[str, object]:
    cfg = TeleopConfig()
    steps = int(round(seconds / cfg.control_period))
    hand = hand_path(cfg, steps)
    out: dict[str, object] = {"steps": steps}
    modes = (("run", cfg), ("call", cfg), ("python", replace(cfg, compiled_step=False)))
    for mode, config in modes:
        loop = make_loop("hook", config)
        meter = Interleaved(loop.model, loop.data, loop.physics_steps)
        with loop:
            for k0 in range(0, steps, chunk):
                n = min(chunk, steps - k0)
                if mode == "run":
                    meter.chunk(lambda k, n=n, lp=loop: lp.run(hand[k : k + n]), k0, n, block=True)
                else:
                    meter.chunk(lambda k, lp=loop: lp.step(hand[k]), k0, n)
        fast = loop._fast
        loop.close()
        if mode == "run":
            out.update(
                teleop_step_us=meter.loop_us,
                teleop_bare_us=meter.bare_us,
                teleop_ratio=meter.ratio,
                teleop_mean_us=meter.loop_mean_us,
                teleop_compiled_fraction=0.0 if fast is None else fast.periods / steps,
            )
        elif mode == "call":
            out.update(teleop_step_call_us=meter.loop_us, teleop_step_call_ratio=meter.ratio)
        else:
            out.update(teleop_python_us=meter.loop_us, teleop_python_ratio=meter.ratio)
    return out


def measure_check(task_name: str, chunk: int | None, block: int) -> dict[str, object]:
    task = load_task(TASKS_DIR / f"{task_name}.toml")
    chunk = chunk or round(task.control_rate * KEYFRAME_INTERVAL)  # one key frame per chunk
    with tempfile.TemporaryDirectory() as tmp:
        session = Session(task, log_dir=Path(tmp), block_periods=block)
        session.start()
        run = session.run
        source = ScriptedInputs(run)
        dt = 1.0 / task.control_rate
        n = int(round(min(source.end_time, task.timeout) / dt))
        meter = Interleaved(run.model, run.data, run.loop.physics_steps)

        def steps(k0: int, count: int) -> None:  # as hapto-sim check: drive()'s step_source
            done = 0
            while done < count and session.state is SessionState.RUNNING:
                used = step_source(session, source)
                if used == 0:
                    break
                done += used

        with callbacks.installed():
            for k0 in range(0, n, chunk):
                c = min(chunk, n - k0)
                meter.chunk(lambda k, c=c: steps(k, c), k0, c, block=True)
            session.step(Inputs(np.zeros(3), commands=(Command.FINISH,)))
        result = session.result
        assert result is not None
        session.close()
    return {
        "check_step_us": meter.loop_us,
        "check_bare_us": meter.bare_us,
        "check_ratio": meter.ratio,
        "check_mean_us": meter.loop_mean_us,
        "check_task": task_name,
        "check_steps": n,
        "check_completed": result.completed,
        "check_block_periods": run.block_periods,
        "check_chunk_periods": chunk,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated teleop time [s]")
    parser.add_argument("--task", default="b_insert_upper_pin", help="task of tasks/ to check")
    parser.add_argument("--chunk", type=int, default=100, help="teleop steps per interleaved chunk")
    parser.add_argument(
        "--check-chunk",
        type=int,
        default=None,
        help="check periods per interleaved chunk (default: the log's key-frame interval, so "
        "that every chunk pays its share of the once-a-second log work)",
    )
    parser.add_argument(
        "--block", type=int, default=BLOCK_PERIODS, help="periods per block of the check"
    )
    args = parser.parse_args()
    core = pin_core(args.core)
    with callbacks.installed():
        backend = callbacks.active_backend()
    teleop = measure_teleop(args.seconds, args.chunk)
    if args.check_chunk is not None and args.check_chunk < 1:
        parser.error(f"--check-chunk must be at least 1 (got {args.check_chunk})")
    check = measure_check(args.task, args.check_chunk, args.block)
    period_us = 1e3
    bare = float(teleop["teleop_bare_us"])  # type: ignore[arg-type]
    t_us = float(teleop["teleop_step_us"])  # type: ignore[arg-type]
    c_us = float(check["check_step_us"])  # type: ignore[arg-type]
    result: dict[str, object] = {
        "bare_mj_step_us": round(bare, 2),
        "teleop_step_us": round(t_us, 2),
        "check_step_us": round(c_us, 2),
        "teleop_rtf_cpu": round(period_us / t_us, 1),
        "check_rtf_cpu": round(period_us / c_us, 1),
        "overhead_ratio": round(float(teleop["teleop_ratio"]), 2),  # type: ignore[arg-type]
        "teleop_mean_us": round(float(teleop["teleop_mean_us"]), 2),  # type: ignore[arg-type]
        "teleop_compiled_fraction": round(float(teleop["teleop_compiled_fraction"]), 4),  # type: ignore[arg-type]
        "teleop_step_call_us": round(float(teleop["teleop_step_call_us"]), 2),  # type: ignore[arg-type]
        "teleop_step_call_ratio": round(float(teleop["teleop_step_call_ratio"]), 2),  # type: ignore[arg-type]
        "teleop_python_us": round(float(teleop["teleop_python_us"]), 2),  # type: ignore[arg-type]
        "teleop_python_ratio": round(float(teleop["teleop_python_ratio"]), 2),  # type: ignore[arg-type]
        "check_mean_us": round(float(check["check_mean_us"]), 2),  # type: ignore[arg-type]
        "check_bare_mj_step_us": round(float(check["check_bare_us"]), 2),  # type: ignore[arg-type]
        "check_overhead_ratio": round(float(check["check_ratio"]), 2),  # type: ignore[arg-type]
        "check_task": check["check_task"],
        "check_completed": check["check_completed"],
        "check_block_periods": check["check_block_periods"],
        "check_chunk_periods": check["check_chunk_periods"],
        "teleop_steps": teleop["steps"],
        "check_steps": check["check_steps"],
        "backend": backend,
        "core": core,
        "targets": {"teleop_rtf_cpu": 50, "check_rtf_cpu": 30, "overhead_ratio": 1.5},
    }
    emit(result, args.json)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
