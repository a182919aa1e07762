"""Task-file fixtures: one pydantic model per fixture kind, and their registry.

A ``[[fixtures]]`` entry is chosen by its ``type`` (guidance or forbidden) and then its ``kind``
(:data:`AnyFixture`, a discriminated union); each model checks its geometry source and point
count and builds its :class:`~hapto_sim.virtual_fixtures.Fixture` (:meth:`FixtureSpec.build`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Self

import numpy as np
from pydantic import (
    Discriminator,
    Field,
    PrivateAttr,
    ValidationInfo,
    field_validator,
    model_validator,
)

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.tasks.fields import (
    Angle,
    Direction,
    Flag,
    Ident,
    Length,
    Name,
    Position,
    choice,
    fail,
    got,
    integer,
    names,
    number,
    vector,
)
from hapto_sim.tasks.meshes import geom_trimesh, load_mesh_file
from hapto_sim.tasks.spec_model import (
    FloatArray,
    PointRef,
    ResolveSite,
    Rotation,
    SpecModel,
    check_rotation,
    file_context,
)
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


# ---------------------------------------------------------------------------------------------
# Fixtures: one model per kind
# ---------------------------------------------------------------------------------------------
Stiffness = Annotated[float, number(0.0, 1e5, unit="N/m")]
Tolerance = Annotated[float, number(0.0, 0.5, unit="m")]
Damping = Annotated[float, number(0.0, 1e4, unit="N·s/m")]
MaxForce = Annotated[float, number(0.0, 100.0, unit="N", lo_open=True)]
Ramp = Annotated[float, number(0.0, 0.5, unit="m", lo_open=True)]
SPRING_KEYS = ("stiffness", "tolerance", "damping", "max_force", "damping_ramp")
MAX_POINTS = 100


class FixtureSpec(SpecModel):
    """One ``[[fixtures]]`` entry (common part); geometry in slave (world) coordinates.

    Exactly one geometry source: ``points`` (literal), ``sites`` (+ ``offsets``), or
    ``capture = true`` with ``capture_phase`` (stylus-button presses during that phase). The
    spring keys give :attr:`spring`.
    """

    type: FixtureType
    kind: FixtureKind
    name: Ident
    mode: Annotated[FixtureMode, choice(FixtureMode)] = FixtureMode.IMPEDANCE
    literal_points: tuple[Position, ...] | None = Field(None, alias="points")
    sites: Annotated[tuple[Name, ...], names(MAX_POINTS)] | None = None
    offsets: tuple[Position, ...] | None = None
    capture: Flag = False
    """True: the points come from stylus-button presses during :attr:`capture_phase`."""
    capture_phase: Ident | None = None
    stiffness: Stiffness | None = None
    tolerance: Tolerance | None = None
    damping: Damping | None = None
    max_force: MaxForce | None = None
    damping_ramp: Ramp | None = None

    POINT_COUNTS: ClassVar[tuple[int, ...]] = (2,)
    """Literal/site point counts the kind accepts (the first: what a capture takes)."""
    ONE_POINT_KEYS: ClassVar[tuple[str, ...]] = ()
    """Keys used (and required, unless defaulted) only with a single start point."""
    _points: tuple[PointRef, ...] = PrivateAttr(())
    _n_points: int = PrivateAttr(0)
    _spring: SpringParams = PrivateAttr(default_factory=SpringParams)

    @classmethod
    def unknown_key(cls, key: str) -> str:
        others = [k for k, c in FIXTURE_KINDS.items() if key in c.file_keys()]
        if others:
            kinds = ", ".join(repr(str(k)) for k in others)
            return f"key {key!r} does not apply to kind {cls.kind_value()!r} (only to {kinds})"
        return super().unknown_key(key)

    @classmethod
    def kind_value(cls) -> str:
        return str(cls.model_fields["kind"].default)

    # -- the runtime view ------------------------------------------------------------------
    @property
    def points(self) -> tuple[PointRef, ...]:
        """Literal or site points (empty when captured, or for a mesh)."""
        return self._points

    @property
    def n_points(self) -> int:
        """Number of points the geometry takes (literal, site or captured)."""
        return self._n_points

    @property
    def spring(self) -> SpringParams:
        """The fixture's spring (defaults of :class:`SpringParams`; regions: tolerance 0)."""
        return self._spring

    @property
    def path_kind(self) -> PathKind | None:
        """:class:`PathKind` for the fixture builder (guidance), else ``None``."""
        return None

    def with_spring(self, spring: SpringParams) -> Self:
        """A copy of this fixture with ``spring`` (e.g. a sweep's scaled stiffness)."""
        keys = ("stiffness", "tolerance", "damping", "max_force", "damping_ramp")
        out = self.model_copy(update={k: getattr(spring, k) for k in keys})
        out._spring = spring
        return out

    # -- validation ------------------------------------------------------------------------
    def _sources(self) -> list[str]:
        given = {"points": self.literal_points, "sites": self.sites}
        out = [k for k, v in given.items() if v is not None]
        return out + (["capture"] if self.capture or "capture" in self.model_fields_set else [])

    @model_validator(mode="after")
    def _geometry(self) -> FixtureSpec:
        sources = self._sources()
        self._check_sources(sources)
        if self.offsets is not None:
            if self.sites is None:
                fail("only used with 'sites'", "offsets")
            if len(self.offsets) != len(self.sites):
                fail(
                    f"expected {len(self.sites)} [x, y, z] offsets (one per site), "
                    f"got an array of {len(self.offsets)}",
                    "offsets",
                )
        if "capture" in self.model_fields_set and not self.capture:
            fail("expected true (omit it for literal or site points)", "capture")
        if self.capture and self.capture_phase is None:
            fail("missing required key 'capture_phase' (a phase name) for capture", "capture_phase")
        if not self.capture and self.capture_phase is not None:
            fail("only used with capture = true", "capture_phase")
        if self.literal_points is not None:
            pts = tuple(PointRef(position=p) for p in self.literal_points)
        elif self.sites is not None:
            offs = self.offsets or ((0.0, 0.0, 0.0),) * len(self.sites)
            pts = tuple(PointRef(site=s, offset=o) for s, o in zip(self.sites, offs, strict=True))
        else:
            pts = ()
        self._points = pts
        self._n_points = self._count(sources[0] if sources else "points", pts)
        self._check_one_point()
        base = SpringParams() if self.type is FixtureType.GUIDANCE else SpringParams(tolerance=0.0)
        given = {k: getattr(self, k) for k in SPRING_KEYS if getattr(self, k) is not None}
        self._spring = SpringParams(**{**{k: getattr(base, k) for k in SPRING_KEYS}, **given})
        return self

    def _check_sources(self, sources: list[str]) -> None:
        if len(sources) != 1:
            what = "exactly one of 'points', 'sites' or 'capture = true'"
            fail(f"expected {what}", sources[1] if sources else "points")

    def _count(self, source: str, pts: tuple[PointRef, ...]) -> int:
        if self.capture:
            return self.POINT_COUNTS[0]
        if len(pts) not in self.POINT_COUNTS:
            want = " or ".join(str(o) for o in sorted(self.POINT_COUNTS))
            fail(f"expected {want} point(s) for kind {self.kind_value()!r}, got {len(pts)}", source)
        return len(pts)

    def _check_one_point(self) -> None:
        if not self.ONE_POINT_KEYS:
            return
        for k in self.ONE_POINT_KEYS:
            if self._n_points == 1 and getattr(self, k) is None:
                fail(f"missing required key {k!r} for a single start point", k)
            if self._n_points != 1 and k in self.model_fields_set:
                fail("only used with a single start point", k)

    # -- building --------------------------------------------------------------------------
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
        return self._fixture(pts, mesh=mesh, model=model, data=data)

    def _fixture(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Fixture:
        """The fixture through ``pts`` [m, world] (per kind family)."""
        raise NotImplementedError


class GuidanceSpec(FixtureSpec):
    """A guidance fixture: stay on a path (Fig. 4.3)."""

    type: Literal[FixtureType.GUIDANCE] = FixtureType.GUIDANCE
    PATH_KIND: ClassVar[PathKind] = PathKind.LINE

    @property
    def path_kind(self) -> PathKind | None:
        return self.PATH_KIND

    def _fixture(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Fixture:
        return GuidanceFixture(
            path=self.path(pts), spring=self.spring, mode=self.mode, name=self.name
        )

    def path(self, pts: list[FloatArray]) -> Any:
        """The path through ``pts`` [m, world]."""
        return path_from_points(self.PATH_KIND, pts)


class LineSpec(GuidanceSpec):
    """Straight line through two points."""

    kind: Literal[FixtureKind.LINE] = FixtureKind.LINE


class HorizontalLineSpec(GuidanceSpec):
    """Horizontal line: two points, or one start point + ``heading`` [rad] + ``length`` [m]."""

    kind: Literal[FixtureKind.HORIZONTAL_LINE] = FixtureKind.HORIZONTAL_LINE
    heading: Angle | None = None
    """Heading [rad] about z from +x (single start point)."""
    length: Length | None = None
    """Length [m] (single start point)."""
    POINT_COUNTS: ClassVar[tuple[int, ...]] = (2, 1)
    ONE_POINT_KEYS: ClassVar[tuple[str, ...]] = ("heading", "length")
    PATH_KIND: ClassVar[PathKind] = PathKind.HORIZONTAL_LINE

    def path(self, pts: list[FloatArray]) -> Any:
        if len(pts) == 1:
            return LinePath.sloped(pts[0], float(self.heading), float(self.length), 0.0)
        return super().path(pts)


Slope = Annotated[float, number(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6, unit="rad")]


class SlopedLineSpec(HorizontalLineSpec):
    """Sloped line: two points, or one start point + ``heading``, ``length``, ``slope`` [rad]."""

    kind: Literal[FixtureKind.SLOPED_LINE] = FixtureKind.SLOPED_LINE  # type: ignore[assignment]
    slope: Slope | None = None
    """Elevation angle [rad] (> 0 rising)."""
    ONE_POINT_KEYS: ClassVar[tuple[str, ...]] = ("heading", "length", "slope")
    PATH_KIND: ClassVar[PathKind] = PathKind.LINE

    def path(self, pts: list[FloatArray]) -> Any:
        if len(pts) == 1:
            slope = math.tan(float(self.slope))
            return LinePath.sloped(pts[0], float(self.heading), float(self.length), slope)
        return path_from_points(PathKind.LINE, pts)


class CircleSpec(GuidanceSpec):
    """Circle from its centre and one perimeter point, in the plane of ``normal``."""

    kind: Literal[FixtureKind.CIRCLE] = FixtureKind.CIRCLE
    normal: Direction = (0.0, 0.0, 1.0)
    """Circle plane normal."""
    PATH_KIND: ClassVar[PathKind] = PathKind.CIRCLE

    def path(self, pts: list[FloatArray]) -> Any:
        if len(pts) != 2:
            raise InvalidParameter(f"circle needs 2 points, got {len(pts)}")
        # The circle lies in the plane through the perimeter point, where the tool works (e.g.
        # a crank's handle); the centre is moved along the normal onto that plane, so it can be
        # captured above an obstacle (the bolt's end).
        n = np.asarray(self.normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        centre = pts[0] + float((pts[1] - pts[0]) @ n) * n
        return CirclePath.from_centre_and_point(centre, pts[1], self.normal)


class PolylineSpec(GuidanceSpec):
    """Polyline through 2 or more points (a capture takes ``n_points``)."""

    kind: Literal[FixtureKind.POLYLINE] = FixtureKind.POLYLINE
    captured_points: Annotated[int, integer(2, MAX_POINTS)] | None = Field(None, alias="n_points")
    PATH_KIND: ClassVar[PathKind] = PathKind.POLYLINE

    def _count(self, source: str, pts: tuple[PointRef, ...]) -> int:
        if self.capture:
            if self.captured_points is None:
                fail("missing required key 'n_points' (an integer >= 2) for capture", "n_points")
            return self.captured_points
        if self.captured_points is not None:
            fail("only used with capture = true", "n_points")
        if len(pts) < 2:
            fail(f"expected at least 2 points for a polyline, got {len(pts)}", source)
        return len(pts)


class BallAndSocketSpec(GuidanceSpec):
    """Ball-and-socket path: five points, or one start point + segment lengths [m]."""

    kind: Literal[FixtureKind.BALL_AND_SOCKET] = FixtureKind.BALL_AND_SOCKET
    heading: Angle | None = None
    approach: Length | None = None
    lift: Length | None = None
    away: Length | None = None
    drop: Length | None = None
    POINT_COUNTS: ClassVar[tuple[int, ...]] = (5, 1)
    ONE_POINT_KEYS: ClassVar[tuple[str, ...]] = ("approach", "lift", "away", "drop")
    PATH_KIND: ClassVar[PathKind] = PathKind.BALL_AND_SOCKET

    def _check_one_point(self) -> None:
        super()._check_one_point()
        if self._n_points != 1 and "heading" in self.model_fields_set:
            fail("only used with a single start point", "heading")

    def path(self, pts: list[FloatArray]) -> Any:
        if len(pts) == 1:
            return PolylinePath.ball_and_socket(
                pts[0],
                approach=float(self.approach),
                lift=float(self.lift),
                away=float(self.away),
                drop=float(self.drop),
                heading=float(self.heading or 0.0),
            )
        return super().path(pts)


class ForbiddenSpec(FixtureSpec):
    """A forbidden region: keep out (the spring's tolerance defaults to 0)."""

    type: Literal[FixtureType.FORBIDDEN] = FixtureType.FORBIDDEN

    def _fixture(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Fixture:
        need = self.POINT_COUNTS[0]
        if need and len(pts) != need:
            raise InvalidParameter(f"{self.kind_value()} needs {need} point(s), got {len(pts)}")
        return ForbiddenRegionFixture(
            region=self.region(pts, mesh=mesh, model=model, data=data),
            spring=self.spring,
            mode=self.mode,
            name=self.name,
        )

    def region(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Any:
        """The keep-out region from ``pts`` [m, world]."""
        raise NotImplementedError


class SphereRegionSpec(ForbiddenSpec):
    """Sphere: centre point and ``radius`` [m]."""

    kind: Literal[FixtureKind.SPHERE] = FixtureKind.SPHERE
    radius: Length
    POINT_COUNTS: ClassVar[tuple[int, ...]] = (1,)

    def region(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Any:
        return SphereRegion(pts[0], float(self.radius))


class CapsuleRegionSpec(ForbiddenSpec):
    """Capsule: two axis end points and ``radius`` [m] (e.g. a conductor)."""

    kind: Literal[FixtureKind.CAPSULE] = FixtureKind.CAPSULE
    radius: Length

    def region(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Any:
        return CapsuleRegion(pts[0], pts[1], float(self.radius))


class BoxRegionSpec(ForbiddenSpec):
    """Box: centre point, ``half_extents`` [m] and optional ``rotation``."""

    kind: Literal[FixtureKind.BOX] = FixtureKind.BOX
    half_extents: Annotated[tuple[float, ...], vector(3, 0.0, 10.0, unit="m")]
    rotation: Rotation | None = None
    """Box axes in world axes, 3×3 (a file may give a quaternion)."""
    POINT_COUNTS: ClassVar[tuple[int, ...]] = (1,)

    @field_validator("half_extents")
    @classmethod
    def _positive(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if min(v) <= 0.0:
            fail(f"expected 3 numbers > 0, got {list(v)}")
        return v

    @field_validator("rotation", mode="before")
    @classmethod
    def _rotation(cls, v: object) -> Rotation | None:
        return None if v is None else check_rotation(v)

    def region(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Any:
        rot = None if self.rotation is None else np.array(self.rotation)
        return BoxRegion(pts[0], np.array(self.half_extents), rot)


class MeshRegionSpec(ForbiddenSpec):
    """Mesh: a model ``geom`` (its world-frame surface) or a mesh ``file`` (+ ``rotation``)."""

    kind: Literal[FixtureKind.MESH] = FixtureKind.MESH
    file: Path | None = None
    """Mesh file (absolute; given relative to models/)."""
    geom: Name | None = None
    """Model geom whose mesh/shape is the region (extracted when the model is loaded)."""
    rotation: Rotation | None = None
    """Mesh file axes in world axes, 3×3."""
    POINT_COUNTS: ClassVar[tuple[int, ...]] = (0,)

    @field_validator("file", mode="before")
    @classmethod
    def _file(cls, v: object, info: ValidationInfo) -> object:
        ctx = file_context(info)
        if ctx is None:
            return v
        if not isinstance(v, str) or not v:
            fail(f"expected a mesh file relative to models/, got {got(v)}")
        path = ctx.resolve(v, "mesh file")
        if not path.is_file():
            fail(f"expected a mesh file relative to {ctx.models_dir}, {v!r} not found")
        try:
            load_mesh_file(path)
        except InvalidInput as exc:
            fail(str(exc))
        return path

    @field_validator("rotation", mode="before")
    @classmethod
    def _rotation(cls, v: object) -> Rotation | None:
        return None if v is None else check_rotation(v)

    def _check_sources(self, sources: list[str]) -> None:
        if sources:
            fail("a mesh region takes 'file' or 'geom', not points", sources[0])
        if (self.file is None) == (self.geom is None):
            fail("expected exactly one of 'file' (relative to models/) or 'geom'", "file")

    def _count(self, source: str, pts: tuple[PointRef, ...]) -> int:
        return 0

    def region(self, pts: list[FloatArray], *, mesh: Any, model: Any, data: Any) -> Any:
        if mesh is None and self.geom is not None and model is not None and data is not None:
            mesh = geom_trimesh(model, data, self.geom)
        if mesh is None:
            if self.file is None:
                raise InvalidParameter(f"mesh fixture {self.name!r} needs the mesh of its geom")
            mesh = load_mesh_file(self.file)
            if self.rotation is not None:
                mesh.vertices = np.asarray(mesh.vertices) @ np.array(self.rotation).T
        from hapto_sim.virtual_fixtures.mesh_region import MeshRegion  # needs trimesh: lazily

        return MeshRegion(mesh)


GUIDANCE_SPECS: tuple[type[GuidanceSpec], ...] = (
    LineSpec,
    HorizontalLineSpec,
    SlopedLineSpec,
    CircleSpec,
    PolylineSpec,
    BallAndSocketSpec,
)
FORBIDDEN_SPECS: tuple[type[ForbiddenSpec], ...] = (
    SphereRegionSpec,
    CapsuleRegionSpec,
    BoxRegionSpec,
    MeshRegionSpec,
)
FIXTURE_KINDS: Mapping[FixtureKind, type[FixtureSpec]] = {
    FixtureKind(c.kind_value()): c for c in (*GUIDANCE_SPECS, *FORBIDDEN_SPECS)
}
"""Registry: the model of each fixture kind (adding a kind: a class here, a test, the docs)."""
GUIDANCE_KINDS = frozenset(FixtureKind(c.kind_value()) for c in GUIDANCE_SPECS)
FORBIDDEN_KINDS = frozenset(FixtureKind(c.kind_value()) for c in FORBIDDEN_SPECS)
KIND_POINTS: Mapping[FixtureKind, int | None] = {
    k: (None if c is PolylineSpec else c.POINT_COUNTS[0]) for k, c in FIXTURE_KINDS.items()
}
"""Number of points each kind takes (``None``: variable, polyline)."""

AnyFixture = Annotated[
    Annotated[
        LineSpec
        | HorizontalLineSpec
        | SlopedLineSpec
        | CircleSpec
        | PolylineSpec
        | BallAndSocketSpec,
        Discriminator("kind"),
    ]
    | Annotated[
        SphereRegionSpec | CapsuleRegionSpec | BoxRegionSpec | MeshRegionSpec,
        Discriminator("kind"),
    ],
    Discriminator("type"),
]
"""A ``[[fixtures]]`` entry: by ``type``, then by ``kind``."""
