"""Sweep throughput: the same small sweep serially (``--jobs 1``, in this process) and on a
local Ray with ``--jobs N``, interleaved, in one run.

Speed-up is a wall-clock quantity (that is what parallel workers buy), so it is the ratio of wall
times; the CPU time of the serial pass (``time.thread_time``) is printed beside it, and the
parallel pass' CPU time is the sum of its workers' per-run ``cpu_time``. The rows of the two
passes are compared: they must be identical, timings aside.

    python benchmarks/sweep_throughput.py [--jobs 2] [--seeds 24] [--repeats 1] [--json]
    → {runs, wall_s, runs_per_min, speedup_vs_serial, serial_wall_s, serial_cpu_s, ...}
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import emit  # noqa: E402

from hapto_sim.sweep import expand, load_sweep  # noqa: E402
from hapto_sim.sweep.execute import execute  # noqa: E402

TIMING = ("wall_time", "cpu_time", "log")


def _sweep_file(tmp: Path, seeds: int) -> Path:
    p = tmp / "bench.toml"
    tasks = [ROOT / "tasks/c_pull_upper_pin.toml", ROOT / "tasks/b_insert_upper_pin.toml"]
    p.write_text(
        f"[sweep]\ntasks = [{', '.join(repr(str(t)) for t in tasks)}]\nseeds = {seeds}\n"
        'keep_logs = "none"\n',
        encoding="utf-8",
    )
    return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        spec = load_sweep(_sweep_file(Path(d), args.seeds))
        runs = expand(spec)
        ops = dict(spec.operator_models)
        serial_wall, serial_cpu, par_wall, par_cpu = [], [], [], []
        same = True
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.thread_time()
            serial = [r for rows in execute(runs, ops, jobs=1) for r in rows]
            serial_wall.append(time.perf_counter() - t0)
            serial_cpu.append(time.thread_time() - c0)
            t0 = time.perf_counter()
            parallel = [r for rows in execute(runs, ops, jobs=args.jobs) for r in rows]
            par_wall.append(time.perf_counter() - t0)
            par_cpu.append(sum(r["cpu_time"] for r in parallel))

            def strip(rows: list[dict]) -> dict[str, dict]:
                return {r["run_id"]: {k: v for k, v in r.items() if k not in TIMING} for r in rows}

            same = same and strip(serial) == strip(parallel)
    sw, pw = min(serial_wall), min(par_wall)
    emit(
        {
            "runs": len(runs),
            "jobs": args.jobs,
            "wall_s": pw,
            "runs_per_min": 60.0 * len(runs) / pw,
            "speedup_vs_serial": sw / pw,
            "serial_wall_s": sw,
            "serial_cpu_s": min(serial_cpu),
            "parallel_cpu_s": min(par_cpu),
            "rows_identical": same,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
