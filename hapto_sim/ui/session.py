"""One operator-training session in the browser: a task run by a person, with pause and hold.

:class:`TrainingSession` wraps :class:`hapto_sim.tasks.runner.TaskSession` (the teleop loop, the
task's phases, fixtures, captures, predicates and the session log, one control period at a
time) with what a live operator needs:

* **Status** ``idle`` → ``running`` ⇄ ``paused`` → ``completed`` | ``failed``. A session fails
  when a failure predicate fires or the task's timeout passes, and ends when its last phase
  ends (completed if the runner's verdict holds). Free practice (no task) is a task without
  fixtures or phases in the live-line scene; it runs until Reset.
* **Start** builds a fresh runner with its log (``<log_dir>/<UTC time>_<task>.hslog``, the
  runner's log format), so a session that is never started leaves no file.
* **Hold.** Whenever the session is not running the valves are closed (``ctrl = 0`` on every
  hydraulic actuator) and the teleop loop is not stepped. While *paused* the simulation is
  frozen (no ``mj_step``: phase timers and the timeout stop with it) and the log is flushed, so
  a lost browser never loses the recording. While *idle* or *finished* the physics keeps
  stepping with closed valves: the arm rests on its oil columns.
* **Score**: :class:`~hapto_sim.ui.score.ScoreCard` (time, deviation, force, collisions,
  clearance), fed from every step; its parts go to the log as a ``score`` event at the end.
* **Report**: the runner's :class:`~hapto_sim.tasks.runner.TaskResult` and the score, markdown.

Not thread-safe: the app calls every method under one lock.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapto_sim.paths import MODELS_DIR
from hapto_sim.tasks import MappingSpec, TaskSpec, Tool
from hapto_sim.tasks.runner import TaskResult, TaskSession
from hapto_sim.teleop import OPERATOR_BEHIND_ARM, StepRecord
from hapto_sim.ui.score import ScoreCard
from hapto_sim.virtual_fixtures import Fixture, ForbiddenRegionFixture, GuidanceFixture

FloatArray = NDArray[np.float64]

#: Scene of free practice: the arm with the hook before the live-line structures.
FREE_PRACTICE_SCENE = MODELS_DIR / "liveline" / "scene_hook.xml"
#: Timeout of free practice [s].
FREE_PRACTICE_TIMEOUT = 600.0
#: Score samples (deviation, clearance, contacts) are taken every this many control steps.
SAMPLE_EVERY = 10


def free_practice_task() -> TaskSpec:
    """Free practice as a task: the hook scene, no fixtures, no phases, a 10 min timeout.

    The mapping is the teleop loop's default (operator behind the arm, scale 5, the stylus' rest
    point on a tool tip clear of the structures).
    """
    return TaskSpec(
        path=FREE_PRACTICE_SCENE,
        name="free_practice",
        title="Free practice",
        description="Drag the gizmo (your hand) to move the tool; press Reset to start over.",
        scene=FREE_PRACTICE_SCENE,
        scene_name="liveline/scene_hook.xml",
        tool=Tool.HOOK,
        timeout=FREE_PRACTICE_TIMEOUT,
        mapping=MappingSpec(scale=5.0, rotation=OPERATOR_BEHIND_ARM, offset=(2.2, 0.0, 1.35)),
    )


class SessionStatus:
    """Where a session is (string constants, compared by value)."""

    IDLE = "idle"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    FAILED = "failed"
    FINISHED = frozenset({COMPLETED, FAILED})


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "session"


class TrainingSession:
    """A live training session (module docstring).

    Args:
        task: The task, or ``None`` for free practice (:func:`free_practice_task`).
        log_dir: Directory of the session logs (created at the first start).
        record: Write a session log.
    """

    def __init__(
        self, task: TaskSpec | None = None, *, log_dir: str | Path = "sessions", record: bool = True
    ) -> None:
        self.task = task if task is not None else free_practice_task()
        self.free_practice = task is None
        self.log_dir = Path(log_dir)
        self.record = record
        self.status = SessionStatus.IDLE
        self.reason = ""
        """Why the session paused or ended."""
        self.result: TaskResult | None = None
        """The runner's result once the session ended."""
        self.log_path: Path | None = None
        self.broken = False
        """The simulation failed (see :meth:`abort`); it is no longer stepped."""
        self._runner(None)

    def _runner(self, log_path: Path | None) -> None:
        """(Re)build the runner (a fresh model, loop and state), logging to ``log_path``."""
        meta = {"source": "hapto-sim serve", "free_practice": self.free_practice}
        self.runner = TaskSession(self.task, log_path=log_path, meta=meta)
        self.model: mujoco.MjModel = self.runner.model
        self.loop = self.runner.loop
        self.data: mujoco.MjData = self.runner.data
        self.config = self.loop.config
        self.tip_site_id = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_SITE, self.loop.tool_tip_site
        )
        """MuJoCo id of the tool-tip site."""
        self._hydraulic_ids = np.asarray(self.loop.hydraulics.actuator_ids, dtype=int)
        self.score = ScoreCard(self.task.timeout)
        self.steps = 0
        self.last: StepRecord | None = None
        self._contacts: set[tuple[int, int]] = set()
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "base_joint")
        self._arm_root = int(self.model.body_rootid[int(self.model.jnt_bodyid[max(jid, 0)])])
        self._wall_start = time.perf_counter()

    # ------------------------------------------------------------------------ properties
    @property
    def title(self) -> str:
        """The task's title."""
        return self.task.title or self.task.name

    @property
    def timeout(self) -> float:
        """The task's timeout [s]."""
        return float(self.task.timeout)

    @property
    def elapsed(self) -> float:
        """Session time [s] (simulated; stops while paused)."""
        return float(self.runner.time) if self.status != SessionStatus.IDLE else 0.0

    @property
    def finished(self) -> bool:
        """Completed or failed."""
        return self.status in SessionStatus.FINISHED

    @property
    def writer(self) -> Any:
        """The open session-log writer, or None."""
        return self.runner.log

    @property
    def fixtures(self) -> dict[str, Fixture]:
        """The task's fixtures built so far (captured ones appear when captured), slave
        coordinates, by name."""
        return self.runner.built_fixtures

    @property
    def has_phases(self) -> bool:
        return bool(self.task.phases)

    @property
    def phase_name(self) -> str:
        """Name of the phase in progress ("" without phases or after the last one)."""
        if not self.has_phases or self.runner.finished_phases:
            return ""
        return self.runner.phase

    @property
    def phase_index(self) -> int:
        return int(self.runner.phase_index)

    @property
    def active_fixtures(self) -> tuple[str, ...]:
        """Names of the fixtures the loop renders now."""
        name = self.phase_name
        if not name:
            return ()
        return tuple(n for n in self.task.phase(name).fixtures if n in self.fixtures)

    @property
    def instructions(self) -> str:
        """What the operator should do now."""
        name = self.phase_name
        if name and self.task.phase(name).instructions:
            return " ".join(self.task.phase(name).instructions.split())
        return " ".join(self.task.description.split()) or "Drag the gizmo to move the tool."

    # ------------------------------------------------------------------------ control
    def start(self) -> None:
        """Start (idle) or resume (paused) the session; nothing otherwise."""
        if self.status == SessionStatus.IDLE:
            path = None
            if self.record:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S_%f")
                path = self.log_dir / f"{stamp}_{_slug(self.task.name)}.hslog"
            self.runner.close()
            self._runner(path)
            self.log_path = path
            self._event("start", {"task": self.task.name})
        elif self.status == SessionStatus.PAUSED:
            self._event("resume", None)
        else:
            return
        self.status = SessionStatus.RUNNING
        self.reason = ""

    def pause(self, reason: str = "paused by the operator") -> None:
        """Pause a running session: valves closed, the simulation frozen, the log flushed."""
        self.close_valves()
        if self.status != SessionStatus.RUNNING:
            return
        self.status = SessionStatus.PAUSED
        self.reason = reason
        self._event("pause", {"reason": reason})
        if self.writer is not None:
            self.writer.flush()

    def next_phase(self) -> None:
        """End the phase in progress (the operator's decision); finish after the last."""
        if self.status != SessionStatus.RUNNING:
            return
        if not self.has_phases:  # free practice: "next" ends the session
            self._finish(timed_out=False)
            return
        self.runner.next_phase(self.runner.time)
        self._check_end()

    def finish(self) -> None:
        """End a running or paused session now (free practice: "Finish")."""
        if self.status in (SessionStatus.RUNNING, SessionStatus.PAUSED):
            self._finish(timed_out=False)

    def abort(self, reason: str) -> None:
        """End the session on an error (e.g. a diverged simulation): valves closed, the log
        closed with the reason, the physics no longer stepped."""
        self.broken = True
        self.close_valves()
        self.status = SessionStatus.FAILED
        self.reason = reason
        if self.writer is not None:
            self.runner.abort(reason)

    def close(self, reason: str = "closed") -> None:
        """End the session (an open log is closed as aborted) and free the model's callbacks."""
        self.close_valves()
        if self.writer is not None:
            self.runner.abort(reason)
        self.runner.close()

    # ------------------------------------------------------------------------ stepping
    def step(self, hand: ArrayLike, button: bool = False, clutch: bool = False) -> bool:
        """One control period; True if the teleop loop stepped (module docstring)."""
        if self.status == SessionStatus.PAUSED or self.broken:
            self.close_valves()
            return False
        if self.status != SessionStatus.RUNNING:
            self.hold_step()
            return False
        rec = self.runner.step(np.asarray(hand, dtype=float), button=button, engaged=not clutch)
        self.last = rec
        self.steps += 1
        self.score.add_time(self.config.control_period)
        self.score.add_force(math.sqrt(float(rec.force @ rec.force)))
        if self.steps % SAMPLE_EVERY == 0:
            self._sample(rec)
        self._check_end()
        return True

    def hold_step(self) -> None:
        """Hold the arm for one control period: every valve closed, the physics stepped."""
        self.close_valves()
        self.loop.hydraulics.step(self.data, self.loop.physics_steps)

    def close_valves(self) -> None:
        """``ctrl = 0`` on every hydraulic actuator."""
        self.data.ctrl[self._hydraulic_ids] = 0.0

    def _sample(self, rec: StepRecord) -> None:
        """Score samples: deviation, clearance and contacts (every :data:`SAMPLE_EVERY`)."""
        active = list(self.loop.fixtures)
        devs = [f.evaluate(rec.tip).distance for f in active if isinstance(f, GuidanceFixture)]
        if devs:
            self.score.add_deviation(min(devs))
        else:
            self.score.add_deviation(math.sqrt(float(rec.tip_error @ rec.tip_error)))
        for f in active:
            if isinstance(f, ForbiddenRegionFixture):
                self.score.add_clearance(float(f.region.signed_distance(rec.tip)))
        self._count_contacts()

    def _count_contacts(self) -> None:
        """Count contacts of the arm with anything but a plane, when they begin."""
        m, d = self.model, self.data
        root = m.body_rootid
        now: set[tuple[int, int]] = set()
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            a1 = root[m.geom_bodyid[g1]] == self._arm_root
            a2 = root[m.geom_bodyid[g2]] == self._arm_root
            if a1 == a2:
                continue
            if m.geom_type[g2 if a1 else g1] == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            now.add((min(g1, g2), max(g1, g2)))
        for _ in now - self._contacts:
            self.score.add_collision()
        self._contacts = now

    def _check_end(self) -> None:
        if self.status != SessionStatus.RUNNING:
            return
        if self.runner.failed is not None:
            self._finish(timed_out=False)
        elif self.runner.time >= self.timeout:
            self._finish(timed_out=True)
        elif self.has_phases and self.runner.finished_phases:
            self._finish(timed_out=False)

    def _finish(self, *, timed_out: bool) -> None:
        self.close_valves()
        self._event("score", self.score.as_dict())
        result = self.runner.finish(
            timed_out=timed_out, wall_time=time.perf_counter() - self._wall_start
        )
        self.result = result
        if self.free_practice and not timed_out and result.failure_reason is None:
            self.status = SessionStatus.COMPLETED
        else:
            self.status = SessionStatus.COMPLETED if result.completed else SessionStatus.FAILED
        self.reason = result.failure_reason or "all phases done"

    def _event(self, kind: str, data: Any) -> None:
        if self.writer is not None:
            self.writer.event(float(self.runner.time), kind, data)

    # ------------------------------------------------------------------------ report
    def status_markdown(self) -> str:
        """Status, phase and timer as markdown."""
        head = f"**Status:** {self.status}"
        if self.reason and self.status != SessionStatus.RUNNING:
            head += f" ({self.reason})"
        lines = [head]
        if self.has_phases:
            n = len(self.task.phases)
            name = self.phase_name or "done"
            lines.append(f"**Phase {min(self.phase_index + 1, n)}/{n}:** {name}")
        lines.append(f"**Time:** {self.elapsed:.1f} s / {self.timeout:.0f} s")
        return "  \n".join(lines)

    def report_markdown(self) -> str:
        """The report of a finished session (markdown)."""
        r = self.result
        lines = [
            f"### Report: {self.title}",
            f"**Result:** {self.status} — {self.reason}",
            f"**Session time:** {self.elapsed:.1f} s",
            "",
            self.score.markdown(),
        ]
        if r is not None:

            def mm(v: float | None) -> str:
                return "–" if v is None else f"{1e3 * v:.1f} mm"

            lines += [
                "",
                "| measure | value |",
                "|---|---|",
                f"| max tool-tip deviation from the path | {mm(r.max_path_deviation)} |",
                f"| max stylus deviation (master) | {mm(r.max_master_deviation)} |",
                f"| max haptic force | {r.max_haptic_force:.2f} N |",
                f"| collision steps | {r.collisions} |",
                f"| min clearance | {mm(r.min_clearance)} |",
                f"| valve saturation | {100 * r.valve_saturation_fraction:.1f} % of steps |",
            ]
            for name, t in r.phase_times.items():
                lines.append(f"| phase {name} | {t:.1f} s |")
            if r.predicates:
                lines += ["", "| predicate | role | holds | detail |", "|---|---|---|---|"]
                for p in r.predicates:
                    lines.append(f"| {p['name']} | {p['role']} | {p['holds']} | {p['detail']} |")
        if self.log_path is not None:
            lines += ["", f"Log: `{self.log_path}`"]
        return "\n".join(lines)
