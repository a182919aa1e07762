"""Running a live-line task: the teleoperation loop, the task's phases, fixtures and predicates,
the score, and the session log.

:class:`TaskSession` is one run of one task, stepped one control period at a time by whoever
holds the stylus: the scripted operator (:func:`run_task`, ``hapto-sim check``), a log being
replayed (:func:`replay_log`), or a person in the browser (``hapto-sim serve``). Per step it

1. advances the phase (the operator's phase tags, a phase duration, or a success predicate);
2. captures stylus-button presses as fixture points during capture phases, and builds each
   captured fixture as soon as it has its points (too few by the phase's end is an error);
3. steps :class:`~hapto_sim.teleop.TeleopLoop` with the phase's fixtures (none with
   ``fixtures=False``; the paths are still measured against);
4. updates the predicates and the score: the slave tool tip's deviation from the active
   guidance path, the stylus' deviation from the same path mapped into master space, the
   haptic force, collisions, clearance, and the valve saturation;
5. records a row of the session log (:mod:`hapto_sim.session_log`).

Composite tasks run their steps in order, each in its own scene (the tool head is changed
between sub-tasks), carrying the live-line hardware's joint positions from one step to the next.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from hapto_sim.exceptions import HaptoSimError, InvalidInput
from hapto_sim.hydraulics import compile_model
from hapto_sim.kinematics.arm_model import ARM_JOINTS
from hapto_sim.session_log import SessionLog, SessionLogWriter
from hapto_sim.tasks.loader import load_task
from hapto_sim.tasks.operator import ScriptedOperator
from hapto_sim.tasks.predicates import PredicateResult, make_predicates, verdict
from hapto_sim.tasks.spec import (
    ClearanceSpec,
    CollisionSpec,
    FixtureType,
    PhaseEnd,
    Role,
    TaskSpec,
)
from hapto_sim.teleop import StepRecord, TeleopConfig, TeleopLoop
from hapto_sim.validation import check_number
from hapto_sim.virtual_fixtures import Fixture, GuidanceFixture

#: Seconds the scripted operator is given after its last waypoint to finish the last phase.
SETTLE_TIME = 1.0

#: Path deviations count from this long after a phase with a guidance fixture starts [s]: the
#: fixture first pulls the stylus onto its path, and that transient is the end of the approach.
DEVIATION_SETTLE = 0.5

#: Control steps between checks for a failure (which ends a scripted run early).
FAILURE_POLL_STEPS = 10

#: Log channels besides t: name → width (objects and state widths depend on the scene).
_FIXED_CHANNELS: dict[str, int] = {
    "hand": 3,
    "button": 1,
    "clutch": 1,
    "phase": 1,
    "master": 3,
    "master_velocity": 3,
    "fixture_force": 3,
    "slave_target": 3,
    "desired_tip": 3,
    "tip": 3,
    "q_desired": 6,
    "q": 6,
    "valve": 6,
    "valve_saturated": 6,
    "pressures": 12,
}


@dataclass(frozen=True)
class CaptureProgress:
    """Point capture in the phase in progress (:meth:`TaskSession.capture_progress`)."""

    points: tuple[tuple[float, ...], ...]
    """Points captured with the stylus button in this phase [m, world]."""
    needed: int
    """Points the phase's captured fixtures take (0: the phase captures nothing)."""
    fixtures: tuple[str, ...]
    """The fixtures captured in this phase."""
    built: tuple[str, ...]
    """Those already defined (built as soon as they have their points)."""
    error: str | None = None
    """Why the last points did not define a fixture (they were dropped), or None."""


@dataclass
class TaskResult:
    """The outcome and score of one task run (the entries of ``hapto-sim check --json``)."""

    task: str
    completed: bool
    failure_reason: str | None
    duration: float
    """Simulated time [s]."""
    phase_times: dict[str, float]
    """Time spent in each phase [s]."""
    max_path_deviation: float | None
    """Largest distance of the slave tool tip from the active guidance path [m], from
    :data:`DEVIATION_SETTLE` (or the fixtures' engagement time ``TeleopConfig.fixture_ramp_time``
    if longer) after the phase starts (None if no phase has a guidance fixture)."""
    max_master_deviation: float | None
    """Largest distance of the stylus from that path mapped into master space [m]."""
    max_haptic_force: float
    """Largest haptic force applied to the operator's hand [N]."""
    collisions: int
    """Control steps with a contact between the groups of the task's collision predicates."""
    min_clearance: float | None
    """Smallest distance to energised parts [m] (from the clearance predicates)."""
    valve_saturation_fraction: float
    """Fraction of control steps with any valve at its ±10 V limit."""
    fixtures: bool
    seed: int
    predicates: list[dict[str, object]] = field(default_factory=list)
    log: str | None = None
    wall_time: float = 0.0
    """Wall-clock time of the run [s]."""
    steps: list[TaskResult] = field(default_factory=list)
    """Per-step results of a composite task."""

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["steps"] = [s.as_dict() for s in self.steps]
        return out


_ZERO1 = np.zeros(1)


def _phase_fixture_names(task: TaskSpec) -> dict[str, tuple[str, ...]]:
    return {p.name: tuple(p.fixtures) for p in task.phases}


class TaskSession:
    """One run of a (non-composite) task, stepped one control period at a time.

    Args:
        task: The task.
        fixtures: Render the virtual fixtures (False: the same run without haptic guidance or
            admittance; the paths are still measured against).
        seed: Seed of the run (default: the task's).
        log_path: Where to write the session log (None: no log).
        initial_objects: Joint name → position for the live-line hardware at the start
            (overrides the task's ``[initial]``; used to carry state between composite steps).
        meta: Extra metadata for the log header.

    Raises:
        InvalidInput: the scene cannot be loaded, or a name in the task is not in the model.
    """

    def __init__(
        self,
        task: TaskSpec,
        *,
        fixtures: bool = True,
        seed: int | None = None,
        log_path: str | Path | None = None,
        initial_objects: Mapping[str, float] | None = None,
        meta: Mapping[str, object] | None = None,
    ) -> None:
        if task.is_composite:
            raise InvalidInput(f"{task.path}: a composite task runs with run_task()")
        self.task = task
        self.fixtures_enabled = fixtures
        self.seed = task.seed if seed is None else int(seed)
        self.model = model = compile_model(task.scene)
        # Object (non-arm) joints, their initial positions, and the sites at the start.
        arm = set(ARM_JOINTS)
        self.object_joints = [
            model.joint(i).name for i in range(model.njnt) if model.joint(i).name not in arm
        ]
        init = dict(task.initial_joints)
        init.update(initial_objects or {})
        for name in init:
            if name not in self.object_joints:
                raise InvalidInput(
                    f"{task.path}: initial.joints.{name}: no live-line joint {name!r} in "
                    f"{task.scene_name} (joints: {', '.join(self.object_joints)})"
                )
        self.initial_objects = {k: float(v) for k, v in init.items()}
        self._object_qadr = np.array(
            [model.jnt_qposadr[model.joint(n).id] for n in self.object_joints], dtype=int
        )
        probe = mujoco.MjData(model)
        self._set_objects(probe, self.initial_objects)
        mujoco.mj_forward(model, probe)

        def site(name: str) -> np.ndarray:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            if i < 0:
                raise InvalidInput(f"{task.path}: no site {name!r} in {task.scene_name}")
            return probe.site_xpos[i].copy()

        self._resolve_site = site
        mapping = task.mapping.build(site)
        config = TeleopConfig(
            control_period=1.0 / task.control_rate,
            mapping_scale=mapping.scale,
            mapping_rotation=tuple(tuple(r) for r in np.asarray(mapping.rotation).tolist()),
            start_tip=tuple(mapping.to_slave(np.zeros(3)).tolist()),
            seed=self.seed,
        )
        self.loop = TeleopLoop(model, None, config=config)
        self.data = self.loop.data
        ha = self.loop.hydraulics
        self._pressure_idx = np.array([a + k for a in ha.act_adrs for k in (1, 2)], dtype=int)
        self._set_objects(self.data, self.initial_objects)
        mujoco.mj_forward(model, self.data)
        self.loop.hydraulics.hold_pose(self.data)
        # Fixtures in slave coordinates (captured ones are built when captured).
        self._built: dict[str, Fixture] = {}
        for f in task.fixtures:
            if not f.capture:
                self._built[f.name] = f.build(resolve_site=site, model=model, data=probe)
        self._captures: list[np.ndarray] = []
        """Captured points not used by a fixture yet (this phase)."""
        self._phase_captures: list[np.ndarray] = []
        """Every point captured in this phase (and not rejected)."""
        self.capture_error: str | None = None
        """Why the last captured points did not define a fixture (None: they did)."""
        self._phase_fixtures = _phase_fixture_names(task)
        self.predicates = make_predicates(task, model)
        self._forbidden = [f.name for f in task.fixtures if f.type is FixtureType.FORBIDDEN]
        self._failure_predicates = [
            p
            for p, spec in zip(self.predicates, task.predicates, strict=True)
            if spec.role is Role.FAILURE
        ]
        # Phase state.
        self.phase_index = 0
        self.phase_started = 0.0
        self.phase_times: dict[str, float] = {p.name: 0.0 for p in task.phases}
        self._apply_phase()
        # Score.
        self.max_path_deviation: float | None = None
        self.max_master_deviation: float | None = None
        self.max_force = 0.0
        self.saturated_steps = 0
        self.steps = 0
        self.failed: PredicateResult | None = None
        self._collisions = [
            p
            for p, spec in zip(self.predicates, task.predicates, strict=True)
            if isinstance(spec, CollisionSpec)
        ]
        self._guidance_key: tuple[int, int, int] | None = None
        self._guidance_cache: tuple[list[GuidanceFixture], list[GuidanceFixture]] = ([], [])
        # Log.
        self.log: SessionLogWriter | None = None
        self.log_path = None if log_path is None else Path(log_path)
        if self.log_path is not None:
            self._open_log(meta or {})

    # ------------------------------------------------------------------------ set-up helpers
    def _set_objects(self, data: mujoco.MjData, values: Mapping[str, float]) -> None:
        for name, v in values.items():
            data.joint(name).qpos[0] = v

    def object_positions(self) -> dict[str, float]:
        """Current positions of the live-line hardware's joints [m or rad]."""
        values = self.data.qpos[self._object_qadr].tolist()
        return dict(zip(self.object_joints, values, strict=True))

    @property
    def built_fixtures(self) -> dict[str, Fixture]:
        """The task's fixtures built so far (slave coordinates), by name."""
        return dict(self._built)

    def capture_progress(self) -> CaptureProgress:
        """The points captured so far in the phase in progress, and how many it needs."""
        if self.finished_phases:
            return CaptureProgress((), 0, (), ())
        phase = self.phase
        mine = [f for f in self.task.fixtures if f.capture and f.capture_phase == phase]
        points = tuple(tuple(float(v) for v in p) for p in self._phase_captures)
        return CaptureProgress(
            points,
            sum(f.n_points or 0 for f in mine),
            tuple(f.name for f in mine),
            tuple(f.name for f in mine if f.name in self._built),
            self.capture_error,
        )

    def _open_log(self, meta: Mapping[str, object]) -> None:
        m = self.model
        channels: dict[str, int] = dict(_FIXED_CHANNELS)
        channels["objects"] = max(1, len(self.object_joints))
        channels["state"] = m.nq + m.nv + m.na
        header = {
            "task": self.task.name,
            "task_file": str(self.task.path),
            "seed": self.seed,
            "scene": self.task.scene_name,
            "tool": str(self.task.tool),
            "timestep": float(m.opt.timestep),
            "fixtures": self.fixtures_enabled,
            "phases": [p.name for p in self.task.phases],
            "object_joints": self.object_joints,
            "initial_objects": self.initial_objects,
            "state_layout": {"qpos": m.nq, "qvel": m.nv, "act": m.na},
            **dict(meta),
        }
        self.log = SessionLogWriter(self.log_path, channels, header, overwrite=True)

    # ------------------------------------------------------------------------ phases
    @property
    def phase(self) -> str:
        return self.task.phases[self.phase_index].name if self.task.phases else "task"

    @property
    def finished_phases(self) -> bool:
        return self.phase_index >= len(self.task.phases)

    def _apply_phase(self) -> None:
        if not self.fixtures_enabled or self.finished_phases:
            self.loop.set_fixtures(None)
            return
        names = self._phase_fixtures.get(self.phase, ())
        self.loop.set_fixtures([self._built[n] for n in names if n in self._built])

    def _end_phase(self, t: float) -> None:
        name = self.phase
        self.phase_times[name] = t - self.phase_started
        self._build_captured(final=True)
        self._captures = []  # presses belong to their phase
        self._phase_captures = []
        self.phase_index += 1
        self.phase_started = t
        self._apply_phase()
        if self.log is not None:
            self.log.event(t, "phase", {"phase": self.phase if not self.finished_phases else None})

    def _build_captured(self, *, final: bool) -> None:
        """Build the phase's captured fixtures that have their points (in file order); at the
        phase's end (``final``) too few points is an error."""
        name = self.phase
        for f in self.task.fixtures:
            if not (f.capture and f.capture_phase == name) or f.name in self._built:
                continue
            n = f.n_points or 0
            if len(self._captures) < n:
                if final:
                    raise InvalidInput(
                        f"fixture {f.name!r} needs {n} captured point(s) in phase {name!r}, "
                        f"got {len(self._captures)}"
                    )
                return
            points, self._captures = self._captures[:n], self._captures[n:]
            try:
                self._built[f.name] = f.build(
                    points, resolve_site=self._resolve_site, model=self.model, data=self.data
                )
            except HaptoSimError as exc:  # e.g. two presses at one point: capture again
                if final:
                    raise
                self._phase_captures = list(self._captures)
                self.capture_error = f"{f.name}: {exc}; capture its points again"
                return
            self.capture_error = None

    def advance_to(self, tag: str | None, t: float) -> None:
        """Move forward to the phase named ``tag`` (an operator's tag or a UI's "next")."""
        names = [p.name for p in self.task.phases]
        if tag is None or tag not in names:
            return
        target = names.index(tag)
        while self.phase_index < target:
            self._end_phase(t)

    def next_phase(self, t: float) -> None:
        """End the current phase (the UI's "next" control)."""
        if not self.finished_phases:
            self._end_phase(t)

    def _auto_phase(self, t: float) -> None:
        if self.finished_phases:
            return
        p = self.task.phases[self.phase_index]
        if p.until is PhaseEnd.DURATION and t - self.phase_started >= float(p.duration or 0.0):
            self._end_phase(t)
        elif p.until is PhaseEnd.PREDICATE:
            for pred, spec in zip(self.predicates, self.task.predicates, strict=True):
                if spec.name == p.predicate and pred.result().holds:
                    self._end_phase(t)
                    break

    # ------------------------------------------------------------------------ stepping
    def _guidance(self) -> tuple[list[GuidanceFixture], list[GuidanceFixture]]:
        """The active phase's guidance fixtures in slave and in master coordinates (the
        master copies are re-mapped only when the phase or the clutch mapping changes)."""
        if self.finished_phases:
            return [], []
        key = (self.phase_index, self.loop.clutch.revision, len(self._built))
        if self._guidance_key != key:
            names = self._phase_fixtures.get(self.phase, ())
            slave = [f for n in names if isinstance(f := self._built.get(n), GuidanceFixture)]
            inverse = self.loop.clutch.mapping.inverse()
            self._guidance_cache = (slave, [g.transformed(inverse) for g in slave])
            self._guidance_key = key
        return self._guidance_cache

    def step(self, hand: np.ndarray, button: bool = False, engaged: bool = True) -> StepRecord:
        """One control period with the hand target ``hand`` [m, master coordinates], the
        stylus button, and the clutch (``engaged=False``: the stylus moves freely)."""
        t = self.loop.time
        self._auto_phase(t)
        pressed_before = self.loop.device.presses[-1] if self.loop.device.presses else None
        rec = self.loop.step(hand, button=button, clutch=not engaged)
        presses = self.loop.device.presses
        if presses and presses[-1] is not pressed_before:
            point = self.loop.clutch.mapping.to_slave(presses[-1].position)
            self._captures.append(np.asarray(point, dtype=float))
            self._phase_captures.append(np.asarray(point, dtype=float))
            if not self.finished_phases:
                self._build_captured(final=False)  # a fixture appears once it is defined
            if self.log is not None:
                self.log.event(t, "capture", {"phase": self.phase, "slave": point.tolist()})
        self._score(rec, t)
        if self.log is not None:
            self._log_row(rec, t, hand, button, engaged)
        self.steps += 1
        return rec

    def _score(self, rec: StepRecord, t: float) -> None:
        d = self.data
        force = float(np.linalg.norm(rec.force))
        self.max_force = max(self.max_force, force)
        if rec.valve_saturated.any():
            self.saturated_steps += 1
        guidance, in_master = self._guidance()
        settle = max(DEVIATION_SETTLE, self.loop.config.fixture_ramp_time)  # engaged fixtures
        if guidance and t - self.phase_started >= settle:
            slave = min(g.evaluate(rec.tip).distance for g in guidance)
            master = min(g.evaluate(rec.master).distance for g in in_master)
            self.max_path_deviation = max(self.max_path_deviation or 0.0, slave)
            self.max_master_deviation = max(self.max_master_deviation or 0.0, master)
        regions = {
            n: self._built[n].region  # type: ignore[attr-defined]
            for n in self._forbidden
            if n in self._built
        }
        extra = {
            "phase": None if self.finished_phases else self.phase,
            "valve_voltages": rec.valve,
            "tool_tip": rec.tip,
            "regions": regions,
        }
        for p in self.predicates:
            p.update(d, t, extra)
        # Failures are latched by the predicates; looking every 10 ms is enough to stop a run.
        if self.failed is None and self.steps % FAILURE_POLL_STEPS == 0:
            self._poll_failures()

    def _poll_failures(self) -> None:
        for p in self._failure_predicates:
            r = p.result()
            if r.holds:
                self.failed = r
                return

    def _log_row(
        self, rec: StepRecord, t: float, hand: np.ndarray, button: bool, engaged: bool
    ) -> None:
        d = self.data
        assert self.log is not None
        objects = d.qpos[self._object_qadr] if self._object_qadr.size else _ZERO1
        self.log.append(
            t,
            hand=hand,
            button=float(button),
            clutch=float(engaged),
            phase=float(self.phase_index),
            master=rec.master,
            master_velocity=self.loop.device.velocity,
            fixture_force=rec.force,
            slave_target=rec.slave_target,
            desired_tip=rec.desired_tip,
            tip=rec.tip,
            q_desired=rec.q_desired,
            q=rec.q,
            valve=rec.valve,
            valve_saturated=rec.valve_saturated.astype(float),
            pressures=d.act[self._pressure_idx],
            objects=objects,
            state=np.concatenate([d.qpos, d.qvel, d.act]),
        )

    # ------------------------------------------------------------------------ result
    @property
    def time(self) -> float:
        return self.loop.time

    def results(self) -> list[PredicateResult]:
        return [p.result() for p in self.predicates]

    def finish(self, *, timed_out: bool = False, wall_time: float = 0.0) -> TaskResult:
        """End the run: close the open phase, evaluate the verdict, write the log's footer."""
        t = self.time
        if not self.finished_phases:
            self.phase_times[self.phase] = t - self.phase_started
        results = self.results()
        failure = self.failed
        if failure is None:
            failure = next((r for r in results if r.role is Role.FAILURE and r.holds), None)
        unmet = [r for r in results if r.role is Role.SUCCESS and not r.holds]
        if failure is not None:
            reason: str | None = f"{failure.name}: {failure.detail}"
        elif timed_out:
            reason = f"timeout after {t:.1f} s"
        elif unmet:
            reason = "; ".join(f"{r.name}: {r.detail}" for r in unmet)
        else:
            reason = None
        clearances = [
            r.value
            for r, s in zip(results, self.task.predicates, strict=True)
            if isinstance(s, ClearanceSpec) and math.isfinite(r.value)
        ]
        result = TaskResult(
            task=self.task.name,
            completed=verdict(results) and reason is None,
            failure_reason=reason,
            duration=t,
            phase_times=dict(self.phase_times),
            max_path_deviation=self.max_path_deviation,
            max_master_deviation=self.max_master_deviation,
            max_haptic_force=self.max_force,
            collisions=max((int(getattr(p, "count", 0)) for p in self._collisions), default=0),
            min_clearance=min(clearances) if clearances else None,
            valve_saturation_fraction=self.saturated_steps / max(self.steps, 1),
            fixtures=self.fixtures_enabled,
            seed=self.seed,
            predicates=[
                {
                    "name": r.name,
                    "kind": r.kind,
                    "role": str(r.role),
                    "holds": r.holds,
                    "value": r.value,
                    "bound": r.bound,
                    "detail": r.detail,
                }
                for r in results
            ],
            log=None if self.log_path is None else str(self.log_path),
            wall_time=wall_time,
        )
        if self.log is not None:
            summary = result.as_dict()
            self.log.close(summary)
            self.log = None
        return result

    def abort(self, reason: str) -> None:
        """Close the log after an error, keeping everything recorded so far."""
        if self.log is not None:
            self.log.event(self.time, "abort", {"reason": reason})
            self.log.close({"aborted": reason})
            self.log = None

    def close(self) -> None:
        if self.log is not None:
            self.abort("closed")
        self.loop.close()


# ---------------------------------------------------------------------------------- runs
def _operator(session: TaskSession) -> ScriptedOperator:
    task = session.task
    if task.operator is None:
        raise InvalidInput(f"{task.path}: [operator] is needed to run the task headless")
    mapping = session.loop.clutch.mapping
    return ScriptedOperator(task.operator, mapping, session._resolve_site, session.seed)


def _run_scripted(
    session: TaskSession, progress: Callable[[float], None] | None = None
) -> TaskResult:
    op = _operator(session)
    task = session.task
    end = min(op.end_time + SETTLE_TIME, task.timeout)
    dt = 1.0 / task.control_rate
    n = int(round(end / dt))
    every = max(1, int(round(1.0 / dt)))
    wall0 = time.perf_counter()
    timed_out = op.end_time + SETTLE_TIME > task.timeout
    try:
        with session.loop:
            for k in range(n):
                t = k * dt
                state = op.state(t)
                session.advance_to(state.phase, t)
                session.step(state.hand, state.button, state.clutch)
                if session.failed is not None:
                    break
                if progress is not None and k % every == 0:
                    progress(t / end)
    except Exception as exc:
        session.abort(f"{type(exc).__name__}: {exc}")
        raise
    return session.finish(timed_out=timed_out, wall_time=time.perf_counter() - wall0)


def _steps(task: TaskSpec) -> Iterator[TaskSpec]:
    yield from task.steps if task.is_composite else (task,)


def run_task(
    task: TaskSpec,
    *,
    fixtures: bool = True,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> TaskResult:
    """Run ``task`` headless with its scripted operator; composite tasks step by step.

    Args:
        task: The task (or composite task).
        fixtures: With (True) or without the virtual fixtures.
        seed: Seed of the run (default: the task's).
        out_dir: Write the session log(s) there: ``<task>.hslog``; a composite task writes one
            per step, ``<task>.<i>_<step>.hslog``.
        progress: Called with (step name, fraction done of that step).
    """
    seed = task.seed if seed is None else int(seed)
    results: list[TaskResult] = []
    objects: dict[str, float] | None = None
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    specs = list(_steps(task))
    for i, step in enumerate(specs):
        if out is None:
            log = None
        elif task.is_composite:
            log = out / f"{task.name}.{i + 1}_{step.name}.hslog"
        else:
            log = out / f"{task.name}.hslog"
        meta = {"composite": task.name, "step": i} if task.is_composite else {}
        session = TaskSession(
            step, fixtures=fixtures, seed=seed, log_path=log, initial_objects=objects, meta=meta
        )
        try:
            cb = None if progress is None else (lambda f, s=step.name: progress(s, f))
            res = _run_scripted(session, cb)
            objects = session.object_positions()
        finally:
            session.close()
        results.append(res)
        if not res.completed:
            break
    if not task.is_composite:
        return results[0]
    return _combine(task, results, fixtures, seed, len(specs))


def _combine(
    task: TaskSpec, results: list[TaskResult], fixtures: bool, seed: int, n_steps: int
) -> TaskResult:
    def worst(values: Sequence[float | None]) -> float | None:
        vals = [v for v in values if v is not None]
        return max(vals) if vals else None

    failed = next((r for r in results if not r.completed), None)
    phase_times: dict[str, float] = {}
    for r in results:
        for k, v in r.phase_times.items():
            phase_times[f"{r.task}.{k}"] = v
    clear = [r.min_clearance for r in results if r.min_clearance is not None]
    total_steps = sum(r.duration for r in results) or 1.0
    return TaskResult(
        task=task.name,
        completed=failed is None and len(results) == n_steps,
        failure_reason=None if failed is None else f"{failed.task}: {failed.failure_reason}",
        duration=sum(r.duration for r in results),
        phase_times=phase_times,
        max_path_deviation=worst([r.max_path_deviation for r in results]),
        max_master_deviation=worst([r.max_master_deviation for r in results]),
        max_haptic_force=max(r.max_haptic_force for r in results),
        collisions=sum(r.collisions for r in results),
        min_clearance=min(clear) if clear else None,
        valve_saturation_fraction=sum(r.valve_saturation_fraction * r.duration for r in results)
        / total_steps,
        fixtures=fixtures,
        seed=seed,
        predicates=[p for r in results for p in r.predicates],
        log=None,
        wall_time=sum(r.wall_time for r in results),
        steps=results,
    )


# ---------------------------------------------------------------------------------- replay
@dataclass
class ReplayResult:
    """A log re-simulated from its recorded inputs."""

    identical: bool
    max_state_difference: float
    steps: int
    log: SessionLog
    replayed: np.ndarray
    """The replayed ``state`` rows (qpos, qvel, act), shape (steps, nq + nv + na)."""


#: Channels a replay reads, with their widths (``state`` is checked against the model).
_REPLAY_CHANNELS: dict[str, int] = {"hand": 3, "button": 1, "clutch": 1, "phase": 1}


def _replay_task(path: Path | str, meta: Mapping[str, object]) -> TaskSpec:
    """The task a log was recorded with, from its validated header."""
    for key in ("task_file", "seed", "fixtures", "initial_objects"):
        if key not in meta:
            raise InvalidInput(f"{path}: not a task session log (no {key!r} in its header)")
    if not isinstance(meta["fixtures"], bool):
        raise InvalidInput(f"{path}: meta['fixtures'] must be true or false")
    objects = meta["initial_objects"]
    if not isinstance(objects, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
        for k, v in objects.items()
    ):
        raise InvalidInput(f"{path}: meta['initial_objects'] must map joint names to numbers")
    for k, v in objects.items():
        check_number(f"{path}: meta['initial_objects'][{k!r}]", v, -1e3, 1e3, "m or rad")
    if meta.get("free_practice") is True:
        # Free practice has no task file of its own; its task is built by the trainer.
        from hapto_sim.ui.session import free_practice_task

        return free_practice_task()
    if not isinstance(meta["task_file"], str) or not meta["task_file"]:
        raise InvalidInput(f"{path}: meta['task_file'] must be a path string")
    task_file = Path(meta["task_file"])
    if not task_file.is_file():
        raise InvalidInput(f"{path}: its task file {task_file} is missing")
    return load_task(task_file)


def _replay_inputs(
    path: Path | str, log: SessionLog, n_phases: int, state_width: int
) -> dict[str, np.ndarray]:
    """The input channels of ``log`` after checking their widths and values."""
    ch = log.channels
    for name, width in (*_REPLAY_CHANNELS.items(), ("state", state_width)):
        if name not in ch:
            raise InvalidInput(f"{path}: not a task session log (no {name!r} channel)")
        if ch[name].shape[1] != width:
            raise InvalidInput(
                f"{path}: channel {name!r} has width {ch[name].shape[1]}, the task's model "
                f"needs {width}"
            )
    phase = ch["phase"][:, 0]
    if not (np.all(phase == np.round(phase)) and np.all((phase >= 0) & (phase <= n_phases))):
        k = int(np.argmax(~((phase == np.round(phase)) & (phase >= 0) & (phase <= n_phases))))
        raise InvalidInput(
            f"{path}: row {k}: phase {phase[k]!r} is not a phase index in [0, {n_phases}]"
        )
    for name in ("button", "clutch"):
        v = ch[name][:, 0]
        if not np.all((v == 0.0) | (v == 1.0)):
            k = int(np.argmax(~((v == 0.0) | (v == 1.0))))
            raise InvalidInput(f"{path}: row {k}: {name} must be 0 or 1, got {v[k]!r}")
    hand = ch["hand"]
    if not np.all(np.abs(hand) <= MAX_HAND):
        k = int(np.argmax(~np.all(np.abs(hand) <= MAX_HAND, axis=1)))
        raise InvalidInput(
            f"{path}: row {k}: hand target {hand[k].tolist()} is outside ±{MAX_HAND} m"
        )
    return ch


#: Largest |hand target| component a replayed log may hold [m] (a stylus' workspace is
#: tens of centimetres).
MAX_HAND = 10.0


def replay_log(
    path: str | Path,
    *,
    progress: Callable[[float], None] | None = None,
    salvage: bool = False,
) -> ReplayResult:
    """Re-simulate a session log from its inputs (hand target, button, clutch, phase) and
    compare the states with the recorded ones.

    Args:
        path: The log.
        progress: Called with the fraction done.
        salvage: Read a corrupted log by skipping its damaged records, and replay the rows
            readable from the start up to the first lost one (:attr:`SessionLog.contiguous_rows`).

    Raises:
        InvalidInput: the file is not a session log, its header or inputs are malformed, or its
            task file cannot be loaded.
        SimulationDiverged: the replayed physics diverged.
    """
    log = SessionLog.read(path, on_corrupt="skip" if salvage else "raise")
    meta = log.meta
    task = _replay_task(path, meta)
    if task.is_composite:
        raise InvalidInput(f"{path}: composite logs replay per step")
    session = TaskSession(
        task,
        fixtures=bool(meta["fixtures"]),
        seed=int(meta["seed"]),  # type: ignore[call-overload]
        initial_objects=meta["initial_objects"],  # type: ignore[arg-type]
    )
    m = session.model
    phases = [p.name for p in task.phases]
    try:
        ch = _replay_inputs(path, log, len(phases), m.nq + m.nv + m.na)
    except Exception:
        session.close()
        raise
    n = log.contiguous_rows if salvage else len(log.t)
    out = np.empty((n, ch["state"].shape[1]))
    d = session.data
    try:
        with session.loop:
            for k in range(n):
                idx = int(ch["phase"][k, 0])
                t = session.time
                session.advance_to(phases[idx] if idx < len(phases) else None, t)
                while idx >= len(phases) and not session.finished_phases:
                    session.next_phase(t)
                session.step(ch["hand"][k], bool(ch["button"][k, 0]), bool(ch["clutch"][k, 0]))
                out[k] = np.concatenate([d.qpos, d.qvel, d.act])
                if progress is not None and k % 1000 == 0:
                    progress(k / max(n, 1))
    finally:
        session.close()
    recorded = ch["state"][:n]
    diff = float(np.max(np.abs(out - recorded))) if n else 0.0
    return ReplayResult(
        identical=bool(np.array_equal(out, recorded)),
        max_state_difference=diff,
        steps=n,
        log=log,
        replayed=out,
    )
