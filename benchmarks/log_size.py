"""Size and speed of session logs (MCAP, :mod:`hapto_sim.logs.layout`).

    python benchmarks/log_size.py [--json] [--seconds 60]

A 1 kHz teleoperation loop on the live-line hook scene is driven for ``--seconds`` of simulated
time by a hand that sweeps the tool tip around (slow Lissajous figure plus a small tremor, the
clutch and button used now and then), and every step is recorded at the layout's rates
(inputs every step, observations at 100 Hz, key frames every second). Then the log is read back
whole.

Prints {mb_per_sim_minute, write_us_per_step, read_mb_per_s, ...}: the file size per simulated
minute [MB = 1e6 B] (target <= 6), the recorder's CPU time per control step (``thread_time``
around the recording calls only, in the same run as the simulation), and the reading rate of
:func:`hapto_sim.logs.read_log` (file MB per CPU second).

With ``--ten-minutes`` it also writes a 10-minute log (the recorded minute's messages repeated
ten times, shifted in time) and reads it in fresh processes: ``stream_10min_rss_mb`` is the peak
resident memory of streaming every message with :class:`~hapto_sim.logs.LogStream`,
``read_10min_rss_mb`` that of :func:`~hapto_sim.logs.read_log` building the whole arrays
(target: under 300 MB).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit

from hapto_sim.logs import AUTO_META_KEYS, LogStream, SessionLogWriter, read_log
from hapto_sim.logs.layout import SessionRecorder, observations
from hapto_sim.logs.writer import KEYFRAME_FIELDS
from hapto_sim.teleop import TeleopLoop, compile_work_scene


def hand_at(t: float, rng: np.random.Generator) -> np.ndarray:
    """A hand target [m, master coordinates]: a slow figure of ±3 cm and 0.2 mm tremor."""
    base = np.array(
        [0.03 * np.sin(0.4 * t), 0.02 * np.sin(0.27 * t + 1.0), 0.015 * np.sin(0.5 * t)]
    )
    return base + 2e-4 * rng.standard_normal(3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated time [s]")
    ap.add_argument("--ten-minutes", action="store_true", help="also measure reading 10 min")
    args = ap.parse_args()
    model = compile_work_scene("hook")
    loop = TeleopLoop(model, None)
    rng = np.random.default_rng(0)
    dt = loop.config.control_period
    n = int(round(args.seconds / dt))
    pressure_idx = np.array([a + k for a in loop.hydraulics.act_adrs for k in (1, 2)])
    objects = np.zeros(8)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        rec_cpu = 0.0
        c0 = time.thread_time()
        recorder = SessionRecorder(
            path,
            model=model,
            data=loop.data,
            control_rate=1.0 / dt,
            object_joints=[f"j{i}" for i in range(8)],
            meta={"task": "benchmark", "seed": 0},
        )
        rec_cpu += time.thread_time() - c0
        with loop:
            for k in range(n):
                t = k * dt
                hand = hand_at(t, rng)
                button = k % 5000 < 200
                clutch_pressed = k % 20000 > 19000
                step = loop.step(hand, button=button, clutch_pressed=clutch_pressed)
                c0 = time.thread_time()
                recorder.step(
                    k,
                    t,
                    hand=hand,
                    button=button,
                    clutch_pressed=clutch_pressed,
                    phase=k // 20000,
                    observe=lambda s=step: observations(
                        s,
                        master_velocity=loop.device.velocity,
                        pressures=loop.data.act[pressure_idx],
                        objects=objects,
                    ),
                )
                rec_cpu += time.thread_time() - c0
        c0 = time.thread_time()
        recorder.close({"benchmark": True})
        rec_cpu += time.thread_time() - c0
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
            "write_us_per_step": 1e6 * rec_cpu / n,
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
