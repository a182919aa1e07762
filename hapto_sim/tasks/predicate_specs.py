"""Task-file predicates: one pydantic model per success or failure kind, and their registry.

The evaluators that run them on a MuJoCo model are in :mod:`hapto_sim.tasks.predicates`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, ClassVar, Literal

from pydantic import (
    Discriminator,
    field_validator,
    model_validator,
)

from hapto_sim.tasks.fields import (
    Direction,
    Distance,
    Duration,
    Flag,
    Ident,
    Name,
    choice,
    fail,
    got,
    names,
    number,
)
from hapto_sim.tasks.fixture_specs import MAX_POINTS
from hapto_sim.tasks.spec_model import SpecModel


class When(StrEnum):
    """When a success predicate must hold."""

    END = "end"
    """At the end of its phase (default: the ``task`` phase)."""
    ANY = "any"
    """At any time during the run (latched)."""


class Role(StrEnum):
    """Success or failure predicate."""

    SUCCESS = "success"
    FAILURE = "failure"


@dataclass(frozen=True)
class GroupSpec:
    """A named set of bodies/geoms: exact names, or ``prefix*`` patterns."""

    name: str
    patterns: tuple[str, ...]


# ---------------------------------------------------------------------------------------------
# Predicates: one model per kind
# ---------------------------------------------------------------------------------------------
def _group_ref(v: object) -> GroupSpec:
    """A group named in a file (its patterns are filled in from ``[groups]`` by the loader)."""
    if isinstance(v, GroupSpec):
        return v
    if not isinstance(v, str):
        fail(f"expected a group name (a string), got {got(v)}")
    return GroupSpec(v, ())


GroupRef = GroupSpec
"""A group named in a file: its patterns come from ``[groups]``."""


class PredicateSpec(SpecModel):
    """Common part of success and failure predicates."""

    INTERNAL: ClassVar[frozenset[str]] = frozenset({"role", "origin"})
    kind: str
    name: Ident = ""
    """Unique among the task's predicates (default ``<kind>_<index>``)."""
    role: Role = Role.SUCCESS
    when: Annotated[When, choice(When)] = When.END
    """Success: at the end of :attr:`phase`, or at any time. Failure: always ``any``."""
    phase: Ident | None = None
    """Success with ``when = "end"``: the phase at whose end it is judged (``None``: the end of
    the run)."""
    phases: Annotated[tuple[Ident, ...], names(MAX_POINTS)] = ()
    """Failure: only counted during these phases (empty: always)."""
    origin: str = ""
    """``file: key`` of the entry, for error messages."""

    @classmethod
    def kind_value(cls) -> str:
        return str(cls.model_fields["kind"].default)

    @field_validator("group_a", "group_b", mode="before", check_fields=False)
    @classmethod
    def _groups(cls, v: object) -> GroupSpec:
        return _group_ref(v)


class SuccessSpec(PredicateSpec):
    """A ``[[success]]`` entry: ``when`` and ``phase`` apply."""

    INTERNAL: ClassVar[frozenset[str]] = frozenset({"role", "origin", "phases"})

    @model_validator(mode="after")
    def _phase_when(self) -> SuccessSpec:
        if self.phase is not None and self.when is not When.END:
            fail("only used with when = 'end'", "phase")
        return self


class FailureSpec(PredicateSpec):
    """A ``[[failure]]`` entry: a running check; ``phases`` restricts it."""

    INTERNAL: ClassVar[frozenset[str]] = frozenset({"role", "origin", "when", "phase"})
    role: Role = Role.FAILURE
    when: Annotated[When, choice(When)] = When.ANY


JointMotion = Annotated[float, number(-100.0, 100.0, unit="m or rad")]


class JointDisplacementSpec(SuccessSpec):
    """Joint moved by at least ``min`` [m] or [rad] from its initial value."""

    kind: Literal["joint_displacement"] = "joint_displacement"
    joint: Name
    min: JointMotion
    """A negative value asks for motion in the negative direction (``d <= min``)."""
    abs: Flag = False
    """Use |d| instead of the signed displacement."""


class JointRotationSpec(SuccessSpec):
    """Hinge rotated by at least ``min_deg`` [deg] from its initial angle (sign as above)."""

    kind: Literal["joint_rotation"] = "joint_rotation"
    joint: Name
    min_deg: Annotated[float, number(-36000.0, 36000.0, unit="deg")]
    abs: Flag = False


class BodyDistanceSpec(SuccessSpec):
    """Distance between a body origin and another body or a site within [min, max] [m]."""

    kind: Literal["body_distance"] = "body_distance"
    body_a: Name
    body_b: Name | None = None
    site: Name | None = None
    min: Distance | None = None
    max: Annotated[float, number(0.0, 100.0, unit="m", lo_open=True)] | None = None

    @model_validator(mode="after")
    def _bounds(self) -> BodyDistanceSpec:
        if (self.body_b is None) == (self.site is None):
            fail("expected exactly one of 'body_b' or 'site'", "body_b")
        if self.min is None and self.max is None:
            fail("expected 'min' and/or 'max' [m]", "min")
        if self.min is not None and self.max is not None and self.max < self.min:
            fail(f"expected max >= min ({self.min:g}), got {self.max:g}", "max")
        return self


_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


class BodyDisplacementSpec(SuccessSpec):
    """Body origin moved by at least ``min`` [m] (along ``axis`` if given, signed)."""

    kind: Literal["body_displacement"] = "body_displacement"
    body: Name
    axis: Direction | None = None
    """Unit direction in world axes (``"x"``, ``"y"``, ``"z"`` or a vector, normalised)."""
    min: Annotated[float, number(-100.0, 100.0, unit="m")]

    @field_validator("axis", mode="before")
    @classmethod
    def _axis(cls, v: object) -> object:
        if isinstance(v, str):
            if v not in _AXES:
                fail(f"expected 'x', 'y', 'z' or [x, y, z], got {got(v)}")
            return _AXES[v]
        return v

    @field_validator("axis")
    @classmethod
    def _unit(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if v is None:
            return None
        n = math.hypot(*v)
        return tuple(x / n for x in v)


class SiteNearSpec(SuccessSpec):
    """Two sites within ``max`` [m]."""

    kind: Literal["site_near"] = "site_near"
    site_a: Name
    site_b: Name
    max: Annotated[float, number(0.0, 100.0, unit="m", lo_open=True)]


class CollisionSpec(FailureSpec):
    """A contact between the two groups penetrating deeper than ``min_depth`` [m]."""

    kind: Literal["collision"] = "collision"
    group_a: GroupRef
    group_b: GroupRef
    min_depth: Annotated[float, number(0.0, 1.0, unit="m")] = 0.0


class ForbiddenEntrySpec(FailureSpec):
    """The tool tip inside a forbidden fixture region by more than ``margin`` [m]."""

    kind: Literal["forbidden_entry"] = "forbidden_entry"
    fixtures: Annotated[tuple[Ident, ...], names(MAX_POINTS)] | None = None
    """Forbidden fixtures checked (default: all of them)."""
    margin: Annotated[float, number(0.0, 1.0, unit="m")] = 0.0
    site: Name | None = None
    """Tool-tip site (``None``: the caller passes ``extra["tool_tip"]``)."""


class ValveSaturationSpec(FailureSpec):
    """Fraction of samples with any valve at |u| >= ``threshold_v`` exceeds ``max_fraction``."""

    kind: Literal["valve_saturation"] = "valve_saturation"
    max_fraction: Annotated[float, number(0.0, 1.0)]
    threshold_v: Annotated[float, number(0.0, 10.0, unit="V", lo_open=True)] = 9.9
    """The servo-valve command saturates at ±10 V."""
    actuators: Annotated[tuple[Name, ...], names(64)] = ()
    """Actuators read from ``data.ctrl`` (empty: all, unless ``extra["valve_voltages"]``)."""


class TimeoutSpec(FailureSpec):
    """The run reached ``timeout`` [s] (default: the task's timeout)."""

    kind: Literal["timeout"] = "timeout"
    timeout: Duration | None = None


class ClearanceSpec(FailureSpec):
    """Distance between the two groups (e.g. stick vs energised parts) below ``min`` [m]."""

    kind: Literal["clearance"] = "clearance"
    group_a: GroupRef
    group_b: GroupRef
    min: Annotated[float, number(0.0, 10.0, unit="m", lo_open=True)]
    every: Annotated[float, number(1e-4, 10.0, unit="s")] = 0.01
    """Sampling interval [s] (mj_geomDistance over all geom pairs is not free)."""


SUCCESS_SPECS: tuple[type[SuccessSpec], ...] = (
    JointDisplacementSpec,
    JointRotationSpec,
    BodyDistanceSpec,
    BodyDisplacementSpec,
    SiteNearSpec,
)
FAILURE_SPECS: tuple[type[FailureSpec], ...] = (
    CollisionSpec,
    ForbiddenEntrySpec,
    ValveSaturationSpec,
    TimeoutSpec,
    ClearanceSpec,
)
PREDICATE_KINDS: Mapping[str, type[PredicateSpec]] = {
    c.kind_value(): c for c in (*SUCCESS_SPECS, *FAILURE_SPECS)
}
"""Registry: the model of each predicate kind (its evaluator: ``predicates.EVALUATORS``)."""
SUCCESS_KINDS = tuple(c.kind_value() for c in SUCCESS_SPECS)
FAILURE_KINDS = tuple(c.kind_value() for c in FAILURE_SPECS)

AnySuccess = Annotated[
    JointDisplacementSpec
    | JointRotationSpec
    | BodyDistanceSpec
    | BodyDisplacementSpec
    | SiteNearSpec,
    Discriminator("kind"),
]
AnyFailure = Annotated[
    CollisionSpec | ForbiddenEntrySpec | ValveSaturationSpec | TimeoutSpec | ClearanceSpec,
    Discriminator("kind"),
]
