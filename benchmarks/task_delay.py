"""Live-line tasks over a delayed link: success rate and score against the one-way delay.

Runs ``hapto-sim check tasks/ --json --link delay=D,loss=L,burst=B`` for each delay of
:data:`DELAYS` (one way; the thesis' LAN had 0.2–5 ms) and reports per delay the fraction of the
tasks the scripted operator completed, their mean score and time, and the link statistics of
the first task. The scripted operator moves the stylus and waits for the task's predicates,
which read the slave: the delay slows it and, where a predicate or a fixture needs the slave to
be somewhere in time, makes it fail. ``--delays`` picks other delays [s], ``--loss`` adds bursty
loss.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _common import add_common_args

ROOT = Path(__file__).resolve().parents[1]
DELAYS = (0.0, 0.05, 0.1, 0.25, 0.5)


def run_check(delay: float, loss: float, burst: float, tasks: str) -> dict:
    link = f"delay={delay},loss={loss},burst={burst}" if delay or loss else None
    cmd = [sys.executable, "-m", "hapto_sim.cli", "check", tasks, "--json"]
    if link:
        cmd += ["--link", link]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if proc.returncode == 2:
        raise SystemExit(f"task_delay: check failed: {proc.stderr.strip()}")
    out = json.loads(proc.stdout)
    rows = out["tasks"]
    done = [r for r in rows if r.get("completed")]
    scores = [
        r["score"]["total"] if isinstance(r.get("score"), dict) else r.get("score") for r in rows
    ]
    scores = [s for s in scores if isinstance(s, (int, float))]
    return {
        "delay": delay,
        "tasks": len(rows),
        "completed": len(done),
        "success_rate": len(done) / len(rows) if rows else 0.0,
        "failed": sorted(r.get("task", r.get("name", "?")) for r in rows if not r.get("completed")),
        "mean_score": sum(scores) / len(scores) if scores else None,
        "wall_s": time.perf_counter() - t0,
        "link": rows[0].get("link") if rows else None,
    }


def main() -> int:
    parser = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    parser.add_argument("--delays", type=float, nargs="+", default=list(DELAYS))
    parser.add_argument("--loss", type=float, default=0.0)
    parser.add_argument("--burst", type=float, default=1.0)
    parser.add_argument("--tasks", default=str(ROOT / "tasks"))
    args = parser.parse_args()
    results = []
    for d in args.delays:
        print(f"delay {1e3 * d:g} ms ...", file=sys.stderr, flush=True)
        results.append(run_check(d, args.loss, args.burst, args.tasks))
        r = results[-1]
        print(
            f"  {r['completed']}/{r['tasks']} completed, mean score {r['mean_score']}",
            file=sys.stderr,
            flush=True,
        )
    out = {"loss": args.loss, "burst": args.burst, "results": results}
    print(json.dumps(out, allow_nan=False) if args.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
