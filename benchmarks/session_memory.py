"""Peak memory of long sessions: a 600 s task under `check --out`, its `replay --json`, and the
RSS growth of a logged session driven like the browser does.

    python benchmarks/session_memory.py [--json] [--seconds 600] [--minutes 3]

Prints {check_600s_rss_mb, replay_600s_rss_mb, rss_growth_mb_per_min, ...}. Targets (issue #9):
check and replay of a 600 s task under 400 MB peak RSS each; a 60-minute `serve` session under
600 MB, i.e. the growth times 60 plus the base stays under 600 MB.

Each measurement runs in its own process (peak RSS = ``ru_maxrss`` of that process). The 600 s
task is ``tasks/c_pull_upper_pin.toml`` with its operator holding still after the script until
``--seconds``. The growth is the slope of the RSS sampled every 30 s of simulated time of a
logged free-practice session with a moving hand, after the first minute.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import emit

from hapto_sim.paths import FREE_PRACTICE_TASK, TASKS_DIR

_CHILD = r"""
import json, resource, sys
mode, *args = sys.argv[1:]
if mode == "cli":
    from hapto_sim.cli import main
    import contextlib, io
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
    extra = {"exit": code}
else:  # a logged session driven every control period, RSS sampled over simulated time
    import numpy as np
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import Inputs, Session
    from hapto_sim.tasks import load_task
    task_file, log_dir, minutes = args[0], args[1], float(args[2])
    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize() / 2**20
    import dataclasses
    task = dataclasses.replace(load_task(task_file), timeout=60.0 * minutes + 10.0)
    s = Session(task, log_dir=log_dir)
    s.start()
    samples = []
    n = int(round(minutes * 60_000))
    with installed():
        for k in range(n):
            t = k * 1e-3
            hand = np.array([0.02 * np.sin(0.5 * t), 0.02 * np.sin(0.3 * t), 0.01])
            s.step(Inputs(hand, button=(k % 20_000) < 50))
            if k % 30_000 == 0:
                samples.append((t / 60.0, rss_mb()))
    s.close()
    late = [(m, r) for m, r in samples if m >= 1.0] or samples
    xs = np.array([m for m, _ in late]); ys = np.array([r for _, r in late])
    slope = float(np.polyfit(xs, ys, 1)[0]) if len(late) > 1 else 0.0
    extra = {"growth_mb_per_min": slope, "samples": samples, "state": str(s.state)}
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"peak_mb": peak, **extra}))
"""


def _child(*args: str) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, *args], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise SystemExit(f"child failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def long_task(seconds: float, folder: Path) -> Path:
    """c_pull_upper_pin with its operator holding still until ``seconds``."""
    text = (TASKS_DIR / "c_pull_upper_pin.toml").read_text()
    text = text.replace("timeout = 30.0", f"timeout = {seconds + 30.0}")
    last = text.rstrip().rsplit("[[operator.waypoints]]", 1)[1]
    hold = last.split("\n", 2)[2]  # the last waypoint without its time
    text = text.rstrip() + f"\n\n[[operator.waypoints]]\nt = {seconds - 1.0}\n{hold}\n"
    path = folder / "c_pull_upper_pin.toml"
    path.write_text(text)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seconds", type=float, default=600.0, help="simulated task length [s]")
    parser.add_argument("--minutes", type=float, default=3.0, help="growth session [min]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        task = long_task(args.seconds, folder)
        out = folder / "logs"
        print(f"check {args.seconds:.0f} s task ...", file=sys.stderr)
        check = _child("cli", "check", str(task), "--json", "--out", str(out))
        log = out / "c_pull_upper_pin.mcap"
        log_mb = log.stat().st_size / 2**20
        print("replay ...", file=sys.stderr)
        replay = _child("cli", "replay", str(log), "--json")
        print(f"session {args.minutes:g} min ...", file=sys.stderr)
        growth = _child("session", str(FREE_PRACTICE_TASK), str(folder / "g"), str(args.minutes))
    grow = float(growth["growth_mb_per_min"])  # type: ignore[arg-type]
    emit(
        {
            "check_600s_rss_mb": check["peak_mb"],
            "replay_600s_rss_mb": replay["peak_mb"],
            "rss_growth_mb_per_min": grow,
            "serve_60min_estimate_mb": float(growth["peak_mb"]) + grow * (60.0 - args.minutes),  # type: ignore[arg-type]
            "check_exit": check["exit"],
            "replay_exit": replay["exit"],
            "log_mb": log_mb,
            "seconds": args.seconds,
            "growth_minutes": args.minutes,
            "targets_mb": {"check": 400, "replay": 400, "serve_60min": 600},
        },
        args.json,
    )


if __name__ == "__main__":
    main()
