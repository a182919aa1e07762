"""Cost of the clearance predicate per 10-period block in a headless check, in place.

    python benchmarks/clearance_cost.py [--json] [--task b_insert_upper_pin ...] [--core N]

Runs one check of each task as ``hapto-sim check`` does (the session engine's block step, the
scripted operator, the log written) and times every call of ``Clearance._observe`` where the
engine makes it, right after each block's ``mj_step``s (cold caches: the cost that counts).
A call is a few µs, less than two reads of the thread CPU clock (a system call here), so each
call is timed in wall time (``perf_counter_ns``, its own cost measured and taken off) and
summarised robustly: ``clearance_median_us`` and ``clearance_trimmed_us`` (the mean of the
fastest 95 %, which drops the calls another process interrupted) per block; the whole run's
thread CPU per period beside it (``check_us_per_period``). It patches nothing but the timing
wrapper, so it runs on older checkouts too: A/B against another tree by alternating
``PYTHONPATH`` (interleaved, several runs; compare within pairs).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import Command, Inputs, ScriptedInputs, Session, SessionState
from hapto_sim.session.headless import BLOCK_PERIODS, step_source
from hapto_sim.tasks import load_task, predicates


def _clock_cost() -> float:
    """The cost of a pair of ``perf_counter_ns`` reads [ns] (least of five)."""
    pc, best = time.perf_counter_ns, float("inf")
    for _ in range(5):
        t0 = pc()
        for _ in range(10_000):
            pc()
            pc()
        best = min(best, (pc() - t0) / 10_000)
    return best


def measure(task_name: str, clock_ns: float) -> dict[str, Any]:
    """One check of ``task_name`` with every ``Clearance._observe`` call timed."""
    pc = time.perf_counter_ns
    calls: list[int] = []
    observe = predicates.Clearance._observe

    def timed(self: Any, data: Any, t: float, extra: Any) -> None:
        t0 = pc()
        observe(self, data, t, extra)
        calls.append(pc() - t0)

    predicates.Clearance._observe = timed  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            session = Session(
                load_task(TASKS_DIR / f"{task_name}.toml"),
                log_dir=Path(tmp),
                block_periods=BLOCK_PERIODS,
            )
            session.start()
            run = session.run
            source = ScriptedInputs(run)
            c0, n0 = time.thread_time(), run.steps
            with callbacks.installed():
                while session.state is SessionState.RUNNING and step_source(session, source):
                    pass
            cpu, periods = time.thread_time() - c0, run.steps - n0
            session.step(Inputs(np.zeros(3), commands=(Command.FINISH,)))
            session.close()
    finally:
        predicates.Clearance._observe = observe  # type: ignore[method-assign]
    ns = np.sort(np.array(calls, dtype=float)) - clock_ns
    return {
        "clearance_median_us": float(np.median(ns)) / 1e3,
        "clearance_trimmed_us": float(ns[: max(1, int(0.95 * len(ns)))].mean()) / 1e3,
        "clearance_mean_us": float(ns.mean()) / 1e3,
        "blocks": len(calls),
        "check_us_per_period": cpu / periods * 1e6,
        "compiled": predicates.judge_kernels() is not None,
    }


def main() -> None:
    parser = add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    parser.add_argument("--task", action="append", help="task name (repeat; default two)")
    args = parser.parse_args()
    core = pin_core(args.core)
    clock_ns = _clock_cost()
    tasks = args.task or ["b_insert_upper_pin", "d_disconnect_upper"]
    result: dict[str, Any] = {"core": core, "clock_pair_ns": clock_ns}
    for name in tasks:
        for key, value in measure(name, clock_ns).items():
            result[f"{name}.{key}"] = value
    emit(result, args.json)


if __name__ == "__main__":
    main()
