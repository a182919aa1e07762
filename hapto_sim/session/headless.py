"""Headless drivers of a :class:`~hapto_sim.session.engine.Session`: the scripted operator
(:func:`run_task`, ``hapto-sim check``) and a log being replayed (:func:`replay_log`,
``hapto-sim replay``). Both feed the same engine the browser does.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import FREE_PRACTICE_TASK
from hapto_sim.session.engine import ENDED, Session, SessionState
from hapto_sim.session.inputs import InputSource, LogInputs, MoveAndWaitInputs, ScriptedInputs
from hapto_sim.session.result import TaskResult
from hapto_sim.session.variation import Variation
from hapto_sim.session_log import LogStream
from hapto_sim.tasks.loader import load_task
from hapto_sim.tasks.spec import TaskSpec
from hapto_sim.teleop.link import LinkParams
from hapto_sim.validation import check_number

#: Control periods between progress reports.
PROGRESS_EVERY = 1000


def drive(
    session: Session,
    source: Callable[[Session], InputSource],
    progress: Callable[[str, float], None] | None = None,
    expected_steps: Callable[[Session], float] | None = None,
) -> TaskResult:
    """Start ``session`` and step it with the inputs of ``source(session)`` (a new source per
    composite step) until it ends; a source that runs dry ends the step.

    Args:
        session: A session, idle.
        source: Makes the input source of the step in progress.
        progress: Called with (step name, fraction done) every :data:`PROGRESS_EVERY` steps.
        expected_steps: Control periods the step in progress is expected to take (progress).
    """
    session.start()
    revision, src = -1, None
    n = 0
    total = 1.0
    with callbacks.installed():
        while session.state not in ENDED:
            if session.run_revision != revision:  # a new step: a new input source
                revision, src = session.run_revision, source(session)
                n, total = 0, max(expected_steps(session) if expected_steps else 1.0, 1.0)
            assert src is not None
            inputs = src(session.run)
            if inputs is None:  # the source ran dry: the step ends as it stands
                session.end_step()
                continue
            session.step(inputs)
            n += 1
            if progress is not None and n % PROGRESS_EVERY == 0:
                progress(session.step_task.name, min(n / total, 1.0))
    assert session.result is not None
    return session.result


def run_task(
    task: TaskSpec,
    *,
    fixtures: bool = True,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    progress: Callable[[str, float], None] | None = None,
    variation: Variation | None = None,
    link: LinkParams | None = None,
    wait_for_slave: bool = False,
) -> TaskResult:
    """Run ``task`` headless with its scripted operator; composite tasks step by step.

    Args:
        task: The task (or composite task).
        fixtures: With (True) or without the virtual fixtures.
        seed: Seed of the run (default: the task's).
        out_dir: Write the session log(s) there: ``<task>.hslog``; a composite task writes one
            per step, ``<task>.<i>_<step>.hslog``.
        progress: Called with (step name, fraction done of that step).
        variation: Uncertain parameters and operator model of the run (a sweep's; recorded in
            the logs, so that they replay with it).
        link: The master–slave link model (:mod:`hapto_sim.teleop.link`; recorded in the
            logs, so that they replay with it; its statistics are the result's ``link``).
        wait_for_slave: The scripted operator closes the loop: at each move it waits to see
            the slave arrive across the link (:class:`~hapto_sim.session.inputs.MoveAndWaitInputs`;
            the log records the hands it gave, so it replays as any log).

    Raises:
        InvalidInput: a task has no ``[operator]``, or its scene cannot be loaded.
    """
    for spec in task.steps or (task,):
        if spec.operator is None:
            raise InvalidInput(f"{spec.path}: [operator] is needed to run the task headless")
    session = Session(
        task, fixtures=fixtures, seed=seed, log_dir=out_dir, variation=variation, link=link
    )
    sources: dict[int, ScriptedInputs] = {}

    def source(s: Session) -> ScriptedInputs:
        kind = MoveAndWaitInputs if wait_for_slave else ScriptedInputs
        sources[s.run_revision] = src = kind(s.run)
        return src

    def expected(s: Session) -> float:
        src = sources.get(s.run_revision) or ScriptedInputs(s.run)
        return min(src.end_time, s.step_task.timeout) / s.run.loop.config.control_period

    try:
        return drive(session, source, progress, expected)
    finally:
        session.close("closed")


@dataclass
class ReplayResult:
    """A log re-simulated from its recorded inputs."""

    identical: bool
    """Every replayed state equals the recorded one bit for bit."""
    max_state_difference: float
    steps: int
    result: TaskResult
    """The replayed run's result (measures, verdict, score)."""
    recorded: dict[str, object] | None
    """The log's footer summary (None for a log without footer)."""
    reproduced: bool | None
    """``completed``, ``failure_reason`` and ``score`` equal the recorded ones (None: the log
    holds no outcome to compare, e.g. an aborted or crashed run)."""
    meta: dict[str, object]
    truncated: bool
    skipped_records: int = 0
    """Damaged records that ended a salvaged log (``salvage=True``)."""


def _replay_task(path: Path | str, meta: Mapping[str, object]) -> TaskSpec:
    """The task a log was recorded with, from its validated header."""
    for key in ("task_file", "seed", "fixtures", "initial_objects"):
        if key not in meta:
            raise InvalidInput(f"{path}: not a task session log (no {key!r} in its header)")
    if not isinstance(meta["fixtures"], bool):
        raise InvalidInput(f"{path}: meta['fixtures'] must be true or false")
    seed = meta["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise InvalidInput(f"{path}: meta['seed'] must be an integer in [0, 2^32), got {seed!r}")
    objects = meta["initial_objects"]
    if not isinstance(objects, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
        for k, v in objects.items()
    ):
        raise InvalidInput(f"{path}: meta['initial_objects'] must map joint names to numbers")
    for k, v in objects.items():
        check_number(f"{path}: meta['initial_objects'][{k!r}]", v, -1e3, 1e3, "m or rad")
    if meta.get("free_practice") is True:  # the trainer's free practice: its task file
        return load_task(FREE_PRACTICE_TASK)
    if not isinstance(meta["task_file"], str) or not meta["task_file"]:
        raise InvalidInput(f"{path}: meta['task_file'] must be a path string")
    task_file = Path(meta["task_file"])
    if not task_file.is_file():
        raise InvalidInput(f"{path}: its task file {task_file} is missing")
    return load_task(task_file)


def _replay_link(path: Path | str, meta: Mapping[str, object]) -> LinkParams | None:
    """The link model a log was recorded with (its header's ``link``), re-created."""
    if meta.get("link") is None:
        return None
    try:
        return LinkParams.from_dict(meta["link"])
    except InvalidParameter as exc:
        raise InvalidInput(f"{path}: meta['link']: {exc}") from None


def replay_log(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    salvage: bool = False,
) -> ReplayResult:
    """Re-simulate a session log from its inputs (hand target, button, clutch, phase; the way
    the run ended) through the session engine, streaming the log chunk by chunk; compare the
    states and the outcome with the recorded ones.

    Args:
        path: The log.
        progress: Called with the fraction done.
        salvage: Replay a corrupted log up to its first damaged record.

    Raises:
        InvalidInput: the file is not a task session log, its header or inputs are malformed, or
            its task file cannot be loaded.
    """
    stream = LogStream(path, salvage=salvage)
    try:
        meta = stream.meta
        task = _replay_task(path, meta)
        if task.is_composite:
            raise InvalidInput(f"{path}: composite logs replay per step")
        n_rows = max(len(stream), 1)
        session = Session(
            task,
            fixtures=bool(meta["fixtures"]),
            seed=int(meta["seed"]),  # type: ignore[call-overload]
            initial_objects=meta["initial_objects"],  # type: ignore[arg-type]
            variation=None if "variation" not in meta else Variation.from_meta(meta["variation"]),
            link=_replay_link(path, meta),
        )
        m = session.run.model
        try:
            inputs = LogInputs(stream, len(task.phases), m.nq + m.nv + m.na)
        except Exception:
            session.close("replay")
            raise
        recorded = stream.summary if isinstance(stream.summary, dict) else None
        ended_by = None if recorded is None else recorded.get("ended_by")
        state: dict[str, object] = {"steps": 0, "max": 0.0, "identical": True}
        try:
            session.start()
            with callbacks.installed():
                while session.state not in ENDED:
                    got = inputs(session.run)
                    if got is None:
                        break
                    session.step(got)
                    assert inputs.state is not None
                    _compare(session, inputs.state, state)
                    state["steps"] = k = int(state["steps"]) + 1  # type: ignore[call-overload]
                    if progress is not None and k % PROGRESS_EVERY == 0:
                        progress(k / n_rows)
                if session.state is SessionState.RUNNING:  # the run ended by the operator
                    if ended_by == "next_phase":
                        session.next_phase()
                    if session.state not in ENDED:
                        session.finish()
        finally:
            session.close("replay")
        result = session.result
        assert result is not None
        mine = result.outcome()
        if recorded is None or "completed" not in recorded:
            reproduced: bool | None = None  # the log holds no outcome (aborted, crashed)
        else:
            reproduced = all(recorded.get(k) == v for k, v in mine.items())
        return ReplayResult(
            identical=bool(state["identical"]),
            max_state_difference=float(state["max"]),  # type: ignore[arg-type]
            steps=int(state["steps"]),  # type: ignore[call-overload]
            result=result,
            recorded=recorded,
            reproduced=reproduced,
            meta=dict(meta),
            truncated=stream.truncated,
            skipped_records=stream.skipped_records,
        )
    finally:
        stream.close()


def _compare(session: Session, recorded: np.ndarray, state: dict[str, object]) -> None:
    d = session.run.data
    now = np.concatenate([d.qpos, d.qvel, d.act])
    if now.shape != recorded.shape:
        state["identical"] = False
        state["max"] = float("inf")
        return
    if not np.array_equal(now, recorded):
        state["identical"] = False
        state["max"] = max(float(state["max"]), float(np.max(np.abs(now - recorded))))  # type: ignore[arg-type]
