"""Live-line task files: the TOML schema and its loader (Sections 4.2–4.3, Fig. 4.3).

A task is data: one TOML file (stdlib ``tomllib``) loaded into a frozen, validated
:class:`TaskSpec`. The loader is strict: an unknown key, a wrong type, a missing required field,
a bad enum value, a vector of the wrong length, a non-finite number or a reference to an
undefined fixture, phase, group or predicate raises :class:`TaskFileError` with one message that
names the file, the key path and what was expected, e.g.::

    tasks/c_pull.toml: fixtures[1].tolerence: unknown key 'tolerence' (did you mean 'tolerance'?)
    tasks/c_pull.toml: phases[2].fixtures[0]: undefined fixture 'pul_line' (defined: 'pull_line')
    tasks/c_pull.toml: line 7, column 12: invalid TOML: Invalid value

All positions are in SLAVE (world, MuJoCo) coordinates [m] unless a key says ``master``. The full
reference, with an example, is ``docs/task-files.md``; in short:

``[task]``
    ``name`` (identifier, required), ``title``, ``description``, ``scene`` (MJCF path relative to
    ``models/``, required), ``tool`` (``"hook" | "u_tool" | "socket_wrench"``, required),
    ``timeout`` [s] (required), ``control_rate`` [Hz] (1000), ``seed`` (0). A *composite* task
    (changing a broken insulator: (c), (d), (b), (a) in sequence) has ``steps = ["file.toml" |
    "task_name", ...]`` (relative to its own directory) instead, and no other tables; its steps
    are loaded too (:attr:`TaskSpec.steps`); each keeps its own scene (tool head).
``[mapping]``
    ``scale`` [-] (1), ``rotation`` (wxyz quaternion or 3×3, identity), ``offset`` ([x, y, z] [m]
    or ``"auto"``; default [0, 0, 0]), ``anchor_site`` (required with ``"auto"``: the master point
    ``master_anchor`` (default [0, 0, 0], the workspace centre) maps onto this site).
``[groups]``
    ``group_name = ["body_or_geom_name", "prefix*", ...]`` — sets of bodies/geoms for the
    ``collision`` and ``clearance`` predicates.
``[[fixtures]]``
    ``name``, ``type`` (``"guidance" | "forbidden"``), ``kind`` (guidance: ``line``,
    ``horizontal_line``, ``sloped_line``, ``circle``, ``polyline``, ``ball_and_socket``;
    forbidden: ``sphere``, ``capsule``, ``box``, ``mesh``), ``mode`` (``"impedance" |
    "admittance"``, impedance). Geometry from exactly one of ``points = [[x, y, z], ...]``,
    ``sites = ["site", ...]`` (+ optional ``offsets``), or ``capture = true`` with
    ``capture_phase`` (points from stylus-button presses during that phase), plus kind-specific
    keys (``normal``; ``radius``; ``half_extents``, ``rotation``; ``file`` or ``geom``;
    ``heading``, ``length``, ``slope`` [rad]; ``approach``, ``lift``, ``away``, ``drop``;
    ``n_points``) and the spring: ``stiffness`` [N/m], ``tolerance`` [m], ``damping`` [N·s/m],
    ``max_force`` [N], ``damping_ramp`` [m] (defaults of :class:`SpringParams`; tolerance 0 for
    forbidden regions).
``[[phases]]``
    ``name`` (identifier), ``instructions``, ``fixtures`` (names active in the phase), ``until``
    (``"operator"``: the operator's phase tags decide; ``"duration"`` with ``duration`` [s];
    ``"predicate"`` with ``predicate`` = the name of a ``[[success]]`` predicate).
``[[success]]`` / ``[[failure]]``
    ``kind`` plus its keys (see the per-kind classes below), optional ``name``; success
    predicates have ``when = "end" | "any"`` and ``phase`` (the phase at whose end ``"end"`` is
    judged; default ``"task"`` if defined, else the last phase); failure predicates may have
    ``phases`` (only counted during these phases).
``[operator]``
    ``interpolation`` (``"minjerk" | "linear"``), ``tremor_amplitude`` [m RMS per axis, master],
    ``tremor_frequency`` [Hz] (a number or a band [lo, hi], default [8, 12]),
    ``drift_amplitude`` [m RMS per axis, master], ``drift_time_constant`` [s], ``button_hold``
    [s], and ``[[operator.waypoints]]`` with ``t`` [s], a position (``position`` [m, slave],
    ``site`` + ``offset`` [m, slave], or ``master`` [m, master coordinates]), ``phase`` (tag),
    ``button`` (press the stylus button at ``t``), ``clutch`` (engaged from ``t`` on).
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import MappingProxyType
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.master import WorkspaceMapping, as_rotation_matrix
from hapto_sim.paths import MODELS_DIR
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    CirclePath,
    Fixture,
    FixtureMode,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    PathKind,
    PolylinePath,
    SphereRegion,
    SpringParams,
    path_from_points,
)

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
ResolveSite = Callable[[str], FloatArray]


class TaskFileError(InvalidInput):
    """A task file is malformed: names the file, the key path (or line) and what was expected."""

    def __init__(
        self, path: Path | str | None, key: str | None, message: str, *, line: int | None = None
    ) -> None:
        """Create the error.

        Args:
            path: The task file (``None`` if unknown).
            key: Key path inside the file, e.g. ``fixtures[1].tolerance`` (``None`` for the file).
            message: What was expected / what is wrong.
            line: Line number for TOML syntax errors.
        """
        self.path = None if path is None else Path(path)
        self.key = key
        self.line = line
        self.message = message
        parts = [str(self.path) if self.path is not None else "<task>"]
        if key:
            parts.append(key)
        parts.append(message)
        super().__init__(": ".join(parts))


# ---------------------------------------------------------------------------------------------
# Enumerations
# ---------------------------------------------------------------------------------------------
class Tool(StrEnum):
    """Hot-stick tool heads (``models/tools/``)."""

    HOOK = "hook"
    U_TOOL = "u_tool"
    SOCKET_WRENCH = "socket_wrench"


class FixtureType(StrEnum):
    """Guidance (stay on a path) or forbidden region (keep out), Section 2.2."""

    GUIDANCE = "guidance"
    FORBIDDEN = "forbidden"


class FixtureKind(StrEnum):
    """Geometry of a fixture (Fig. 4.3 paths; keep-out regions)."""

    LINE = "line"
    HORIZONTAL_LINE = "horizontal_line"
    SLOPED_LINE = "sloped_line"
    CIRCLE = "circle"
    POLYLINE = "polyline"
    BALL_AND_SOCKET = "ball_and_socket"
    SPHERE = "sphere"
    CAPSULE = "capsule"
    BOX = "box"
    MESH = "mesh"


GUIDANCE_KINDS = frozenset(
    {
        FixtureKind.LINE,
        FixtureKind.HORIZONTAL_LINE,
        FixtureKind.SLOPED_LINE,
        FixtureKind.CIRCLE,
        FixtureKind.POLYLINE,
        FixtureKind.BALL_AND_SOCKET,
    }
)
FORBIDDEN_KINDS = frozenset(
    {FixtureKind.SPHERE, FixtureKind.CAPSULE, FixtureKind.BOX, FixtureKind.MESH}
)


class PhaseEnd(StrEnum):
    """What ends a phase."""

    OPERATOR = "operator"
    """The operator decides (scripted: its waypoint phase tags; a person: the UI)."""
    DURATION = "duration"
    """After ``duration`` [s]."""
    PREDICATE = "predicate"
    """As soon as the named success predicate holds."""


class When(StrEnum):
    """When a success predicate must hold."""

    END = "end"
    """At the end of its phase (default: the ``task`` phase)."""
    ANY = "any"
    """At any time during the run (latched)."""


class Interpolation(StrEnum):
    """Interpolation of the scripted operator between waypoints."""

    MINJERK = "minjerk"
    LINEAR = "linear"


class Role(StrEnum):
    """Success or failure predicate."""

    SUCCESS = "success"
    FAILURE = "failure"


# ---------------------------------------------------------------------------------------------
# Spec dataclasses
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointRef:
    """A point in slave (world) coordinates: literal, or a site's position plus an offset."""

    position: Vec3 | None = None
    """Literal position [m]."""
    site: str | None = None
    """Site name whose position (at the start of the run) is used."""
    offset: Vec3 = (0.0, 0.0, 0.0)
    """Added to the site position [m] (world axes)."""

    def resolve(self, resolve_site: ResolveSite | None = None) -> FloatArray:
        """The point [m]; ``resolve_site(name)`` gives a site's world position."""
        if self.site is None:
            return np.array(self.position, dtype=np.float64)
        if resolve_site is None:
            raise InvalidInput(f"site {self.site!r} needs a resolve_site function")
        base = np.asarray(resolve_site(self.site), dtype=np.float64).reshape(3)
        return base + np.array(self.offset)


@dataclass(frozen=True)
class MappingSpec:
    """Master → slave workspace mapping ``p_s = o + s · R · p_m`` (Fig. 4.1)."""

    scale: float = 1.0
    """s [-], slave metres per master metre."""
    rotation: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    """R, 3×3 (master axes in slave axes)."""
    offset: Vec3 | None = (0.0, 0.0, 0.0)
    """o [m]; ``None`` means "auto" (from :attr:`anchor_site`)."""
    anchor_site: str | None = None
    """With ``offset = "auto"``: the site onto which :attr:`master_anchor` maps."""
    master_anchor: Vec3 = (0.0, 0.0, 0.0)
    """Master point [m] mapped onto the anchor site (default: the workspace centre)."""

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


@dataclass(frozen=True)
class GroupSpec:
    """A named set of bodies/geoms: exact names, or ``prefix*`` patterns."""

    name: str
    patterns: tuple[str, ...]


#: Number of points each kind takes (``None``: variable, polyline).
KIND_POINTS: Mapping[FixtureKind, int | None] = {
    FixtureKind.LINE: 2,
    FixtureKind.HORIZONTAL_LINE: 2,
    FixtureKind.SLOPED_LINE: 2,
    FixtureKind.CIRCLE: 2,
    FixtureKind.POLYLINE: None,
    FixtureKind.BALL_AND_SOCKET: 5,
    FixtureKind.SPHERE: 1,
    FixtureKind.CAPSULE: 2,
    FixtureKind.BOX: 1,
    FixtureKind.MESH: 0,
}


@dataclass(frozen=True, kw_only=True)
class FixtureSpec:
    """One ``[[fixtures]]`` entry; geometry in slave (world) coordinates."""

    name: str
    type: FixtureType
    kind: FixtureKind
    mode: FixtureMode = FixtureMode.IMPEDANCE
    points: tuple[PointRef, ...] = ()
    """Literal or site points (empty when captured, or for a mesh)."""
    capture: bool = False
    """True: the points come from stylus-button presses during :attr:`capture_phase`."""
    capture_phase: str | None = None
    n_points: int = 0
    """Number of points the geometry takes (literal, site or captured)."""
    spring: SpringParams = field(default_factory=SpringParams)
    normal: Vec3 = (0.0, 0.0, 1.0)
    """Circle plane normal."""
    radius: float | None = None
    """Sphere/capsule radius [m]."""
    half_extents: Vec3 | None = None
    """Box half sizes [m]."""
    rotation: tuple[Vec3, Vec3, Vec3] | None = None
    """Box (or mesh file) axes in world axes, 3×3."""
    file: Path | None = None
    """Mesh file (absolute; given relative to models/)."""
    geom: str | None = None
    """Model geom whose mesh/shape is the region (extracted by the caller)."""
    heading: float | None = None
    """Sloped/horizontal line or ball-and-socket heading [rad] about z from +x."""
    length: float | None = None
    """Sloped/horizontal line length [m]."""
    slope: float | None = None
    """Sloped line elevation angle [rad] (> 0 rising)."""
    approach: float | None = None
    """Ball-and-socket segment lengths [m] (with one start point)."""
    lift: float | None = None
    away: float | None = None
    drop: float | None = None

    @property
    def path_kind(self) -> PathKind | None:
        """:class:`PathKind` for the :class:`~hapto_sim.virtual_fixtures.FixtureBuilder`
        (guidance)."""
        return {
            FixtureKind.LINE: PathKind.LINE,
            FixtureKind.SLOPED_LINE: PathKind.LINE,
            FixtureKind.HORIZONTAL_LINE: PathKind.HORIZONTAL_LINE,
            FixtureKind.CIRCLE: PathKind.CIRCLE,
            FixtureKind.POLYLINE: PathKind.POLYLINE,
            FixtureKind.BALL_AND_SOCKET: PathKind.BALL_AND_SOCKET,
        }.get(self.kind)

    def resolve_points(self, resolve_site: ResolveSite | None = None) -> list[FloatArray]:
        """World positions [m] of the literal/site points (empty for captured fixtures)."""
        return [p.resolve(resolve_site) for p in self.points]

    def build(
        self,
        points: Sequence[FloatArray] | None = None,
        *,
        resolve_site: ResolveSite | None = None,
        mesh: Any = None,
        model: Any = None,
        data: Any = None,
    ) -> Fixture:
        """The fixture in SLAVE coordinates (move it to master with ``transformed``).

        Args:
            points: The geometry points [m, world]: captured points for a captured fixture;
                if ``None``, the literal/site points (via ``resolve_site``).
            resolve_site: Site positions, for site points.
            mesh: A ``trimesh.Trimesh`` in world coordinates for a ``geom`` mesh region; if
                ``None`` it is taken from ``model``/``data`` (:func:`geom_trimesh`). A ``file``
                mesh is loaded here.
            model: ``mujoco.MjModel``, for a ``geom`` mesh region.
            data: ``mujoco.MjData`` (after ``mj_forward``), for a ``geom`` mesh region.

        Raises:
            InvalidParameter: On a wrong number of points or degenerate geometry.
        """
        pts = self.resolve_points(resolve_site) if points is None else list(points)
        if self.type is FixtureType.GUIDANCE:
            return GuidanceFixture(
                path=self._path(pts), spring=self.spring, mode=self.mode, name=self.name
            )
        if mesh is None and self.geom is not None and model is not None and data is not None:
            mesh = geom_trimesh(model, data, self.geom)
        return ForbiddenRegionFixture(
            region=self._region(pts, mesh), spring=self.spring, mode=self.mode, name=self.name
        )

    def _path(self, pts: list[FloatArray]) -> Any:
        k = self.kind
        if len(pts) == 1 and k in (FixtureKind.SLOPED_LINE, FixtureKind.HORIZONTAL_LINE):
            slope = 0.0 if k is FixtureKind.HORIZONTAL_LINE else math.tan(float(self.slope or 0))
            return LinePath.sloped(pts[0], float(self.heading), float(self.length), slope)
        if len(pts) == 1 and k is FixtureKind.BALL_AND_SOCKET:
            return PolylinePath.ball_and_socket(
                pts[0],
                approach=float(self.approach),
                lift=float(self.lift),
                away=float(self.away),
                drop=float(self.drop),
                heading=float(self.heading or 0.0),
            )
        if k is FixtureKind.CIRCLE:
            if len(pts) != 2:
                raise InvalidParameter(f"circle needs 2 points, got {len(pts)}")
            # The circle lies in the plane through the perimeter point, where the tool works
            # (e.g. a crank's handle); the centre is moved along the normal onto that plane, so
            # it can be captured above an obstacle (the bolt's end).
            n = np.asarray(self.normal, dtype=np.float64)
            n = n / np.linalg.norm(n)
            centre = pts[0] + float((pts[1] - pts[0]) @ n) * n
            return CirclePath.from_centre_and_point(centre, pts[1], self.normal)
        return path_from_points(self.path_kind, pts)  # type: ignore[arg-type]

    def _region(self, pts: list[FloatArray], mesh: Any) -> Any:
        k = self.kind
        need = KIND_POINTS[k]
        if need and len(pts) != need:
            raise InvalidParameter(f"{k.value} needs {need} point(s), got {len(pts)}")
        if k is FixtureKind.SPHERE:
            return SphereRegion(pts[0], float(self.radius))
        if k is FixtureKind.CAPSULE:
            return CapsuleRegion(pts[0], pts[1], float(self.radius))
        if k is FixtureKind.BOX:
            rot = None if self.rotation is None else np.array(self.rotation)
            return BoxRegion(pts[0], np.array(self.half_extents), rot)
        if mesh is None:
            if self.file is None:
                raise InvalidParameter(f"mesh fixture {self.name!r} needs the mesh of its geom")
            import trimesh

            mesh = trimesh.load(self.file, force="mesh")
            if self.rotation is not None:
                mesh.vertices = np.asarray(mesh.vertices) @ np.array(self.rotation).T
        from hapto_sim.virtual_fixtures.mesh_region import MeshRegion  # needs trimesh: lazily

        return MeshRegion(mesh)


def geom_trimesh(model: Any, data: Any, geom: str) -> Any:
    """World-frame triangle mesh of a model geom, for a ``mesh`` forbidden region.

    Mesh geoms give their (compiled) mesh, or its convex hull if it is not watertight (MuJoCo
    collides with the hull anyway); boxes, spheres, capsules, cylinders and ellipsoids are
    tessellated with ``trimesh.creation``.

    Args:
        model: ``mujoco.MjModel``.
        data: ``mujoco.MjData`` with current ``geom_xpos`` / ``geom_xmat`` (after mj_forward).
        geom: Geom name.

    Raises:
        InvalidInput: If there is no such geom or its type has no closed surface (plane, ...).
    """
    import mujoco
    import trimesh

    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if gid < 0:
        raise InvalidInput(f"no geom named {geom!r} in the model")
    gtype = int(model.geom_type[gid])
    size = np.asarray(model.geom_size[gid], dtype=np.float64)
    g = mujoco.mjtGeom
    if gtype == int(g.mjGEOM_MESH):
        mid = int(model.geom_dataid[gid])
        va, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        local = trimesh.Trimesh(
            vertices=np.array(model.mesh_vert[va : va + nv], dtype=np.float64),
            faces=np.array(model.mesh_face[fa : fa + nf]),
            process=True,
        )
        if not local.is_watertight:
            local = local.convex_hull
    elif gtype == int(g.mjGEOM_BOX):
        local = trimesh.creation.box(extents=2.0 * size)
    elif gtype == int(g.mjGEOM_SPHERE):
        local = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif gtype == int(g.mjGEOM_CAPSULE):
        local = trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 8])
    elif gtype == int(g.mjGEOM_CYLINDER):
        local = trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    elif gtype == int(g.mjGEOM_ELLIPSOID):
        local = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        local.vertices = np.asarray(local.vertices) * size
    else:
        raise InvalidInput(f"geom {geom!r} has no closed surface for a mesh region")
    rot = np.asarray(data.geom_xmat[gid], dtype=np.float64).reshape(3, 3)
    pos = np.asarray(data.geom_xpos[gid], dtype=np.float64)
    vertices = np.asarray(local.vertices) @ rot.T + pos
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(local.faces), process=False)


@dataclass(frozen=True)
class PhaseSpec:
    """One ``[[phases]]`` entry (approach, task, return, or custom)."""

    name: str
    instructions: str = ""
    """Shown to trainees."""
    fixtures: tuple[str, ...] = ()
    """Fixtures active during the phase."""
    until: PhaseEnd = PhaseEnd.OPERATOR
    duration: float | None = None
    """[s], for ``until = "duration"``."""
    predicate: str | None = None
    """Success predicate name, for ``until = "predicate"``."""


@dataclass(frozen=True, kw_only=True)
class PredicateSpec:
    """Common part of success and failure predicates."""

    name: str
    """Unique among the task's predicates (default ``<kind>_<index>``)."""
    kind: str
    role: Role
    when: When = When.END
    """Success: at the end of :attr:`phase`, or at any time. Failure: always ``any`` (set by
    the loader; failure predicates are running checks whatever this says)."""
    phase: str | None = None
    """Success with ``when = "end"``: the phase at whose end it is judged (``None``: the end of
    the run)."""
    phases: tuple[str, ...] = ()
    """Failure: only counted during these phases (empty: always)."""
    origin: str = ""
    """``file: key`` of the entry, for error messages."""


@dataclass(frozen=True, kw_only=True)
class JointDisplacementSpec(PredicateSpec):
    """Joint moved by at least ``min`` [m] or [rad] from its initial value."""

    joint: str
    min: float
    """A negative value asks for motion in the negative direction (``d <= min``)."""
    abs: bool = False
    """Use |d| instead of the signed displacement."""


@dataclass(frozen=True, kw_only=True)
class JointRotationSpec(PredicateSpec):
    """Hinge rotated by at least ``min_deg`` [deg] from its initial angle (sign as above)."""

    joint: str
    min_deg: float
    abs: bool = False


@dataclass(frozen=True, kw_only=True)
class BodyDistanceSpec(PredicateSpec):
    """Distance between a body origin and another body or a site within [min, max] [m]."""

    body_a: str
    body_b: str | None = None
    site: str | None = None
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True, kw_only=True)
class BodyDisplacementSpec(PredicateSpec):
    """Body origin moved by at least ``min`` [m] (along ``axis`` if given, signed)."""

    body: str
    axis: Vec3 | None = None
    """Unit direction in world axes (normalised by the loader)."""
    min: float


@dataclass(frozen=True, kw_only=True)
class SiteNearSpec(PredicateSpec):
    """Two sites within ``max`` [m]."""

    site_a: str
    site_b: str
    max: float


@dataclass(frozen=True, kw_only=True)
class CollisionSpec(PredicateSpec):
    """A contact between the two groups penetrating deeper than ``min_depth`` [m]."""

    group_a: GroupSpec
    group_b: GroupSpec
    min_depth: float = 0.0


@dataclass(frozen=True, kw_only=True)
class ForbiddenEntrySpec(PredicateSpec):
    """The tool tip inside a forbidden fixture region by more than ``margin`` [m]."""

    fixtures: tuple[str, ...]
    """Forbidden fixtures checked (default: all of them)."""
    margin: float = 0.0
    site: str | None = None
    """Tool-tip site (``None``: the caller passes ``extra["tool_tip"]``)."""


@dataclass(frozen=True, kw_only=True)
class ValveSaturationSpec(PredicateSpec):
    """Fraction of samples with any valve at |u| >= ``threshold_v`` exceeds ``max_fraction``."""

    max_fraction: float
    threshold_v: float = 9.9
    actuators: tuple[str, ...] = ()
    """Actuators read from ``data.ctrl`` (empty: all, unless ``extra["valve_voltages"]``)."""


@dataclass(frozen=True, kw_only=True)
class TimeoutSpec(PredicateSpec):
    """The run reached ``timeout`` [s] (default: the task's timeout)."""

    timeout: float


@dataclass(frozen=True, kw_only=True)
class ClearanceSpec(PredicateSpec):
    """Distance between the two groups (e.g. stick vs energised parts) below ``min`` [m]."""

    group_a: GroupSpec
    group_b: GroupSpec
    min: float
    every: float = 0.01
    """Sampling interval [s] (mj_geomDistance over all geom pairs is not free)."""


@dataclass(frozen=True)
class WaypointSpec:
    """One scripted-operator waypoint."""

    t: float
    """Time [s]."""
    point: PointRef | None = None
    """Slave (world) position; ``None`` when :attr:`master` is given."""
    master: Vec3 | None = None
    """Hand position in master coordinates [m] (e.g. while the clutch is open)."""
    phase: str | None = None
    """Phase tag: the phase in progress from ``t`` on."""
    button: bool = False
    """Press the stylus button at ``t`` (point capture)."""
    clutch: bool | None = None
    """Clutch engaged (True) or open (False) from ``t`` on; ``None``: unchanged."""


@dataclass(frozen=True)
class OperatorSpec:
    """The scripted operator of the headless checks."""

    waypoints: tuple[WaypointSpec, ...]
    interpolation: Interpolation = Interpolation.MINJERK
    tremor_amplitude: float = 0.0
    """Physiological tremor, RMS per axis [m, master]."""
    tremor_frequency: tuple[float, float] = (8.0, 12.0)
    """Tremor band [Hz] (8–12 Hz physiological); equal ends: one frequency."""
    drift_amplitude: float = 0.0
    """Slow drift (Ornstein–Uhlenbeck), stationary RMS per axis [m, master]."""
    drift_time_constant: float = 2.0
    """Drift correlation time [s]."""
    button_hold: float = 0.05
    """How long a button press is held down [s]."""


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
    """Sub-tasks of a composite task, run in order on one session."""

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
# Reading helpers
# ---------------------------------------------------------------------------------------------
_MISSING: Any = object()
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _got(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (str, int, float)):
        return repr(value)
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def _suggest(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _choices(options: Iterable[str]) -> str:
    return ", ".join(repr(o) for o in options)


class _Ctx:
    """The file being read."""

    def __init__(self, path: Path, models_dir: Path) -> None:
        self.path = path
        self.models_dir = models_dir

    def fail(self, key: str | None, message: str) -> NoReturn:
        raise TaskFileError(self.path, key, message)

    def origin(self, key: str) -> str:
        return f"{self.path}: {key}"


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Table:
    """A TOML table with its key path; checks unknown keys on construction."""

    def __init__(self, ctx: _Ctx, data: object, key: str, allowed: Iterable[str]) -> None:
        self.ctx = ctx
        self.key = key
        if not isinstance(data, dict):
            ctx.fail(key or None, f"expected a table, got {_got(data)}")
        self.d: dict[str, Any] = data
        allowed = set(allowed)
        for k in data:
            if k not in allowed:
                ctx.fail(self.k(k), f"unknown key {k!r}{_suggest(k, allowed)}")

    def k(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def has(self, name: str) -> bool:
        return name in self.d

    def fail(self, name: str, message: str) -> NoReturn:
        self.ctx.fail(self.k(name), message)

    def _raw(self, name: str, default: Any, what: str) -> Any:
        if name in self.d:
            return self.d[name]
        if default is _MISSING:
            where = (
                (f"[{self.key}]" if "[" not in self.key else self.key) if self.key else "the file"
            )
            self.ctx.fail(self.k(name), f"missing required key {name!r} ({what}) in {where}")
        return default

    def str(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        choices: Iterable[str] | None = None,
        ident: bool = False,
    ) -> Any:
        opts = None if choices is None else list(choices)
        what = "a string" if opts is None else f"one of {_choices(opts)}"
        v = self._raw(name, default, what)
        if v is default and name not in self.d:
            return v
        if not isinstance(v, str):
            self.fail(name, f"expected {what}, got {_got(v)}")
        if opts is not None and v not in opts:
            self.fail(name, f"expected one of {_choices(opts)}, got {v!r}{_suggest(v, opts)}")
        if ident and not _IDENT.match(v):
            self.fail(name, f"expected an identifier (letters, digits, '_'), got {v!r}")
        return v

    def num(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        unit: str = "",
    ) -> Any:
        v = self._raw(name, default, f"a number{unit}")
        if v is default and name not in self.d:
            return v
        return _check_num(self.ctx, self.k(name), v, gt=gt, ge=ge, le=le)

    def int(self, name: str, default: Any = _MISSING, *, ge: int | None = None) -> Any:
        v = self._raw(name, default, "an integer")
        if v is default and name not in self.d:
            return v
        if not isinstance(v, int) or isinstance(v, bool):
            self.fail(name, f"expected an integer, got {_got(v)}")
        if ge is not None and v < ge:
            self.fail(name, f"expected an integer >= {ge}, got {v}")
        return v

    def bool(self, name: str, default: Any = _MISSING) -> Any:
        v = self._raw(name, default, "true or false")
        if name not in self.d:
            return v
        if not isinstance(v, bool):
            self.fail(name, f"expected true or false, got {_got(v)}")
        return v

    def vec(self, name: str, n: int = 3, default: Any = _MISSING) -> Any:
        v = self._raw(name, default, f"{n} numbers")
        if v is default and name not in self.d:
            return v
        return _check_vec(self.ctx, self.k(name), v, n)

    def str_list(self, name: str, default: Any = _MISSING) -> Any:
        v = self._raw(name, default, "an array of strings")
        if v is default and name not in self.d:
            return v
        if not isinstance(v, list):
            self.fail(name, f"expected an array of strings, got {_got(v)}")
        for i, item in enumerate(v):
            if not isinstance(item, str):
                self.ctx.fail(f"{self.k(name)}[{i}]", f"expected a string, got {_got(item)}")
        return tuple(v)

    def table_list(self, name: str) -> list[Any]:
        v = self.d.get(name, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.fail(name, f"expected an array of tables ([[{name}]]), got {_got(v)}")
        return v


def _check_num(
    ctx: _Ctx,
    key: str,
    v: object,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
) -> float:
    if not _is_num(v):
        ctx.fail(key, f"expected a number, got {_got(v)}")
    x = float(v)  # type: ignore[arg-type]
    if not math.isfinite(x):
        ctx.fail(key, f"expected a finite number, got {v!r}")
    if gt is not None and not x > gt:
        ctx.fail(key, f"expected a number > {gt:g}, got {v!r}")
    if ge is not None and not x >= ge:
        ctx.fail(key, f"expected a number >= {ge:g}, got {v!r}")
    if le is not None and not x <= le:
        ctx.fail(key, f"expected a number <= {le:g}, got {v!r}")
    return x


def _check_vec(ctx: _Ctx, key: str, v: object, n: int) -> tuple[float, ...]:
    shape = "[x, y, z]" if n == 3 else ("[w, x, y, z]" if n == 4 else f"of {n}")
    if not isinstance(v, list):
        ctx.fail(key, f"expected an array of {n} numbers {shape}, got {_got(v)}")
    if len(v) != n:
        ctx.fail(key, f"expected an array of {n} numbers {shape}, got {_got(v)}")
    return tuple(_check_num(ctx, f"{key}[{i}]", x) for i, x in enumerate(v))


def _check_rotation(ctx: _Ctx, key: str, v: object) -> tuple[Vec3, Vec3, Vec3]:
    what = "a quaternion [w, x, y, z] or a 3x3 array of rows"
    if isinstance(v, list) and len(v) == 4 and all(_is_num(x) for x in v):
        arr = np.array(_check_vec(ctx, key, v, 4))
    elif isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) for r in v):
        arr = np.array([_check_vec(ctx, f"{key}[{i}]", r, 3) for i, r in enumerate(v)])
    else:
        ctx.fail(key, f"expected {what}, got {_got(v)}")
    try:
        mat = as_rotation_matrix(arr, key)
    except InvalidParameter as exc:
        ctx.fail(key, f"expected {what}: {exc}")
    return tuple(tuple(float(x) for x in row) for row in mat)  # type: ignore[return-value]


def _check_names(
    ctx: _Ctx, key: str, names: Sequence[str], defined: Sequence[str], what: str
) -> None:
    for i, n in enumerate(names):
        if n not in defined:
            shown = _choices(defined) if defined else "none"
            ctx.fail(
                f"{key}[{i}]",
                f"undefined {what} {n!r}{_suggest(n, defined)} (defined: {shown})",
            )


# ---------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------
_TASK_KEYS = (
    "name",
    "title",
    "description",
    "scene",
    "tool",
    "timeout",
    "control_rate",
    "seed",
    "steps",
)
_TOP_KEYS = (
    "task", "mapping", "groups", "initial", "fixtures", "phases", "success", "failure", "operator",
)  # fmt: skip


def _read_scene(ctx: _Ctx, t: _Table) -> tuple[str, Path]:
    scene = t.str("scene")
    if not scene.endswith(".xml"):
        t.fail("scene", f"expected an MJCF file (.xml) relative to models/, got {scene!r}")
    path = (ctx.models_dir / scene).resolve()
    if not path.is_file():
        t.fail("scene", f"expected an MJCF file relative to {ctx.models_dir}, {scene!r} not found")
    return scene, path


def _read_mapping(ctx: _Ctx, raw: object) -> MappingSpec:
    t = _Table(ctx, raw, "mapping", ("scale", "rotation", "offset", "anchor_site", "master_anchor"))
    scale = t.num("scale", 1.0, gt=0.0)
    rot = MappingSpec().rotation
    if t.has("rotation"):
        rot = _check_rotation(ctx, "mapping.rotation", t.d["rotation"])
    offset_raw = t.d.get("offset", [0.0, 0.0, 0.0])
    anchor = t.str("anchor_site", None)
    if offset_raw == "auto":
        if anchor is None:
            t.fail(
                "anchor_site", "missing required key 'anchor_site' (a site name) for offset 'auto'"
            )
        offset = None
    elif isinstance(offset_raw, str):
        t.fail("offset", f"expected 3 numbers [x, y, z] or 'auto', got {offset_raw!r}")
    else:
        offset = _check_vec(ctx, "mapping.offset", offset_raw, 3)
        if anchor is not None:
            t.fail("anchor_site", "only used with offset = 'auto'")
    master_anchor = t.vec("master_anchor", 3, (0.0, 0.0, 0.0))
    return MappingSpec(scale, rot, offset, anchor, master_anchor)


def _read_groups(ctx: _Ctx, raw: object) -> dict[str, GroupSpec]:
    if not isinstance(raw, dict):
        ctx.fail("groups", f"expected a table of name = [patterns], got {_got(raw)}")
    groups: dict[str, GroupSpec] = {}
    t = _Table(ctx, raw, "groups", raw.keys())
    for name in raw:
        if not _IDENT.match(name):
            ctx.fail(f"groups.{name}", "expected an identifier as group name")
        pats = t.str_list(name)
        if not pats:
            ctx.fail(f"groups.{name}", "expected a non-empty array of body/geom names")
        groups[name] = GroupSpec(name, pats)
    return groups


_SPRING_KEYS = ("stiffness", "tolerance", "damping", "max_force", "damping_ramp")
_FIXTURE_KEYS = (
    "name",
    "type",
    "kind",
    "mode",
    "points",
    "sites",
    "offsets",
    "capture",
    "capture_phase",
    "n_points",
    "normal",
    "radius",
    "half_extents",
    "rotation",
    "file",
    "geom",
    "heading",
    "length",
    "slope",
    "approach",
    "lift",
    "away",
    "drop",
    *_SPRING_KEYS,
)
#: Kind-specific keys (all other kinds reject them).
_KIND_KEYS: Mapping[FixtureKind, frozenset[str]] = {
    FixtureKind.LINE: frozenset(),
    FixtureKind.HORIZONTAL_LINE: frozenset({"heading", "length"}),
    FixtureKind.SLOPED_LINE: frozenset({"heading", "length", "slope"}),
    FixtureKind.CIRCLE: frozenset({"normal"}),
    FixtureKind.POLYLINE: frozenset({"n_points"}),
    FixtureKind.BALL_AND_SOCKET: frozenset({"heading", "approach", "lift", "away", "drop"}),
    FixtureKind.SPHERE: frozenset({"radius"}),
    FixtureKind.CAPSULE: frozenset({"radius"}),
    FixtureKind.BOX: frozenset({"half_extents", "rotation"}),
    FixtureKind.MESH: frozenset({"file", "geom", "rotation"}),
}
_ALL_KIND_KEYS = frozenset().union(*_KIND_KEYS.values())


def _read_points(ctx: _Ctx, t: _Table) -> tuple[PointRef, ...]:
    if t.has("points"):
        raw = t.d["points"]
        if not isinstance(raw, list):
            t.fail("points", f"expected an array of [x, y, z] points, got {_got(raw)}")
        return tuple(
            PointRef(position=_check_vec(ctx, f"{t.k('points')}[{i}]", p, 3))  # type: ignore[arg-type]
            for i, p in enumerate(raw)
        )
    if t.has("sites"):
        sites = t.str_list("sites")
        offsets_raw = t.d.get("offsets")
        if offsets_raw is None:
            offsets = [(0.0, 0.0, 0.0)] * len(sites)
        else:
            if not isinstance(offsets_raw, list) or len(offsets_raw) != len(sites):
                t.fail(
                    "offsets",
                    f"expected {len(sites)} [x, y, z] offsets (one per site), "
                    f"got {_got(offsets_raw)}",
                )
            offsets = [
                _check_vec(ctx, f"{t.k('offsets')}[{i}]", o, 3) for i, o in enumerate(offsets_raw)
            ]
        return tuple(
            PointRef(site=s, offset=o)  # type: ignore[arg-type]
            for s, o in zip(sites, offsets, strict=True)
        )
    return ()


def _read_fixture(ctx: _Ctx, raw: object, i: int) -> FixtureSpec:
    key = f"fixtures[{i}]"
    t = _Table(ctx, raw, key, _FIXTURE_KEYS)
    name = t.str("name", ident=True)
    ftype = FixtureType(t.str("type", choices=[x.value for x in FixtureType]))
    allowed_kinds = GUIDANCE_KINDS if ftype is FixtureType.GUIDANCE else FORBIDDEN_KINDS
    kinds = [k.value for k in FixtureKind if k in allowed_kinds]
    kind = FixtureKind(t.str("kind", choices=kinds))
    mode = FixtureMode(t.str("mode", "impedance", choices=[m.value for m in FixtureMode]))
    for k in _ALL_KIND_KEYS - _KIND_KEYS[kind]:
        if t.has(k):
            t.fail(k, f"key {k!r} does not apply to kind {kind.value!r}")
    if t.has("offsets") and not t.has("sites"):
        t.fail("offsets", "only used with 'sites'")

    sources = [s for s in ("points", "sites", "capture") if t.has(s)]
    if kind is FixtureKind.MESH:
        if sources:
            t.fail(sources[0], "a mesh region takes 'file' or 'geom', not points")
        src = [s for s in ("file", "geom") if t.has(s)]
        if len(src) != 1:
            t.fail("file", "expected exactly one of 'file' (relative to models/) or 'geom'")
    elif len(sources) != 1:
        what = "exactly one of 'points', 'sites' or 'capture = true'"
        t.fail(sources[1] if sources else "points", f"expected {what}")
    capture = t.bool("capture", False)
    if t.has("capture") and not capture:
        t.fail("capture", "expected true (omit it for literal or site points)")
    capture_phase = t.str("capture_phase", None)
    if capture and capture_phase is None:
        t.fail("capture_phase", "missing required key 'capture_phase' (a phase name) for capture")
    if not capture and capture_phase is not None:
        t.fail("capture_phase", "only used with capture = true")
    if capture and kind is FixtureKind.MESH:
        t.fail("capture", "a mesh region cannot be captured")

    points = _read_points(ctx, t)
    fixed = KIND_POINTS[kind]
    if kind is FixtureKind.POLYLINE:
        if capture:
            n = t.int("n_points", ge=2)
        else:
            if t.has("n_points"):
                t.fail("n_points", "only used with capture = true")
            n = len(points)
            if n < 2:
                t.fail(sources[0], f"expected at least 2 points for a polyline, got {n}")
    else:
        n = int(fixed or 0)
        options = {n}
        if kind in (FixtureKind.SLOPED_LINE, FixtureKind.HORIZONTAL_LINE):
            options.add(1)
        if kind is FixtureKind.BALL_AND_SOCKET:
            options.add(1)
        if not capture and kind is not FixtureKind.MESH and len(points) not in options:
            want = " or ".join(str(o) for o in sorted(options))
            t.fail(
                sources[0], f"expected {want} point(s) for kind {kind.value!r}, got {len(points)}"
            )
        if not capture and kind is not FixtureKind.MESH:
            n = len(points)

    # kind-specific parameters
    heading = length = slope = approach = lift = away = drop = None
    if kind in (FixtureKind.SLOPED_LINE, FixtureKind.HORIZONTAL_LINE):
        if n == 1:
            heading = t.num("heading", unit=" [rad]")
            length = t.num("length", gt=0.0, unit=" [m]")
            if kind is FixtureKind.SLOPED_LINE:
                slope = t.num("slope", ge=-math.pi / 2 + 1e-6, le=math.pi / 2 - 1e-6, unit=" [rad]")
        else:
            for k in ("heading", "length", "slope"):
                if t.has(k):
                    t.fail(k, "only used with a single start point")
    if kind is FixtureKind.BALL_AND_SOCKET:
        if n == 1:
            approach = t.num("approach", gt=0.0, unit=" [m]")
            lift = t.num("lift", gt=0.0, unit=" [m]")
            away = t.num("away", gt=0.0, unit=" [m]")
            drop = t.num("drop", gt=0.0, unit=" [m]")
            heading = t.num("heading", 0.0, unit=" [rad]")
        else:
            for k in ("heading", "approach", "lift", "away", "drop"):
                if t.has(k):
                    t.fail(k, "only used with a single start point")
    normal = t.vec("normal", 3, (0.0, 0.0, 1.0))
    if kind is FixtureKind.CIRCLE and math.hypot(*normal) < 1e-9:
        t.fail("normal", "expected a non-zero vector")
    radius = (
        t.num("radius", gt=0.0, unit=" [m]")
        if kind in (FixtureKind.SPHERE, FixtureKind.CAPSULE)
        else None
    )
    half = None
    if kind is FixtureKind.BOX:
        half = t.vec("half_extents", 3)
        if min(half) <= 0.0:
            t.fail("half_extents", f"expected 3 numbers > 0, got {list(half)}")
    rotation = _check_rotation(ctx, t.k("rotation"), t.d["rotation"]) if t.has("rotation") else None
    file = None
    if t.has("file"):
        rel = t.str("file")
        file = (ctx.models_dir / rel).resolve()
        if not file.is_file():
            t.fail("file", f"expected a mesh file relative to {ctx.models_dir}, {rel!r} not found")
    geom = t.str("geom", None)

    base = SpringParams() if ftype is FixtureType.GUIDANCE else SpringParams(tolerance=0.0)
    spring_kw = {k: t.num(k, getattr(base, k), ge=0.0) for k in _SPRING_KEYS if t.has(k)}
    for k in ("max_force", "damping_ramp"):
        if k in spring_kw and spring_kw[k] <= 0.0:
            t.fail(k, f"expected a number > 0, got {t.d[k]!r}")
    spring = SpringParams(**{**{k: getattr(base, k) for k in _SPRING_KEYS}, **spring_kw})
    return FixtureSpec(
        name=name,
        type=ftype,
        kind=kind,
        mode=mode,
        points=points,
        capture=capture,
        capture_phase=capture_phase,
        n_points=n,
        spring=spring,
        normal=normal,
        radius=radius,
        half_extents=half,
        rotation=rotation,
        file=file,
        geom=geom,
        heading=heading,
        length=length,
        slope=slope,
        approach=approach,
        lift=lift,
        away=away,
        drop=drop,
    )


def _read_phase(ctx: _Ctx, raw: object, i: int) -> PhaseSpec:
    t = _Table(
        ctx,
        raw,
        f"phases[{i}]",
        ("name", "instructions", "fixtures", "until", "duration", "predicate"),
    )
    name = t.str("name", ident=True)
    until = PhaseEnd(t.str("until", "operator", choices=[p.value for p in PhaseEnd]))
    duration = predicate = None
    if until is PhaseEnd.DURATION:
        duration = t.num("duration", gt=0.0, unit=" [s]")
    elif t.has("duration"):
        t.fail("duration", "only used with until = 'duration'")
    if until is PhaseEnd.PREDICATE:
        predicate = t.str("predicate")
    elif t.has("predicate"):
        t.fail("predicate", "only used with until = 'predicate'")
    return PhaseSpec(
        name=name,
        instructions=t.str("instructions", ""),
        fixtures=t.str_list("fixtures", ()),
        until=until,
        duration=duration,
        predicate=predicate,
    )


_COMMON_PRED_KEYS = ("kind", "name")
_SUCCESS_KINDS: Mapping[str, tuple[str, ...]] = {
    "joint_displacement": ("joint", "min", "abs"),
    "joint_rotation": ("joint", "min_deg", "abs"),
    "body_distance": ("body_a", "body_b", "site", "min", "max"),
    "body_displacement": ("body", "axis", "min"),
    "site_near": ("site_a", "site_b", "max"),
}
_FAILURE_KINDS: Mapping[str, tuple[str, ...]] = {
    "collision": ("group_a", "group_b", "min_depth"),
    "forbidden_entry": ("fixtures", "margin", "site"),
    "valve_saturation": ("max_fraction", "threshold_v", "actuators"),
    "timeout": ("timeout",),
    "clearance": ("group_a", "group_b", "min", "every"),
}
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _read_predicate(
    ctx: _Ctx,
    raw: object,
    key: str,
    role: Role,
    *,
    groups: Mapping[str, GroupSpec],
    fixtures: Sequence[FixtureSpec],
    phases: Sequence[PhaseSpec],
    timeout: float,
) -> PredicateSpec:
    kinds = _SUCCESS_KINDS if role is Role.SUCCESS else _FAILURE_KINDS
    if not isinstance(raw, dict):
        ctx.fail(key, f"expected a table, got {_got(raw)}")
    other = _FAILURE_KINDS if role is Role.SUCCESS else _SUCCESS_KINDS
    if raw.get("kind") in other:
        section = "[[failure]]" if role is Role.SUCCESS else "[[success]]"
        ctx.fail(
            f"{key}.kind",
            f"expected one of {_choices(kinds)}, got {raw['kind']!r} "
            f"(a {Role.FAILURE if role is Role.SUCCESS else Role.SUCCESS} kind: put it "
            f"under {section})",
        )
    kind = _Table(ctx, {k: v for k, v in raw.items() if k == "kind"}, key, ["kind"]).str(
        "kind", choices=list(kinds)
    )
    extra = ("when", "phase") if role is Role.SUCCESS else ("phases",)
    t = _Table(ctx, raw, key, (*_COMMON_PRED_KEYS, *extra, *kinds[kind]))
    index = int(key[key.index("[") + 1 : -1])
    name = t.str("name", f"{kind}_{index}", ident=True)
    phase_names = [p.name for p in phases]
    common: dict[str, Any] = {"name": name, "kind": kind, "role": role, "origin": ctx.origin(key)}
    if role is Role.SUCCESS:
        when = When(t.str("when", "end", choices=[w.value for w in When]))
        common["when"] = when
        if t.has("phase"):
            if when is not When.END:
                t.fail("phase", "only used with when = 'end'")
            ph = t.str("phase")
            if ph not in phase_names:
                t.fail(
                    "phase",
                    f"undefined phase {ph!r}{_suggest(ph, phase_names)} "
                    f"(defined: {_choices(phase_names) or 'none'})",
                )
            common["phase"] = ph
        elif when is When.END and phases:
            common["phase"] = "task" if "task" in phase_names else phase_names[-1]
    else:
        common["when"] = When.ANY
        ph = t.str_list("phases", ())
        _check_names(ctx, t.k("phases"), ph, phase_names, "phase")
        common["phases"] = ph

    def group(k: str) -> GroupSpec:
        g = t.str(k)
        if g not in groups:
            t.fail(
                k,
                f"undefined group {g!r}{_suggest(g, groups)} "
                f"(define it in [groups]; defined: {_choices(groups) or 'none'})",
            )
        return groups[g]

    if kind == "joint_displacement":
        return JointDisplacementSpec(
            **common, joint=t.str("joint"), min=t.num("min"), abs=t.bool("abs", False)
        )
    if kind == "joint_rotation":
        return JointRotationSpec(
            **common, joint=t.str("joint"), min_deg=t.num("min_deg"), abs=t.bool("abs", False)
        )
    if kind == "body_distance":
        if t.has("body_b") == t.has("site"):
            t.fail("body_b", "expected exactly one of 'body_b' or 'site'")
        lo = t.num("min", None, ge=0.0)
        hi = t.num("max", None, gt=0.0)
        if lo is None and hi is None:
            t.fail("min", "expected 'min' and/or 'max' [m]")
        if lo is not None and hi is not None and hi < lo:
            t.fail("max", f"expected max >= min ({lo:g}), got {hi:g}")
        return BodyDistanceSpec(
            **common,
            body_a=t.str("body_a"),
            body_b=t.str("body_b", None),
            site=t.str("site", None),
            min=lo,
            max=hi,
        )
    if kind == "body_displacement":
        axis = None
        if t.has("axis"):
            raw_axis = t.d["axis"]
            if isinstance(raw_axis, str):
                axis = _AXES.get(raw_axis)
                if axis is None:
                    t.fail("axis", f"expected 'x', 'y', 'z' or [x, y, z], got {raw_axis!r}")
            else:
                v = _check_vec(ctx, t.k("axis"), raw_axis, 3)
                norm = math.hypot(*v)
                if norm < 1e-9:
                    t.fail("axis", "expected a non-zero vector")
                axis = tuple(x / norm for x in v)
        return BodyDisplacementSpec(
            **common, body=t.str("body"), axis=axis, min=t.num("min", unit=" [m]")
        )
    if kind == "site_near":
        return SiteNearSpec(
            **common, site_a=t.str("site_a"), site_b=t.str("site_b"), max=t.num("max", gt=0.0)
        )
    if kind == "collision":
        return CollisionSpec(
            **common,
            group_a=group("group_a"),
            group_b=group("group_b"),
            min_depth=t.num("min_depth", 0.0, ge=0.0),
        )
    if kind == "forbidden_entry":
        forbidden = [f.name for f in fixtures if f.type is FixtureType.FORBIDDEN]
        names = t.str_list("fixtures", tuple(forbidden))
        _check_names(ctx, t.k("fixtures"), names, forbidden, "forbidden fixture")
        return ForbiddenEntrySpec(
            **common,
            fixtures=names,
            margin=t.num("margin", 0.0, ge=0.0),
            site=t.str("site", None),
        )
    if kind == "valve_saturation":
        return ValveSaturationSpec(
            **common,
            max_fraction=t.num("max_fraction", ge=0.0, le=1.0),
            threshold_v=t.num("threshold_v", 9.9, gt=0.0),
            actuators=t.str_list("actuators", ()),
        )
    if kind == "timeout":
        return TimeoutSpec(**common, timeout=t.num("timeout", timeout, gt=0.0))
    return ClearanceSpec(
        **common,
        group_a=group("group_a"),
        group_b=group("group_b"),
        min=t.num("min", gt=0.0),
        every=t.num("every", 0.01, gt=0.0),
    )


_WAYPOINT_KEYS = ("t", "position", "site", "offset", "master", "phase", "button", "clutch")


def _read_operator(ctx: _Ctx, raw: object, phases: Sequence[PhaseSpec]) -> OperatorSpec:
    t = _Table(
        ctx,
        raw,
        "operator",
        (
            "waypoints",
            "interpolation",
            "tremor_amplitude",
            "tremor_frequency",
            "drift_amplitude",
            "drift_time_constant",
            "button_hold",
        ),
    )
    interp = Interpolation(
        t.str("interpolation", "minjerk", choices=[i.value for i in Interpolation])
    )
    tremor_amp = t.num("tremor_amplitude", 0.0, ge=0.0, unit=" [m]")
    band: tuple[float, float] = (8.0, 12.0)
    if t.has("tremor_frequency"):
        f = t.d["tremor_frequency"]
        if _is_num(f):
            x = _check_num(ctx, t.k("tremor_frequency"), f, gt=0.0)
            band = (x, x)
        else:
            if not isinstance(f, list) or len(f) != 2:
                t.fail(
                    "tremor_frequency", f"expected a number [Hz] or a band [lo, hi], got {_got(f)}"
                )
            lo, hi = _check_vec(ctx, t.k("tremor_frequency"), f, 2)
            if not 0.0 < lo <= hi:
                t.fail("tremor_frequency", f"expected 0 < lo <= hi [Hz], got {f!r}")
            band = (lo, hi)
    drift_amp = t.num("drift_amplitude", 0.0, ge=0.0, unit=" [m]")
    drift_tc = t.num("drift_time_constant", 2.0, gt=0.0, unit=" [s]")
    hold = t.num("button_hold", 0.05, gt=0.0, unit=" [s]")

    raws = t.table_list("waypoints")
    if not raws:
        t.fail("waypoints", "expected at least one [[operator.waypoints]] entry")
    phase_names = [p.name for p in phases]
    waypoints: list[WaypointSpec] = []
    last_t = -math.inf
    phase_index = -1
    clutch = True
    for i, w in enumerate(raws):
        wt = _Table(ctx, w, f"operator.waypoints[{i}]", _WAYPOINT_KEYS)
        time = wt.num("t", ge=0.0, unit=" [s]")
        if time <= last_t:
            wt.fail("t", f"expected times increasing, got {time:g} after {last_t:g}")
        last_t = time
        given = [k for k in ("position", "site", "master") if wt.has(k)]
        if len(given) != 1:
            wt.fail(
                given[1] if given else "position",
                "expected exactly one of 'position', 'site' (+ 'offset') or 'master'",
            )
        if wt.has("offset") and not wt.has("site"):
            wt.fail("offset", "only used with 'site'")
        point = master = None
        if wt.has("position"):
            point = PointRef(position=wt.vec("position", 3))
        elif wt.has("site"):
            point = PointRef(site=wt.str("site"), offset=wt.vec("offset", 3, (0.0, 0.0, 0.0)))
        else:
            master = wt.vec("master", 3)
        phase = wt.str("phase", None)
        if phase is not None:
            if phase not in phase_names:
                wt.fail(
                    "phase",
                    f"undefined phase {phase!r}{_suggest(phase, phase_names)} "
                    f"(defined: {_choices(phase_names) or 'none'})",
                )
            j = phase_names.index(phase)
            if j < phase_index:
                wt.fail(
                    "phase",
                    f"expected phases in the order of [[phases]] "
                    f"({_choices(phase_names)}), got {phase!r} after "
                    f"{phase_names[phase_index]!r}",
                )
            phase_index = j
        elif i == 0 and phase_names:
            phase = phase_names[0]
            phase_index = 0
        new_clutch = wt.bool("clutch", None)
        engaging = new_clutch is True and not clutch
        if new_clutch is not None:
            clutch = new_clutch
        if point is not None and (not clutch or engaging):
            wt.fail(
                given[0],
                "expected 'master' coordinates while the clutch is open or "
                "being engaged (slave positions are not mapped then)",
            )
        waypoints.append(
            WaypointSpec(
                t=time,
                point=point,
                master=master,
                phase=phase,
                button=wt.bool("button", False),
                clutch=new_clutch,
            )
        )
    return OperatorSpec(
        waypoints=tuple(waypoints),
        interpolation=interp,
        tremor_amplitude=tremor_amp,
        tremor_frequency=band,
        drift_amplitude=drift_amp,
        drift_time_constant=drift_tc,
        button_hold=hold,
    )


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
# Loader
# ---------------------------------------------------------------------------------------------
def _parse_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TaskFileError(path, None, f"cannot read task file ({exc.strerror})") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        if m:
            reason = msg[: m.start()].strip()
            line, col = int(m.group(1)), int(m.group(2))
            raise TaskFileError(
                path, None, f"line {line}, column {col}: invalid TOML: {reason}", line=line
            ) from exc
        raise TaskFileError(path, None, f"invalid TOML: {msg}") from exc


def load_task(path: Path | str, *, models_dir: Path | str | None = None) -> TaskSpec:
    """Load and validate one task file.

    Args:
        path: The ``.toml`` task file.
        models_dir: Directory scene and mesh paths are relative to (default ``models/``).

    Returns:
        The frozen :class:`TaskSpec`.

    Raises:
        TaskFileError: On any malformed content, naming file, key and what was expected.
    """
    return _load(Path(path), Path(models_dir) if models_dir is not None else MODELS_DIR, ())


def _load(path: Path, models_dir: Path, stack: tuple[Path, ...]) -> TaskSpec:
    ctx = _Ctx(path, models_dir)
    data = _parse_toml(path)
    top = _Table(ctx, data, "", _TOP_KEYS)
    if not top.has("task"):
        ctx.fail("task", "missing required table [task]")
    t = _Table(ctx, data["task"], "task", _TASK_KEYS)
    name = t.str("name", ident=True)
    title = t.str("title", name)
    description = t.str("description", "")
    control_rate = t.num("control_rate", 1000.0, gt=0.0, unit=" [Hz]")
    seed = t.int("seed", 0, ge=0)

    if t.has("steps"):
        return _load_composite(ctx, t, top, stack, name, title, description, control_rate, seed)

    scene_name, scene = _read_scene(ctx, t)
    tool = Tool(t.str("tool", choices=[x.value for x in Tool]))
    timeout = t.num("timeout", gt=0.0, unit=" [s]")
    mapping = _read_mapping(ctx, data["mapping"]) if top.has("mapping") else MappingSpec()
    groups = _read_groups(ctx, data["groups"]) if top.has("groups") else {}
    initial = _read_initial(ctx, data["initial"]) if top.has("initial") else {}

    fixtures = tuple(_read_fixture(ctx, f, i) for i, f in enumerate(top.table_list("fixtures")))
    fixture_names = [f.name for f in fixtures]
    for i, f in enumerate(fixtures):
        if f.name in fixture_names[:i]:
            ctx.fail(f"fixtures[{i}].name", f"duplicate fixture name {f.name!r}")

    phases = tuple(_read_phase(ctx, p, i) for i, p in enumerate(top.table_list("phases")))
    phase_names = [p.name for p in phases]
    for i, p in enumerate(phases):
        if p.name in phase_names[:i]:
            ctx.fail(f"phases[{i}].name", f"duplicate phase name {p.name!r}")
        _check_names(ctx, f"phases[{i}].fixtures", p.fixtures, fixture_names, "fixture")
    for i, f in enumerate(fixtures):
        if f.capture:
            if f.capture_phase not in phase_names:
                cp = str(f.capture_phase)
                ctx.fail(
                    f"fixtures[{i}].capture_phase",
                    f"undefined phase {cp!r}{_suggest(cp, phase_names)} "
                    f"(defined: {_choices(phase_names) or 'none'})",
                )
            cap = phase_names.index(str(f.capture_phase))
            for j, p in enumerate(phases[: cap + 1]):
                if f.name in p.fixtures:
                    k = p.fixtures.index(f.name)
                    ctx.fail(
                        f"phases[{j}].fixtures[{k}]",
                        f"fixture {f.name!r} is captured during phase {f.capture_phase!r} "
                        "and can only be active in a later phase",
                    )

    kw = {"groups": groups, "fixtures": fixtures, "phases": phases, "timeout": timeout}
    success = tuple(
        _read_predicate(ctx, p, f"success[{i}]", Role.SUCCESS, **kw)  # type: ignore[arg-type]
        for i, p in enumerate(top.table_list("success"))
    )
    failure = tuple(
        _read_predicate(ctx, p, f"failure[{i}]", Role.FAILURE, **kw)  # type: ignore[arg-type]
        for i, p in enumerate(top.table_list("failure"))
    )
    seen: dict[str, str] = {}
    for p in success + failure:
        key = p.origin.rsplit(": ", 1)[-1]
        if p.name in seen:
            ctx.fail(f"{key}.name", f"duplicate predicate name {p.name!r} (also {seen[p.name]})")
        seen[p.name] = key
    success_names = [p.name for p in success]
    for i, p in enumerate(phases):
        if p.predicate is not None and p.predicate not in success_names:
            ctx.fail(
                f"phases[{i}].predicate",
                f"undefined success predicate {p.predicate!r}"
                f"{_suggest(p.predicate, success_names)} "
                f"(defined: {_choices(success_names) or 'none'})",
            )

    operator = _read_operator(ctx, data["operator"], phases) if top.has("operator") else None
    if operator is not None:
        _check_captures(ctx, operator, fixtures, phases)
    return TaskSpec(
        path=path,
        name=name,
        title=title,
        description=description,
        scene=scene,
        scene_name=scene_name,
        tool=tool,
        timeout=timeout,
        control_rate=control_rate,
        seed=seed,
        mapping=mapping,
        groups=MappingProxyType(groups),
        fixtures=fixtures,
        phases=phases,
        success=success,
        failure=failure,
        operator=operator,
        initial_joints=MappingProxyType(initial),
    )


def _read_initial(ctx: _Ctx, data: object) -> dict[str, float]:
    """``[initial]``: ``joints = { name = value, ... }``."""
    t = _Table(ctx, data, "initial", ("joints",))
    raw = t.d.get("joints", {})
    if not isinstance(raw, dict):
        t.fail("joints", f"expected a table of joint name = position, got {_got(raw)}")
    return {
        str(name): _check_num(ctx, f"initial.joints.{name}", value) for name, value in raw.items()
    }


def _check_captures(
    ctx: _Ctx, op: OperatorSpec, fixtures: Sequence[FixtureSpec], phases: Sequence[PhaseSpec]
) -> None:
    for p in phases:
        need = [(f.name, f.n_points) for f in fixtures if f.capture and f.capture_phase == p.name]
        if not need:
            continue
        presses = sum(1 for w in op.waypoints if w.button and waypoint_phase(op, w.t) == p.name)
        total = sum(n for _, n in need)
        if presses != total:
            detail = ", ".join(f"{n!r}: {k}" for n, k in need)
            ctx.fail(
                "operator.waypoints",
                f"expected {total} button press(es) during phase {p.name!r} for the "
                f"captured fixtures ({detail}), got {presses}",
            )


def _load_composite(
    ctx: _Ctx,
    t: _Table,
    top: _Table,
    stack: tuple[Path, ...],
    name: str,
    title: str,
    description: str,
    control_rate: float,
    seed: int,
) -> TaskSpec:
    for k in _TOP_KEYS[1:]:
        if top.has(k):
            ctx.fail(k, "a composite task (with task.steps) cannot define its own " + k)
    for k in ("tool",):
        if t.has(k):
            t.fail(k, "a composite task takes its tools from its steps")
    raw_steps = t.str_list("steps")
    if not raw_steps:
        t.fail("steps", "expected a non-empty array of task files or names")
    here = ctx.path.resolve()
    steps: list[TaskSpec] = []
    for i, s in enumerate(raw_steps):
        p = (ctx.path.parent / (s if s.endswith(".toml") else s + ".toml")).resolve()
        if p == here or p in stack:
            ctx.fail(f"task.steps[{i}]", f"step {s!r} includes itself (cycle)")
        if not p.is_file():
            ctx.fail(f"task.steps[{i}]", f"expected a task file or name, {s!r} not found")
        steps.append(_load(p, ctx.models_dir, (*stack, here)))
    # Steps may use different scenes (a different tool head on the stick, as linemen swap
    # heads between sub-tasks); the runner carries the live-line hardware's state across.
    scene_name, scene = steps[0].scene_name, steps[0].scene
    if t.has("scene"):
        scene_name, scene = _read_scene(ctx, t)
    timeout = t.num("timeout", sum(s.timeout for s in steps), gt=0.0, unit=" [s]")
    return TaskSpec(
        path=ctx.path,
        name=name,
        title=title,
        description=description,
        scene=scene,
        scene_name=scene_name,
        tool=None,
        timeout=timeout,
        control_rate=control_rate,
        seed=seed,
        steps=tuple(steps),
    )


def load_tasks(
    paths_or_dirs: Path | str | Iterable[Path | str], *, models_dir: Path | str | None = None
) -> list[TaskSpec]:
    """Load several task files; a directory means every ``*.toml`` in it, sorted by name.

    Raises:
        TaskFileError: On the first malformed file, a missing path or duplicate task names.
    """
    items = [paths_or_dirs] if isinstance(paths_or_dirs, (str, Path)) else list(paths_or_dirs)
    files: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            files.extend(sorted(p.glob("*.toml")))
        elif p.is_file():
            files.append(p)
        else:
            raise TaskFileError(p, None, "no such task file or directory")
    tasks = [load_task(f, models_dir=models_dir) for f in files]
    seen: dict[str, Path] = {}
    for task in tasks:
        if task.name in seen:
            raise TaskFileError(
                task.path,
                "task.name",
                f"duplicate task name {task.name!r} (also in {seen[task.name]})",
            )
        seen[task.name] = task.path
    return tasks
