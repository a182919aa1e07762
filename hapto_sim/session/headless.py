"""Headless drivers of a :class:`~hapto_sim.session.engine.Session`: the scripted operator
(:func:`run_task`, ``hapto-sim check``) and a log being replayed (:func:`replay_log`,
``hapto-sim replay``). Both feed the same engine the browser does.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from hapto_sim.exceptions import HaptoSimError, InvalidInput, InvalidParameter
from hapto_sim.hydraulics import callbacks
from hapto_sim.logs.export import convert_hslog, is_hslog
from hapto_sim.logs.keyframe import restore as restore_keyframe
from hapto_sim.logs.layout import state_difference, task_from_log
from hapto_sim.logs.reader import KeyFrame, LogStream
from hapto_sim.paths import FREE_PRACTICE_TASK
from hapto_sim.session.engine import ENDED, Session, SessionState
from hapto_sim.session.inputs import InputSource, LogInputs, MoveAndWaitInputs, ScriptedInputs
from hapto_sim.session.result import TaskResult
from hapto_sim.session.run import BLOCK_PERIODS, TaskRun
from hapto_sim.session.variation import Variation
from hapto_sim.tasks.loader import load_task
from hapto_sim.tasks.spec import TaskSpec
from hapto_sim.teleop.force_feedback import BilateralArmParams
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
            used = step_source(session, src)
            if used == 0:  # the source ran dry: the step ends as it stands
                session.end_step()
                continue
            if progress is not None and (n + used) // PROGRESS_EVERY > n // PROGRESS_EVERY:
                progress(session.step_task.name, min((n + used) / total, 1.0))
            n += used
    assert session.result is not None
    return session.result


def step_source(session: Session, src: InputSource) -> int:
    """Step ``session`` once with the inputs of ``src``: a batch of blocks
    (:meth:`~hapto_sim.session.engine.Session.step_block`, up to
    :meth:`~hapto_sim.session.engine.Session.batch_room` periods) when the run steps in
    blocks, else one period. Returns the periods used (0: the source ran dry)."""
    room = session.batch_room()
    if room > 1 or session.run.block_periods > 1:
        block = src.block(session.run, room)  # type: ignore[attr-defined]
        if block is None:
            return 0
        used = session.step_block(block)
        src.consume(used)  # type: ignore[attr-defined]
        return used
    inputs = src(session.run)
    if inputs is None:
        return 0
    session.step(inputs)
    return 1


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
    bilateral: bool | None = None,
    block_periods: int = BLOCK_PERIODS,
) -> TaskResult:
    """Run ``task`` headless with its scripted operator; composite tasks step by step.

    Args:
        task: The task (or composite task).
        fixtures: With (True) or without the virtual fixtures.
        seed: Seed of the run (default: the task's).
        out_dir: Write the session log(s) there: ``<task>.mcap``; a composite task writes one
            per step, ``<task>.<i>_<step>.mcap``.
        progress: Called with (step name, fraction done of that step).
        variation: Uncertain parameters and operator model of the run (a sweep's; recorded in
            the logs, so that they replay with it).
        link: The master–slave link model (:mod:`hapto_sim.teleop.link`; recorded in the
            logs, so that they replay with it; its statistics are the result's ``link``).
        wait_for_slave: The scripted operator closes the loop: at each move it waits to see
            the slave arrive across the link (:class:`~hapto_sim.session.inputs.MoveAndWaitInputs`;
            the log records the hands it gave, so it replays as any log).
        bilateral: The arm's bilateral mode on (True) or off (False) for every step; None: as
            the task files say (``[bilateral]``).
        block_periods: Periods per block of the engine's block step
            (:data:`~hapto_sim.session.run.BLOCK_PERIODS`; 1: period by period). The
            bilateral mode and ``wait_for_slave`` (both react to each period's state) always
            step period by period.

    Raises:
        InvalidInput: a task has no ``[operator]``, or its scene cannot be loaded.
    """
    for spec in task.steps or (task,):
        if spec.operator is None:
            raise InvalidInput(f"{spec.path}: [operator] is needed to run the task headless")
    session = Session(
        task,
        fixtures=fixtures,
        seed=seed,
        log_dir=out_dir,
        variation=variation,
        link=link,
        bilateral=bilateral,
        block_periods=1 if wait_for_slave else block_periods,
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
    """Every recorded key frame (and the final state) equals the replayed state bit for bit."""
    max_state_difference: float
    """Largest |difference| over the compared key frames [mixed units]."""
    steps: int
    """Control steps replayed."""
    result: TaskResult
    """The replayed run's result (measures, verdict, score)."""
    recorded: dict[str, object] | None
    """The log's footer summary (None for a log without footer)."""
    reproduced: bool | None
    """``completed``, ``failure_reason`` and ``score`` equal the recorded ones (None: the log
    holds no outcome to compare, e.g. an aborted or crashed run)."""
    meta: dict[str, object]
    truncated: bool
    """The log ends before MCAP's footer (the writer was killed)."""
    skipped_records: int = 0
    """Damaged records that ended a salvaged log (``salvage=True``)."""
    keyframes: int = 0
    """Recorded key frames compared."""
    start: float = 0.0
    """Simulated time the replay started from [s] (a key frame's with ``start``)."""
    damage: str | None = None
    """Why the log could not be read to its end (torn or damaged), or None."""
    task_note: str | None = None
    """Set when the log's own copy of the task file was replayed (the file is gone or changed)."""
    converted_from: str | None = None
    """The ``.hslog`` file converted to MCAP for this replay, or None."""


class StepSink(Protocol):
    """Sees a replay step by step (:func:`replay_log`'s ``on_step``)."""

    def begin(self, run: TaskRun) -> None:
        """The run is about to replay its first step (its state is the starting state)."""

    def step(self, run: TaskRun, k: int, t: float, record: dict[str, Any]) -> None:
        """Step ``k``, started at ``t`` [s], has run; ``record`` holds what the run records of
        it (``hand``, ``button``, ``clutch_pressed``, ``phase``; ``observe()`` gives the
        observation topics)."""


class _Verifier:
    """Stands in for the session log's recorder during a replay: where the recorder wrote a key
    frame (between two steps, and as the run ended), the replayed state is compared with it."""

    def __init__(self, run: TaskRun, inputs: LogInputs, on_step: StepSink | None = None) -> None:
        self.run = run
        self.model, self.data = run.model, run.data
        self.inputs = inputs
        self.on_step = on_step
        self.compared = 0
        self.worst = 0.0

    def _compare(self, frame: KeyFrame | None) -> None:
        if frame is not None:
            self.compared += 1
            self.worst = max(self.worst, state_difference(self.model, self.data, frame))

    def step(self, k: int, t: float, **record: Any) -> None:
        if self.on_step is not None:
            self.on_step.step(self.run, k, t, record)
        self._compare(self.inputs.take_keyframe(k))

    def steps(self, k0: int, t: Any, **record: Any) -> None:
        """A block of steps (the run's ``period_hook`` showed ``on_step`` each of them)."""
        self._compare(self.inputs.take_keyframe(k0 + len(t) - 1))

    def event(self, t: float, kind: str, data: object = None) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self, summary: object = None, *, aborted: str | None = None, **_: object) -> None:
        self._compare(self.inputs.take_final())


def _replay_task(
    path: Path | str, meta: Mapping[str, object], attachments: Mapping[str, bytes], where: Path
) -> tuple[TaskSpec, str | None]:
    """The task a log was recorded with (the log's own copy if the file is gone or changed),
    from its validated metadata, and a note when the copy is used."""
    for key in ("task_file", "seed", "fixtures", "initial_objects"):
        if key not in meta:
            raise InvalidInput(f"{path}: not a task session log (no {key!r} in its metadata)")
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
        return load_task(FREE_PRACTICE_TASK), None
    if not isinstance(meta["task_file"], str) or not meta["task_file"]:
        raise InvalidInput(f"{path}: meta['task_file'] must be a path string")
    try:
        task_file, note = task_from_log(meta, attachments, where)
    except InvalidInput as exc:
        raise InvalidInput(f"{path}: {exc}") from None
    return load_task(task_file), note


def _resume_frame(path: Path, start: float) -> KeyFrame | None:
    """The last key frame between two steps at or before ``start`` [s] (None: before the first
    one, the replay starts at the beginning)."""
    best: KeyFrame | None = None
    with LogStream(path) as stream:
        for msg in stream.messages({"keyframe"}):
            if msg.t > start + 1e-9:
                break
            frame = KeyFrame.from_message(msg.data, stream.keyframe_components)
            if not frame.final:
                best = frame
    if best is not None and best.engine is None:
        raise InvalidInput(
            f"{path}: its key frames hold no engine state (a log converted from .hslog): it "
            "replays from the start only"
        )
    return best


def _replay_link(path: Path | str, meta: Mapping[str, object]) -> LinkParams | None:
    """The link model a log was recorded with (its header's ``link``), re-created."""
    if meta.get("link") is None:
        return None
    try:
        return LinkParams.from_dict(meta["link"])
    except InvalidParameter as exc:
        raise InvalidInput(f"{path}: meta['link']: {exc}") from None


def _replay_bilateral(path: Path | str, meta: Mapping[str, object]) -> BilateralArmParams | bool:
    """The bilateral settings a log was recorded with (False: unilateral, or a log from
    before the key existed)."""
    raw = meta.get("bilateral")
    if raw is None:
        return False
    if not isinstance(raw, dict):
        raise InvalidInput(f"{path}: meta['bilateral'] must be a table or null")
    try:
        return BilateralArmParams(**raw)
    except (TypeError, HaptoSimError) as exc:
        raise InvalidInput(f"{path}: meta['bilateral']: {exc}") from None


def _replay_block(path: Path | str, meta: Mapping[str, object]) -> int:
    """The block size a log was recorded with (its header's ``block_periods``; 1: period by
    period, also for a log from before the key existed)."""
    raw = meta.get("block_periods", 1)
    if isinstance(raw, bool) or not isinstance(raw, int) or not 1 <= raw <= 1000:
        raise InvalidInput(f"{path}: meta['block_periods'] must be an integer in [1, 1000]")
    return raw


def _replay_sleep(path: Path | str, meta: Mapping[str, object]) -> bool:
    """Whether the run a log recorded let trees sleep (its header's ``island_sleep``; False
    for a log from before the work scenes slept, which has no such key)."""
    raw = meta.get("island_sleep", False)
    if not isinstance(raw, bool):
        raise InvalidInput(f"{path}: meta['island_sleep'] must be true or false")
    return raw


def replay_log(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    salvage: bool = False,
    start: float | None = None,
    on_step: StepSink | None = None,
) -> ReplayResult:
    """Re-simulate a session log from its inputs (hand target, button, clutch, phase; the way
    the run ended) through the session engine, streaming the log chunk by chunk; compare the
    state with every recorded key frame and the final state, and the outcome with the
    recorded one.

    An old ``.hslog`` is converted to MCAP first (:func:`~hapto_sim.logs.export.convert_hslog`).
    A log cut off by a crash replays up to its last complete chunk.

    Args:
        path: The log (``.mcap``, or an old ``.hslog``).
        progress: Called with the fraction done.
        salvage: Replay a damaged log up to its first damaged record (otherwise damage other
            than a torn end is an error).
        start: Resume at the last key frame at or before this time [s] (the run's full state
            and the engine's restored there) and replay from there on.
        on_step: Called after every replayed step, with the state after it in the run's
            ``MjData`` (e.g. :func:`export_hdf5`).

    Raises:
        InvalidInput: the file is not a task session log, its metadata or inputs are malformed,
            its task file cannot be loaded, or it is damaged (without ``salvage``).
    """
    path = Path(path)
    if start is not None:
        start = check_number("--from", start, 0.0, 1e7, "s")
    if is_hslog(path):
        with tempfile.TemporaryDirectory(prefix="hapto-replay-") as tmp:
            converted = Path(tmp) / f"{path.stem}.mcap"
            done = convert_hslog(path, converted, salvage=salvage)
            res = _replay_mcap(converted, progress, salvage, start, on_step, label=path)
            res.skipped_records = done.skipped_records
            res.converted_from = str(path)
            return res
    return _replay_mcap(path, progress, salvage, start, on_step, label=path)


def _replay_mcap(
    path: Path,
    progress: Callable[[float], None] | None,
    salvage: bool,
    start: float | None,
    on_step: StepSink | None,
    *,
    label: Path,
) -> ReplayResult:
    resume = None if start is None else _resume_frame(path, start)
    with LogStream(path) as stream, tempfile.TemporaryDirectory(prefix="hapto-task-") as tmp:
        meta = stream.meta
        task, note = _replay_task(label, meta, stream.attachments, Path(tmp))
        if task.is_composite:
            raise InvalidInput(f"{label}: composite logs replay per step")
        session = Session(
            task,
            fixtures=bool(meta["fixtures"]),
            seed=int(meta["seed"]),  # type: ignore[call-overload]
            initial_objects=meta["initial_objects"],  # type: ignore[arg-type]
            variation=None if "variation" not in meta else Variation.from_meta(meta["variation"]),
            link=_replay_link(label, meta),
            bilateral=_replay_bilateral(label, meta),
            block_periods=_replay_block(label, meta),
            island_sleep=_replay_sleep(label, meta),
        )
        skip = 0 if resume is None else resume.step + 1
        try:
            inputs = LogInputs(stream, len(task.phases), skip=skip)
        except Exception:
            session.close("replay")
            raise
        recorded = stream.summary if isinstance(stream.summary, dict) else None
        steps = 0
        try:
            session.start()
            run = session.run
            if resume is not None:
                run.restore_engine_state(resume.engine)
                restore_keyframe(run.model, run.data, resume.mujoco)
            verifier = _Verifier(run, inputs, on_step)
            run.log = verifier  # type: ignore[assignment]  # the recorder's methods
            if on_step is not None:
                on_step.begin(run)
                if run.block_periods > 1:  # the sink sees every period's state
                    run.period_hook = lambda k, t, rec: on_step.step(run, k, t, rec)
            with callbacks.installed():
                if resume is not None:
                    session.check_end()  # the key frame may be the run's last step
                while session.state not in ENDED:
                    used = step_source(session, inputs)
                    if used == 0:
                        break
                    if progress is not None and (steps + used) // PROGRESS_EVERY > (
                        steps // PROGRESS_EVERY
                    ):
                        progress(stream.file_position / max(stream.size, 1))
                    steps += used
                if stream.corrupt and not salvage:
                    raise InvalidInput(f"{stream.damage}; --salvage replays what precedes it")
                # The run ended by the operator, or the log ends (torn by a crash).
                recorded = stream.summary if isinstance(stream.summary, dict) else None
                ended_by = None if recorded is None else recorded.get("ended_by")
                if session.state is SessionState.RUNNING:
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
            identical=verifier.worst == 0.0 and inputs.dropped == 0,
            max_state_difference=verifier.worst,
            steps=steps,
            result=result,
            recorded=recorded,
            reproduced=reproduced,
            meta=dict(meta),
            truncated=stream.truncated,
            skipped_records=int(stream.corrupt),
            keyframes=verifier.compared,
            start=0.0 if resume is None else resume.t,
            damage=stream.damage,
            task_note=note,
        )
