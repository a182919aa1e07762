"""CPU cost of the session log in a headless check, in place (issue #14's check with logging).

    python benchmarks/log_cost.py [--json] [--task b_insert_upper_pin] [--against TREE]

Runs one check of a task as ``hapto-sim check`` does (the session engine's block step, the
scripted operator, the log written) and times, in thread CPU, every call of the recorder
(:meth:`~hapto_sim.logs.layout.SessionRecorder.steps`, which writes the key frames, and its
events) against the whole run: ``log_us_per_period`` is the log's mean cost per control period
(the once-a-second key-frame batch included), ``log_share`` its part of the run,
``normal_batch_us`` the median call without a key frame, ``keyframe_batch_us`` the median one
with it.

``--against TREE``: the same run also feeds every recorder call to the recorder of another
checkout (its ``hapto_sim/logs``, loaded under another name, with its own engine-state walker),
interleaved call by call in one process (which of the two goes first alternates every second of
simulated time), and prints its figures beside them and ``ratio`` (this tree's / TREE's).
"""

from __future__ import annotations

import argparse
import importlib
import re
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import callbacks
from hapto_sim.logs import writer as this_writer
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import Command, Inputs, ScriptedInputs, Session, SessionState
from hapto_sim.session.headless import step_source
from hapto_sim.session.run import _not_state
from hapto_sim.tasks import load_task

_OTHER = "hapto_sim_logs_against"


def _other_logs(tree: Path, where: Path) -> Any:
    """TREE's ``hapto_sim/logs`` as the package :data:`_OTHER` (its imports of itself renamed),
    its chunks at this writer's zstd level through this writer's compressor hook."""
    src = tree / "hapto_sim" / "logs"
    if not (src / "layout.py").is_file():
        raise SystemExit(f"--against: {src} has no layout.py")
    dst = where / _OTHER
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
    for f in dst.glob("*.py"):
        f.write_text(re.sub(r"\bhapto_sim\.logs\b", _OTHER, f.read_text()))
    sys.path.insert(0, str(where))
    writer = importlib.import_module(f"{_OTHER}.writer")
    if hasattr(writer, "_COMPRESSOR"):  # one hook inside mcap.writer serves both writers
        writer._COMPRESSOR = this_writer._COMPRESSOR
        writer._levelled_chunks = lambda: True
    return importlib.import_module(f"{_OTHER}.layout"), importlib.import_module(
        f"{_OTHER}.engine_state"
    )


def measure(task_name: str, against: Path | None) -> dict[str, Any]:
    task = load_task(TASKS_DIR / f"{task_name}.toml")
    clock = time.thread_time
    with tempfile.TemporaryDirectory() as tmp:
        other = None if against is None else _other_logs(against, Path(tmp))
        session = Session(task, log_dir=Path(tmp), block_periods=10)
        session.start()
        run = session.run
        rec = run.log
        assert rec is not None
        mine: list[tuple[float, bool]] = []
        theirs: list[tuple[float, bool]] = []
        steps, event = rec.steps, rec.event
        if other is None:

            def timed_steps(k0: int, t: Any, **kw: Any) -> None:
                c0 = clock()
                steps(k0, t, **kw)
                mine.append((clock() - c0, (k0 + len(t)) % rec.keyframe_every == 0))

            def timed_event(t: float, kind: str, data: Any = None) -> None:
                c0 = clock()
                event(t, kind, data)
                mine.append((clock() - c0, False))

        else:
            layout, walker = other
            peer = layout.SessionRecorder(
                Path(tmp) / "against.mcap", model=run.model, data=run.data,
                control_rate=float(task.control_rate), object_joints=run.object_joints, meta={},
            )  # fmt: skip
            cache = walker.SnapshotCache()

            def peer_engine() -> Any:
                return walker.snapshot(run, skip=_not_state, cache=cache)

            def both(a: Callable[[], None], b: Callable[[], None], key: bool, first: bool) -> None:
                order = ((a, mine), (b, theirs)) if first else ((b, theirs), (a, mine))
                for call, out in order:
                    c0 = clock()
                    call()
                    out.append((clock() - c0, key))

            def timed_steps(k0: int, t: Any, **kw: Any) -> None:
                key = (k0 + len(t)) % rec.keyframe_every == 0
                both(lambda: steps(k0, t, **kw),
                     lambda: peer.steps(k0, t, **dict(kw, engine=peer_engine)),
                     key, (k0 // rec.keyframe_every) % 2 == 0)  # fmt: skip

            def timed_event(t: float, kind: str, data: Any = None) -> None:
                both(lambda: event(t, kind, data), lambda: peer.event(t, kind, data), False, True)

        rec.steps, rec.event = timed_steps, timed_event  # type: ignore[method-assign]
        source = ScriptedInputs(run)
        c0 = clock()
        with callbacks.installed():
            while session.state is SessionState.RUNNING:
                if step_source(session, source) == 0:
                    break
        total = clock() - c0
        periods = run.steps
        session.step(Inputs(np.zeros(3), commands=(Command.FINISH,)))
        session.close()
        if other is not None:
            peer.close({})

    def figures(calls: list[tuple[float, bool]], prefix: str) -> dict[str, Any]:
        cost = sum(c for c, _ in calls)
        normal = [c for c, key in calls if not key]
        key = [c for c, key in calls if key]
        return {
            f"{prefix}log_us_per_period": round(cost / periods * 1e6, 3),
            f"{prefix}normal_batch_us": round(statistics.median(normal) * 1e6, 1),
            f"{prefix}keyframe_batch_us": round(statistics.median(key) * 1e6, 1),
        }

    out: dict[str, Any] = {"task": task_name, "periods": periods}
    out.update(figures(mine, ""))
    out["log_share"] = round(sum(c for c, _ in mine) / total, 4)
    out["run_us_per_period"] = round(total / periods * 1e6, 2)
    if against is not None:
        out.update(figures(theirs, "against_"))
        out["ratio"] = round(out["log_us_per_period"] / out["against_log_us_per_period"], 3)
        out["against"] = str(against)
    return out


def main() -> None:
    parser = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    parser.add_argument("--task", default="b_insert_upper_pin", help="task of tasks/ to check")
    parser.add_argument("--against", type=Path, help="another checkout to compare with")
    args = parser.parse_args()
    pin_core(args.core)
    emit(measure(args.task, args.against), args.json)


if __name__ == "__main__":
    main()
