"""Running a sweep's runs: in this process (``--jobs 1``) or on Ray (a local cluster with
``--jobs N`` workers, or an existing one with ``--address``).

The unit of work is a batch of runs of one task (:func:`~hapto_sim.sweep.expand.by_task`), so a
worker loads the task file and compiles its scene once per batch. Both paths call the same
:func:`run_batch`, and a run is an ordinary headless task check of the session engine, so a row
does not depend on where it ran (wall and CPU times aside).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from hapto_sim.exceptions import HaptoSimError, InvalidInput
from hapto_sim.session.variation import Variation
from hapto_sim.sweep.expand import Run, by_task
from hapto_sim.tasks.operator_models import OperatorModel

Row = dict[str, Any]


def _finite_or_none(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def run_one(
    task: Any,
    run: Run,
    operator: OperatorModel | None,
    *,
    log_dir: Path | None,
    keep_logs: str,
) -> tuple[Row, Any]:
    """One run of a sweep: its row (inputs and outcome) and the session's result (None if the
    run raised).

    A run is ``hapto-sim check`` of one task with the run's seed, fixtures and
    :class:`~hapto_sim.session.variation.Variation`. A run that raises an expected error (a
    diverged simulation, an unreachable start) is a failed row naming the error, never a
    crashed sweep.
    """
    from hapto_sim.session import run_task

    row: Row = run.inputs()
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    out = None if log_dir is None or keep_logs == "none" else log_dir / run.run_id
    result = None
    try:
        result = run_task(
            task,
            fixtures=run.fixtures,
            seed=run.seed,
            out_dir=out,
            variation=Variation(dict(run.parameters), operator),
            **_link_kwargs(run),
        )
    except HaptoSimError as exc:
        row.update(
            task=task.name,
            completed=False,
            failure_reason=f"{type(exc).__name__}: {exc}",
            error=type(exc).__name__,
            duration=None,
            score_total=None,
            max_path_deviation=None,
            max_haptic_force=None,
            valve_saturation_time=None,
            log=None,
        )
    else:
        score = result.score.as_dict() if result.score is not None else {}
        logs = [p for p in (result.log, *(s.log for s in result.steps)) if p]
        if logs and keep_logs == "failed" and result.completed:
            for p in logs:
                Path(p).unlink(missing_ok=True)
            logs = []
            if out is not None and out.is_dir() and not any(out.iterdir()):
                out.rmdir()  # a passed row leaves no empty directory behind
        row.update(
            task=result.task,
            completed=bool(result.completed),
            failure_reason=result.failure_reason,
            error=None,
            duration=_finite_or_none(result.duration),
            score_total=_finite_or_none(score.get("total")),
            max_path_deviation=_finite_or_none(result.max_path_deviation),
            max_haptic_force=_finite_or_none(result.max_haptic_force),
            valve_saturation_time=_finite_or_none(
                result.valve_saturation_fraction * result.duration
            ),
            log=";".join(str(p) for p in logs) or None,
        )
        for name, part in (score.get("parts") or {}).items():
            row[f"score.{name}"] = _finite_or_none(part.get("points"))
    row["wall_time"] = time.perf_counter() - wall0
    row["cpu_time"] = time.thread_time() - cpu0
    return row, result


def _link_kwargs(run: Run) -> dict[str, Any]:
    """``check --link``'s path: the run's link condition as the session's link model."""
    return {} if run.link is None else {"link": run.link.params(run.seed)}


def run_batch(
    runs: Sequence[Run],
    operators: dict[str, OperatorModel | None],
    log_dir: str | None,
    keep_logs: str,
) -> list[Row]:
    """Every run of one batch (all of one task), the task file loaded once."""
    from hapto_sim.tasks import load_task

    if not runs:
        return []
    task = load_task(runs[0].task_path)
    logs = None if log_dir is None else Path(log_dir)
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
    return [
        run_one(task, r, operators.get(r.operator), log_dir=logs, keep_logs=keep_logs)[0]
        for r in runs
    ]


class Progress:
    """A progress bar on stderr: done/total, failures and an ETA (one line per 10 % when
    stderr is not a terminal)."""

    def __init__(self, total: int, skipped: int = 0, stream: Any = None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.skipped = skipped
        self.t0 = time.monotonic()
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def update(self, rows: Iterable[Row]) -> None:
        for r in rows:
            self.done += 1
            self.failed += not r.get("completed")
        self.show()

    def line(self) -> str:
        n, total = self.done, max(self.total, 1)
        elapsed = time.monotonic() - self.t0
        eta = elapsed / n * (self.total - n) if n else float("nan")
        width = 30
        fill = int(width * n / total)
        eta_s = "--:--" if not math.isfinite(eta) else f"{int(eta // 60)}:{int(eta % 60):02d}"
        skip = f", {self.skipped} already done" if self.skipped else ""
        return (
            f"[{'#' * fill}{'.' * (width - fill)}] {n}/{self.total} runs, {self.failed} failed"
            f"{skip}, {elapsed:.0f} s, ETA {eta_s}"
        )

    def show(self) -> None:
        if self.tty:
            print("\r" + self.line(), end="", file=self.stream, flush=True)
            return
        decile = 10 * self.done // max(self.total, 1)
        if decile != self._last_decile:
            self._last_decile = decile
            print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=self.stream)


def _batch_size(n_runs: int, jobs: int) -> int:
    # A worker compiles a scene once per process (``Variation.compile`` keeps it), so a batch
    # only saves Ray's per-task overhead, a few milliseconds against seconds of simulation.
    # Small batches keep every worker busy to the end (a large last batch leaves the other
    # workers idle) and move the bar often: about sixteen batches per worker, at most eight
    # runs each.
    return max(1, min(8, math.ceil(n_runs / max(16 * jobs, 1))))


def execute(
    runs: Sequence[Run],
    operators: dict[str, OperatorModel | None],
    *,
    jobs: int = 1,
    address: str | None = None,
    log_dir: Path | None = None,
    keep_logs: str = "failed",
    on_batch: Callable[[list[Row]], None] | None = None,
) -> Iterator[list[Row]]:
    """Run ``runs`` and yield each batch's rows as it finishes.

    ``jobs == 1`` without ``address`` runs in this process; otherwise on Ray.
    """
    batches = list(by_task(list(runs), _batch_size(len(runs), jobs)))
    logs = None if log_dir is None else str(log_dir)
    if jobs == 1 and address is None:
        for b in batches:
            rows = run_batch(b, operators, logs, keep_logs)
            if on_batch is not None:
                on_batch(rows)
            yield rows
        return
    yield from _execute_ray(batches, operators, jobs, address, logs, keep_logs, on_batch)


def _check_one(
    path: str,
    fixtures: bool,
    seed: int | None,
    out_dir: str | None,
    link: Any = None,
    bilateral: bool | None = None,
) -> Any:
    from hapto_sim.session import run_task
    from hapto_sim.tasks import load_task

    task = load_task(path)
    return run_task(
        task, fixtures=fixtures, seed=seed, out_dir=out_dir, link=link, bilateral=bilateral
    )


def check_parallel(
    paths: Sequence[Path],
    *,
    jobs: int,
    address: str | None = None,
    fixtures: bool = True,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    on_result: Callable[[int, Any], None] | None = None,
    link: Any = None,
    bilateral: bool | None = None,
) -> list[Any]:
    """``hapto-sim check --jobs N``: each task file a Ray task; the results in file order.

    ``on_result(index, result)`` is called as each task finishes (progress); ``link`` is
    ``--link``'s :class:`~hapto_sim.teleop.link.LinkParams` (None: no link).
    """
    ray = _ray()
    started = _ray_init(ray, jobs, address)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_check_one)
        out = None if out_dir is None else str(out_dir)
        refs = [remote.remote(str(p), fixtures, seed, out, link, bilateral) for p in paths]
        results: list[Any] = [None] * len(refs)
        for i, res in _as_completed(ray, refs):
            results[i] = res
            if on_result is not None:
                on_result(i, res)
        return results
    finally:
        if started:
            ray.shutdown()


def _as_completed(ray: Any, refs: list[Any]) -> Iterator[tuple[int, Any]]:
    """``(index in refs, value)`` of each Ray task as it finishes."""
    index = {ref: i for i, ref in enumerate(refs)}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for ref in ready:
            yield index[ref], _get(ray, ref)


def _get(ray: Any, ref: Any) -> Any:
    """``ray.get``, with an expected error of the worker re-raised as itself."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.as_instanceof_cause()
        if isinstance(cause, HaptoSimError):
            raise cause from None
        raise


def _ray_init(ray: Any, jobs: int, address: str | None) -> bool:
    """Start (or join) Ray unless it is running; True if this call started it."""
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "configure_logging": False,
    }
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "RAY_worker_niceness")}
    if address is None:
        kwargs["num_cpus"] = jobs
        # The workers import this checkout, not a copy: the driver's sys.path goes along in
        # the environment the local raylet starts with (its workers inherit it). A runtime_env
        # would do the same but makes Ray start a second set of workers for it (~2 s).
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        # Ray starts its workers at nice 15 by default: on a shared machine they would then
        # get a fraction of a core while the serial path runs at full priority. A local sweep
        # is the user's own foreground job, so its workers run at the driver's priority.
        os.environ["RAY_worker_niceness"] = "0"
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except Exception as exc:  # Ray raises ConnectionError, RuntimeError, ValueError …
        target = address or "a local Ray"
        raise InvalidInput(f"--address {target}: cannot start or reach Ray ({exc})") from None
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return True


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InvalidInput(
            "parallel runs use Ray: pip install -e '.[sweep]' (or run with --jobs 1)"
        ) from None
    return ray


def _execute_ray(
    batches: list[list[Run]],
    operators: dict[str, OperatorModel | None],
    jobs: int,
    address: str | None,
    logs: str | None,
    keep_logs: str,
    on_batch: Callable[[list[Row]], None] | None,
) -> Iterator[list[Row]]:
    ray = _ray()
    started = _ray_init(ray, jobs, address)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_batch)
        ops = ray.put(operators)
        refs = [remote.remote(b, ops, logs, keep_logs) for b in batches]
        for _, rows in _as_completed(ray, refs):
            if on_batch is not None:
                on_batch(rows)
            yield rows
    finally:
        if started:
            ray.shutdown()
