"""Shared helpers of the benchmark scripts: choose a core, time in CPU and wall time, print.

Every script takes ``--json`` (one JSON line, strict: no NaN) and ``--core N`` (default: the
least-loaded core, measured over 0.2 s from ``/proc/stat``; ``--core -1`` leaves the affinity
alone). Timings are reported in thread CPU time (``time.thread_time``), which other processes on
a shared machine do not inflate, beside wall time; ratios are measured interleaved in one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable
from typing import Any


def add_common_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--json`` and ``--core`` to ``parser``."""
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument(
        "--core",
        type=int,
        default=None,
        help="run on this core (default: the least-loaded one; -1: do not pin)",
    )
    return parser


def _busy_jiffies() -> dict[int, tuple[int, int]]:
    """Per core: (busy, total) jiffies from /proc/stat."""
    out: dict[int, tuple[int, int]] = {}
    with open("/proc/stat") as f:
        for line in f:
            if not line.startswith("cpu") or line.startswith("cpu "):
                continue
            name, *vals = line.split()
            nums = [int(v) for v in vals]
            idle = nums[3] + (nums[4] if len(nums) > 4 else 0)
            out[int(name[3:])] = (sum(nums) - idle, sum(nums))
    return out


def least_loaded_core(sample: float = 0.2) -> int | None:
    """The core of this process' affinity with the least busy time over ``sample`` seconds."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    try:
        a = _busy_jiffies()
        time.sleep(sample)
        b = _busy_jiffies()
    except OSError:
        return allowed[0]

    def load(c: int) -> float:
        if c not in a or c not in b:
            return math.inf
        busy, total = b[c][0] - a[c][0], b[c][1] - a[c][1]
        return busy / total if total > 0 else 0.0

    return min(allowed, key=load)


def pin_core(core: int | None = None) -> int | None:
    """Run this process on one core (the targets are per core): ``core``, or the least-loaded
    one if None; -1 leaves the affinity alone. Returns the core used, or None."""
    if not hasattr(os, "sched_setaffinity") or core == -1:
        return None
    chosen = least_loaded_core() if core is None else core
    if chosen is None:
        return None
    os.sched_setaffinity(0, {chosen})
    return chosen


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(thread CPU time, wall time) of one call of ``fn`` [s]."""
    c0, w0 = time.thread_time(), time.perf_counter()
    fn()
    return time.thread_time() - c0, time.perf_counter() - w0


def best_of(fn: Callable[[], object], repeats: int = 3) -> float:
    """Least thread CPU time of ``repeats`` calls of ``fn`` [s]."""
    return best_of_both(fn, repeats)[0]


def best_of_both(fn: Callable[[], object], repeats: int = 3) -> tuple[float, float]:
    """(least thread CPU time, least wall time) of ``repeats`` calls of ``fn`` [s]."""
    cpu, wall = math.inf, math.inf
    for _ in range(repeats):
        c, w = timed(fn)
        cpu, wall = min(cpu, c), min(wall, w)
    return cpu, wall


def _strict(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def emit(result: dict[str, object], as_json: bool) -> None:
    """Print ``result`` as one strict JSON line (non-finite numbers as null), or as a table."""
    if as_json:
        print(json.dumps(_strict(result), allow_nan=False))
        return
    width = max(len(k) for k in result)
    for key, value in result.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")


def hand_circle(app: Any) -> Callable[[int], None]:
    """The browser benchmarks' operator: ``move(k)`` puts the controlling tab's hand on a 20 mm
    circle about where it rests, one 1/30 rad step per call (``app`` a running ``ServeApp``)."""
    import numpy as np

    cid = app.controller_id
    rest = app.hand_world_position()

    def move(k: int) -> None:
        s = k / 30.0
        app.on_hand_moved(cid, rest + 0.02 * np.array([math.sin(s), math.cos(s) - 1.0, 0.0]))

    return move
