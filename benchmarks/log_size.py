"""Size and speed of the session engine's logs (MCAP, :mod:`hapto_sim.logs.layout`).

    python benchmarks/log_size.py [--json] [--seconds 60] [--ten-minutes]

The session engine (:class:`~hapto_sim.session.Session`, as ``check``, ``serve`` and ``sweep``
run it) runs the free-practice task on the live-line hook scene for ``--seconds`` of simulated
time, driven by a hand that sweeps the tool tip around (slow Lissajous figure plus a small
tremor, the clutch and the button used now and then), and writes its log as it always does
(inputs every step, observations at 100 Hz, key frames with the engine state every second).
Then the log is read back whole.

Prints {mb_per_sim_minute, write_us_per_step, read_mb_per_s, ...}: the engine's log file size
per simulated minute [MB = 1e6 B] (target <= 6), the recorder's CPU time per control step
(``thread_time`` around the run's recorder calls, observations and key frames included, in the
same run as the simulation; ``step_us`` is the whole session step for comparison), and the
reading rate of :func:`hapto_sim.logs.read_log` (file MB per CPU second).

With ``--ten-minutes`` it also writes a 10-minute log (the recorded messages repeated, shifted
in time) and reads it in fresh processes: ``stream_10min_rss_mb`` is the peak resident memory of
streaming every message with :class:`~hapto_sim.logs.LogStream`, ``read_10min_rss_mb`` that of
:func:`~hapto_sim.logs.read_log` building the whole arrays (target: under 300 MB).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import installed
from hapto_sim.logs import AUTO_META_KEYS, LogStream, SessionLogWriter, read_log
from hapto_sim.logs.writer import KEYFRAME_FIELDS
from hapto_sim.paths import FREE_PRACTICE_TASK
from hapto_sim.session import Inputs, Session
from hapto_sim.tasks import load_task


def hand_at(t: float, rng: np.random.Generator) -> np.ndarray:
    """A hand target [m, master coordinates]: a slow figure of ±3 cm and 0.2 mm tremor."""
    base = np.array(
        [0.03 * np.sin(0.4 * t), 0.02 * np.sin(0.27 * t + 1.0), 0.015 * np.sin(0.5 * t)]
    )
    return base + 2e-4 * rng.standard_normal(3)


class _Timed:
    """The run's recorder, with the CPU time of every call to it summed."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder
        self.cpu = 0.0

    def __getattr__(self, name: str) -> Any:
        fn = getattr(self.recorder, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu += time.thread_time() - c0

        return timed


def main() -> None:
    ap = add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated time [s]")
    ap.add_argument("--ten-minutes", action="store_true", help="also measure reading 10 min")
    args = ap.parse_args()
    pin_core(args.core)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        session = Session(load_task(FREE_PRACTICE_TASK), log_dir=tmp)
        c0 = time.thread_time()
        session.start()  # opens the log
        recorder = _Timed(session.run.log)
        session.run.log = recorder
        recorder.cpu += time.thread_time() - c0
        dt = session.run.loop.config.control_period
        n = int(round(args.seconds / dt))
        c_all = time.thread_time()
        with installed():
            for k in range(n):
                session.step(
                    Inputs(
                        hand_at(k * dt, rng),
                        button=k % 5000 < 200,
                        clutch_pressed=k % 20000 > 19000,
                    )
                )
            step_cpu = time.thread_time() - c_all
            session.finish()  # closes the log (summary, final key frame)
        session.close()
        (path,) = Path(tmp).glob("*.mcap")
        size = path.stat().st_size
        c0 = time.thread_time()
        log = read_log(path)
        read_cpu = time.thread_time() - c0
        extra = ten_minutes(path, Path(tmp), args.seconds) if args.ten_minutes else {}
    assert log.complete and len(log["inputs"]) == n
    emit(
        {
            **extra,
            "mb_per_sim_minute": size / 1e6 / (args.seconds / 60.0),
            "write_us_per_step": 1e6 * recorder.cpu / n,
            "step_us": 1e6 * step_cpu / n,
            "read_mb_per_s": size / 1e6 / read_cpu,
            "file_mb": size / 1e6,
            "sim_seconds": args.seconds,
            "steps": n,
            "keyframes": len(log.keyframes),
        },
        args.json,
    )


_RSS = """
import sys
from hapto_sim.logs import LogStream, read_log
if sys.argv[2] == "stream":
    with LogStream(sys.argv[1]) as s:
        n = sum(1 for _ in s.messages())
else:
    log = read_log(sys.argv[1])
    n = sum(len(t) for t in log.topics.values())
# VmHWM: the peak of this process since exec (ru_maxrss would include the forking parent's).
hwm = next(ln for ln in open("/proc/self/status") if ln.startswith("VmHWM"))
print(int(hwm.split()[1]) / 1024, n)
"""


def ten_minutes(one: Path, tmp: Path, seconds: float) -> dict[str, float]:
    """Peak RSS [MB] of reading a 10-minute log built from the recorded one."""
    big = tmp / "ten.mcap"
    repeats = max(1, round(600.0 / seconds))
    with LogStream(one) as s:
        topics, meta = s.topics, {k: v for k, v in s.meta.items() if k not in AUTO_META_KEYS}
        msgs = list(s.messages())
    with SessionLogWriter(big, topics, meta) as w:
        for i in range(repeats):
            shift = i * (seconds + 1.0)
            for m in msgs:
                d = dict(m.data)
                t = m.t + shift
                if m.topic == "events":
                    w.event(t, d["kind"], d["data"])
                elif m.topic == "keyframe":
                    state = {k: v for k, v in d.items() if k not in KEYFRAME_FIELDS}
                    w.keyframe(t, state, step=d["step"] + i * 10**6, engine=d["engine"])
                else:
                    d.pop("t")
                    w.append(t, m.topic, d)
    out = {"ten_minute_file_mb": big.stat().st_size / 1e6}
    for how in ("stream", "read"):
        proc = subprocess.run(
            [sys.executable, "-c", _RSS, str(big), how], capture_output=True, text=True, check=True
        )
        rss, _ = proc.stdout.split()
        out[f"{how}_10min_rss_mb"] = float(rss)
    return out


if __name__ == "__main__":
    main()
