"""A sweep from its file to its results: expand, skip what is done, run, store, report."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hapto_sim.exceptions import InvalidInput
from hapto_sim.sweep.execute import Progress, execute, run_one
from hapto_sim.sweep.expand import Run, expand
from hapto_sim.sweep.report import success_table, write_report
from hapto_sim.sweep.results import ResultStore
from hapto_sim.sweep.spec import SweepSpec


@dataclass(frozen=True)
class SweepSummary:
    """What ``hapto-sim sweep`` prints at the end."""

    runs: int
    ran: int
    skipped: int
    failed: int
    wall_s: float
    results: Path
    report: Path

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs": self.runs,
            "ran": self.ran,
            "skipped": self.skipped,
            "failed": self.failed,
            "wall_s": self.wall_s,
            "results": str(self.results),
            "report": str(self.report),
        }


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    jobs: int = 1,
    address: str | None = None,
    progress: bool = True,
) -> SweepSummary:
    """Run every run of ``spec`` not already in ``out_dir``; write results and report."""
    runs = expand(spec)
    store = ResultStore(out_dir)
    done = store.done()
    todo = [r for r in runs if r.run_id not in done]
    bar = Progress(len(todo), skipped=len(runs) - len(todo)) if progress else None
    t0 = time.perf_counter()
    failed = 0
    try:
        for rows in execute(
            todo,
            dict(spec.operator_models),
            jobs=jobs,
            address=address,
            log_dir=store.logs,
            keep_logs=spec.keep_logs,
        ):
            store.add(rows)
            failed += sum(not r.get("completed") for r in rows)
            if bar is not None:
                bar.update(rows)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    results = store.consolidate(r.run_id for r in runs)
    ids = {r.run_id for r in runs}
    rows = [r for r in store.rows() if r["run_id"] in ids]
    report = write_report(rows, store.dir, f"Sweep {spec.path.name}")
    return SweepSummary(len(runs), len(todo), len(runs) - len(todo), failed, wall, results, report)


def find_run(spec: SweepSpec, run_id: str) -> Run:
    """The run of ``spec`` with ``run_id``."""
    for r in expand(spec):
        if r.run_id == run_id:
            return r
    raise InvalidInput(
        f"{spec.path}: no run with run_id {run_id!r} (has the sweep or a task file changed?)"
    )


def rerun(spec: SweepSpec, run_id: str, out_dir: str | Path) -> tuple[dict[str, Any], Any]:
    """Re-run one row bit-exactly, keeping its session log: (its row, the session's result)."""
    from hapto_sim.tasks import load_task

    run = find_run(spec, run_id)
    store = ResultStore(out_dir)
    store.logs.mkdir(parents=True, exist_ok=True)
    return run_one(
        load_task(run.task_path),
        run,
        spec.operator_models.get(run.operator),
        log_dir=store.logs,
        keep_logs="all",
    )


def success_rows(rows: list[dict[str, Any]]) -> list[list[str]]:
    """The success table as text rows (header first)."""
    tasks, ops, cells = success_table(rows)
    return [["task", *ops]] + [[t, *(cells.get((t, o), "–") for o in ops)] for t in tasks]
