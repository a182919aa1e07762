"""Shared helpers of the benchmark scripts: pin to one core, time a loop, print the result."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable


def pin_to_one_core() -> int | None:
    """Run this process on a single core (the targets are per core); returns the core or None."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def best_of(fn: Callable[[], None], repeats: int = 3) -> float:
    """Best wall time of ``repeats`` calls of ``fn`` [s] (the least disturbed by other load)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def emit(result: dict[str, object], as_json: bool) -> None:
    """Print ``result`` as one JSON line, or as an aligned table."""
    if as_json:
        print(json.dumps(result))
        return
    width = max(len(k) for k in result)
    for key, value in result.items():
        shown = f"{value:.4g}" if isinstance(value, float) else value
        print(f"{key:<{width}}  {shown}")
