"""Live-line task files: the schema, as pydantic models (Sections 4.2–4.3, Fig. 4.3).

A task is data: one TOML file loaded (by :mod:`hapto_sim.tasks.loader`) into a frozen
:class:`TaskSpec`. The schema is a set of pydantic v2 models: one model per fixture kind
(:mod:`~hapto_sim.tasks.fixture_specs`) and per predicate kind
(:mod:`~hapto_sim.tasks.predicate_specs`), chosen by the file's ``type`` and ``kind``
(discriminated unions), with a registry of each (:data:`FIXTURE_KINDS`, :data:`PREDICATE_KINDS`);
this module holds the mapping, phases, operator script, the ``[task]`` table, the whole file
(:class:`TaskFile`, with the references between sections) and :class:`TaskSpec`, and re-exports
the rest. Every number has a physical range (:mod:`hapto_sim.tasks.fields`). The reference,
with an example, is ``docs/task-files.md``; a malformed file raises :class:`TaskFileError` with
one line naming the file, the key path and what was expected::

    tasks/c_pull.toml: fixtures[1].tolerence: unknown key 'tolerence' (did you mean 'tolerance'?)
    tasks/c_pull.toml: phases[2].fixtures[0]: undefined fixture 'pul_line' (defined: 'pull_line')

All positions are in SLAVE (world, MuJoCo) coordinates [m] unless a key says ``master``.

Models validated from a file get a validation *context* (:class:`FileContext`: the models
directory, the allowed roots); only then are scene and mesh paths resolved and file keys checked
strictly. Models built in code (tests, the UI's free practice) skip that.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, ClassVar

import numpy as np
from pydantic import (
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from hapto_sim.exceptions import InvalidInput
from hapto_sim.master import WorkspaceMapping
from hapto_sim.tasks.bilateral_spec import BilateralSpec
from hapto_sim.tasks.fields import (
    IDENT_RE,
    MAX_DURATION,
    MAX_NAME,
    Direction,
    Duration,
    Flag,
    Ident,
    MasterPosition,
    Name,
    Position,
    Text,
    check_number,
    choice,
    choices,
    fail,
    got,
    integer,
    names,
    number,
    suggest,
)
from hapto_sim.tasks.fixture_specs import (
    FIXTURE_KINDS,
    FORBIDDEN_KINDS,
    GUIDANCE_KINDS,
    KIND_POINTS,
    MAX_POINTS,
    AnyFixture,
    BallAndSocketSpec,
    BoxRegionSpec,
    CapsuleRegionSpec,
    CircleSpec,
    FixtureKind,
    FixtureSpec,
    FixtureType,
    ForbiddenSpec,
    GuidanceSpec,
    HorizontalLineSpec,
    LineSpec,
    MeshRegionSpec,
    PolylineSpec,
    SlopedLineSpec,
    SphereRegionSpec,
)
from hapto_sim.tasks.meshes import geom_trimesh
from hapto_sim.tasks.predicate_specs import (
    FAILURE_KINDS,
    PREDICATE_KINDS,
    SUCCESS_KINDS,
    AnyFailure,
    AnySuccess,
    BodyDisplacementSpec,
    BodyDistanceSpec,
    ClearanceSpec,
    CollisionSpec,
    FailureSpec,
    ForbiddenEntrySpec,
    GroupSpec,
    JointDisplacementSpec,
    JointRotationSpec,
    PredicateSpec,
    Role,
    SiteNearSpec,
    SuccessSpec,
    TimeoutSpec,
    ValveSaturationSpec,
    When,
)
from hapto_sim.tasks.rubric import DEFAULT_RUBRIC, ScoreRubric
from hapto_sim.tasks.spec_model import (
    IDENTITY,
    FileContext,
    FloatArray,
    PointRef,
    ResolveSite,
    Rotation,
    SpecModel,
    TaskFileError,
    Vec3,
    check_rotation,
    file_context,
)


class Tool(StrEnum):
    """Hot-stick tool heads (``models/tools/``)."""

    HOOK = "hook"
    U_TOOL = "u_tool"
    SOCKET_WRENCH = "socket_wrench"


class PhaseEnd(StrEnum):
    """What ends a phase."""

    OPERATOR = "operator"
    """The operator decides (scripted: its waypoint phase tags; a person: the UI)."""
    DURATION = "duration"
    """After ``duration`` [s]."""
    PREDICATE = "predicate"
    """As soon as the named success predicate holds."""


class Interpolation(StrEnum):
    """Interpolation of the scripted operator between waypoints."""

    MINJERK = "minjerk"
    LINEAR = "linear"


class MappingSpec(SpecModel):
    """Master → slave workspace mapping ``p_s = o + s · R · p_m`` (Fig. 4.1)."""

    scale: Annotated[float, number(0.0, 100.0, lo_open=True)] = 1.0
    """s [-], slave metres per master metre."""
    rotation: Rotation = IDENTITY
    """R, 3×3 (master axes in slave axes); a file may give a quaternion [w, x, y, z]."""
    offset: Position | None = (0.0, 0.0, 0.0)
    """o [m]; ``None`` (``"auto"`` in a file) means from :attr:`anchor_site`."""
    anchor_site: Name | None = None
    """With ``offset = "auto"``: the site onto which :attr:`master_anchor` maps."""
    master_anchor: MasterPosition = (0.0, 0.0, 0.0)
    """Master point [m] mapped onto the anchor site (default: the workspace centre)."""

    @field_validator("rotation", mode="before")
    @classmethod
    def _rotation(cls, v: object) -> Rotation:
        return check_rotation(v)

    @field_validator("offset", mode="before")
    @classmethod
    def _auto(cls, v: object) -> object:
        if v == "auto" or v is None:
            return None
        if isinstance(v, str):
            fail(f"expected 3 numbers [x, y, z] or 'auto', got {got(v)}")
        return v

    @model_validator(mode="after")
    def _anchor(self) -> MappingSpec:
        if self.offset is None and self.anchor_site is None:
            fail(
                "missing required key 'anchor_site' (a site name) for offset 'auto'", "anchor_site"
            )
        if self.offset is not None and self.anchor_site is not None:
            fail("only used with offset = 'auto'", "anchor_site")
        return self

    def build(self, resolve_site: ResolveSite | None = None) -> WorkspaceMapping:
        """The :class:`WorkspaceMapping`; ``resolve_site`` is needed for an automatic offset."""
        if self.offset is not None:
            return WorkspaceMapping(self.scale, np.array(self.rotation), np.array(self.offset))
        if resolve_site is None:
            raise InvalidInput(f"mapping offset 'auto' needs the site {self.anchor_site!r}")
        target = np.asarray(resolve_site(str(self.anchor_site)), dtype=np.float64)
        return WorkspaceMapping.from_points(
            self.master_anchor, target, scale=self.scale, rotation=np.array(self.rotation)
        )


# ---------------------------------------------------------------------------------------------
# Phases
# ---------------------------------------------------------------------------------------------
class PhaseSpec(SpecModel):
    """One ``[[phases]]`` entry (approach, task, return, or custom)."""

    name: Ident
    instructions: Text = ""
    """Shown to trainees."""
    fixtures: Annotated[tuple[Ident, ...], names(MAX_POINTS)] = ()
    """Fixtures active during the phase."""
    until: Annotated[PhaseEnd, choice(PhaseEnd)] = PhaseEnd.OPERATOR
    duration: Duration | None = None
    """[s], for ``until = "duration"``."""
    predicate: Ident | None = None
    """Success predicate name, for ``until = "predicate"``."""
    skippable: Flag = False
    """The trainee may end the phase with the trainer's Next phase at once (else it asks)."""

    @model_validator(mode="after")
    def _until(self) -> PhaseSpec:
        if self.until is PhaseEnd.DURATION and self.duration is None:
            fail("missing required key 'duration' [s] for until = 'duration'", "duration")
        if self.until is not PhaseEnd.DURATION and self.duration is not None:
            fail("only used with until = 'duration'", "duration")
        if self.until is PhaseEnd.PREDICATE and self.predicate is None:
            fail("missing required key 'predicate' for until = 'predicate'", "predicate")
        if self.until is not PhaseEnd.PREDICATE and self.predicate is not None:
            fail("only used with until = 'predicate'", "predicate")
        return self


# ---------------------------------------------------------------------------------------------
# Operator
# ---------------------------------------------------------------------------------------------
MAX_WAYPOINTS = 100_000
"""Most waypoints of a script (after expanding sweeps)."""


class SweepSpec(SpecModel):
    """A ``sweep`` of a ``site`` waypoint: its offset turned about the site, in equal steps.

    The waypoint at ``t`` is the start; one waypoint follows every ``every`` [s] until
    ``t + duration``, with the offset rotated by ``turn_deg · k / n`` about ``axis`` (through
    the site). A nut's handle turned along its circle is one waypoint with a sweep.
    """

    turn_deg: Annotated[float, number(-3600.0, 3600.0, unit="deg")]
    """Total rotation [deg], counter-clockwise about ``axis`` (negative: clockwise)."""
    duration: Duration
    """[s] from the waypoint's ``t`` to the end of the sweep."""
    every: Annotated[float, number(1e-3, 10.0, unit="s")] = 0.25
    """Time between generated waypoints [s]; ``duration`` must be a whole multiple."""
    axis: Direction = (0.0, 0.0, 1.0)
    """Rotation axis in world axes (default vertical: a horizontal circle)."""

    @model_validator(mode="after")
    def _steps(self) -> SweepSpec:
        n = self.duration / self.every
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            fail(f"expected duration a whole multiple of every ({self.every:g} s)", "duration")
        if round(n) > MAX_WAYPOINTS:
            fail(f"expected at most {MAX_WAYPOINTS} steps, got {round(n)}", "every")
        return self

    @property
    def steps(self) -> int:
        """Number of generated waypoints."""
        return round(self.duration / self.every)

    def offsets(self, offset: Sequence[float]) -> list[tuple[float, float, float]]:
        """The rotated offsets of the generated waypoints (Rodrigues' rotation formula)."""
        k = np.asarray(self.axis, dtype=np.float64)
        k = k / np.linalg.norm(k)
        v = np.asarray(offset, dtype=np.float64)
        out = []
        for i in range(1, self.steps + 1):
            a = math.radians(self.turn_deg) * i / self.steps
            r = v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * (k @ v) * (1 - math.cos(a))
            out.append((float(r[0]), float(r[1]), float(r[2])))
        return out


class WaypointSpec(SpecModel):
    """One scripted-operator waypoint: a time and exactly one of a slave position (literal or
    site + offset) or a master position."""

    INTERNAL: ClassVar[frozenset[str]] = frozenset({"point"})
    t: Annotated[float, number(0.0, MAX_DURATION, unit="s")]
    """Time [s]."""
    position: Position | None = None
    site: Name | None = None
    offset: Position | None = None
    point: PointRef | None = None
    """Slave (world) position (from ``position`` or ``site`` + ``offset``); ``None`` when
    :attr:`master` is given."""
    master: MasterPosition | None = None
    """Hand position in master coordinates [m] (e.g. while the clutch is pressed)."""
    phase: Ident | None = None
    """Phase tag: the phase in progress from ``t`` on."""
    button: Flag = False
    """Press the stylus button at ``t`` (point capture)."""
    clutch_pressed: Flag | None = None
    """Clutch pressed (True: the slave target is held) or released (False) from ``t`` on;
    ``None``: unchanged."""
    sweep: SweepSpec | None = None
    """Turn the offset about the site from ``t`` on (:class:`SweepSpec`)."""

    @model_validator(mode="after")
    def _point(self) -> WaypointSpec:
        if self.point is not None and self.position is None and self.site is None:
            return self  # built in code
        given = [k for k in ("position", "site", "master") if getattr(self, k) is not None]
        if len(given) != 1:
            fail(
                "expected exactly one of 'position', 'site' (+ 'offset') or 'master'",
                given[1] if given else "position",
            )
        if self.offset is not None and self.site is None:
            fail("only used with 'site'", "offset")
        if self.sweep is not None and (self.site is None or self.offset is None):
            fail("a sweep turns a 'site' waypoint's 'offset' about the site", "sweep")
        if self.position is not None:
            point = PointRef(position=self.position)
        elif self.site is not None:
            point = PointRef(site=self.site, offset=self.offset or (0.0, 0.0, 0.0))
        else:
            return self
        return self.model_copy(update={"point": point})

    @property
    def end(self) -> float:
        """Time [s] of the waypoint, or of the end of its sweep."""
        return self.t + (self.sweep.duration if self.sweep is not None else 0.0)

    def expanded(self) -> list[WaypointSpec]:
        """This waypoint, followed by the waypoints its sweep generates."""
        if self.sweep is None or self.offset is None:
            return [self]
        first = self.model_copy(update={"sweep": None})
        times = [self.t + self.sweep.every * i for i in range(1, self.sweep.steps + 1)]
        times[-1] = self.end
        return [first] + [
            WaypointSpec(t=t, point=PointRef(site=self.site, offset=o))
            for t, o in zip(times, self.sweep.offsets(self.offset), strict=True)
        ]

    @property
    def position_key(self) -> str:
        """The file key that gave the position."""
        return "position" if self.position is not None else ("site" if self.site else "master")


class OperatorSpec(SpecModel):
    """The scripted operator of the headless checks."""

    waypoints: tuple[WaypointSpec, ...] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    interpolation: Annotated[Interpolation, choice(Interpolation)] = Interpolation.MINJERK
    tremor_amplitude: Annotated[float, number(0.0, 0.01, unit="m")] = 0.0
    """Physiological tremor, RMS per axis [m, master]."""
    tremor_frequency: tuple[float, float] = (8.0, 12.0)
    """Tremor band [Hz] (8–12 Hz physiological); equal ends: one frequency."""
    drift_amplitude: Annotated[float, number(0.0, 0.05, unit="m")] = 0.0
    """Slow drift (Ornstein–Uhlenbeck), stationary RMS per axis [m, master]."""
    drift_time_constant: Annotated[float, number(0.0, 600.0, unit="s", lo_open=True)] = 2.0
    """Drift correlation time [s]."""
    button_hold: Annotated[float, number(0.0, 10.0, unit="s", lo_open=True)] = 0.05
    """How long a button press is held down [s]."""

    @field_validator("tremor_frequency", mode="before")
    @classmethod
    def _band(cls, v: object) -> tuple[float, float]:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            x = check_number(v, 0.0, 100.0, unit="Hz", lo_open=True)
            return (x, x)
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            fail(f"expected a number [Hz] or a band [lo, hi], got {got(v)}")
        lo, hi = (
            check_number(x, 0.0, 100.0, unit="Hz", lo_open=True, sub=(i,)) for i, x in enumerate(v)
        )
        if lo > hi:
            fail(f"expected 0 < lo <= hi [Hz], got {list(v)!r}")
        return (lo, hi)

    @field_validator("waypoints", mode="before")
    @classmethod
    def _tables(cls, v: object) -> object:
        if not isinstance(v, (list, tuple)):
            fail(f"expected an array of tables ([[operator.waypoints]]), got {got(v)}")
        if not v:
            fail("expected at least one [[operator.waypoints]] entry")
        return v

    @model_validator(mode="after")
    def _times(self) -> OperatorSpec:
        last = -math.inf
        for i, w in enumerate(self.waypoints):
            if w.t <= last:
                what = "" if i == 0 or self.waypoints[i - 1].sweep is None else " (a sweep's end)"
                fail(
                    f"expected times increasing, got {w.t:g} after {last:g}{what}",
                    "waypoints",
                    i,
                    "t",
                )
            last = w.end
        if last > MAX_DURATION:
            fail(f"expected the script to end by {MAX_DURATION:g} s, got {last:g}", "waypoints")
        return self

    def expanded(self) -> OperatorSpec:
        """The script with its sweeps expanded into plain waypoints."""
        waypoints = tuple(x for w in self.waypoints for x in w.expanded())
        if len(waypoints) > MAX_WAYPOINTS:
            fail(f"expected at most {MAX_WAYPOINTS} waypoints, got {len(waypoints)}", "waypoints")
        return self.model_copy(update={"waypoints": waypoints})


def waypoint_phase(op: OperatorSpec, t: float) -> str | None:
    """Phase tag in force at time ``t`` [s] (the latest tagged waypoint at or before ``t``)."""
    phase = None
    for w in op.waypoints:
        if w.t > t:
            break
        if w.phase is not None:
            phase = w.phase
    return phase


# ---------------------------------------------------------------------------------------------
# The task
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """A validated live-line task file."""

    path: Path
    """The task file."""
    name: str
    title: str
    description: str
    scene: Path
    """Absolute path of the scene MJCF."""
    scene_name: str
    """The scene as written (relative to models/)."""
    tool: Tool | None
    """``None`` only for composite tasks."""
    timeout: float
    """[s]"""
    control_rate: float = 1000.0
    """[Hz]"""
    seed: int = 0
    mapping: MappingSpec = field(default_factory=MappingSpec)
    groups: Mapping[str, GroupSpec] = field(default_factory=dict)
    fixtures: tuple[FixtureSpec, ...] = ()
    phases: tuple[PhaseSpec, ...] = ()
    success: tuple[PredicateSpec, ...] = ()
    failure: tuple[PredicateSpec, ...] = ()
    operator: OperatorSpec | None = None
    initial_joints: Mapping[str, float] = field(default_factory=dict)
    """``[initial] joints``: joint name → position [m or rad] at the start of the run, for the
    live-line hardware (e.g. the cotter pin already out for an insert task). Names are checked
    when the model is loaded."""
    steps: tuple[TaskSpec, ...] = ()
    """Sub-tasks of a composite task, run in order on one session (always simple tasks: nested
    composites are flattened)."""
    score: ScoreRubric = DEFAULT_RUBRIC
    """``[score]``: parts, points and thresholds of the score (:mod:`hapto_sim.tasks.rubric`)."""
    link: Any = None
    """``[link]``: the :class:`~hapto_sim.teleop.link.LinkParams` the task runs across by
    default (None: no link); a composite task's applies to every step."""
    bilateral: BilateralSpec | None = None
    """``[bilateral]``: the arm's bilateral mode (:mod:`hapto_sim.tasks.bilateral_spec`);
    ``None``: the task is unilateral unless a run asks for it."""

    @property
    def is_composite(self) -> bool:
        """True for a task made of ``steps``."""
        return bool(self.steps)

    def fixture(self, name: str) -> FixtureSpec:
        """The fixture called ``name``."""
        for f in self.fixtures:
            if f.name == name:
                return f
        raise KeyError(name)

    def phase(self, name: str) -> PhaseSpec:
        """The phase called ``name``."""
        for p in self.phases:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def predicates(self) -> tuple[PredicateSpec, ...]:
        """Success then failure predicates."""
        return self.success + self.failure


# ---------------------------------------------------------------------------------------------
# The file as a whole
# ---------------------------------------------------------------------------------------------
MAX_STEPS = 64
"""Most steps a composite task may expand to (nested composites are flattened)."""
MAX_ENTRIES = 100
"""Most ``[[fixtures]]``, ``[[phases]]``, ``[[success]]`` or ``[[failure]]`` entries."""


class JitterDistribution(StrEnum):
    NORMAL = "normal"
    UNIFORM = "uniform"
    EXPONENTIAL = "exponential"


class LinkSpec(SpecModel):
    """``[link]``: the master–slave network the task runs across (:mod:`hapto_sim.teleop.link`);
    ``check --link`` and ``serve --link`` override it. Keys as ``--link``: ``delay`` and
    ``jitter`` [s] (one way), ``loss`` [-], ``burst`` [packets], ``dist``, ``fifo``, ``seed``."""

    delay: Annotated[float, number(0.0, 10.0, unit="s")] = 0.0
    jitter: Annotated[float, number(0.0, 10.0, unit="s")] = 0.0
    loss: Annotated[float, number(0.0, 1.0, hi_open=True)] = 0.0
    burst: Annotated[float, number(1.0, 1e6, unit="packets")] = 1.0
    dist: Annotated[JitterDistribution, choice(JitterDistribution)] = JitterDistribution.NORMAL
    fifo: Flag = False
    seed: Annotated[int, integer(0, 2**32 - 1)] = 0

    @model_validator(mode="after")
    def _possible(self) -> LinkSpec:
        if self.loss > self.burst / (1.0 + self.burst):
            fail(
                f"loss {self.loss:g} with mean burst {self.burst:g} packets is impossible "
                f"(needs loss <= burst/(1 + burst) = {self.burst / (1.0 + self.burst):.3g})",
                "loss",
            )
        return self

    def params(self) -> Any:
        """The :class:`~hapto_sim.teleop.link.LinkParams`."""
        from hapto_sim.teleop.link import LinkParams

        return LinkParams(
            delay=self.delay,
            jitter=self.jitter,
            jitter_distribution=self.dist.value,  # type: ignore[arg-type]
            loss=self.loss,
            burst=self.burst,
            fifo=self.fifo,
            seed=self.seed,
        )


class TaskTable(SpecModel):
    """The ``[task]`` table."""

    INTERNAL: ClassVar[frozenset[str]] = frozenset({"scene_path"})
    name: Ident
    title: Text | None = None
    description: Text = ""
    scene: Name | None = None
    """MJCF file relative to models/ (required unless composite)."""
    scene_path: Path | None = None
    """:attr:`scene` resolved (set when read from a file)."""
    tool: Annotated[Tool, choice(Tool)] | None = None
    timeout: Duration | None = None
    control_rate: Annotated[float, number(10.0, 10_000.0, unit="Hz")] = 1000.0
    seed: Annotated[int, integer(0, 2**32 - 1)] = 0
    steps: Annotated[tuple[Name, ...], names(MAX_STEPS)] | None = None
    """Composite task: its steps (task files or names, relative to this file's directory)."""

    @model_validator(mode="after")
    def _kind(self, info: ValidationInfo) -> TaskTable:
        if self.steps is not None:
            if self.tool is not None:
                fail("a composite task takes its tools from its steps", "tool")
            if not self.steps:
                fail("expected a non-empty array of task files or names", "steps")
        else:
            wanted = {
                "scene": "an MJCF file relative to models/",
                "tool": f"one of {', '.join(repr(t.value) for t in Tool)}",
                "timeout": "a number [s]",
            }
            for key, what in wanted.items():
                if getattr(self, key) is None:
                    fail(f"missing required key {key!r} ({what}) in [task]", key)
        ctx = file_context(info)
        if ctx is None or self.scene is None:
            return self
        if not self.scene.endswith(".xml"):
            fail(f"expected an MJCF file (.xml) relative to models/, got {self.scene!r}", "scene")
        path = ctx.resolve(self.scene, "scene", "scene")
        if not path.is_file():
            fail(
                f"expected an MJCF file relative to {ctx.models_dir}, {self.scene!r} not found",
                "scene",
            )
        return self.model_copy(update={"scene_path": path})


def _check_groups(v: object) -> dict[str, GroupSpec]:
    if not isinstance(v, dict):
        fail(f"expected a table of name = [patterns], got {got(v)}")
    if len(v) > MAX_ENTRIES:
        fail(f"expected at most {MAX_ENTRIES} groups, got {len(v)}")
    out: dict[str, GroupSpec] = {}
    for name, pats in v.items():
        if not IDENT_RE.match(name) or len(name) > 64:
            fail("expected an identifier as group name", name)
        if not isinstance(pats, list) or not pats:
            fail(f"expected a non-empty array of body/geom names, got {got(pats)}", name)
        if len(pats) > 1000:
            fail(f"expected at most 1000 names, got {len(pats)}", name)
        for i, p in enumerate(pats):
            if not isinstance(p, str) or not p or len(p) > MAX_NAME:
                fail(f"expected a body/geom name or 'prefix*', got {got(p)}", name, i)
        out[name] = GroupSpec(name, tuple(pats))
    return out


def _check_initial(v: object) -> dict[str, float]:
    if not isinstance(v, dict):
        fail(f"expected a table, got {got(v)}")
    for k in v:
        if k != "joints":
            fail(f"unknown key {k!r}{suggest(k, ['joints'])}", k)
    raw = v.get("joints", {})
    if not isinstance(raw, dict):
        fail(f"expected a table of joint name = position, got {got(raw)}", "joints")
    if len(raw) > 1000:
        fail(f"expected at most 1000 joints, got {len(raw)}", "joints")
    return {
        str(n): check_number(x, -100.0, 100.0, unit="m or rad", sub=("joints", n))
        for n, x in raw.items()
    }


def _tables(name: str) -> Callable[[object], object]:
    def check(v: object) -> object:
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            fail(f"expected an array of tables ([[{name}]]), got {got(v)}")
        if len(v) > MAX_ENTRIES:
            fail(f"expected at most {MAX_ENTRIES} [[{name}]] entries, got {len(v)}")
        return v

    return check


def _undefined(what: str, name: str, defined: Sequence[str], *key: str | int) -> None:
    shown = choices(defined) if defined else "none"
    fail(f"undefined {what} {name!r}{suggest(name, defined)} (defined: {shown})", *key)


class TaskFile(SpecModel):
    """A whole task file: the tables and arrays of tables, with their cross-references.

    ``model_validate(data, context=FileContext(...))`` checks the references between sections
    (fixtures in phases, capture phases, groups, predicates ending a phase, phase tags, button
    presses for captures) and fills the loader's defaults (predicate names and phases, the
    time-out predicate's time-out, a forbidden-entry's fixtures, the first waypoint's phase).
    """

    task: TaskTable
    mapping: MappingSpec = MappingSpec()
    groups: dict[str, GroupSpec] = {}
    initial: dict[str, float] = {}
    fixtures: tuple[AnyFixture, ...] = ()
    phases: tuple[PhaseSpec, ...] = ()
    success: tuple[AnySuccess, ...] = ()
    failure: tuple[AnyFailure, ...] = ()
    operator: OperatorSpec | None = None
    score: ScoreRubric = DEFAULT_RUBRIC
    link: LinkSpec | None = None
    bilateral: BilateralSpec | None = None

    @classmethod
    def file_keys(cls) -> list[str]:
        return [*super().file_keys(), "include"]  # merged away by the loader

    @model_validator(mode="before")
    @classmethod
    def _composite(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("task"), dict):
            if "steps" in data["task"]:
                for k in data:
                    if k not in ("task", "score", "link") and k in cls.model_fields:
                        fail(f"a composite task (with task.steps) cannot define its own {k}", k)
        return data

    @field_validator("groups", mode="plain")
    @classmethod
    def _groups(cls, v: object) -> dict[str, GroupSpec]:
        return _check_groups(v)

    @field_validator("initial", mode="plain")
    @classmethod
    def _initial(cls, v: object) -> dict[str, float]:
        return _check_initial(v)

    @field_validator("fixtures", "phases", "success", "failure", mode="before")
    @classmethod
    def _arrays(cls, v: object, info: ValidationInfo) -> object:
        return _tables(str(info.field_name))(v)

    @model_validator(mode="after")
    def _references(self, info: ValidationInfo) -> TaskFile:
        ctx = file_context(info)
        fixtures = self._check_fixtures_and_phases()
        success = self._predicates(self.success, "success", ctx)
        failure = self._predicates(self.failure, "failure", ctx)
        seen: dict[str, str] = {}
        for section, preds in (("success", success), ("failure", failure)):
            for i, p in enumerate(preds):
                if p.name in seen:
                    fail(
                        f"duplicate predicate name {p.name!r} (also {seen[p.name]})",
                        section,
                        i,
                        "name",
                    )
                seen[p.name] = f"{section}[{i}]"
        success_names = [p.name for p in success]
        for i, p in enumerate(self.phases):
            if p.predicate is not None and p.predicate not in success_names:
                _undefined(
                    "success predicate", p.predicate, success_names, "phases", i, "predicate"
                )
        operator = self._check_operator(fixtures)
        return self.model_copy(
            update={"success": success, "failure": failure, "operator": operator}
        )

    def _check_fixtures_and_phases(self) -> tuple[FixtureSpec, ...]:
        fixture_names = [f.name for f in self.fixtures]
        for i, f in enumerate(self.fixtures):
            if f.name in fixture_names[:i]:
                fail(f"duplicate fixture name {f.name!r}", "fixtures", i, "name")
        phase_names = [p.name for p in self.phases]
        for i, p in enumerate(self.phases):
            if p.name in phase_names[:i]:
                fail(f"duplicate phase name {p.name!r}", "phases", i, "name")
            for j, n in enumerate(p.fixtures):
                if n not in fixture_names:
                    _undefined("fixture", n, fixture_names, "phases", i, "fixtures", j)
        for i, f in enumerate(self.fixtures):
            if not f.capture:
                continue
            cp = str(f.capture_phase)
            if cp not in phase_names:
                _undefined("phase", cp, phase_names, "fixtures", i, "capture_phase")
            for j, p in enumerate(self.phases[: phase_names.index(cp) + 1]):
                if f.name in p.fixtures:
                    fail(
                        f"fixture {f.name!r} is captured during phase {cp!r} "
                        "and can only be active in a later phase",
                        "phases",
                        j,
                        "fixtures",
                        p.fixtures.index(f.name),
                    )
        return self.fixtures

    def _predicates(
        self, preds: Sequence[PredicateSpec], section: str, ctx: FileContext | None
    ) -> tuple[PredicateSpec, ...]:
        phase_names = [p.name for p in self.phases]
        forbidden = [f.name for f in self.fixtures if f.type is FixtureType.FORBIDDEN]
        out = []
        for i, p in enumerate(preds):
            update: dict[str, Any] = {"name": p.name or f"{p.kind}_{i}"}
            if ctx is not None:
                update["origin"] = f"{ctx.path}: {section}[{i}]"
            if isinstance(p, SuccessSpec):
                if p.phase is not None and p.phase not in phase_names:
                    _undefined("phase", p.phase, phase_names, section, i, "phase")
                if p.phase is None and p.when is When.END and phase_names:
                    update["phase"] = "task" if "task" in phase_names else phase_names[-1]
            else:
                for j, ph in enumerate(p.phases):
                    if ph not in phase_names:
                        _undefined("phase", ph, phase_names, section, i, "phases", j)
            for key in ("group_a", "group_b"):
                g = getattr(p, key, None)
                if isinstance(g, GroupSpec):
                    if g.name not in self.groups:
                        shown = choices(self.groups) if self.groups else "none"
                        fail(
                            f"undefined group {g.name!r}{suggest(g.name, self.groups)} "
                            f"(define it in [groups]; defined: {shown})",
                            section,
                            i,
                            key,
                        )
                    update[key] = self.groups[g.name]
            if isinstance(p, TimeoutSpec) and p.timeout is None:
                update["timeout"] = self.task.timeout
            if isinstance(p, ForbiddenEntrySpec):
                if p.fixtures is None:
                    update["fixtures"] = tuple(forbidden)
                else:
                    for j, n in enumerate(p.fixtures):
                        if n not in forbidden:
                            _undefined("forbidden fixture", n, forbidden, section, i, "fixtures", j)
            out.append(p.model_copy(update=update))
        return tuple(out)

    def _check_operator(self, fixtures: Sequence[FixtureSpec]) -> OperatorSpec | None:
        op = self.operator
        if op is None:
            return None
        phase_names = [p.name for p in self.phases]
        waypoints = list(op.waypoints)
        phase_index = -1
        pressed = False
        for i, w in enumerate(waypoints):
            key = ("operator", "waypoints", i)
            if w.phase is not None:
                if w.phase not in phase_names:
                    _undefined("phase", w.phase, phase_names, *key, "phase")
                j = phase_names.index(w.phase)
                if j < phase_index:
                    fail(
                        f"expected phases in the order of [[phases]] ({choices(phase_names)}), "
                        f"got {w.phase!r} after {phase_names[phase_index]!r}",
                        *key,
                        "phase",
                    )
                phase_index = j
            elif i == 0 and phase_names:
                waypoints[0] = w.model_copy(update={"phase": phase_names[0]})
                phase_index = 0
            releasing = w.clutch_pressed is False and pressed
            if w.clutch_pressed is not None:
                pressed = w.clutch_pressed
            if w.point is not None and (pressed or releasing):
                fail(
                    "expected 'master' coordinates while the clutch is pressed or being released "
                    "(slave positions are not mapped then)",
                    *key,
                    w.position_key,
                )
        op = op.model_copy(update={"waypoints": tuple(waypoints)}).expanded()
        for p in self.phases:
            need = [
                (f.name, f.n_points) for f in fixtures if f.capture and f.capture_phase == p.name
            ]
            if not need:
                continue
            presses = sum(1 for w in op.waypoints if w.button and waypoint_phase(op, w.t) == p.name)
            total = sum(n for _, n in need)
            if presses != total:
                detail = ", ".join(f"{n!r}: {k}" for n, k in need)
                fail(
                    f"expected {total} button press(es) during phase {p.name!r} for the "
                    f"captured fixtures ({detail}), got {presses}",
                    "operator",
                    "waypoints",
                )
        return op


def __getattr__(name: str) -> Any:
    """``load_task`` / ``load_tasks`` moved to :mod:`hapto_sim.tasks.loader` (old imports)."""
    if name in ("load_task", "load_tasks"):
        from hapto_sim.tasks import loader

        return getattr(loader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [  # the schema's public names, re-exported from its modules
    "BallAndSocketSpec",
    "BilateralSpec",
    "BodyDisplacementSpec",
    "BodyDistanceSpec",
    "BoxRegionSpec",
    "CapsuleRegionSpec",
    "CircleSpec",
    "ClearanceSpec",
    "CollisionSpec",
    "FAILURE_KINDS",
    "FIXTURE_KINDS",
    "FORBIDDEN_KINDS",
    "FailureSpec",
    "FileContext",
    "FixtureKind",
    "FixtureSpec",
    "FixtureType",
    "FloatArray",
    "ForbiddenEntrySpec",
    "ForbiddenSpec",
    "GUIDANCE_KINDS",
    "GroupSpec",
    "GuidanceSpec",
    "HorizontalLineSpec",
    "Interpolation",
    "JointDisplacementSpec",
    "JointRotationSpec",
    "KIND_POINTS",
    "LineSpec",
    "MAX_STEPS",
    "MappingSpec",
    "MeshRegionSpec",
    "OperatorSpec",
    "PREDICATE_KINDS",
    "PhaseEnd",
    "PhaseSpec",
    "PointRef",
    "PolylineSpec",
    "PredicateSpec",
    "ResolveSite",
    "Role",
    "Rotation",
    "SUCCESS_KINDS",
    "SiteNearSpec",
    "SlopedLineSpec",
    "SphereRegionSpec",
    "SuccessSpec",
    "TaskFile",
    "TaskFileError",
    "TaskSpec",
    "TaskTable",
    "TimeoutSpec",
    "Tool",
    "ValveSaturationSpec",
    "Vec3",
    "SweepSpec",
    "WaypointSpec",
    "When",
    "geom_trimesh",
    "waypoint_phase",
]
