"""The session engine: one person's or one script's run of one task, or of a composite task.

:class:`Session` owns

* the state machine ``idle → running ⇄ paused → passed | failed`` (:class:`SessionState`);
* the run of the step in progress (:class:`~hapto_sim.session.run.TaskRun`: its phases, the
  fixtures of each phase, the success and failure predicates, the measures and the session log);
* the score (:func:`~hapto_sim.session.score.score_result`, the task file's rubric) and the
  result (:class:`~hapto_sim.session.result.TaskResult`);
* the steps of a composite task: run in order, each in its own scene (the tool head is changed
  between them), the live-line hardware's joint positions carried from one step to the next, one
  log per step.

``hapto-sim check``, ``hapto-sim replay``, ``hapto-sim serve`` and the Python API drive this one
class; they differ only in where the :class:`~hapto_sim.session.inputs.Inputs` of each control
period come from (a scripted operator, a log being replayed, a browser). :meth:`Session.step`
takes them every control period:

* **running**: the run steps the teleoperation loop, the predicates and the score;
* **paused**: every valve closed, nothing stepped (the phase timers and the timeout stop), the
  log flushed;
* **idle**, **passed**, **failed**: every valve closed and the physics stepped, the arm resting
  on its oil columns.

A run ends as failed with its real reason (a failure predicate, the time-out in a phase, too
few captured points, unmet success predicates) and only as a simulation error when the physics
diverged (:class:`~hapto_sim.exceptions.SimulationDiverged`). It passes when it completed and
its score reaches the pass mark.

Not thread-safe: a caller with several threads (``serve``) holds one lock around every call.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapto_sim.exceptions import InvalidInput, SimulationDiverged
from hapto_sim.hydraulics import callbacks
from hapto_sim.master import WorkspaceMapping
from hapto_sim.session.inputs import Command, InputBlock, Inputs
from hapto_sim.session.result import TaskResult
from hapto_sim.session.run import TaskRun
from hapto_sim.session.score import Score, score_result
from hapto_sim.session.variation import Variation
from hapto_sim.tasks.spec import TaskSpec
from hapto_sim.teleop.force_feedback import BilateralArmParams
from hapto_sim.teleop.link import Link, LinkParams, merged_stats
from hapto_sim.virtual_fixtures import Fixture

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Workspace:
    """The device workspace drawn in the world (through the start mapping)."""

    centre: FloatArray
    """World position of the workspace centre [m]."""
    size: FloatArray
    """Edge lengths in the world [m] (the master workspace scaled by the mapping)."""
    rotation: FloatArray
    """Master axes in world axes (3×3)."""


class Snapshot(NamedTuple):
    """What a renderer shows of a session at one instant (copies and read-only arrays: safe to
    hand to a thread; a tuple: the cheapest object to build, 50 times a second)."""

    xpos: FloatArray
    """Body positions (``data.xpos``) [m]."""
    xquat: FloatArray
    """Body orientations (``data.xquat``, wxyz)."""
    stylus: FloatArray
    """Stylus position drawn in the world [m] (the device position through the start mapping)."""
    force: FloatArray
    """The fixtures' haptic force on the stylus as a world-direction vector [N]."""
    felt_force: FloatArray
    """The felt environment force on the stylus (bilateral mode; zero otherwise), world
    direction [N]."""
    tip: FloatArray
    """Tool tip [m], world."""
    signals: tuple[float, ...] | None
    """(session time [s], |tool error| [mm], |haptic force| [N], six valve voltages [V]) of the
    last running step, None when the loop did not step."""


class SessionState(StrEnum):
    """Where a session is."""

    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    PASSED = "passed"
    FAILED = "failed"


#: A zero force of a :class:`Snapshot` (shared, read-only).
_NO_FORCE = np.zeros(3)
_NO_FORCE.flags.writeable = False

Rows3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class _Drawing:
    """A start mapping as plain floats, for :meth:`Session.snapshot`: p_s = offset + s·R·p_m
    (Fig. 4.1) and forces turned by R."""

    scaled: Rows3
    """s·R by rows."""
    rotation: Rows3
    """R by rows."""
    offset: tuple[float, float, float]
    """The slave position of the master origin [m]."""

    @staticmethod
    def of(mapping: WorkspaceMapping) -> _Drawing:
        rot = np.asarray(mapping.rotation, dtype=float)
        return _Drawing(
            tuple(map(tuple, (mapping.scale * rot).tolist())),  # type: ignore[arg-type]
            tuple(map(tuple, rot.tolist())),  # type: ignore[arg-type]
            tuple(np.asarray(mapping.offset, dtype=float).tolist()),  # type: ignore[arg-type]
        )


def _apply(
    rows: Rows3, v: list[float], offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> list[float]:
    """``offset + M·v`` for a 3×3 ``M`` by rows, in plain floats."""
    x, y, z = v
    (a, b, c), (d, e, f), (g, h, i) = rows
    ox, oy, oz = offset
    return [
        ox + (a * x + b * y + c * z),
        oy + (d * x + e * y + f * z),
        oz + (g * x + h * y + i * z),
    ]


#: The states of a session that has ended.
ENDED = frozenset({SessionState.PASSED, SessionState.FAILED})


def combine_results(
    task: TaskSpec,
    results: Sequence[TaskResult],
    n_steps: int,
    links: Sequence[Link] = (),
) -> TaskResult:
    """The result of a composite task from its steps' results (worst measures, summed times;
    the steps' ``links`` pooled)."""

    def worst(values: Sequence[float | None]) -> float | None:
        vals = [v for v in values if v is not None]
        return max(vals) if vals else None

    failed = next((r for r in results if not r.completed), None)
    phase_times = {f"{r.task}.{k}": v for r in results for k, v in r.phase_times.items()}
    clear = [r.min_clearance for r in results if r.min_clearance is not None]
    duration = sum(r.duration for r in results)
    weight = duration or 1.0
    if failed is not None:
        reason: str | None = f"{failed.task}: {failed.failure_reason}"
    elif len(results) < n_steps:
        reason = f"not finished: step {len(results) + 1} of {n_steps} not run"
    else:
        reason = None
    return TaskResult(
        task=task.name,
        completed=reason is None,
        failure_reason=reason,
        duration=duration,
        phase_times=phase_times,
        max_path_deviation=worst([r.max_path_deviation for r in results]),
        max_master_deviation=worst([r.max_master_deviation for r in results]),
        max_haptic_force=max((r.max_haptic_force for r in results), default=0.0),
        mean_haptic_force=sum(r.mean_haptic_force * r.duration for r in results) / weight,
        collisions=sum(r.collisions for r in results),
        min_clearance=min(clear) if clear else None,
        valve_saturation_fraction=sum(r.valve_saturation_fraction * r.duration for r in results)
        / weight,
        fixtures=results[0].fixtures if results else True,
        seed=results[0].seed if results else task.seed,
        predicates=[p for r in results for p in r.predicates],
        events=[{**e, "step": r.task} for r in results for e in r.events],
        log=None,
        wall_time=sum(r.wall_time for r in results),
        steps=list(results),
        link=merged_stats(links),
        bilateral=_combine_bilateral([r.bilateral for r in results]),
        gain_schedule=_combine_schedules([r.gain_schedule for r in results]),
    )


def _combine_bilateral(reports: Sequence[dict[str, object] | None]) -> dict[str, object] | None:
    """A composite task's bilateral report: the worst of its steps' (per-step reports are in
    ``steps``)."""
    done = [r for r in reports if r is not None]
    if not done:
        return None
    worst = ("max_energy_delivered_j", "max_felt_force_n", "energy_bound_j")
    out: dict[str, object] = {k: max(float(r[k]) for r in done) for k in worst}  # type: ignore[arg-type]
    out["dissipated_j"] = sum(float(r["dissipated_j"]) for r in done)  # type: ignore[arg-type]
    out["bilateral_steps"] = len(done)
    return out


def _combine_schedules(reports: Sequence[dict[str, object] | None]) -> dict[str, object] | None:
    """A composite task's gain-schedule report: the largest payload, the smallest factors."""
    done = [r for r in reports if r is not None]
    if not done:
        return None
    scales: dict[str, float] = {}
    for r in done:
        for joint, s in r["min_scale"].items():  # type: ignore[attr-defined]
            scales[joint] = min(scales.get(joint, 1.0), float(s))
    payload = max(float(r["max_payload_kg"]) for r in done)  # type: ignore[arg-type]
    return {"max_payload_kg": payload, "min_scale": scales}


class Session:
    """One run of a task or a composite task (module docstring).

    Args:
        task: The task.
        fixtures: Render the virtual fixtures (False: the same run without them).
        seed: Seed of the run (default: the task's).
        log_dir: Write the session logs there (None: no log): ``<prefix><task>.mcap``, or one
            per step of a composite task, ``<prefix><task>.<i>_<step>.mcap``.
        log_prefix: Prefix of the log names, or a function giving it at :meth:`start`
            (``serve``: the UTC start time).
        initial_objects: Live-line joint positions at the start (overrides ``[initial]``).
        meta: Extra metadata for the logs' headers (e.g. ``{"source": "hapto-sim serve"}``).
        variation: Uncertain parameters and operator model (recorded in the logs' headers).
        link: The master–slave link of every step (:mod:`hapto_sim.teleop.link`; default: the
            task file's ``[link]``, if any; recorded in the logs' headers as ``link``, its
            statistics in the result and the logs' footers).
        compiled_step: Run the loop's periods in the compiled whole step where it applies
            (:mod:`hapto_sim.teleop.fast_step`, bitwise the same results); False: the Python
            step (``serve`` uses it, see :class:`~hapto_sim.ui.app.ServeApp`).
        bilateral: The arm's bilateral mode: ``True`` on every step (each step's
            ``[bilateral]`` settings, or the defaults), ``False`` off, settings to use on every
            step (a replayed log's), or ``None``: as each task file says
            (:meth:`bilateral_params`).
        block_periods: Periods per block of the engine's block step (:meth:`step_block`,
            :data:`~hapto_sim.session.run.BLOCK_PERIODS`); 1 (the default): period by period
            (:meth:`step`), the reference. Each run records the value it used in its log's
            header (1 in the bilateral mode).
        island_sleep: Let the scenes' resting trees sleep (:class:`TaskRun`; False: a replay
            of a log recorded before the work scenes slept, whose header has no
            ``island_sleep``).

    Raises:
        InvalidInput: the scene cannot be loaded, or a name in the task is not in the model.
    """

    def __init__(
        self,
        task: TaskSpec,
        *,
        fixtures: bool = True,
        seed: int | None = None,
        log_dir: str | Path | None = None,
        log_prefix: str | Callable[[], str] = "",
        initial_objects: Mapping[str, float] | None = None,
        meta: Mapping[str, object] | None = None,
        variation: Variation | None = None,
        link: LinkParams | None = None,
        compiled_step: bool = True,
        bilateral: bool | BilateralArmParams | None = None,
        block_periods: int = 1,
        island_sleep: bool = True,
    ) -> None:
        self.task = task
        self.block_periods = block_periods
        self.island_sleep = island_sleep
        self.compiled_step = compiled_step
        self.fixtures_enabled = fixtures
        self.bilateral = bilateral
        self.seed = task.seed if seed is None else int(seed)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.log_prefix = log_prefix
        self._prefix = log_prefix if isinstance(log_prefix, str) else ""
        self.meta = dict(meta or {})
        self.variation = None if variation is None or variation.is_nominal else variation
        if self.variation is not None:
            task = self.variation.task(task)
            self.meta["variation"] = self.variation.as_meta()
        self.link = link
        """The link every step runs across (``--link``), overriding the task files' ``[link]``."""
        self._links: list[Link] = []
        """The links of the steps run so far (a composite task's statistics pool them)."""
        self.specs: tuple[TaskSpec, ...] = task.steps if task.is_composite else (task,)
        self._initial = dict(initial_objects or {})
        self.state = SessionState.IDLE
        self.reason = ""
        """Why the session paused or ended."""
        self.result: TaskResult | None = None
        """The final result once the session ended."""
        self.step_results: list[TaskResult] = []
        self.step_index = 0
        self.run_revision = 0
        """Incremented whenever :attr:`run` is replaced (a renderer rebuilds its scene)."""
        self.broken = False
        """The physics diverged; the run is no longer stepped."""
        self.run = self._new_run(0, self._initial, log=False)
        self._mapping: tuple[int, WorkspaceMapping] = (-1, self.run.loop.config.mapping)
        self._drawn: tuple[int, _Drawing] = (-1, _Drawing.of(self._mapping[1]))
        self._stepped_idle = False
        self._wall_start = time.perf_counter()

    # ------------------------------------------------------------------------ runs
    @staticmethod
    def physics_context() -> AbstractContextManager[object]:
        """A context in which a thread may step sessions (the hydraulic callbacks installed)."""
        return callbacks.installed()

    def log_path(self, index: int) -> Path | None:
        """The log of step ``index`` (None without a log directory)."""
        if self.log_dir is None:
            return None
        name = f"{self._prefix}{self.task.name}"
        if self.task.is_composite:
            name += f".{index + 1}_{self.specs[index].name}"
        return self.log_dir / f"{name}.mcap"

    def _new_run(self, index: int, objects: Mapping[str, float] | None, *, log: bool) -> TaskRun:
        path = self.log_path(index) if log else None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        meta = self._log_meta(index)
        run = TaskRun(
            self.specs[index],
            fixtures=self.fixtures_enabled,
            seed=self.seed,
            log_path=path,
            initial_objects=objects,
            meta=meta,
            variation=self.variation,
            link=self.step_link(index),
            compiled_step=self.compiled_step,
            bilateral=self.bilateral_params(self.specs[index]),
            block_periods=self.block_periods,
            island_sleep=self.island_sleep,
        )
        self.run_revision += 1
        return run

    def step_link(self, index: int) -> LinkParams | None:
        """The link of step ``index``: the session's, else the task file's ``[link]`` (a
        composite's, else its step's), else none."""
        if self.link is not None:
            return self.link
        return self.task.link if self.task.link is not None else self.specs[index].link

    def bilateral_params(self, spec: TaskSpec) -> BilateralArmParams | None:
        """The bilateral settings of a step (None: unilateral): the session's, if it was given
        settings; the step's ``[bilateral]`` table (or the defaults) if it was asked for
        (``True``); none if it was refused (``False``); else the step's table if enabled."""
        want, table = self.bilateral, spec.bilateral
        if isinstance(want, BilateralArmParams):
            return want
        if want is None:
            want = table is not None and table.enabled
        if not want:
            return None
        return table.params() if table is not None else BilateralArmParams()

    def _log_meta(self, index: int) -> dict[str, object]:
        meta = dict(self.meta)
        link = self.step_link(index)
        if link is not None:
            meta["link"] = link.as_dict()
        if self.task.is_composite:
            meta.update({"composite": self.task.name, "step": index})
        return meta

    def _replace_run(self, run: TaskRun) -> None:
        self.run.close()
        self.run = run

    @property
    def log_paths(self) -> list[Path]:
        """The logs written so far (one per step started)."""
        return [p for i in range(self.step_index + 1) if (p := self.log_path(i)) is not None]

    # ------------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulated time of the step in progress [s] (0 while idle)."""
        return 0.0 if self.state is SessionState.IDLE else self.run.time

    @property
    def elapsed(self) -> float:
        """Session time [s]: the steps done plus the step in progress (stops while paused)."""
        state = self.state
        if state is SessionState.IDLE:
            return 0.0
        done = sum(r.duration for r in self.step_results) if self.step_results else 0
        return done + (0.0 if state in ENDED else float(self.run.data.time))

    @property
    def ended(self) -> bool:
        return self.state in ENDED

    @property
    def title(self) -> str:
        """The task's title."""
        return self.task.title or self.task.name

    @property
    def timeout(self) -> float:
        return float(self.task.timeout)

    @property
    def step_task(self) -> TaskSpec:
        """The (sub-)task in progress."""
        return self.specs[min(self.step_index, len(self.specs) - 1)]

    @property
    def phase(self) -> str | None:
        """The phase in progress (None before the start, after the last, or without phases)."""
        return None if self.state is SessionState.IDLE else self.run.phase

    @property
    def instructions(self) -> str:
        """What the operator should do now."""
        name = self.run.phase
        spec = self.step_task
        if name is not None and spec.phase(name).instructions:
            return " ".join(spec.phase(name).instructions.split())
        return " ".join((spec.description or self.task.description).split())

    @property
    def mapping(self) -> WorkspaceMapping:
        """The start mapping master → world of the step in progress (for drawing)."""
        if self._mapping[0] != self.run_revision:
            self._mapping = (self.run_revision, self.run.loop.config.mapping)
        return self._mapping[1]

    def hand_from_world(self, position: ArrayLike) -> FloatArray:
        """Master-space hand target [m] for a hand placed at world ``position`` [m] (the start
        mapping: a browser gizmo is a hand in the world)."""
        return np.asarray(self.mapping.to_master(np.asarray(position, dtype=float)), dtype=float)

    def world_from_hand(self, hand: ArrayLike) -> FloatArray:
        """World position [m] of a master-space hand target (inverse of :meth:`hand_from_world`)."""
        return np.asarray(self.mapping.to_slave(np.asarray(hand, dtype=float)), dtype=float)

    def world_stylus(self, master: ArrayLike, force: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """A stylus position [m, master] and its force [N, master] as drawn in the world (the
        start mapping; e.g. a replayed log's rows)."""
        rot = np.asarray(self.mapping.rotation, dtype=float)
        return self.world_from_hand(master), rot @ np.asarray(force, dtype=float)

    @property
    def workspace(self) -> Workspace:
        """The device workspace in the world (for drawing)."""
        m = self.mapping
        half = np.asarray(self.run.loop.config.device.half_extents, dtype=float)
        return Workspace(
            centre=self.world_from_hand(np.zeros(3)),
            size=2.0 * m.scale * half,
            rotation=np.asarray(m.rotation, dtype=float).copy(),
        )

    def snapshot(self, stepped: bool) -> Snapshot:
        """The state to render (``stepped``: the last :meth:`step` stepped the loop).

        ``serve`` takes one at the UI rate (50 a second) right after a block, on caches the
        block has just filled with other code; so it reads the last record as plain floats
        and draws the stylus and the forces through the start mapping in plain arithmetic,
        with two array copies and one array built (about 40 against 120 µs of thread CPU
        with numpy's small-array calls, which run cold there)."""
        run = self.run
        d = run.data
        rec = run.last
        m = self._drawing()
        if rec is not None and stepped:
            master = rec.master.tolist()
            tip = rec.tip.tolist()
            force = rec.force.tolist()
            fx, fy, fz = force
            ex, ey, ez = rec.tip_error.tolist()
            signals: tuple[float, ...] | None = (
                self.elapsed,
                1e3 * math.sqrt(ex * ex + ey * ey + ez * ez),
                math.sqrt(fx * fx + fy * fy + fz * fz),
                *rec.valve.tolist(),
            )
            felt = None
            if run.loop.feedback is not None:
                fixture, felt_force = run.force_split(rec)
                force, felt = fixture.tolist(), felt_force.tolist()
        else:
            master = run.loop.device.position.tolist()
            tip = d.site_xpos[run.tip_site_id].tolist()
            force, felt, signals = None, None, None
        rows = [_apply(m.scaled, master, m.offset), tip]
        if force is not None:
            rows.append(_apply(m.rotation, force))
        if felt is not None:
            rows.append(_apply(m.rotation, felt))
        drawn = np.array(rows)
        drawn.flags.writeable = False
        return Snapshot(
            d.xpos.copy(),
            d.xquat.copy(),
            drawn[0],
            _NO_FORCE if force is None else drawn[2],
            _NO_FORCE if felt is None else drawn[3],
            drawn[1],
            signals,
        )

    def _drawing(self) -> _Drawing:
        """The start mapping of the step in progress as plain floats (once per run)."""
        if self._drawn[0] != self.run_revision:
            m = self.mapping
            self._drawn = (self.run_revision, _Drawing.of(m))
        return self._drawn[1]

    @property
    def fixtures(self) -> dict[str, Fixture]:
        """The step's fixtures built so far (captured ones appear when captured), world."""
        return self.run.built_fixtures

    @property
    def active_fixtures(self) -> tuple[str, ...]:
        """Names of the fixtures of the phase in progress."""
        return self.run.active_fixture_names

    # ------------------------------------------------------------------------ commands
    def command(self, command: Command | str) -> None:
        """Apply a UI command (start, pause, next phase, finish)."""
        c = Command(command)
        if c is Command.START:
            self.start()
        elif c is Command.PAUSE:
            self.pause()
        elif c is Command.NEXT_PHASE:
            self.next_phase()
        elif c is Command.FINISH:
            self.finish()

    def start(self) -> None:
        """Start (idle) or resume (paused) the session; nothing otherwise. Starting opens the
        log: a session that is never started leaves no file."""
        if self.state is SessionState.IDLE:
            if callable(self.log_prefix):
                self._prefix = self.log_prefix()
            if self._stepped_idle:  # the held arm has moved: start from the initial state
                self._replace_run(self._new_run(0, self._initial, log=True))
            elif (path := self.log_path(0)) is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                self.run.open_log(path, self._log_meta(0))
            self._wall_start = time.perf_counter()
            self.state = SessionState.RUNNING
            self.reason = ""
            self.run.event("start", {"task": self.task.name, "step": self.step_index})
        elif self.state is SessionState.PAUSED:
            self.state = SessionState.RUNNING
            self.reason = ""
            self.run.event("resume")

    def pause(self, reason: str = "paused by the operator") -> None:
        """Pause a running session: valves closed, nothing stepped, the log flushed."""
        self.run.close_valves()
        if self.state is not SessionState.RUNNING:
            return
        self.state = SessionState.PAUSED
        self.reason = reason
        self.run.event("pause", {"reason": reason})
        if self.run.log is not None:
            self.run.log.flush()

    def next_phase(self) -> None:
        """End the phase in progress (the operator's decision); after the last phase the step
        ends. Without phases (free practice) "next" finishes the session."""
        if self.state is not SessionState.RUNNING:
            return
        self.run.event("command", {"command": "next_phase"})
        if not self.step_task.phases:
            self._end_step("next_phase")
            return
        self.run.next_phase()
        self._check_end()

    def finish(self) -> None:
        """End a running or paused session now, judged as it stands (a composite task's later
        steps are not run)."""
        if self.state in (SessionState.RUNNING, SessionState.PAUSED):
            self.state = SessionState.RUNNING
            self._end_step("finish", last=True)

    def end_step(self, ended_by: str = "end_of_inputs") -> None:
        """End the step in progress now, judged as it stands; a completed step of a composite
        task goes on to the next step (the scripted operator's script has ended)."""
        if self.state is SessionState.RUNNING:
            self._end_step(ended_by)

    def abort(self, reason: str) -> None:
        """End the session on an error: valves closed, the log closed with the reason, the
        physics no longer stepped."""
        self.broken = True
        self.run.close_valves()
        was = self.state
        self.state = SessionState.FAILED
        self.reason = reason
        if was is not SessionState.IDLE:
            self.run.fail(reason)
            res = self.run.result(final=True)
            self._finish_with(res, aborted=reason)

    def reset(self) -> None:
        """End the session (an open log is closed as aborted) and start over, idle."""
        self._replace_run(self._new_run(0, self._initial, log=False))
        self.state = SessionState.IDLE
        self.reason = ""
        self.result = None
        self.step_results = []
        self._links = []
        self.step_index = 0
        self.broken = False
        self._stepped_idle = False

    def close(self, reason: str = "closed") -> None:
        """Close an open log (as aborted) and free the model's callbacks."""
        self.run.close_valves()
        if self.run.log is not None:
            self.run.close_log(None, aborted=reason)
        self.run.close()

    # ------------------------------------------------------------------------ stepping
    def step(self, inputs: Inputs) -> bool:
        """One control period (module docstring); True if the teleoperation loop stepped."""
        for c in inputs.commands:
            self.command(c)
        if self.broken or self.state is SessionState.PAUSED:
            self.run.close_valves()
            return False
        if self.state is not SessionState.RUNNING:
            self.run.hold()
            self._stepped_idle = self._stepped_idle or self.state is SessionState.IDLE
            return False
        run = self.run
        if run.block_periods > 1:
            raise InvalidInput(
                "this session steps in blocks (block_periods > 1): use Session.step_block"
            )
        try:
            if inputs.phase is not None:
                run.advance_to(inputs.phase)
            if inputs.phase_index is not None:
                run.advance_to_index(inputs.phase_index)
            if run.failure is None:
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
        except SimulationDiverged as exc:
            text = str(exc)
            self.abort(
                text if text.startswith("simulation diverged") else f"simulation diverged: {text}"
            )
            return False
        self._check_end()
        return True

    def block_room(self) -> int:
        """Periods the next :meth:`step_block` can take at most (1: step period by period)."""
        run = self.run
        if self.state is not SessionState.RUNNING or run.block_periods == 1:
            return 1
        return run.block_periods - run.steps % run.block_periods

    def batch_room(self) -> int:
        """Periods the next :meth:`step_block` can take at most when its inputs are known
        ahead (a headless driver: up to a batch of blocks,
        :data:`~hapto_sim.session.run.BATCH_PERIODS`; 1: step period by period)."""
        run = self.run
        if self.state is not SessionState.RUNNING or run.block_periods == 1:
            return 1
        return run.batch_periods - run.steps % run.batch_periods

    def step_block(self, block: InputBlock) -> int:
        """A block of control periods with the inputs ``block`` (period 0's commands and
        phase first, as :meth:`step`); returns how many of its periods were used (≥ 1: the
        input source consumes them). Up to :meth:`block_room` periods make one block; up to
        :meth:`batch_room`, a batch of blocks
        (:meth:`~hapto_sim.session.run.TaskRun.step_block`). A run that steps period by
        period (``block_periods`` 1), or a session that is not running, takes one period, as
        :meth:`step`."""
        for c in block.commands:
            self.command(c)
        run = self.run
        if self.broken or self.state is not SessionState.RUNNING or run.block_periods == 1:
            self.step(dataclasses.replace(block.inputs(0), commands=()))
            return 1
        try:
            target = int(block.phase[0])
            if target >= 0:
                run.advance_to_index(target)
            used = 1
            if run.failure is None:
                used = run.step_block(block.hands, block.buttons, block.clutch, block.phase)
        except SimulationDiverged as exc:
            text = str(exc)
            self.abort(
                text if text.startswith("simulation diverged") else f"simulation diverged: {text}"
            )
            return 1
        finally:  # (a block step that raised may have held the loop's state back in C)
            run.loop.hand_over()
        self._check_end()
        return used

    def check_end(self) -> None:
        """End the step in progress if its run has failed or finished its phases (a run just
        restored from a key frame may have)."""
        self._check_end()

    def _check_end(self) -> None:
        if self.state is not SessionState.RUNNING:
            return
        run = self.run
        if run.failure is not None:
            self._end_step("failure")
        elif self.step_task.phases and run.finished_phases:
            self._end_step("phases")

    def _end_step(self, ended_by: str, *, last: bool = False) -> None:
        run = self.run
        run.close_valves()
        res = run.result(final=True, wall_time=time.perf_counter() - self._wall_start)
        spec = self.step_task
        res.score = score_result(res, spec.score, spec.timeout)
        run.event("end", {"ended_by": ended_by, "completed": res.completed})
        res.events = list(run.events)
        self._add_step_result(res)
        summary = {**res.as_dict(), "ended_by": ended_by}
        run.close_log(summary)
        more = self.step_index + 1 < len(self.specs)
        if res.completed and more and not last:
            objects = run.object_positions()
            self.step_index += 1
            self._replace_run(self._new_run(self.step_index, objects, log=True))
            self._wall_start = time.perf_counter()
            self.run.event("start", {"task": self.task.name, "step": self.step_index})
            return
        self._finish_with(None)

    def _add_step_result(self, result: TaskResult) -> None:
        self.step_results.append(result)
        if self.run.loop.link is not None:
            self._links.append(self.run.loop.link)

    def _finish_with(self, step_result: TaskResult | None, aborted: str | None = None) -> None:
        if aborted is not None and step_result is not None:
            spec = self.step_task
            step_result.score = score_result(step_result, spec.score, spec.timeout)
            self._add_step_result(step_result)
            self.run.close_log(None, aborted=aborted)
        if self.task.is_composite:
            res = combine_results(self.task, self.step_results, len(self.specs), self._links)
            res.score = score_result(res, self.task.score, self.task.timeout)
        else:
            res = self.step_results[-1]
        self.result = res
        assert res.score is not None
        if aborted is None:
            self.state = SessionState.PASSED if res.score.passed else SessionState.FAILED
            if res.failure_reason is not None:
                self.reason = res.failure_reason
            elif not res.score.passed:
                self.reason = (
                    f"score {res.score.total:.0f} below the pass mark {res.score.pass_mark:.0f}"
                )
            else:
                self.reason = "completed"

    # ------------------------------------------------------------------------ score
    def score(self) -> Score | None:
        """The score: None before the start ("–"), the live score while running or paused
        (completion not yet earned), the final score once ended."""
        if self.state is SessionState.IDLE:
            return None
        if self.result is not None:
            return self.result.score
        live = self.run.result(final=False)
        done = self.step_results
        if self.task.is_composite:
            links = [*self._links, *([] if self.run.loop.link is None else [self.run.loop.link])]
            live = combine_results(self.task, [*done, live], len(self.specs), links)
            live.completed, live.failure_reason = False, "not finished"
        return score_result(live, self.task.score, self.task.timeout)
