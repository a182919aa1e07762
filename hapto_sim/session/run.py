"""One run of one (non-composite) task in its scene, one control period at a time.

:class:`TaskRun` is what a :class:`~hapto_sim.session.engine.Session` steps while it is running
(a composite task is a sequence of runs, one per step, each in its own scene). Per control
period, :meth:`TaskRun.step`

1. advances the phase (a phase duration or a success predicate; the input source's phase tags
   and "next phase" commands arrive through :meth:`advance_to` / :meth:`next_phase`);
2. captures stylus-button presses as fixture points during capture phases, and builds the
   captured fixtures when their phase ends (too few points is a failure of the run, with that
   reason);
3. steps :class:`~hapto_sim.teleop.TeleopLoop` with the phase's fixtures (none with
   ``fixtures=False``; the paths are still measured against);
4. updates the measures (the slave tool tip's deviation from the active guidance path, the
   stylus' deviation from the same path mapped into master space, the haptic force, collisions,
   clearance, the valve saturation) and the predicates; a failure predicate that fires or the
   task's timeout ends the run as failed, with the real reason;
5. records the step in the session log (:class:`~hapto_sim.logs.layout.SessionRecorder`: the
   inputs every step, the observations at their rate, a key frame of the full state between two
   steps every second).

:meth:`step_block` runs a block of up to :attr:`TaskRun.block_periods` periods at once (the
session engine's block step, ``docs/session.md``): the teleoperation loop in one compiled call,
the phase machine, the state predicates and the failure poll once per block (100 Hz with the
default :data:`BLOCK_PERIODS`), the measures that must see every period from the block's record
rows, the log's rows in one batch. A block ends before an input changes, after a phase's
duration runs out or the time-out falls, and a button press runs alone, so those act at their
exact period; a phase ended by a success predicate ends up to one block later than period by
period. The log's header records the block size and a replay steps in the same blocks.

:meth:`hold` is the step of a run that is not running (idle or finished): every valve closed,
the physics stepped, the arm resting on its oil columns. The run keeps nothing per step in
memory: the measures are running maxima and sums, the records go to the log file.

:meth:`engine_state` and :meth:`restore_engine_state` carry the run's own state (phase machine,
measures, predicates, the teleoperation loop's controllers, device and noise generator) through a
key frame, so a run restored from one continues bit for bit (``hapto-sim replay --from``).
"""

from __future__ import annotations

import ctypes
import math
from bisect import bisect_right
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from hapto_sim.exceptions import HaptoSimError, InvalidInput
from hapto_sim.hydraulics import callbacks, compile_model
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.island_sleep import enabled as island_sleep_enabled
from hapto_sim.kinematics.arm_model import ARM_JOINTS
from hapto_sim.logs import engine_state as _engine_state
from hapto_sim.logs.layout import (
    KEYFRAME_INTERVAL,
    OBS_RATE,
    SessionRecorder,
    model_attachments,
    observation_matrix,
    observations,
)
from hapto_sim.session.result import TaskResult, finite_or_none
from hapto_sim.session.variation import Variation
from hapto_sim.tasks.predicates import (
    BlockJudge,
    ForbiddenEntry,
    JudgeKernels,
    Predicate,
    PredicateResult,
    Timeout,
    ValveSaturation,
    judge_kernels,
    make_predicates,
)
from hapto_sim.tasks.spec import (
    ClearanceSpec,
    CollisionSpec,
    FixtureType,
    PhaseEnd,
    Role,
    TaskSpec,
    TimeoutSpec,
)
from hapto_sim.teleop import StepRecord, TeleopConfig, TeleopLoop
from hapto_sim.teleop.fast_step import RECORD_WIDTH, record_measures, record_slice
from hapto_sim.teleop.force_feedback import BilateralArmParams
from hapto_sim.teleop.link import LinkParams
from hapto_sim.teleop.loop import ARM_HYDRAULICS_TOML, _record_from_row, _row_from_record
from hapto_sim.virtual_fixtures import Fixture, GuidanceFixture

#: Path deviations count from this long after a phase with a guidance fixture starts [s]: the
#: fixture first pulls the stylus onto its path, and that transient is the end of the approach.
DEVIATION_SETTLE = 0.5

#: Control steps between checks for a failure (which ends the run).
FAILURE_POLL_STEPS = 10

#: Control periods of a block of the engine's block step (:meth:`TaskRun.step_block`, the
#: default of ``hapto-sim check`` and ``serve``): the phase machine, the state predicates and
#: the failure poll run once per block, i.e. at 100 Hz (module docstring).
BLOCK_PERIODS = 10

#: Control periods a headless driver runs in one :meth:`TaskRun.step_block` call at most (a
#: *batch* of blocks, aligned to multiples of it): the blocks' phase machine, predicates and
#: failure poll still run once per block; the accumulating measures and the log's rows are
#: taken once per batch. Divides the log's key-frame period (key frames fall at batch ends).
BATCH_PERIODS = 100

#: Version of the task-session metadata (``session_format``): 2 has ``clutch_pressed``
#: (1: pressed); version 1 (no key) had ``clutch`` meaning *engaged*.
SESSION_FORMAT = 2

_ZERO1 = np.zeros(1)
_ZERO3 = np.zeros(3)

#: Record-row columns that :meth:`TaskRun.step_block` reads.
_TIME, _MASTER, _FORCE, _TIP = (record_slice(n) for n in ("time", "master", "force", "tip"))
_VALVE, _VALVE_SATURATED = record_slice("valve"), record_slice("valve_saturated")

FloatArray = NDArray[np.float64]

#: Attributes of a :class:`TaskRun` that are configuration or output, not state (left out of
#: :meth:`TaskRun.engine_state`: a fresh run for the same task already has them).
_NOT_STATE = frozenset({"task", "variation", "log", "log_path", "resolve_site", "_guidance_cache",
                        "_guidance_key", "_rows", "_obs_at", "_obs_pressures", "_obs_objects",
                        "_plans", "_snapshot_cache",
                        "period_hook", "block_hook"})  # fmt: skip


#: Deeper parts that are not state: the compiled step holds the fresh run's C addresses (it
#: reloads the loop's state from Python when it next runs; :meth:`TaskRun.restore_engine_state`).
_NOT_STATE_PATHS = frozenset({"root.loop._fast"})


#: Attributes of the predicates that are configuration, fixed at construction (their spec, the
#: ids, masks and geom pairs resolved from it): left out of a key frame's engine state, which
#: they would otherwise fill by half (a fresh run for the same task already has them).
_PREDICATE_CONFIG = frozenset(
    {"spec", "model", "pairs", "_first", "_second", "_reach", "_unbounded", "in_a", "in_b",
     "_a", "_b", "ids", "names", "_boxes", "_anchors", "_reach2", "_geoms", "_ends",
     "_gate", "_bounds", "_ends_a", "_ends_b", "_rbound", "_unbounded_list"}
)  # fmt: skip


def _not_state(path: str) -> bool:
    if path.startswith("root.predicates["):
        return path.rpartition(".")[2] in _PREDICATE_CONFIG
    return (path.startswith("root.") and path[5:] in _NOT_STATE) or path in _NOT_STATE_PATHS


@dataclass
class _Plan:
    """The predicates of a phase and when :meth:`TaskRun.step_block` updates them."""

    phase: str | None
    regions: dict[str, Any]
    each_block: list[Predicate]
    each_batch: list[Predicate]
    saturation: list[ValveSaturation]
    flushed: list[ForbiddenEntry]
    """Measured once per batch (their ``flush``)."""
    tips: list[ForbiddenEntry]
    """Those of :attr:`flushed` that judge the record rows' tool tips, every block (the
    others are in :attr:`each_block`)."""
    duration: float | None
    """The phase's duration when a duration ends it [s] (None: something else does)."""
    ends_it: list[Predicate]
    """The success predicates that end the phase when one holds (empty: none does)."""
    kernels: JudgeKernels | None = None
    """The compiled per-block arithmetic (None: not built; the numpy paths run)."""
    rows_at: int = 0
    """The address of the record rows (``TaskRun._rows``)."""
    box: Any = None
    box_at: int = 0
    """The tips' box of a block (a ctypes array of 9) and its address."""
    saturation_room: int = 0
    """Periods the valve-saturation predicates may leave unseen (:meth:`TaskRun._judge_block`)
    that provably keep each within its bound (:func:`_saturation_room`)."""
    last: tuple[float, dict[str, Any]] | None = None
    """(time, extra) of the batch's last block."""
    judge: BlockJudge | None = None
    """The compiled block judge of :attr:`each_block` and :attr:`tips` (None: each
    predicate's own ``_observe``, the reference; :meth:`TaskRun._judge_block`)."""
    poll: list[Predicate] | None = None
    """The failure predicates whose verdict may change in any block (in the poll's order):
    those :attr:`judge` leaves to their own ``_observe`` and its state predicates."""
    extra: dict[str, Any] | None = None
    """The extra of a block that no predicate reads beyond its phase (:attr:`last`'s when
    :attr:`judge` takes every per-block predicate)."""


@dataclass(frozen=True)
class CaptureProgress:
    """Point capture in the phase in progress (:meth:`TaskRun.capture_progress`)."""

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


def _saturation_room(saturation: list[ValveSaturation]) -> int:
    """How many more periods, saturated or not, keep each of ``saturation`` within its bound
    (``saturated + n <= max_fraction * (samples + n)``, with 2 periods to spare for rounding;
    −1: maybe none)."""
    room = 1 << 62
    for p in saturation:
        f = p.max_fraction
        if not 0.0 <= f < 1.0 - 1e-6:  # near 1 the margin would not cover the rounding
            return -1
        room = min(room, math.floor((f * p.samples - p.saturated) / (1.0 - f)) - 2)
    return max(room, -1)


def _nearest(guidance: list[GuidanceFixture], points: FloatArray) -> float:
    """The largest over ``points`` (n, 3) of the distance to the nearest of ``guidance``."""
    if len(guidance) == 1:
        return float(np.maximum.reduce(guidance[0].distances(points)))
    return float(np.min([g.distances(points) for g in guidance], axis=0).max())


class TaskRun:
    """One run of a non-composite task (module docstring).

    Args:
        task: The task.
        fixtures: Render the virtual fixtures (False: the same run without haptic guidance or
            admittance; the paths are still measured against).
        seed: Seed of the run (default: the task's).
        log_path: Where to write the session log (None: no log).
        initial_objects: Joint name → position for the live-line hardware at the start
            (overrides the task's ``[initial]``; carries the state between composite steps).
        meta: Extra metadata for the log header.
        variation: Uncertain parameters and operator model of the run (a sweep's).
        link: The master–slave link (:mod:`hapto_sim.teleop.link`): the slave command crosses
            it, the fixtures stay in master space (None: no link).
        compiled_step: Let the loop run its periods in the compiled whole step where it
            applies (``TeleopConfig.compiled_step``; bitwise the same results). False: the
            Python step.
        bilateral: Run in the arm's bilateral mode with these settings (None: unilateral).
        block_periods: Periods per block of :meth:`step_block` (1: the run steps period by
            period, :meth:`step`, the reference engine; the bilateral mode always does, its
            scripted hold needs each period's stylus). Recorded in the log's header, which a
            replay follows.
        island_sleep: Let the scene's resting trees sleep as its MJCF asks
            (:mod:`hapto_sim.island_sleep`); False: every tree stays awake, as in the work
            scenes before they slept (a replay of a log from then). Recorded in the log's
            header as ``island_sleep`` (whether the run's model let trees sleep).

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
        variation: Variation | None = None,
        link: LinkParams | None = None,
        compiled_step: bool = True,
        bilateral: BilateralArmParams | None = None,
        block_periods: int = 1,
        island_sleep: bool = True,
    ) -> None:
        if task.is_composite:
            raise InvalidInput(f"{task.path}: a composite task runs as a Session")
        self.task = task
        self.fixtures_enabled = fixtures
        self.seed = task.seed if seed is None else int(seed)
        self.variation = variation
        self.model = model = (
            compile_model(task.scene) if variation is None else variation.compile(task.scene)
        )
        if not island_sleep:
            model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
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

        self.resolve_site = site
        mapping = task.mapping.build(site)
        config = TeleopConfig(
            control_period=1.0 / task.control_rate,
            mapping_scale=mapping.scale,
            mapping_rotation=tuple(tuple(r) for r in np.asarray(mapping.rotation).tolist()),
            start_tip=tuple(mapping.to_slave(np.zeros(3)).tolist()),
            seed=self.seed,
            link=link,
            compiled_step=compiled_step,
        )
        hydraulics = load_actuator_params(ARM_HYDRAULICS_TOML)
        if variation is not None:
            hydraulics = variation.actuator_params(hydraulics)
        self.loop = TeleopLoop(model, None, config=config, hydraulics=hydraulics)
        self.data = self.loop.data
        self.bilateral = bilateral
        """The bilateral mode's settings (None: unilateral)."""
        if bilateral is not None:
            self.loop.enable_bilateral(bilateral)
        self.block_periods = self._block_size(block_periods)
        """Periods per block of :meth:`step_block` (1: period by period, :meth:`step`)."""
        self._n_phases = len(task.phases)
        self._timestep = float(model.opt.timestep)
        self._snapshot_cache = _engine_state.SnapshotCache()
        self._plans: dict[tuple[int, int], _Plan] = {}
        rate = float(task.control_rate)
        self._obs_every = max(1, round(rate / OBS_RATE))
        self.batch_periods = math.gcd(BATCH_PERIODS, max(1, round(rate * KEYFRAME_INTERVAL)))
        """Periods per batch of :meth:`step_block` at most (key frames fall at batch ends)."""
        if self.batch_periods % self.block_periods:
            self.batch_periods = self.block_periods
        self._rows = np.zeros((self.batch_periods, RECORD_WIDTH))
        most = self.batch_periods // self._obs_every + 1  # observations in a batch
        self._obs_at = np.zeros(most, dtype=np.intp)
        # The state after each observation period of a batch, as step_block copies it: all of
        # MuJoCo's act and qpos (one copy each a block), from which it takes the chamber
        # pressures and the hardware's joints once a batch (the objects: zeros without any).
        self._obs_pressures = np.zeros((most, self.data.act.shape[0]))
        self._obs_objects = np.zeros(
            (most, self.data.qpos.shape[0] if self._object_qadr.size else 1)
        )
        self.period_hook: Callable[[int, float, dict[str, Any]], None] | None = None
        """Called after every period of a block with (step, start time, what the log records
        of it), the state after that period in :attr:`data`: the block then runs period by
        period (the same results; a replay's per-step sink)."""
        self.block_hook: Callable[[], None] | None = None
        """Called after every block of :meth:`step_block` but a call's last (``serve``'s UI
        frames inside a call), :attr:`last` then the block's last record; it only reads."""
        ha = self.loop.hydraulics
        self._hydraulic_ids = np.asarray(ha.actuator_ids, dtype=int)
        self._pressure_idx = np.array([a + k for a in ha.act_adrs for k in (1, 2)], dtype=int)
        self.tip_site_id = mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_SITE, self.loop.tool_tip_site
        )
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
        self._phase_fixtures = {p.name: tuple(p.fixtures) for p in task.phases}
        self.predicates = make_predicates(task, model)
        self._forbidden = [f.name for f in task.fixtures if f.type is FixtureType.FORBIDDEN]
        specs = task.predicates
        self._failure_predicates = [
            p
            for p, s in zip(self.predicates, specs, strict=True)
            if s.role is Role.FAILURE and not isinstance(s, TimeoutSpec)
        ]
        self._collisions = [
            p for p, s in zip(self.predicates, specs, strict=True) if isinstance(s, CollisionSpec)
        ]
        self._clearances = [
            p for p, s in zip(self.predicates, specs, strict=True) if isinstance(s, ClearanceSpec)
        ]
        # Phase state.
        self.phase_index = 0
        self.phase_started = 0.0
        self.phase_times: dict[str, float] = {p.name: 0.0 for p in task.phases}
        self._apply_phase()
        # Measures.
        self.max_path_deviation: float | None = None
        self.max_master_deviation: float | None = None
        self.max_force = 0.0
        self.force_sum = 0.0
        self.saturated_steps = 0
        self.max_felt_force = 0.0
        self.steps = 0
        self.failure: str | None = None
        """The reason the run failed (None while it has not)."""
        self.events: list[dict[str, object]] = []
        self._guidance_key: tuple[int, int, int] | None = None
        self._guidance_cache: tuple[list[GuidanceFixture], list[GuidanceFixture]] = ([], [])
        self.last: StepRecord | None = None
        """The record of the last running step."""
        # Log.
        self.log: SessionRecorder | None = None
        """The session log's recorder (a replay puts a verifier with the same methods here)."""
        self.log_path: Path | None = None
        if log_path is not None:
            self.open_log(log_path, meta or {})

    # ------------------------------------------------------------------------ set-up helpers
    def _block_size(self, wanted: int) -> int:
        """The block size to use: 1 in the bilateral mode, else ``wanted`` reduced to a divisor
        of the log's observation and key-frame periods (they then fall at block ends)."""
        if isinstance(wanted, bool) or not isinstance(wanted, int) or wanted < 1:
            raise InvalidInput(f"block_periods must be an integer >= 1, got {wanted!r}")
        if self.bilateral is not None:
            return 1
        rate = float(self.task.control_rate)
        obs = max(1, round(rate / OBS_RATE))
        key = max(1, round(rate * KEYFRAME_INTERVAL))
        return math.gcd(wanted, obs, key)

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
        phase = self.phase
        if phase is None:
            return CaptureProgress((), 0, (), ())
        mine = [f for f in self.task.fixtures if f.capture and f.capture_phase == phase]
        return CaptureProgress(
            tuple(tuple(float(v) for v in p) for p in self._phase_captures),
            sum(f.n_points or 0 for f in mine),
            tuple(f.name for f in mine),
            tuple(f.name for f in mine if f.name in self._built),
            self.capture_error,
        )

    def open_log(self, path: str | Path, meta: Mapping[str, object]) -> None:
        """Start the session log at ``path`` (before the first step): the run's metadata, the
        task file, the flattened scene and the actuator parameters attached."""
        self.log_path = Path(path)
        m = self.model
        header = {
            "session_format": SESSION_FORMAT,
            "task": self.task.name,
            "task_file": str(self.task.path),
            "seed": self.seed,
            "scene": self.task.scene_name,
            "tool": str(self.task.tool),
            "timestep": float(m.opt.timestep),
            "fixtures": self.fixtures_enabled,
            "phases": [p.name for p in self.task.phases],
            "initial_objects": self.initial_objects,
            "state_layout": {"qpos": m.nq, "qvel": m.nv, "act": m.na},
            "bilateral": None if self.bilateral is None else asdict(self.bilateral),
            "block_periods": self.block_periods,
            "island_sleep": island_sleep_enabled(m),
            **dict(meta),
        }
        self.log = SessionRecorder(
            self.log_path,
            model=m,
            data=self.data,
            control_rate=float(self.task.control_rate),
            object_joints=self.object_joints,
            meta=header,
            attachments=model_attachments(self.task.path, self.task.scene, ARM_HYDRAULICS_TOML),
        )

    def _observations(self) -> dict[str, dict[str, Any]]:
        """The observation topics of the last step (the recorder asks when they are due)."""
        d = self.data
        rec = self.last
        assert rec is not None
        return observations(
            rec,
            master_velocity=self.loop.device.velocity,
            pressures=d.act[self._pressure_idx],
            objects=d.qpos[self._object_qadr] if self._object_qadr.size else _ZERO1,
            felt_force=self.force_split(rec)[1],
        )

    def engine_state(self) -> dict[str, Any]:
        """The run's state beyond MuJoCo's, as strict-JSON-ready data (a key frame's
        ``engine``; :mod:`hapto_sim.logs.engine_state`)."""
        return _engine_state.snapshot(self, skip=_not_state, cache=self._snapshot_cache)

    def restore_engine_state(self, state: Mapping[str, Any]) -> None:
        """Write an :meth:`engine_state` back into this run, freshly built for the same task,
        seed and variation (then restore MuJoCo's state from the same key frame).

        Raises:
            InvalidInput: the state does not fit this run.
        """
        _engine_state.restore(self, dict(state), skip=_not_state)
        # Restoring writes into the objects in place, frozen parameters too: the encodings
        # cached from before would be stale.
        self._snapshot_cache = _engine_state.SnapshotCache()
        self._guidance_key = None
        fast = getattr(self.loop, "_fast", None)
        if fast is not None:  # the compiled step reloads the restored state, fixtures, gains
            fast.invalidate()

    # ------------------------------------------------------------------------ events
    def event(self, kind: str, data: Any = None) -> None:
        """Record an event at the current time (the result's list and the log)."""
        t = self.time
        self.events.append({"t": t, "kind": kind, "data": data})
        if self.log is not None:
            self.log.event(t, kind, data)

    # ------------------------------------------------------------------------ phases
    @property
    def phase(self) -> str | None:
        """The phase in progress (None after the last one, or without phases)."""
        return None if self.finished_phases else self.task.phases[self.phase_index].name

    @property
    def finished_phases(self) -> bool:
        return self.phase_index >= len(self.task.phases)

    @property
    def active_fixture_names(self) -> tuple[str, ...]:
        """Names of the fixtures of the phase in progress that are built."""
        name = self.phase
        if name is None:
            return ()
        return tuple(n for n in self._phase_fixtures.get(name, ()) if n in self._built)

    def _apply_phase(self) -> None:
        if not self.fixtures_enabled or self.finished_phases:
            self.loop.set_fixtures(None)
            return
        self.loop.set_fixtures([self._built[n] for n in self.active_fixture_names])

    def _end_phase(self) -> None:
        t = self.time
        name = self.phase
        assert name is not None
        self.phase_times[name] = t - self.phase_started
        self._build_captured(final=True)
        if self.failure is not None:
            return
        self._captures = []  # presses belong to their phase
        self._phase_captures = []
        self.phase_index += 1
        self.phase_started = t
        self._apply_phase()
        self.event("phase", {"phase": self.phase})

    def _build_captured(self, *, final: bool) -> None:
        """Build the phase's captured fixtures that have their points (in file order), so a
        fixture appears once it is defined; at the phase's end (``final``) too few points, or
        points that define no fixture, fail the run with that reason."""
        name = self.phase
        for f in self.task.fixtures:
            if not (f.capture and f.capture_phase == name) or f.name in self._built:
                continue
            n = f.n_points or 0
            if len(self._captures) < n:
                if final:
                    self.fail(
                        f"capture: fixture {f.name!r} needs {n} captured point(s) in phase "
                        f"{name!r}, got {len(self._captures)}"
                    )
                return
            points, self._captures = self._captures[:n], self._captures[n:]
            try:
                self._built[f.name] = f.build(
                    points, resolve_site=self.resolve_site, model=self.model, data=self.data
                )
            except HaptoSimError as exc:  # e.g. two presses at one point: capture again
                if final:
                    self.fail(f"capture: fixture {f.name!r}: {exc}")
                    return
                self._phase_captures = list(self._captures)
                self.capture_error = f"{f.name}: {exc}; capture its points again"
                return
            self.capture_error = None
            self._apply_phase()

    def advance_to(self, tag: str | None) -> None:
        """Move forward to the phase named ``tag`` (an input source's phase tag)."""
        names = [p.name for p in self.task.phases]
        if tag is None or tag not in names:
            return
        target = names.index(tag)
        while self.phase_index < target and self.failure is None:
            self._end_phase()

    def advance_to_index(self, index: int) -> None:
        """Move forward until ``index`` phases have ended (a replayed log's phase channel)."""
        while self.phase_index < index and not self.finished_phases and self.failure is None:
            self._end_phase()

    def next_phase(self) -> None:
        """End the phase in progress (the operator's "next phase")."""
        if not self.finished_phases:
            self._end_phase()

    def _block_length(self, buttons: FloatArray, clutch: FloatArray, phase: np.ndarray) -> int:
        """How many of a block's periods (inputs ``buttons``, ``clutch``, ``phase``) run as one
        block from here: to the next multiple of :attr:`block_periods`, ended before an input
        changes (button, clutch, a phase it moves forward to), after the period in which a
        phase's duration runs out or the time-out falls, and a single period for a button
        press (its point is captured before the next period, as period by period)."""
        n = min(buttons.shape[0], self.block_periods - self.steps % self.block_periods)
        b, c, p = buttons[:n].tolist(), clutch[:n].tolist(), phase[:n].tolist()
        if b[0] != 0.0 and not self.loop.device.button:
            return 1
        here = self.phase_index
        for j in range(1, n):
            if b[j] != b[0] or c[j] != c[0] or p[j] > here:
                n = j
                break
        return self._timed_cut(n, self._phase_duration())

    def _phase_duration(self) -> float | None:
        """The phase in progress's duration when a duration ends it [s] (None: something
        else does, or every phase is done)."""
        if self.finished_phases:
            return None
        spec = self.task.phases[self.phase_index]
        return float(spec.duration or 0.0) if spec.until is PhaseEnd.DURATION else None

    def _timed_cut(self, n: int, duration: float | None) -> int:
        """``n`` periods from here, or fewer: up to the one in which the phase's ``duration``
        [s] (None: no duration ends it) runs out or the time-out falls."""
        # Predict the start time of each period as MuJoCo accumulates it (mj_step adds the
        # timestep), so that a phase's duration and the time-out end a block exactly where
        # the period-by-period engine acts on them.
        timeout = self.task.timeout - 1e-9
        h, steps = self._timestep, self.loop.physics_steps
        t = float(self.data.time)
        end = t + n * steps * h + 1e-6  # beyond the accumulated times (rounding ≪ 1 µs)
        if end < timeout and (duration is None or end - self.phase_started < duration):
            return n
        for j in range(1, n + 1):
            for _ in range(steps):
                t += h
            if t >= timeout or (duration is not None and t - self.phase_started >= duration):
                return j
        return n

    def _batch_cuts(self, b: list[float], c: list[float], p: list[int], room: int) -> list[int]:
        """Where a batch's inputs (buttons ``b``, clutch ``c``, phases asked for ``p``, its
        ``room`` periods) cut its blocks: the periods j in [1, room) whose button or clutch
        differs from period j − 1's or that ask for a later phase, ascending, then ``room``
        (:meth:`_next_block`; a block from period i ends before the first cut after i, as
        :meth:`_block_length` ends it before the first input that differs from period i's)."""
        here = self.phase_index
        if b.count(b[0]) == room and c.count(c[0]) == room and max(p) <= here:
            return [room]  # the common case: nothing changes
        cuts = [j for j in range(1, room) if b[j] != b[j - 1] or c[j] != c[j - 1] or p[j] > here]
        cuts.append(room)
        return cuts

    def _next_block(self, j: int, room: int, b: list[float], cuts: list[int], plan: _Plan) -> int:
        """:meth:`_block_length` of the block from period ``j`` of a batch of ``room`` periods,
        from the batch's buttons ``b`` and :meth:`_batch_cuts`."""
        n = min(room - j, self.block_periods - self.steps % self.block_periods)
        # a press: the button is up after period j - 1 (its input; the loop's device state
        # may be held back in the compiled step within a batch: step_block)
        if b[j] != 0.0 and (b[j - 1] == 0.0 if j else not self.loop.device.button):
            return 1
        n = min(n, cuts[bisect_right(cuts, j)] - j)
        return self._timed_cut(n, plan.duration)

    def _phase_due(self, plan: _Plan) -> bool:
        """Whether the phase in progress ends now (``plan``: its plan): its duration has run
        out, or a success predicate that ends it holds (:meth:`_auto_phase` ends it then)."""
        if plan.duration is not None:  # (data.time: the loop's time, without two properties)
            return self.data.time - self.phase_started >= plan.duration
        for p in plan.ends_it:  # (a loop: no generator to build once per block)
            if p.holding():
                return True
        return False

    def _auto_phase(self) -> None:
        """End the phase in progress if its duration has run out or the predicate that ends it
        holds (:meth:`_phase_due` on its plan)."""
        if not self.finished_phases and self._phase_due(self._plan()):
            self._end_phase()

    # ------------------------------------------------------------------------ stepping
    def _guidance(self) -> tuple[list[GuidanceFixture], list[GuidanceFixture]]:
        """The active phase's guidance fixtures in slave and in master coordinates (the
        master copies are re-mapped only when the phase or the clutch mapping changes)."""
        if self.finished_phases:
            return [], []
        cm = self.loop.clutched_mapping
        key = (self.phase_index, cm.revision, len(self._built))
        if self._guidance_key != key:
            names = self._phase_fixtures.get(self.phase or "", ())
            slave = [f for n in names if isinstance(f := self._built.get(n), GuidanceFixture)]
            inverse = cm.mapping.inverse()
            self._guidance_cache = (slave, [g.transformed(inverse) for g in slave])
            self._guidance_key = key
        return self._guidance_cache

    def step(self, hand: np.ndarray, button: bool = False, clutch_pressed: bool = False) -> None:
        """One running control period with the hand target ``hand`` [m, master coordinates],
        the stylus button and the clutch (pressed: the slave target is held)."""
        t = self.time
        self._auto_phase()
        if self.failure is not None:
            return
        dev = self.loop.device
        pressed_before = dev.presses[-1] if dev.presses else None
        rec = self.loop.step(hand, button=button, clutch_pressed=clutch_pressed)
        self.last = rec
        if dev.presses and dev.presses[-1] is not pressed_before:
            self._capture(dev, t)
        self._measure(rec, t)
        k = self.steps
        self.steps += 1
        self._check_timeout()
        if self.log is not None:  # last: a key frame is the state between two steps
            self.log.step(
                k,
                t,
                hand=hand,
                button=button,
                clutch_pressed=clutch_pressed,
                phase=self.phase_index,
                observe=self._observations,
                engine=self.engine_state,
            )

    def step_block(
        self, hands: FloatArray, buttons: FloatArray, clutch: FloatArray, phase: np.ndarray
    ) -> int:
        """Blocks of running control periods (:attr:`block_periods` > 1): hand targets
        ``hands`` (n, 3) [m, master], ``buttons`` and ``clutch`` (n,) as 0.0 / 1.0, ``phase``
        (n,) the phase index each period asks to move forward to (−1: none; period 0's has been
        applied). Runs the blocks :meth:`_block_length` cuts from the leading part (computed
        once per batch: :meth:`_batch_cuts`, :meth:`_next_block`), each in one
        compiled :meth:`~hapto_sim.teleop.TeleopLoop.run_rows` call, up to the next multiple
        of :data:`BATCH_PERIODS` (a *batch*), and returns how many periods it took (≥ 1; 1
        without stepping if the run failed as it began). A batch ends after a block that was
        cut short (an input changes, a phase's duration runs out, the time-out, a button
        press), that failed the run, or after which the phase machine would end the phase.

        Once per block: the state predicates (at the block's last state), clearance, the
        failure poll. Every period: the haptic force's maximum and sum, the valve saturation
        count, the path deviations, the tool tip against the forbidden regions, the log's rows
        (the measures that only accumulate and the log are taken once per batch, from its
        record rows: the same values as per block).

        Between two blocks of a batch the loop's Python state (device, held target, command,
        controllers, gain schedule, sleep record) is not current: the compiled step holds it
        back and hands it over after the batch (``run_rows(..., hold=True)``, as
        :meth:`~hapto_sim.teleop.TeleopLoop.rows_runner` runs it: the compiled call alone while
        C holds the state;
        :meth:`~hapto_sim.teleop.TeleopLoop.hand_over`). What runs between blocks reads
        MuJoCo's state and the record rows, never the loop's objects.
        """
        plan = self._plan()
        if not self.finished_phases and self._phase_due(plan):  # _auto_phase, on this plan
            self._end_phase()
            plan = self._plan()
        if self.failure is not None:
            return 1
        loop = self.loop
        dev = loop.device
        k0 = self.steps
        room = min(hands.shape[0], self.batch_periods - k0 % self.batch_periods)
        hooked = self.period_hook is not None
        if hooked:
            room = 1  # one block at a time: the hook sees every period
        obs_every, log, data = self._obs_every, self.log, self.data
        act, qpos = data.act, data.qpos  # (views of MuJoCo's buffers: asked once a batch)
        n_obs = 0
        obs_at, pressures, objects = self._obs_at, self._obs_pressures, self._obs_objects
        at: list[int] = []  # (the rows of the observation periods: into obs_at once a batch)
        pressure_idx, object_idx = self._pressure_idx, self._object_qadr
        objects_too = object_idx.size > 0
        done = pending = 0
        here = self.phase_index
        installed = callbacks.is_installed()
        block = self.block_periods
        b, c, p = buttons[:room].tolist(), clutch[:room].tolist(), phase[:room].tolist()
        cuts = self._batch_cuts(b, c, p, room)
        # A plain batch: no input changes, no press at its start, and neither the phase's
        # duration nor the time-out runs out in any of its periods (the last one included:
        # room + 1 predicted); its blocks are then full to the next multiple of block_periods
        # (what _next_block would give every block), and no block ends in the time-out.
        plain = len(cuts) == 1 and not (b[0] != 0.0 and not dev.button)
        plain = plain and self._timed_cut(room + 1, plan.duration) > room
        # (_phase_due: a duration that ends the phase cannot run out in a plain batch, so only
        # a success predicate that ends it can make it due there)
        asks_due = not plain
        timeout = self.task.timeout - 1e-9
        ends_step = bool(self._n_phases) and self.finished_phases  # the session ends the step
        rows_all = self._rows
        # run_rows(hands, buttons, clutch, rows_all, j, done, hold=True); while C holds the
        # loop's state back, the compiled call alone
        run_block = loop.rows_runner(hands, buttons, clutch, rows_all)
        t_block = 0.0  # the block's start time [s], read when it may capture (b[j] != 0)
        pressed_before = None
        while True:
            j = done
            steps = self.steps
            full = block - steps % block
            if plain:
                n = room - j if room - j < full else full
            else:
                n = self._next_block(j, room, b, cuts, plan)
            done = j + n
            rows = rows_all[j:done]
            may_press = b[j] != 0.0  # (a press is a rising edge: blocks are cut at changes)
            if may_press:
                t_block = data.time
                presses = dev.presses
                pressed_before = presses[-1] if presses else None
            if hooked:  # period by period (the same results): the hook sees each state
                self._hooked_periods(hands[j:done], buttons[j:done], clutch[j:done], rows, k0)
            elif installed:  # the batch's arrays, rows j..done-1 (their addresses asked once);
                # the loop's state is handed over once, after the batch (hold: nothing here
                # reads it, _next_block takes the button from b)
                run_block(j, done)
            else:
                with callbacks.installed():
                    run_block(j, done)
            pressed = False
            if may_press:
                presses = dev.presses
                pressed = bool(presses) and presses[-1] is not pressed_before
                if pressed:
                    self.last = _record_from_row(rows[n - 1].copy())
                    self._capture(dev, t_block)
            self.steps = steps + n
            pending = self._judge_block(rows, plan, pending, done)
            if not plain and self.failure is None and data.time >= timeout:
                self._check_timeout()
            if log is not None and (steps + n) % obs_every == 0:  # the state after the
                pressures[n_obs] = act  # period (its pressures and objects: in observe)
                if objects_too:
                    objects[n_obs] = qpos
                at.append(done - 1)
                n_obs += 1
            if self.block_hook is not None and done < room:
                self.last = _record_from_row(rows[n - 1].copy())
                self.block_hook()
            if (
                pressed
                or n < full
                or done >= room
                or self.failure is not None
                or self.phase_index != here
                or p[done] > here
                or ((asks_due or plan.ends_it) and self._phase_due(plan))
                or ends_step
            ):
                break
        loop.hand_over()
        self._end_batch(plan, pending, done)
        rows = self._rows[:done]
        self.last = _record_from_row(rows[done - 1].copy())
        self._measure_rows(rows)
        if log is not None:  # last: a key frame is the state between two steps

            def observe() -> np.ndarray:
                obs_at[:n_obs] = at
                return observation_matrix(
                    self._rows,
                    at=obs_at[:n_obs],
                    pressures=pressures[:n_obs].take(pressure_idx, axis=1),
                    objects=objects[:n_obs].take(object_idx, axis=1)
                    if objects_too
                    else objects[:n_obs],
                    felt_force=np.zeros((n_obs, 3)),
                )

            log.steps(
                k0,
                rows[:, _TIME.start],
                hand=hands[:done],
                button=buttons[:done],
                clutch_pressed=clutch[:done],
                phase=here,
                observe=observe,
                engine=self.engine_state,
            )
        return done

    def _check_timeout(self) -> None:
        """Fail the run once its time reaches the task's time-out (after a step or a block)."""
        if self.failure is None and self.time >= self.task.timeout - 1e-9:
            where = f" in phase {self.phase!r}" if self.phase else ""
            self.fail(f"time-out{where} after {self.time:.1f} s (timeout {self.task.timeout:g} s)")

    def _hooked_periods(
        self, hands: FloatArray, buttons: FloatArray, clutch: FloatArray, rows: FloatArray, k0: int
    ) -> None:
        hook = self.period_hook
        assert hook is not None
        for j in range(hands.shape[0]):
            rec = self.loop.step(hands[j], buttons[j] != 0.0, clutch[j] != 0.0)
            rows[j] = _row_from_record(rec, self.loop.device.velocity)
            self.last = rec
            hook(
                k0 + j,
                rec.time,
                {
                    "hand": hands[j],
                    "button": rec.button,
                    "clutch_pressed": rec.clutch_pressed,
                    "phase": self.phase_index,
                    "observe": self._observations,
                },
            )

    def _measure_rows(self, rows: FloatArray, reference: bool = False) -> None:
        """The measures that accumulate over every period, from record rows of the phase in
        progress (:meth:`step_block`'s batch): the haptic force's maximum and sum (in period
        order), the valve saturation count (in one compiled call,
        :func:`~hapto_sim.teleop.fast_step.record_measures`, where the library is built;
        ``reference``: the numpy path, as without it), the path deviations."""
        measured = None if reference else record_measures(rows, self.max_force, self.force_sum)
        if measured is not None:  # one compiled call (the numpy below is its reference)
            self.max_force, self.force_sum, saturated_rows = measured
            self.saturated_steps += saturated_rows
        else:
            f = rows[:, _FORCE]
            fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
            force = np.sqrt(fx * fx + fy * fy + fz * fz).tolist()
            self.max_force = max(self.max_force, *force)
            total = self.force_sum
            for f in force:  # in period order: the same sum as period by period
                total += f
            self.force_sum = total
            saturated = np.logical_or.reduce(rows[:, _VALVE_SATURATED], axis=1)
            self.saturated_steps += int(np.count_nonzero(saturated))
        guidance, in_master = self._guidance()
        if guidance:
            settle = max(DEVIATION_SETTLE, self.loop.config.fixture_ramp_time)  # engaged
            # from the first row engaged (the times ascend: the first and last row tell most)
            n, start, time = rows.shape[0], self.phase_started, _TIME.start
            if rows[0, time] - start >= settle:
                j = 0
            elif rows[n - 1, time] - start < settle:
                j = n
            else:
                j = int(np.searchsorted(rows[:, time] - start >= settle, True))
            if j < n:
                slave = _nearest(guidance, rows[j:, _TIP])
                master = _nearest(in_master, rows[j:, _MASTER])
                self.max_path_deviation = max(self.max_path_deviation or 0.0, slave)
                self.max_master_deviation = max(self.max_master_deviation or 0.0, master)

    def _judge_block(self, rows: FloatArray, plan: _Plan, pending: int, done: int) -> int:
        """The predicates on a block's record rows ``rows`` and the state after it, then the
        failure poll (:meth:`step_block`, once per block). ``rows`` are ``self._rows[j:done]``;
        the valve-saturation predicates have not seen ``self._rows[pending:j]`` yet: they see
        them, with this block's, only when these could make one hold (until then its fraction
        provably stays within its bound: the same verdicts, the same final count). Returns
        the new ``pending``.

        With the compiled block judge (:attr:`_Plan.judge`) one C call measures the state
        predicates, scans the contacts and makes the forbidden regions' skips; the poll then
        asks only the failure predicates whose verdict may have changed in the block (after
        a poll that found none holding, the others still do not), except in a batch's first
        block, which asks all (between batches anything may have changed: a batch's end, a
        restored key frame, a phase's end)."""
        n = rows.shape[0]
        judge = plan.judge
        touched: Any = None  # None: poll every failure predicate
        if judge is None:  # the reference: every predicate's own _observe
            times, tips, regions = rows[:, _TIME.start], rows[:, _TIP], plan.regions
            extra = {
                "phase": plan.phase,
                "tool_tip": tips,
                "times": times,
                "periods": n,
                "regions": regions,
            }  # (no valve voltages: the saturation predicates see them in _flush_saturation)
            d, t = self.data, float(times[-1])
            for p in plan.each_block:
                p._observe(d, t, extra)
            if regions and plan.tips:  # what their _observe would do with this extra, directly
                k = plan.kernels
                box = None
                if k is not None:  # the tips' box in one compiled call (row done - n, col _TIP)
                    at = plan.rows_at + 8 * ((done - n) * RECORD_WIDTH + _TIP.start)
                    k.tip_box(at, RECORD_WIDTH, n, plan.box_at)
                    box = plan.box[:]
                for f in plan.tips:
                    f._observe_block(tips, times, regions, t, box)
        else:
            seen = judge.block(done - n, n)
            t = judge.out[9]  # (the block's last time: BlockJudge.time, without the property)
            touched = judge.settle(seen, rows, _TIP, _TIME.start) if seen else ()
            if judge.rest:  # (clearance, and what the judge does not take)
                extra = {"phase": plan.phase, "periods": n, "regions": plan.regions}
                if judge.rest_reads_rows:  # (clearance does not: no views to make)
                    extra["tool_tip"], extra["times"] = rows[:, _TIP], rows[:, _TIME.start]
                d = self.data
                for p in judge.rest:
                    p._observe(d, t, extra)
            else:
                extra = plan.extra  # type: ignore[assignment]
        if plan.saturation and done - pending > plan.saturation_room:
            m = done - pending
            if any(p.saturated + m > p.max_fraction * (p.samples + m) for p in plan.saturation):
                pending = self._flush_saturation(plan, pending, done)
        plan.last = (t, extra)
        if self.failure is None:
            if touched is None or done == n:
                self._poll_failures()
            elif touched:
                asked = {*plan.poll, *touched}  # type: ignore[misc]
                self._poll([p for p in self._failure_predicates if p in asked])
            else:
                self._poll(plan.poll)  # type: ignore[arg-type]
        return pending

    def _flush_saturation(self, plan: _Plan, pending: int, done: int) -> int:
        """Bring the valve-saturation predicates up to date with rows pending … done − 1
        (the block judge counted them already: its counts are written into them)."""
        if done > pending:
            k = plan.kernels
            if plan.judge is not None:
                plan.judge.store_counts()
            elif k is not None:  # the count over rows pending … done − 1 in one compiled call
                at = plan.rows_at + 8 * (pending * RECORD_WIDTH + _VALVE.start)
                width = _VALVE.stop - _VALVE.start
                for p in plan.saturation:
                    n = k.count_beyond(at, RECORD_WIDTH, done - pending, width, p.threshold)
                    p.observe_count(done - pending, n)
            else:
                u = {"valve_voltages": self._rows[pending:done, _VALVE]}
                for p in plan.saturation:
                    p._observe(self.data, 0.0, u)
            plan.saturation_room = _saturation_room(plan.saturation)
        return done

    def _end_batch(self, plan: _Plan, pending: int, done: int) -> None:
        """The predicates a batch updates once, at its end (:meth:`step_block`); the state
        predicates that the compiled block judge held get their state back."""
        if plan.judge is not None:
            plan.judge.store()
        self._flush_saturation(plan, pending, done)
        for p in plan.flushed:
            p.flush()
        if plan.last is not None:
            t, extra = plan.last
            for p in plan.each_batch:
                p._observe(self.data, t, extra)

    def _plan(self) -> _Plan:
        """Which predicates count in the phase in progress, and when :meth:`step_block`
        updates them: the time-out once per batch (only its last update matters), valve
        saturation when it could hold (:meth:`_judge_block`), the others every block; and
        how the phase ends (:meth:`_phase_due`, :meth:`_timed_cut`)."""
        key = (self.phase_index, len(self._built))
        plan = self._plans.get(key)
        if plan is None:
            phase = self.phase
            active = [p for p in self.predicates if p.counts({"phase": phase})]
            spec = None if self.finished_phases else self.task.phases[self.phase_index]
            until = None if spec is None else spec.until
            plan = _Plan(
                phase=phase,
                regions=self._regions(),
                each_block=[
                    p
                    for p in active
                    if not isinstance(p, (Timeout, ValveSaturation))
                    and not (isinstance(p, ForbiddenEntry) and p.site is None)
                ],
                tips=[p for p in active if isinstance(p, ForbiddenEntry) and p.site is None],
                each_batch=[p for p in active if isinstance(p, Timeout)],
                saturation=[p for p in active if isinstance(p, ValveSaturation)],
                flushed=[p for p in active if isinstance(p, ForbiddenEntry)],
                duration=self._phase_duration(),
                ends_it=[
                    pred
                    for pred, s in zip(self.predicates, self.task.predicates, strict=True)
                    if spec is not None and until is PhaseEnd.PREDICATE and s.name == spec.predicate
                ],
                kernels=judge_kernels(),
                rows_at=self._rows.ctypes.data,
                box=(ctypes.c_double * 9)(),
            )
            plan.box_at = ctypes.addressof(plan.box)
            k = plan.kernels
            if k is not None and k.judge_block is not None and self.block_periods > 1:
                failing = set(self._failure_predicates)
                judge = plan.judge = BlockJudge(
                    k.judge_block,
                    self.model,
                    self.data,
                    plan.each_block,
                    plan.tips,
                    plan.regions,
                    self._rows,
                    (_TIP.start, _TIME.start, _VALVE.start, _VALVE.stop - _VALVE.start),
                    eager={*plan.ends_it, *failing},  # (read between blocks)
                    saturation=plan.saturation,
                )
                every = {*judge.rest, *(p for _, p in judge.states)}
                plan.poll = [p for p in self._failure_predicates if p in every]
                plan.extra = {"phase": phase, "regions": plan.regions}
            self._plans = {key: plan}
        elif plan.judge is not None:
            plan.judge.load()
        plan.last = None
        plan.saturation_room = _saturation_room(plan.saturation)
        return plan

    def _capture(self, dev: Any, t: float) -> None:
        """The stylus button was pressed in the period that started at ``t`` [s]: its point."""
        point = self.loop.clutched_mapping.mapping.to_slave(dev.presses[-1].position)
        self._captures.append(np.asarray(point, dtype=float))
        self._phase_captures.append(np.asarray(point, dtype=float))
        if not self.finished_phases:
            self._build_captured(final=False)  # a fixture appears once it is defined
        data = {"phase": self.phase, "slave": point.tolist()}
        self.events.append({"t": t, "kind": "capture", "data": data})
        if self.log is not None:
            self.log.event(t, "capture", data)
        dev.presses.clear()  # the capture is kept here; the device keeps no history

    def hold(self) -> None:
        """One control period of a run that is not running: valves closed, physics stepped."""
        self.close_valves()
        self.loop.hydraulics.step(self.data, self.loop.physics_steps)

    def close_valves(self) -> None:
        """``ctrl = 0`` on every hydraulic actuator."""
        self.data.ctrl[self._hydraulic_ids] = 0.0

    def force_split(self, rec: StepRecord) -> tuple[np.ndarray, np.ndarray]:
        """(fixture force, felt force) applied to the stylus in ``rec`` [N], master axes: the
        device's force split into the fixtures' part and the bilateral mode's felt
        environment force (zero when unilateral), each limited as the device limited their
        sum."""
        feedback = self.loop.feedback
        if feedback is None:
            return rec.force, np.zeros(3)
        req = float(np.linalg.norm(rec.force_requested))
        ratio = float(np.linalg.norm(rec.force)) / req if req > 0.0 else 1.0
        felt = ratio * feedback.felt
        return rec.force - felt, felt

    def _measure(self, rec: StepRecord, t: float) -> None:
        fx, fy, fz = rec.force.tolist()
        force = math.sqrt(fx * fx + fy * fy + fz * fz)
        self.max_force = max(self.max_force, force)
        self.force_sum += force
        if self.loop.feedback is not None:
            felt = float(np.linalg.norm(self.force_split(rec)[1]))
            self.max_felt_force = max(self.max_felt_force, felt)
        if rec.valve_saturated.any():
            self.saturated_steps += 1
        guidance, in_master = self._guidance()
        settle = max(DEVIATION_SETTLE, self.loop.config.fixture_ramp_time)  # engaged fixtures
        if guidance and t - self.phase_started >= settle:
            slave = min(g.evaluate(rec.tip).distance for g in guidance)
            master = min(g.evaluate(rec.master).distance for g in in_master)
            self.max_path_deviation = max(self.max_path_deviation or 0.0, slave)
            self.max_master_deviation = max(self.max_master_deviation or 0.0, master)
        regions = self._regions()
        extra = {
            "phase": self.phase,
            "valve_voltages": rec.valve,
            "tool_tip": rec.tip,
            "regions": regions,
        }
        d = self.data
        for p in self.predicates:
            p.update(d, t, extra)
        # Failures are latched by the predicates; looking every 10 ms is enough to stop a run.
        if self.failure is None and self.steps % FAILURE_POLL_STEPS == 0:
            self._poll_failures()

    def _regions(self) -> dict[str, Any]:
        """The built forbidden fixtures' regions (world), by name."""
        return {
            n: self._built[n].region  # type: ignore[attr-defined]
            for n in self._forbidden
            if n in self._built
        }

    def _poll_failures(self) -> None:
        self._poll(self._failure_predicates)

    def _poll(self, predicates: list[Predicate]) -> None:
        """Fail the run for the first of the failure predicates ``predicates`` that holds."""
        for p in predicates:
            if p.holding():
                r = p.result()
                self.fail(f"{r.name}: {r.detail}")
                return

    def fail(self, reason: str) -> None:
        """End the run as failed for ``reason`` (the first reason sticks)."""
        if self.failure is None:
            self.failure = reason
            self.close_valves()
            self.event("failure", {"reason": reason})

    # ------------------------------------------------------------------------ result
    @property
    def time(self) -> float:
        return self.loop.time

    def results(self) -> list[PredicateResult]:
        for plan in self._plans.values():  # (a block step that raised: the state it held)
            if plan.judge is not None and plan.judge.held:
                plan.judge.store()
        return [p.result() for p in self.predicates]

    def result(self, *, final: bool, wall_time: float = 0.0) -> TaskResult:
        """The run's measures and verdict; ``final``: the run has ended (otherwise the verdict
        is "not completed yet", for the live score)."""
        t = self.time
        phase_times = dict(self.phase_times)
        if not self.finished_phases and self.phase is not None:
            phase_times[self.phase] = t - self.phase_started
        if self.failure is None:
            self._poll_failures()
        results = self.results()
        unmet = [r for r in results if r.role is Role.SUCCESS and not r.holds]
        if self.failure is not None:
            reason: str | None = self.failure
        elif not final:
            reason = "not finished"
        elif unmet:
            reason = "; ".join(f"{r.name}: {r.detail}" for r in unmet)
        else:
            reason = None
        clearances = [v for p in self._clearances if (v := finite_or_none(p.result().value))]
        return TaskResult(
            task=self.task.name,
            completed=reason is None,
            failure_reason=reason,
            duration=t,
            phase_times=phase_times,
            max_path_deviation=self.max_path_deviation,
            max_master_deviation=self.max_master_deviation,
            max_haptic_force=self.max_force,
            mean_haptic_force=self.force_sum / self.steps if self.steps else 0.0,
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
            events=list(self.events),
            log=None if self.log_path is None else str(self.log_path),
            wall_time=wall_time,
            link=None if self.loop.link is None else self.loop.link.stats(),
            bilateral=self._bilateral_report(),
            gain_schedule=None if self.loop.schedule is None else self.loop.schedule.summary(),
        )

    def _bilateral_report(self) -> dict[str, object] | None:
        """The bilateral mode's report: its settings, the master port energies per axis
        (:meth:`~hapto_sim.teleop.force_feedback.ForceFeedback.summary`), the largest energy the
        feedback delivered to the operator beyond what it absorbed (``max_energy_delivered_j``,
        ≤ ``energy_bound_j`` with the passivity controller) and the largest felt force."""
        feedback = self.loop.feedback
        if feedback is None or self.bilateral is None:
            return None
        return {
            "force_scale": self.bilateral.force_scale,
            "passivity": self.bilateral.passivity,
            **feedback.summary(),
            "max_energy_delivered_j": max(0.0, -float(feedback.min_port_energy.min())),
            "max_felt_force_n": self.max_felt_force,
        }

    def close_log(self, summary: Mapping[str, object] | None, aborted: str | None = None) -> None:
        """Write the log's footer (``aborted``: the run ended on an error)."""
        if self.log is None:
            return
        if aborted is not None:
            self.log.event(self.time, "abort", {"reason": aborted})
            self.log.close({"aborted": aborted}, aborted=aborted, engine=self.engine_state)
        else:
            self.log.close(dict(summary or {}), engine=self.engine_state)
        self.log = None

    def close(self) -> None:
        """Close an open log (as aborted; the valves closed first, as every end of a run
        does) and unregister the hydraulics."""
        if self.log is not None:
            self.close_valves()
            self.close_log(None, aborted="closed")
        self.loop.close()
