"""Success and failure predicates of a task, evaluated on MuJoCo model/data.

:func:`make_predicate` turns a :class:`~hapto_sim.tasks.spec.PredicateSpec` into a
:class:`Predicate`. Names (joints, bodies, sites, actuators, groups) are resolved to ids once,
at construction; an unknown name raises :class:`TaskFileError` naming the task file and key.

Protocol, for the runner: call :meth:`Predicate.update` after every control step (or at least
whenever the state it judges changes) with the simulated time and an ``extra`` mapping; then read
:meth:`Predicate.result`. ``extra`` may hold:

* ``"phase"`` (str): the phase in progress. Success predicates with ``when = "end"`` and a
  ``phase`` only update during that phase, so their result is the state at its end; failure
  predicates with ``phases`` only count during those phases. Without ``"phase"`` every update
  counts.
* ``"valve_voltages"`` (array [V]): valve commands for ``valve_saturation`` (default: the listed
  actuators' ``data.ctrl``).
* ``"tool_tip"`` (3-vector [m, world]) and ``"regions"`` (mapping fixture name →
  :class:`~hapto_sim.virtual_fixtures.Region` in world coordinates) for ``forbidden_entry``.
* ``"timed_out"`` (bool) for ``timeout`` (default ``t >= timeout``).

Initial values (for displacements) are taken at the first update that counts. Success
predicates: ``holds`` is True when satisfied. Failure predicates: ``holds`` is True when the
failure happened; :attr:`PredicateResult.passed` is the verdict either way.

Per-step cost: state predicates read a few entries of ``data``; ``collision`` scans
``data.contact`` with two boolean geom masks (no distance queries); ``clearance`` calls
``mujoco.mj_geomDistance`` only every ``every`` seconds (100 Hz by default), and only for the
geom pairs of its groups whose bounding spheres come within its cap ``distmax`` (an exact broad
phase: the others would measure ``distmax``). The engine's block step judges the state,
collision, tool-tip forbidden-entry and valve-saturation predicates of a phase in one compiled
call per block (:class:`BlockJudge`); their own ``_observe`` is the reference.
"""

from __future__ import annotations

import ctypes
import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import mujoco
import numpy as np

from hapto_sim import native
from hapto_sim.tasks.fields import suggest as _suggest
from hapto_sim.tasks.spec import (
    BodyDisplacementSpec,
    BodyDistanceSpec,
    ClearanceSpec,
    CollisionSpec,
    FloatArray,
    ForbiddenEntrySpec,
    GroupSpec,
    JointDisplacementSpec,
    JointRotationSpec,
    PredicateSpec,
    Role,
    SiteNearSpec,
    TaskFileError,
    TaskSpec,
    TimeoutSpec,
    ValveSaturationSpec,
    When,
)

Extra = Mapping[str, Any] | None
_SQRT3 = math.sqrt(3.0)
#: The ufuncs' reductions, without ndarray.max's and .min's Python wrappers (per block).
_MAX, _MIN = np.maximum.reduce, np.minimum.reduce
_F64 = np.dtype(np.float64)
#: Slack of the exact skips [m]: a bound must clear its threshold by this much, so rounding in
#: the bound can never skip a value that would have counted.
_SLACK = 1e-12


@dataclass(frozen=True)
class PredicateResult:
    """Outcome of one predicate."""

    name: str
    kind: str
    role: Role
    holds: bool
    """Success: the condition is satisfied. Failure: the failure occurred."""
    value: float | None
    """The measured quantity (displacement, distance, fraction, ...) [SI / deg]; None when it
    was never measured (e.g. a predicate of a phase that never ran: "not reached")."""
    bound: float
    """The threshold it is compared with."""
    detail: str
    """One human-readable line."""

    @property
    def passed(self) -> bool:
        """True if this predicate does not make the task fail."""
        return self.holds if self.role is Role.SUCCESS else not self.holds


def _fail(spec: PredicateSpec, key: str, message: str) -> TaskFileError:
    path, _, where = spec.origin.rpartition(": ")
    return TaskFileError(path or None, f"{where}.{key}" if where else key, message)


def _name_id(
    model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, spec: PredicateSpec, key: str
) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        kind = obj.name.removeprefix("mjOBJ_").lower()
        count = {
            "joint": model.njnt,
            "body": model.nbody,
            "site": model.nsite,
            "actuator": model.nu,
            "geom": model.ngeom,
        }[kind]
        names = [mujoco.mj_id2name(model, obj, j) or "" for j in range(count)]
        raise _fail(spec, key, f"no {kind} named {name!r} in the model{_suggest(name, names)}")
    return i


def resolve_group(model: mujoco.MjModel, group: GroupSpec) -> np.ndarray:
    """Geom ids of a group: geoms of bodies named by it, or geoms named by it.

    A pattern ``"name"`` matches a body (all its geoms) or a geom of that exact name; a pattern
    ``"prefix*"`` matches every body and geom whose name starts with ``prefix``. Geoms that take
    part in no collisions (``contype = conaffinity = 0``, e.g. visual meshes) are left out.

    Raises:
        ValueError: If a pattern matches nothing (message names the pattern).
    """
    bodies = [model.body(i).name for i in range(model.nbody)]
    geoms = [model.geom(i).name for i in range(model.ngeom)]
    body_of = model.geom_bodyid
    selected = np.zeros(model.ngeom, dtype=bool)
    for pat in group.patterns:
        if pat.endswith("*"):
            pre = pat[:-1]
            b_hit = {i for i, n in enumerate(bodies) if n.startswith(pre)}
            g_hit = {i for i, n in enumerate(geoms) if n and n.startswith(pre)}
        else:
            b_hit = {i for i, n in enumerate(bodies) if n == pat}
            g_hit = {i for i, n in enumerate(geoms) if n == pat}
        if not b_hit and not g_hit:
            raise ValueError(
                f"group {group.name!r}: pattern {pat!r} matches no body or geom"
                f"{_suggest(pat.rstrip('*'), bodies + [g for g in geoms if g])}"
            )
        for g in range(model.ngeom):
            if body_of[g] in b_hit or g in g_hit:
                selected[g] = True
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    return np.flatnonzero(selected & collides)


class Predicate(ABC):
    """A success or failure condition observed over a run."""

    def __init__(self, spec: PredicateSpec) -> None:
        self.spec = spec
        self._phase = spec.phase if spec.when is When.END else None
        self._phases = frozenset(spec.phases)

    def counts(self, extra: Extra) -> bool:
        """True if an update with this ``extra`` is taken into account (phase filter)."""
        if not extra or "phase" not in extra:
            return True
        phase = extra["phase"]
        if self._phase is not None and phase != self._phase:
            return False
        return not self._phases or phase in self._phases

    def update(self, data: mujoco.MjData, t: float, extra: Extra = None) -> None:
        """Observe the state at time ``t`` [s] (see the module docstring for ``extra``)."""
        if self.counts(extra):
            self._observe(data, t, extra)

    @abstractmethod
    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None: ...

    @abstractmethod
    def result(self) -> PredicateResult:
        """The verdict so far."""

    def holding(self) -> bool:
        """``result().holds``, without building the result (the engine polls it)."""
        return self.result().holds

    def _result(
        self, holds: bool, value: float | None, bound: float, detail: str
    ) -> PredicateResult:
        s = self.spec
        v = None if value is None or not math.isfinite(value) else float(value)
        return PredicateResult(s.name, s.kind, s.role, bool(holds), v, float(bound), detail)

    def not_reached(self, bound: float) -> PredicateResult:
        """The result of a predicate that was never evaluated."""
        where = f"phase {self._phase!r} never ran" if self._phase else "never evaluated"
        return self._result(False, None, bound, f"not reached ({where})")


class _StateViews(NamedTuple):
    data: mujoco.MjData
    qpos: FloatArray
    xpos: FloatArray
    site_xpos: FloatArray


_last_views: list[_StateViews | None] = [None]
"""The state predicates' views of the last ``data`` they read (:func:`_views`)."""


def _views(data: mujoco.MjData) -> _StateViews:
    """``data``'s ``qpos``, ``xpos`` and ``site_xpos`` (views of its memory, asked once per
    ``data``: each ask costs µs right after the physics; one tuple, swapped whole)."""
    v = _last_views[0]
    if v is None or v.data is not data:
        v = _last_views[0] = _StateViews(data, data.qpos, data.xpos, data.site_xpos)
    return v


def _norm(v: FloatArray) -> float:
    """``np.linalg.norm(v)`` of a vector, bit for bit: what it computes, ``sqrt(v.dot(v))``,
    without its Python checks (several µs a call right after the physics)."""
    return math.sqrt(v.dot(v))


class _Threshold(Predicate):
    """State predicates: a value compared with a bound, at the end (last update) or any time."""

    unit = "m"
    scale = 1.0

    def __init__(self, spec: PredicateSpec, bound: float, *, upper: bool = False) -> None:
        super().__init__(spec)
        self.bound = bound
        self.upper = upper
        """True: holds if value <= bound; else value >= bound (or <= for a negative bound)."""
        self.value = math.nan
        self.ever = False
        self.best = math.nan

    def _ok(self, v: float) -> bool:
        if self.upper:
            return v <= self.bound
        return v >= self.bound if self.bound >= 0.0 else v <= self.bound

    @abstractmethod
    def measure(self, data: mujoco.MjData) -> float: ...

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        self._take(self.measure(data))

    def _take(self, v: float) -> None:
        """Take the measure ``v`` (:meth:`measure`'s, or the engine's compiled
        :class:`BlockJudge`'s): the value now, the best so far, whether it ever held."""
        self.value = v
        better = math.isnan(self.best) or (
            (v < self.best) if (self.upper or self.bound < 0.0) else (v > self.best)
        )
        if better:
            self.best = v
        if self._ok(v):
            self.ever = True

    def holding(self) -> bool:
        if math.isnan(self.value):
            return False
        return self.ever if self.spec.when is When.ANY else self._ok(self.value)

    def result(self) -> PredicateResult:
        if math.isnan(self.value):
            return self.not_reached(self.bound)
        any_time = self.spec.when is When.ANY
        v = self.best if any_time else self.value
        holds = self.ever if any_time else self._ok(self.value)
        op = "<=" if self.upper else (">=" if self.bound >= 0 else "<=")
        when = "best" if any_time else "final"
        detail = (
            f"{self.spec.kind} {when} {v * self.scale:.4g} {self.unit} "
            f"({op} {self.bound * self.scale:.4g} {self.unit} required)"
        )
        return self._result(holds, v * self.scale, self.bound * self.scale, detail)


class JointDisplacement(_Threshold):
    """Displacement of a slide [m] or hinge [rad] joint from its initial value."""

    def __init__(self, spec: JointDisplacementSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec, spec.min)
        j = _name_id(model, mujoco.mjtObj.mjOBJ_JOINT, spec.joint, spec, "joint")
        jtype = model.jnt_type[j]
        if jtype not in (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)):
            raise _fail(spec, "joint", f"expected a slide or hinge joint, {spec.joint!r} is not")
        self.unit = "m" if jtype == int(mujoco.mjtJoint.mjJNT_SLIDE) else "rad"
        self.adr = int(model.jnt_qposadr[j])
        self.abs = spec.abs
        self.q0: float | None = None

    def measure(self, data: mujoco.MjData) -> float:
        q = float(_views(data).qpos[self.adr])
        if self.q0 is None:
            self.q0 = q
        d = q - self.q0
        return abs(d) if self.abs else d


class JointRotation(JointDisplacement):
    """Rotation of a hinge from its initial angle, bound in degrees."""

    unit = "deg"
    scale = 180.0 / math.pi

    def __init__(self, spec: JointRotationSpec, model: mujoco.MjModel) -> None:
        j = _name_id(model, mujoco.mjtObj.mjOBJ_JOINT, spec.joint, spec, "joint")
        if model.jnt_type[j] != int(mujoco.mjtJoint.mjJNT_HINGE):
            raise _fail(spec, "joint", f"expected a hinge joint, {spec.joint!r} is not")
        proxy = JointDisplacementSpec.model_construct(
            **_common(spec), joint=spec.joint, min=math.radians(spec.min_deg), abs=spec.abs
        )
        super().__init__(proxy, model)
        self.spec = spec
        self.unit = "deg"


def _common(spec: PredicateSpec) -> dict[str, Any]:
    return {
        "name": spec.name,
        "kind": spec.kind,
        "role": spec.role,
        "when": spec.when,
        "phase": spec.phase,
        "phases": spec.phases,
        "origin": spec.origin,
    }


class BodyDistance(_Threshold):
    """Distance between a body origin and another body origin or a site [m], in [min, max]."""

    def __init__(self, spec: BodyDistanceSpec, model: mujoco.MjModel) -> None:
        upper = spec.min is None
        super().__init__(spec, spec.max if upper else spec.min, upper=upper)  # type: ignore[arg-type]
        self.lo, self.hi = spec.min, spec.max
        self.a = _name_id(model, mujoco.mjtObj.mjOBJ_BODY, spec.body_a, spec, "body_a")
        if spec.body_b is not None:
            self.b = _name_id(model, mujoco.mjtObj.mjOBJ_BODY, spec.body_b, spec, "body_b")
            self.site = False
        else:
            self.b = _name_id(model, mujoco.mjtObj.mjOBJ_SITE, str(spec.site), spec, "site")
            self.site = True

    def _ok(self, v: float) -> bool:
        return (self.lo is None or v >= self.lo) and (self.hi is None or v <= self.hi)

    def measure(self, data: mujoco.MjData) -> float:
        v = _views(data)
        pb = v.site_xpos[self.b] if self.site else v.xpos[self.b]
        return _norm(v.xpos[self.a] - pb)


class BodyDisplacement(_Threshold):
    """Displacement of a body origin from its initial position [m] (along ``axis`` if given)."""

    def __init__(self, spec: BodyDisplacementSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec, spec.min)
        self.body = _name_id(model, mujoco.mjtObj.mjOBJ_BODY, spec.body, spec, "body")
        self.axis = None if spec.axis is None else np.array(spec.axis)
        self.p0: FloatArray | None = None

    def measure(self, data: mujoco.MjData) -> float:
        p = _views(data).xpos[self.body]
        if self.p0 is None:
            self.p0 = p.copy()
        d = p - self.p0
        return _norm(d) if self.axis is None else float(d @ self.axis)


class SiteNear(_Threshold):
    """Distance between two sites at most ``max`` [m]."""

    def __init__(self, spec: SiteNearSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec, spec.max, upper=True)
        self.a = _name_id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site_a, spec, "site_a")
        self.b = _name_id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site_b, spec, "site_b")

    def measure(self, data: mujoco.MjData) -> float:
        sites = _views(data).site_xpos
        return _norm(sites[self.a] - sites[self.b])


def _group_geoms(model: mujoco.MjModel, spec: PredicateSpec, key: str, g: GroupSpec) -> np.ndarray:
    try:
        ids = resolve_group(model, g)
    except ValueError as exc:
        raise _fail(spec, key, str(exc)) from exc
    if ids.size == 0:
        raise _fail(spec, key, f"group {g.name!r} has no colliding geoms")
    return ids


class Collision(Predicate):
    """Contact between the two groups deeper than ``min_depth`` [m], from ``data.contact``."""

    def __init__(self, spec: CollisionSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec)
        self.min_depth = spec.min_depth
        self.in_a = np.zeros(model.ngeom, dtype=bool)
        self.in_b = np.zeros(model.ngeom, dtype=bool)
        self.in_a[_group_geoms(model, spec, "group_a", spec.group_a)] = True
        self.in_b[_group_geoms(model, spec, "group_b", spec.group_b)] = True
        self._a: list[bool] = self.in_a.tolist()
        self._b: list[bool] = self.in_b.tolist()
        self.model = model
        self.depth = 0.0
        self.count = 0
        self.first: str | None = None

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        if data.ncon == 0:
            return
        con = data.contact
        limit = -self.min_depth
        dist = con.dist.tolist()
        deep = [k for k, x in enumerate(dist) if x < limit]
        if not deep:
            return
        geom = con.geom.tolist()
        in_a, in_b = self._a, self._b
        hit_k, hit_pen = -1, -math.inf
        for k in deep:
            g1, g2 = geom[k]
            if ((in_a[g1] and in_b[g2]) or (in_b[g1] and in_a[g2])) and -dist[k] > hit_pen:
                hit_k, hit_pen = k, -dist[k]
        if hit_k >= 0:
            self._hit(geom[hit_k], hit_pen, t, (extra or {}).get("periods", 1))

    def _hit(self, geoms: Sequence[int], penetration: float, t: float, periods: int) -> None:
        """The deepest contact between the groups at ``t`` [s] was between ``geoms``,
        ``penetration`` deep [m] (the scan's, or the engine's compiled :class:`BlockJudge`'s),
        and counts for ``periods`` periods."""
        self.count += periods
        self.depth = max(self.depth, penetration)
        if self.first is None:
            m = self.model
            a, b = geoms
            na = m.geom(a).name or m.body(m.geom_bodyid[a]).name
            nb = m.geom(b).name or m.body(m.geom_bodyid[b]).name
            self.first = f"{na} vs {nb} at t = {t:.3f} s"

    def holding(self) -> bool:
        return self.first is not None

    def result(self) -> PredicateResult:
        s: CollisionSpec = self.spec  # type: ignore[assignment]
        groups = f"{s.group_a.name!r} and {s.group_b.name!r}"
        if self.first is None:
            return self._result(False, 0.0, self.min_depth, f"no contact between {groups}")
        detail = (
            f"contact between {groups}: first {self.first}, max depth {self.depth * 1e3:.2f} mm,"
            f" {self.count} step(s)"
        )
        return self._result(True, self.depth, self.min_depth, detail)


class ForbiddenEntry(Predicate):
    """Tool tip deeper than ``margin`` [m] inside a forbidden fixture region (world coords)."""

    def __init__(self, spec: ForbiddenEntrySpec, model: mujoco.MjModel) -> None:
        super().__init__(spec)
        self.names = spec.fixtures
        self.margin = spec.margin
        self.site = (
            None
            if spec.site is None
            else _name_id(model, mujoco.mjtObj.mjOBJ_SITE, spec.site, spec, "site")
        )
        self.depth = -math.inf
        self.first: str | None = None
        self._boxes: dict[str, tuple[Any, ...]] = {}
        self._anchors: dict[str, tuple[Any, FloatArray, float, tuple[float, float, float]]] = {}
        """Per region: (region, a block's last tip, its signed distance, the tip as floats) [m]."""
        self._pending: list[tuple[str, Any, Sequence[float]]] = []
        """Blocks' last tips whose closest approach is still to be measured (flush())."""

    def flush(self) -> None:
        """Measure the closest approach of the blocks' last tips kept by :meth:`_observe`
        (one vectorised query per region; the engine calls it at the end of a batch of
        blocks, :meth:`result` before it answers)."""
        pending, self._pending = self._pending, []
        while pending:
            name, region = pending[0][0], pending[0][1]
            mine = [p for p in pending if p[0] == name and p[1] is region]
            pending = [p for p in pending if not (p[0] == name and p[1] is region)]
            d = region.signed_distance_list([p[2] for p in mine])
            self.depth = max(self.depth, -min(d))

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        regions = (extra or {}).get("regions")
        if not regions:
            return
        if self.site is not None:
            tip = data.site_xpos[self.site]
        else:
            tip = (extra or {}).get("tool_tip")
            if tip is None:
                return
        if type(tip) is not np.ndarray or tip.dtype is not _F64:  # (the engine's are)
            tip = np.asarray(tip, dtype=np.float64)
        if tip.ndim == 2:  # a block of periods (the engine's block step): each tip
            self._observe_block(tip, (extra or {}).get("times"), regions, t)
            return
        self._observe_tip(tip, t, regions)

    def _box(self, name: str, region: Any) -> tuple[Any, ...]:
        box = self._boxes.get(name)
        if box is None or box[0] is not region:
            lo, hi = region.bounds()
            box = self._boxes[name] = (region, *lo.tolist(), *hi.tolist())
        return box

    def _observe_block(
        self,
        tips: FloatArray,
        times: Any,
        regions: Mapping[str, Any],
        t: float,
        box: Sequence[float] | None = None,
    ) -> None:
        """A block of tool tips ``tips`` (n, 3) at ``times`` (the engine's block step);
        ``box``: their smallest and largest coordinates then the last tip's (9 floats, the
        engine's compiled :attr:`JudgeKernels.tip_box`; None: taken here)."""
        # The tips' bounding box as plain floats (the per-axis extremes are exactly the ones
        # numpy's reductions give: comparisons only).
        if box is None:
            xs, ys, zs = tips.T.tolist()
            lo = [min(xs), min(ys), min(zs)]
            hi = [max(xs), max(ys), max(zs)]
            end = (xs[-1], ys[-1], zs[-1])
        else:
            lo, hi, end = box[0:3], box[3:6], tuple(box[6:9])
        for name in self.names:
            region = regions.get(name)
            if region is not None:
                self._block_region(name, region, tips, times, t, lo, hi, end)

    def _block_region(
        self,
        name: str,
        region: Any,
        tips: FloatArray,
        times: Any,
        t: float,
        lo: Sequence[float],
        hi: Sequence[float],
        end: tuple[float, ...],
    ) -> None:
        """:meth:`_observe_block` for one of its regions, ``region`` (named ``name``): the
        tips' box ``lo``, ``hi`` and the last tip ``end``. The engine's compiled
        :class:`BlockJudge` makes the same two skips first and calls this only where
        neither applies."""
        anchor = self._anchors.get(name)
        if anchor is not None and anchor[0] is region:
            # The last tip measured exactly, at signed distance d: every tip of the block
            # is within r ≤ √3·max|Δ| of it, so none is deeper than r − d (1-Lipschitz);
            # if that cannot exceed the depth so far, the block changes nothing (exact).
            # max|Δ| from the box: max_j fl(x_j − a) = fl(max_j x_j − a) (rounding is
            # monotonic), so it is the largest |tip − anchor| coordinate to the last bit.
            ax, ay, az = anchor[3]
            r = _SQRT3 * max(hi[0] - ax, ax - lo[0], hi[1] - ay, ay - lo[1], hi[2] - az, az - lo[2])
            if r - anchor[2] + _SLACK <= self.depth:  # the slack covers the rounding
                return
            if r - anchor[2] + _SLACK <= self.margin:
                # No tip can enter: the closest approach is the last tip's, measured with
                # the others of the batch (flush()), as below.
                self._pending.append((name, region, end))
                return
        _, x0, y0, z0, x1, y1, z1 = self._box(name, region)
        dx = x0 - hi[0] if hi[0] < x0 else (lo[0] - x1 if lo[0] > x1 else 0.0)
        dy = y0 - hi[1] if hi[1] < y0 else (lo[1] - y1 if lo[1] > y1 else 0.0)
        dz = z0 - hi[2] if hi[2] < z0 else (lo[2] - z1 if lo[2] > z1 else 0.0)
        outside2 = dx * dx + dy * dy + dz * dz
        if outside2 > 0.0 and -math.sqrt(outside2) < self.depth:
            return
        # The signed distance is 1-Lipschitz: every tip of the block lies within r of the
        # last one, so its depth is at most r − d(last). If that cannot reach the depth so
        # far, the last tip decides (exact); if it cannot reach the margin, no tip enters
        # and the depth is the last tip's (the closest approach sampled once per block
        # while provably outside); otherwise every tip is measured.
        last = tips[-1]
        d = float(region.signed_distance(last))
        self._anchors[name] = (region, last.copy(), d, end)
        r2 = 0.0  # r bounded by the tips' bounding box around the last one
        for a, b, c in zip(lo, hi, end, strict=True):
            r2 += max(c - a, b - c) ** 2
        r = math.sqrt(r2)
        if r - d <= max(self.depth, self.margin):
            self.depth = max(self.depth, -d)
            return
        for j, tip in enumerate(tips):
            self._observe_tip(tip, t if times is None else float(times[j]), {name: region})

    def _observe_tip(self, tip: FloatArray, t: float, regions: Mapping[str, Any]) -> None:
        x, y, z = tip.tolist()
        for name in self.names:
            region = regions.get(name)
            if region is None:
                continue
            # Broad phase: the distance to the region's bounding box bounds the distance to the
            # region from below, so a box farther than the closest approach so far cannot
            # change the result (exact, not an approximation).
            _, x0, y0, z0, x1, y1, z1 = self._box(name, region)
            dx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
            dy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
            dz = z0 - z if z < z0 else (z - z1 if z > z1 else 0.0)
            outside2 = dx * dx + dy * dy + dz * dz
            if outside2 > 0.0 and -math.sqrt(outside2) < self.depth:
                continue
            depth = -float(region.signed_distance(tip))
            if depth > self.depth:
                self.depth = depth
            if depth > self.margin and self.first is None:
                self.first = f"{name!r} at t = {t:.3f} s"

    def holding(self) -> bool:
        return self.first is not None

    def result(self) -> PredicateResult:
        self.flush()
        if self.first is None:
            v = self.depth if math.isfinite(self.depth) else 0.0
            return self._result(False, v, self.margin, "tool tip stayed out of forbidden regions")
        detail = (
            f"tool tip entered forbidden region {self.first}, max depth "
            f"{self.depth * 1e3:.2f} mm (margin {self.margin * 1e3:.2f} mm)"
        )
        return self._result(True, self.depth, self.margin, detail)


class ValveSaturation(Predicate):
    """Fraction of updates with any valve at |u| >= ``threshold_v`` above ``max_fraction``."""

    def __init__(self, spec: ValveSaturationSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec)
        self.threshold = spec.threshold_v
        self.max_fraction = spec.max_fraction
        ids = [
            _name_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a, spec, f"actuators[{i}]")
            for i, a in enumerate(spec.actuators)
        ]
        self.ids = np.array(ids if ids else range(model.nu), dtype=int)
        self._all = not ids
        self.samples = 0
        self.saturated = 0

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        u = (extra or {}).get("valve_voltages")
        if u is None:
            u = data.ctrl if self._all else data.ctrl[self.ids]
        else:
            u = np.asarray(u)
        if u.ndim == 2:  # a block of periods (the engine's block step): every period counts
            self.samples += u.shape[0]
            if u.size:
                peak = _MAX(np.abs(u), axis=1)
                self.saturated += int(np.count_nonzero(peak >= self.threshold))
            return
        self.samples += 1
        if u.size and float(np.abs(u).max()) >= self.threshold:
            self.saturated += 1

    def observe_count(self, samples: int, saturated: int) -> None:
        """Count ``samples`` periods of which ``saturated`` had a valve at |u| >= the
        threshold (the engine's compiled count over its record rows; the same as
        :meth:`update` with those periods' voltages)."""
        self.samples += samples
        self.saturated += saturated

    @property
    def fraction(self) -> float:
        """Saturated fraction of the updates so far [-]."""
        return self.saturated / self.samples if self.samples else 0.0

    def holding(self) -> bool:
        return self.fraction > self.max_fraction

    def result(self) -> PredicateResult:
        f = self.fraction
        holds = f > self.max_fraction
        detail = (
            f"valves at |u| >= {self.threshold:g} V in {100 * f:.2f} % of {self.samples} samples"
            f" (max {100 * self.max_fraction:.2f} %)"
        )
        return self._result(holds, f, self.max_fraction, detail)


class Timeout(Predicate):
    """The run reached the timeout [s]."""

    def __init__(self, spec: TimeoutSpec, model: mujoco.MjModel) -> None:
        super().__init__(spec)
        self.timeout = spec.timeout
        self.t = 0.0
        self.timed_out = False

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        self.t = t
        flag = (extra or {}).get("timed_out")
        self.timed_out = bool(flag) if flag is not None else t >= self.timeout

    def holding(self) -> bool:
        return self.timed_out

    def result(self) -> PredicateResult:
        if self.timed_out:
            return self._result(True, self.t, self.timeout, f"timed out at {self.t:.2f} s")
        return self._result(
            False, self.t, self.timeout, f"finished at {self.t:.2f} s (timeout {self.timeout:g} s)"
        )


class _BlockJudgeArgs(ctypes.Structure):
    """``hapto_block_judge`` of ``_judge.c`` (its fields' meaning is there)."""

    _fields_ = [
        ("model", ctypes.c_void_p),
        ("data", ctypes.c_void_p),
        ("n_state", ctypes.c_int),
        ("state_kind", ctypes.c_void_p),
        ("state_ids", ctypes.c_void_p),
        ("state_axis", ctypes.c_void_p),
        ("state_ref", ctypes.c_void_p),
        ("state_has_ref", ctypes.c_void_p),
        ("state_take", ctypes.c_void_p),
        ("state_flags", ctypes.c_void_p),
        ("n_coll", ctypes.c_int),
        ("coll_in", ctypes.c_void_p),
        ("coll_limit", ctypes.c_void_p),
        ("coll_hit", ctypes.c_void_p),
        ("coll_pen", ctypes.c_void_p),
        ("rows", ctypes.c_void_p),
        ("stride", ctypes.c_int),
        ("tip", ctypes.c_int),
        ("time", ctypes.c_int),
        ("n_slot", ctypes.c_int),
        ("slot_entry", ctypes.c_void_p),
        ("slot", ctypes.c_void_p),
        ("entry", ctypes.c_void_p),
        ("slack", ctypes.c_double),
        ("slot_code", ctypes.c_void_p),
        ("out", ctypes.c_void_p),
        ("kept", ctypes.c_void_p),
        ("kept_tip", ctypes.c_void_p),
        ("kept_room", ctypes.c_int),
        ("n_kept", ctypes.c_int),
        ("n_sat", ctypes.c_int),
        ("valve", ctypes.c_int),
        ("n_valve", ctypes.c_int),
        ("sat_bound", ctypes.c_void_p),
        ("sat_count", ctypes.c_void_p),
    ]


#: _judge.c's measures of the state predicates (HAPTO_JOINT ...), their verdict's flags
#: (HAPTO_LO ...) and what the call returns (HAPTO_SEEN_...).
_JOINT, _BODY_BODY, _BODY_SITE, _SITE_SITE, _BODY_MOVED, _BODY_ALONG = range(6)
_LO, _HI, _LOWER = 1, 2, 4
_SEEN_CONTACT, _SEEN_REGION, _SEEN_REF, _SEEN_SATURATED = 1, 2, 4, 8
#: Doubles per forbidden region of a tip predicate (HAPTO_SLOT).
_SLOT = 11


def _state_kind(p: Predicate) -> tuple[int, int, int] | None:
    """(measure, id, id) of a state predicate that :class:`BlockJudge` measures in C (None:
    it keeps its own :meth:`_Threshold.measure`): the classes here, not subclasses, which may
    measure otherwise."""
    cls = type(p)
    if cls is JointDisplacement or cls is JointRotation:
        return _JOINT, p.adr, int(p.abs)  # type: ignore[attr-defined]
    if cls is BodyDistance:
        return (_BODY_SITE if p.site else _BODY_BODY), p.a, p.b  # type: ignore[attr-defined]
    if cls is SiteNear:
        return _SITE_SITE, p.a, p.b  # type: ignore[attr-defined]
    if cls is BodyDisplacement:
        along = p.axis is not None  # type: ignore[attr-defined]
        return (_BODY_ALONG if along else _BODY_MOVED), p.body, 0  # type: ignore[attr-defined]
    return None


def _verdict(p: _Threshold) -> tuple[int, float, float]:
    """(flags, lo, hi) of :meth:`_Threshold._ok` and :meth:`_Threshold._take`'s "better"
    for ``p`` (_judge.c's HAPTO_LO, HAPTO_HI, HAPTO_LOWER)."""
    flags = _LOWER if (p.upper or p.bound < 0.0) else 0
    if isinstance(p, BodyDistance):
        lo, hi = p.lo, p.hi
        flags |= (0 if lo is None else _LO) | (0 if hi is None else _HI)
        return flags, 0.0 if lo is None else lo, 0.0 if hi is None else hi
    if p.upper or p.bound < 0.0:
        return flags | _HI, 0.0, p.bound
    if p.bound >= 0.0:
        return flags | _LO, p.bound, 0.0
    return flags | _HI, 0.0, p.bound  # (a NaN bound: never holds, as v <= NaN)


class BlockJudge:
    """The predicates of a phase that the engine's block step judges in one compiled call
    per block (``hapto_judge_block`` of ``tasks/_judge.c``, a function of MuJoCo's model and
    data and one struct; built per phase plan by
    :meth:`~hapto_sim.session.run.TaskRun._plan`):

    * the state predicates (:class:`_Threshold`'s classes here): their measure and what
      :meth:`_Threshold._take` does with it (value, best, ever), kept in the struct within a
      batch: :meth:`load` at the batch's start, :meth:`store` at its end (and every block for
      the ``eager`` ones, which the failure poll or the phase's end read);
    * the collision predicates: the contact scan of :meth:`Collision._observe`;
    * the forbidden-entry predicates on the record rows' tool tips: the block's tip box and,
      per region, the two exact skips of :meth:`ForbiddenEntry._block_region`;
    * the valve-saturation predicates: every period's count (the compiled count of
      :meth:`ValveSaturation.observe_count`), kept in the struct and written into them where
      the engine brings them up to date (:meth:`store_counts`: when one could hold, at a
      batch's end), and whether one's fraction is beyond its bound.

    :meth:`block` returns what Python must act on (0 in most blocks), :meth:`settle` acts on
    it: a contact between a collision predicate's groups (:meth:`Collision._hit`), a state
    predicate's first measure (its reference), a region not skipped (the predicate's own
    :meth:`ForbiddenEntry._block_region`, and for its later regions in that block).

    The reference is every predicate's own ``_observe``, which the engine runs without the
    library; ``tests/test_task_predicates.py`` runs tasks both ways and compares every
    predicate's state after every batch.
    """

    def __init__(
        self,
        call: Any,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        predicates: Sequence[Predicate],
        tips: Sequence[ForbiddenEntry],
        regions: Mapping[str, Any],
        rows: np.ndarray,
        columns: tuple[int, int, int, int],
        eager: Collection[Predicate] = (),
        saturation: Sequence[ValveSaturation] = (),
    ) -> None:
        """``call``: :attr:`JudgeKernels.judge_block`; ``predicates``: those the engine
        updates every block (the ones this class does not take are left in :attr:`rest`);
        ``tips``: the forbidden-entry predicates on the record rows' tool tips, ``regions``
        their regions by name; ``rows``: the record rows (their address stays), ``columns``:
        the tip's first, the time's, the first valve's column and how many valves;
        ``eager``: predicates read between two blocks (stored after every block);
        ``saturation``: the valve-saturation predicates, which count every period's valves
        (as their ``observe_count`` of the engine's compiled count)."""
        c_int, c_double = ctypes.c_int, ctypes.c_double
        self.states: list[tuple[int, _Threshold]] = []
        """The state predicates it takes, with their index in the struct."""
        kinds: list[tuple[int, int, int]] = []
        axes: list[float] = []
        verdicts: list[tuple[int, float, float]] = []
        self.collisions: list[Collision] = []
        self.rest: list[Predicate] = []
        """The per-block predicates left to their own ``_observe``."""
        for p in predicates:
            kind = _state_kind(p)
            if kind is not None:
                assert isinstance(p, _Threshold)
                self.states.append((len(kinds), p))
                kinds.append(kind)
                axis = getattr(p, "axis", None)
                axes += [0.0] * 3 if axis is None else [float(x) for x in axis]
                verdicts.append(_verdict(p))
            elif type(p) is Collision:
                self.collisions.append(p)
            else:
                self.rest.append(p)
        self.rest_reads_rows = any(type(p) is not Clearance for p in self.rest)
        """Whether a predicate of :attr:`rest` may read the block's tool tips and times from
        its extra (clearance reads neither)."""
        self.referenced = [
            (i, p) for i, p in self.states if isinstance(p, (JointDisplacement, BodyDisplacement))
        ]
        """The state predicates measured from a reference taken at their first measure."""
        self.eager = [(i, p) for i, p in self.states if p in eager]
        self.slots = [
            (e, f, name, regions[name])
            for e, f in enumerate(tips)
            for name in f.names
            if regions.get(name) is not None
        ]
        """(its predicate's index, the predicate, the region's name, the region), in the
        order :meth:`ForbiddenEntry._observe_block` goes through them."""
        self.tips = list(tips)
        ns, nc, nt = len(kinds), len(self.collisions), len(self.slots)
        self._kind = (c_int * max(ns, 1))(*[k[0] for k in kinds])
        self._ids = (c_int * max(2 * ns, 1))(*[i for k in kinds for i in k[1:]])
        self._axis = (c_double * max(3 * ns, 1))(*axes)
        self.ref = (c_double * max(3 * ns, 1))()
        self.has_ref = (c_int * max(ns, 1))()
        self.take = (c_double * max(4 * ns, 1))(
            *[x for _, lo, hi in verdicts for x in (math.nan, math.nan, lo, hi)]
        )
        """Per state predicate: its value, its best so far, the bounds of its verdict."""
        self.flags = (c_int * max(2 * ns, 1))(*[x for f, _, _ in verdicts for x in (0, f)])
        """Per state predicate: whether it ever held, its verdict's flags."""
        masks = np.zeros((max(nc, 1), 2, model.ngeom), dtype=np.uint8)
        for c, p in enumerate(self.collisions):
            masks[c, 0], masks[c, 1] = p.in_a, p.in_b
        self._masks = masks
        self._limit = (c_double * max(nc, 1))(*[-p.min_depth for p in self.collisions])
        self.hit = (c_int * max(nc, 1))()
        self.pen = (c_double * max(nc, 1))()
        self._slot_entry = (c_int * max(nt, 1))(*[e for e, *_ in self.slots])
        self.slot = (c_double * max(_SLOT * nt, 1))()
        self.entry = (c_double * max(2 * len(tips), 1))()
        self.code = (c_int * max(nt, 1))()
        self.out = (c_double * 10)()
        """The block's tips' box (9: smallest, largest, last) and its last period's time."""
        room = rows.shape[0] * nt  # (a batch's blocks at most, each slot once)
        self.kept = (c_int * max(room, 1))()
        self.kept_tip = (c_double * max(3 * room, 1))()
        """The slots and the blocks' last tips kept for the batch's closest approach (code 1
        in a block where no region is measured), in order; :meth:`_take_kept`."""
        self.saturation = list(saturation)
        bounds = [x for p in self.saturation for x in (p.threshold, p.max_fraction)]
        self._sat_bound = (c_double * max(len(bounds), 1))(*bounds)
        self.sat_count = (c_int * max(len(bounds), 1))()
        """Per valve-saturation predicate: its periods and saturated periods so far."""
        address = ctypes.addressof
        self._args = _BlockJudgeArgs(
            model._address, data._address,
            ns, address(self._kind), address(self._ids), address(self._axis),
            address(self.ref), address(self.has_ref), address(self.take), address(self.flags),
            nc, masks.ctypes.data, address(self._limit), address(self.hit), address(self.pen),
            rows.ctypes.data, rows.shape[1], columns[0], columns[1],
            nt, address(self._slot_entry), address(self.slot), address(self.entry), _SLACK,
            address(self.code), address(self.out), address(self.kept), address(self.kept_tip),
            room, 0, len(self.saturation), columns[2], columns[3], address(self._sat_bound),
            address(self.sat_count),
        )  # fmt: skip
        self._keep = (model, data, rows)  # (their memory, while the struct holds addresses)
        self._data = data
        self._call = call
        self._struct = ctypes.byref(self._args)
        self.held = False
        """Whether the struct holds the state predicates' state ahead of their attributes
        (a block ran since the last :meth:`store`)."""
        for i, (_, f, name, region) in enumerate(self.slots):
            self.slot[_SLOT * i + 5 : _SLOT * (i + 1)] = f._box(name, region)[1:]
        for e in range(len(tips)):
            self._load_anchors(e)
        self.load()

    def load(self) -> None:
        """Load what the call reads of the predicates' state (at each batch's start: a key
        frame may have been restored, a batch's end measured the tips' closest approach):
        the state predicates' references, values, bests and whether they ever held, the
        tip predicates' depths."""
        if self.held:  # (a batch that raised: its blocks' state first)
            self.store()
        ref, has, take, flags = self.ref, self.has_ref, self.take, self.flags
        for i, p in self.referenced:
            r = p.p0 if isinstance(p, BodyDisplacement) else p.q0  # type: ignore[attr-defined]
            has[i] = r is not None
            if r is not None:
                ref[3 * i : 3 * i + 3] = [r, 0.0, 0.0] if type(r) is float else r.tolist()
        for i, p in self.states:
            take[4 * i] = p.value
            take[4 * i + 1] = p.best
            flags[2 * i] = p.ever
        entry = self.entry
        for e, f in enumerate(self.tips):
            entry[2 * e : 2 * e + 2] = [f.depth, f.margin]
        count = self.sat_count
        for i, v in enumerate(self.saturation):
            count[2 * i : 2 * i + 2] = [v.samples, v.saturated]

    def store(self) -> None:
        """Write the state predicates' state from the struct into their attributes, and the
        tips it kept into their predicates' (at a batch's end, before anything reads them:
        the flush, a key frame, a result). The saturation counts are written where the engine
        brings those predicates up to date (:meth:`store_counts`)."""
        self.held = False
        self._take_kept()
        self._store_states(self.states)

    def _store_states(self, states: list[tuple[int, _Threshold]]) -> None:
        """Write ``states``' value, best and whether it ever held from the struct (their
        index in it, the predicate) into their attributes."""
        take, flags = self.take, self.flags
        for i, p in states:
            p.value = take[4 * i]
            p.best = take[4 * i + 1]
            p.ever = flags[2 * i] != 0

    def store_counts(self) -> None:
        """Write the valve-saturation counts into their predicates (where the engine brings
        them up to date: when one could hold, at a batch's end)."""
        count = self.sat_count
        for i, v in enumerate(self.saturation):
            v.samples, v.saturated = count[2 * i], count[2 * i + 1]

    def _take_kept(self) -> None:
        """Hand the blocks' last tips the call kept to their predicates' ``_pending``, in the
        order :meth:`ForbiddenEntry._block_region` would have (blocks, then slots)."""
        args = self._args
        n = args.n_kept
        if n:
            args.n_kept = 0
            slots, tips = self.slots, self.kept_tip[: 3 * n]
            ends = zip(tips[0::3], tips[1::3], tips[2::3], strict=True)  # (as the box's)
            for i, end in zip(self.kept[:n], ends, strict=True):
                _, f, name, region = slots[i]
                f._pending.append((name, region, end))

    def _load_anchors(self, e: int) -> None:
        """Load tip predicate ``e``'s anchors and depth (only its own
        :meth:`ForbiddenEntry._block_region` changes its anchors: here, or in the reference
        path, which runs without this class)."""
        f = self.tips[e]
        self.entry[2 * e : 2 * e + 2] = [f.depth, f.margin]
        slot = self.slot
        for i, (k, _, name, region) in enumerate(self.slots):
            if k == e:
                anchor = f._anchors.get(name)
                if anchor is not None and anchor[0] is region:
                    slot[_SLOT * i : _SLOT * i + 5] = [1.0, *anchor[3], anchor[2]]
                else:
                    slot[_SLOT * i] = 0.0

    def block(self, row: int, n: int) -> int:
        """Judge the block of ``n`` periods from record row ``row`` (the state after it in
        ``data``). Returns the call's flags (0: nothing else to do; else :meth:`settle`)."""
        seen: int = self._call(self._struct, row, n)
        self.held = True
        if self.eager:
            self._store_states(self.eager)
        return seen

    @property
    def time(self) -> float:
        """The block's last period's time [s] (its record row's)."""
        return self.out[9]  # type: ignore[no-any-return]

    def settle(self, seen: int, rows: np.ndarray, tip: slice, time: int) -> list[Predicate]:
        """What the call flagged (``seen``) for the block's record rows ``rows`` (their
        tip columns ``tip``, time column ``time``): a state predicate's reference, a
        collision predicate's contact, a region not skipped. Returns the predicates whose
        verdict may have changed (for the failure poll)."""
        touched: list[Predicate] = []
        n, t = rows.shape[0], self.time
        if seen & _SEEN_SATURATED:  # (one may hold: the poll reads their counts)
            self.store_counts()
            touched += self.saturation
        if seen & _SEEN_REF:
            for i, p in self.referenced:
                if isinstance(p, BodyDisplacement):
                    if p.p0 is None:
                        p.p0 = np.array(self.ref[3 * i : 3 * i + 3])
                elif p.q0 is None:  # type: ignore[attr-defined]
                    p.q0 = self.ref[3 * i]  # type: ignore[attr-defined]
        if seen & _SEEN_CONTACT:
            hit, pen = self.hit, self.pen
            for c, p in enumerate(self.collisions):
                k = hit[c]
                if k >= 0:
                    p._hit(self._data.contact.geom[k].tolist(), pen[c], t, n)
                    touched.append(p)
        if seen & _SEEN_REGION:
            self._take_kept()  # (the earlier blocks' first)
            box, code = self.out, self.code
            lo, hi, end = box[0:3], box[3:6], tuple(box[6:9])
            tips, times = rows[:, tip], rows[:, time]
            redo: set[int] = set()  # the predicates whose state their own method changed
            for i, (e, f, name, region) in enumerate(self.slots):
                c = code[i]
                if e in redo:  # (the call's skips took its depth before the change)
                    f._block_region(name, region, tips, times, t, lo, hi, end)
                elif c == 1:
                    f._pending.append((name, region, end))
                elif c == 2:
                    f._block_region(name, region, tips, times, t, lo, hi, end)
                    redo.add(e)
                    touched.append(f)
            for e in redo:
                self._load_anchors(e)
        return touched


#: Slack of the clearance broad phase [m]: a pair is skipped only if its lower bound exceeds
#: ``distmax`` by this much, so rounding in the bound can never skip a pair that is nearer.
#: Also the slack of a measured pair's lower bound: ``mj_geomDistance`` on meshes converges
#: to MuJoCo's ``ccd_tolerance`` (1e-6), so two of its answers may disagree by that much.
_BROAD_SLACK = 1e-6


class _ClearanceGate:
    """The broad phase of :class:`Clearance` at the reference poses (:class:`_PairBounds`), a
    view of the numbers that both samples, the compiled and the Python one, read and write
    (the geoms' ``counts`` and ``numbers``, :class:`_ClearanceGeoms`): whether there is one
    yet, by how much every far pair was beyond the reach [m], the cap [m], the near pairs, and
    their least lower bound when they were last gone through [m] (−∞: one has none, or is
    unbounded; while every geom moves less than half of what it exceeds the cap by, no near
    pair can be nearer than the cap)."""

    __slots__ = ("_counts", "_numbers", "_near")

    def __init__(self, geoms: _ClearanceGeoms) -> None:
        self._counts, self._numbers, self._near = geoms.counts, geoms.numbers, geoms.near

    @property
    def ready(self) -> bool:
        return bool(self._counts[_CI_READY])

    @property
    def margin(self) -> float:
        return self._numbers[_CD_MARGIN]  # type: ignore[no-any-return]

    @property
    def cap(self) -> float:
        return self._numbers[_CD_CAP]  # type: ignore[no-any-return]

    @property
    def floor(self) -> float:
        return self._numbers[_CD_FLOOR]  # type: ignore[no-any-return]

    @property
    def near(self) -> list[int]:
        return self._near[: self._counts[_CI_NEAR]].tolist()  # type: ignore[no-any-return]

    def state(self) -> tuple[bool, float, float, float, list[int]]:
        """(:attr:`ready`, :attr:`margin`, :attr:`cap`, :attr:`floor`, :attr:`near`)."""
        return self.ready, self.margin, self.cap, self.floor, self.near


@dataclass(frozen=True)
class _PairBounds:
    """Reference poses of :class:`Clearance`'s geoms and their bodies (one array,
    :class:`_ClearanceGeoms`) and lower bounds of the pair distances at them: per pair its
    distance when measured less its geoms' moves from the reference poses until then (less a
    slack) [m], −∞ for none. Views of the geoms' arrays, which both samples update in place."""

    poses: np.ndarray
    lower: np.ndarray


#: Clearance asks a pair measured beyond distmax again up to this many times distmax, once,
#: for a lower bound that lets it skip the pair while the geoms move less than that.
_FAR = 4.0
#: Clearance takes fresh reference poses once a geom may have moved this far [m].
_REBASE = 0.05
#: Clearance's broad phase counts as near the pairs within this much beyond the reach [m].
_NEAR = 0.01
_HALF_SQRT2 = math.sqrt(0.5)
#: Rounding in ‖ΔR‖₂ ≤ ‖ΔR‖_F / √2 per metre of bounding radius (the orientations are
#: orthonormal to ~1e-16, so the bound holds to ~1e-15) [-].
_ROT_SLACK = 1e-12


#: _judge.c's HAPTO_JUDGE_LAYOUT.
_JUDGE_LAYOUT = 3
#: _judge.c's hapto_clearance_sample layout: its pointer block (CA_*), its ints (CI_*) and
#: doubles (CD_*), a pair's ints (CP_*) and doubles (CR_*), and what it did (CLEAR_*).
(_CA_MODEL, _CA_DATA, _CA_DISTANCE, _CA_INTS, _CA_DOUBLES, _CA_IDS, _CA_ARM, _CA_REFERENCE,
 _CA_POSES, _CA_SQUARES, _CA_MOVES, _CA_PAIR_INTS, _CA_PAIR_DOUBLES, _CA_LOWER, _CA_NEAR,
 _CA_COUNT) = range(16)  # fmt: skip
(_CI_N, _CI_NB, _CI_BODY0, _CI_PAIRS, _CI_READY, _CI_NEAR, _CI_WHERE_I, _CI_WHERE_J,
 _CI_COUNT) = range(9)  # fmt: skip
(_CD_VALUE, _CD_DMAX, _CD_FAR, _CD_MARGIN, _CD_CAP, _CD_FLOOR, _CD_SLACK, _CD_REBASE, _CD_NEAR,
 _CD_MOVED, _CD_SHIFT, _CD_COUNT) = range(12)  # fmt: skip
_CP_I, _CP_J, _CP_END_A, _CP_END_B, _CP_ROW_A, _CP_ROW_B, _CP_UNBOUNDED, _CP_STRIDE = range(8)
_CR_RADIUS_A, _CR_RADIUS_B, _CR_SLACK, _CR_REACH, _CR_STRIDE = range(5)
_CLEAR_SAME, _CLEAR_VALUE, _CLEAR_WHERE = 0, 1, 2
_CLEARANCE_LAYOUT = (_CA_COUNT, _CI_COUNT, _CD_COUNT, _CP_STRIDE, _CR_STRIDE)


class JudgeKernels(NamedTuple):
    """The compiled per-block arithmetic of judging (``tasks/_judge.c``; ctypes functions)."""

    clearance_sample: Any
    """:meth:`Clearance._observe`'s common path of a due sample (one pointer block)."""
    geom_distance: int
    """The address of MuJoCo's ``mj_geomDistance`` (the clearance sample calls it)."""
    tip_box: Any
    """The smallest and largest of 3 columns over rows, and the last row's
    (:meth:`ForbiddenEntry._observe_block`'s ``box``)."""
    count_beyond: Any
    """How many rows have any of their columns at |u| >= a threshold
    (:meth:`ValveSaturation.observe_count`)."""
    judge_block: Any = None
    """:class:`BlockJudge`'s call (None: its norms are not numpy's here, :func:`_norms_agree`;
    the engine judges a block with the predicates' own methods)."""


_kernels: list[JudgeKernels | None] = []


def _norms_agree(norms: Any) -> bool:
    """Whether the compiled state predicates' two measures, ``|a − b|`` and ``(a − b) · axis``
    (``hapto_judge_norms``), are bit for bit :func:`_norm` and ``@`` here (numpy's dot may
    take another order or fused multiply-adds on another build or CPU), on vectors that tell
    those apart (random scales and signs, and a few exact cases)."""
    rng = np.random.default_rng(20261224)
    n = 512
    v = rng.standard_normal((n, 9)) * np.exp(rng.uniform(-9.0, 3.0, (n, 1)))
    v[:4] = 0.0
    v[1, :3] = (3.0, 4.0, 12.0)
    v[2, :6] = (1e-170, 2e-170, -3e-170, 1e150, -1e150, 2e150)
    v[3, :3] = v[3, 3:6] = (0.1, 0.2, 0.3)
    v = np.ascontiguousarray(v)
    out = np.zeros(2 * n)
    norms(v.ctypes.data, n, out.ctypes.data)
    for i in range(n):
        a, b, axis = v[i, :3], v[i, 3:6], v[i, 6:]
        if out[2 * i] != _norm(a - b) or out[2 * i + 1] != float((a - b) @ axis):
            return False
    return True


def judge_kernels() -> JudgeKernels | None:
    """The compiled per-block arithmetic of judging (``_judge``), or None with a warning
    (once) if it is missing or stale: the numpy and plain-float references run then."""
    if _kernels:
        return _kernels[0]
    _kernels.append(None)
    try:
        lib = native.load_extension(__file__, "_judge", "hapto_judge_layout", _JUDGE_LAYOUT)
        p, i, f = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        lib.hapto_clearance_layout.restype = ctypes.c_int
        lib.hapto_clearance_layout.argtypes = [i]
        sizes = tuple(lib.hapto_clearance_layout(k) for k in range(len(_CLEARANCE_LAYOUT)))
        if sizes != _CLEARANCE_LAYOUT:
            raise OSError(f"its clearance layout is {sizes}, not {_CLEARANCE_LAYOUT}: rebuild it")
        from hapto_sim import mujoco_capi

        distance = mujoco_capi.function_pointers(("mj_geomDistance",))[0]
        # The clearance sample keeps the GIL (a PYFUNCTYPE: a few hundred ns of C and
        # mj_geomDistance) and has no argtypes: the call passes its pointer block as it is (a
        # ctypes array: its address). ctypes never unloads the library.
        address = ctypes.cast(lib.hapto_clearance_sample, ctypes.c_void_p).value
        sample = ctypes.PYFUNCTYPE(ctypes.c_int)(address)
        sample.argtypes = None
        kernels = JudgeKernels(sample, distance, lib.hapto_tip_box, lib.hapto_count_beyond)
        kernels.tip_box.restype = None
        kernels.tip_box.argtypes = [p, i, i, p]
        kernels.count_beyond.restype = ctypes.c_int
        kernels.count_beyond.argtypes = [p, i, i, i, f]
        lib.hapto_judge_norms.restype = None
        lib.hapto_judge_norms.argtypes = [p, i, p]
        # The block judge: called once a block with ctypes objects and two ints, no argtypes
        # (their conversions cost more than the call), the GIL held (it is short).
        address = ctypes.cast(lib.hapto_judge_block_of, ctypes.c_void_p).value
        block = ctypes.PYFUNCTYPE(ctypes.c_int)(address)
        if _norms_agree(lib.hapto_judge_norms):
            kernels = kernels._replace(judge_block=block)
        else:
            warnings.warn(
                "hapto_sim: the compiled norms differ from numpy's here; judging a block "
                "with the predicates' own methods",
                RuntimeWarning,
                stacklevel=3,
            )
    except (OSError, AttributeError) as exc:
        warnings.warn(
            f"hapto_sim: compiled judging unavailable, using numpy ({exc})",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    _kernels[0] = kernels
    return kernels


@dataclass(frozen=True)
class _ClearanceGeoms:
    """The geoms of :class:`Clearance`'s pairs, what bounds how far they move, and the arrays
    that its samples (the compiled one and the Python one) read and write.

    A point of geom i, at most r_i from its centre c_i, moves by at most |Δc_i| + r_i·‖ΔR‖₂,
    R its body's orientation. R and R' rotations: R' − R = R(Q − I), Q a rotation by θ,
    whose singular values are 2 sin(θ/2) twice and 0, so ‖ΔR‖₂ = ‖ΔR‖_F / √2 (plus
    rounding: :data:`_ROT_SLACK`). One flat array of poses holds the geoms' centres (3 numbers
    each) then their bodies' orientations (9 each, one slice of ``data.xmat``): move k is the
    norm of the change of group k, its squares summed in order. :meth:`sample` is the
    reference of the compiled sample's first part (``_judge.c``'s ``clearance_moves``).
    The compiled sample is one call of ``hapto_clearance_sample`` on the arrays here (one
    pointer block, built once per ``data``: :meth:`views_for`).
    """

    model: mujoco.MjModel
    ids: np.ndarray
    """The geoms' ids."""
    span: tuple[int, int]
    """The slice of bodies that carry them."""
    rows_a: list[int]
    rows_b: list[int]
    """The rows in the moves of each pair's geoms' bodies' orientations."""
    radius_a: list[float]
    radius_b: list[float]
    """The bounding radii of each pair's geoms over √2 [m]."""
    slack: list[float]
    """Each pair's slack of a lower bound [m]."""
    reach: list[float]
    """Each pair's reach, its geoms' bounding radii plus :data:`_BROAD_SLACK` [m]."""
    arm: list[float]
    """The largest bounding radius of each body's geoms over √2 [m] (0: none)."""
    coords: np.ndarray
    """The geoms' centres' indices into ``data.geom_xpos`` flattened."""
    buffer: np.ndarray
    """The poses of a sample (:meth:`poses`)."""
    reference: np.ndarray
    """The reference poses (:class:`_PairBounds`)."""
    squares: np.ndarray
    """The compiled sample's squared moves: each centre's [m²], then each body's ‖ΔR‖_F² [-]."""
    moves: np.ndarray
    """Their roots [m, -] (the compiled sample's, where it needs them)."""
    lower: np.ndarray
    """The pairs' lower bounds [m] (:class:`_PairBounds`; −∞: none)."""
    near: np.ndarray
    """The broad phase's near pairs (the first ``counts[_CI_NEAR]``; :class:`_ClearanceGate`)."""
    counts: memoryview
    """The samples' ints (the ``_CI_*`` layout), as Python ints."""
    numbers: memoryview
    """The samples' doubles (the ``_CD_*`` layout), as Python floats."""
    pair_ints: np.ndarray
    pair_doubles: np.ndarray
    """Each pair's ints (``_CP_*``) and doubles (``_CR_*``), for the compiled sample."""
    ids32: np.ndarray
    arm64: np.ndarray
    """:attr:`ids` and :attr:`arm` as the compiled call takes them."""
    compiled: bool
    """Whether the compiled sample may run (False: the Python one, its reference, always)."""
    views: list[Any]
    """(data, its ``geom_xpos`` flattened, its orientations of :attr:`span` flattened,
    :attr:`buffer`'s centres, its orientations, the compiled sample or None, its pointer
    block): asked once per ``data``."""
    arrays: tuple[np.ndarray, np.ndarray]
    """The arrays of :attr:`counts` and :attr:`numbers`."""

    @classmethod
    def of(
        cls,
        model: mujoco.MjModel,
        pairs: list[tuple[int, int]],
        ids: np.ndarray,
        ends: tuple[np.ndarray, np.ndarray],
        reach: np.ndarray,
        unbounded: list[bool],
        compiled: bool = True,
    ) -> _ClearanceGeoms:
        bodies = model.geom_bodyid[ids]
        lo = int(bodies.min())
        span = (lo, int(bodies.max()) + 1)
        rows = (bodies - lo + len(ids)).tolist()
        radius = (model.geom_rbound[ids] * _HALF_SQRT2).tolist()
        ia, ib = ends[0].tolist(), ends[1].tolist()
        arm = [0.0] * (span[1] - lo)
        for r, x in zip(rows, radius, strict=True):
            arm[r - len(ids)] = max(arm[r - len(ids)], x)
        rows_a, rows_b = [rows[e] for e in ia], [rows[e] for e in ib]
        radius_a, radius_b = [radius[e] for e in ia], [radius[e] for e in ib]
        slack = [
            _BROAD_SLACK + 4.0 * _ROT_SLACK * (1.0 + radius[a] + radius[b])
            for a, b in zip(ia, ib, strict=True)
        ]
        reaches = reach.tolist()
        size, groups = 3 * len(ids) + 9 * len(arm), len(ids) + len(arm)
        counts = np.zeros(_CI_COUNT, dtype=np.int32)
        counts[[_CI_N, _CI_NB, _CI_BODY0, _CI_PAIRS]] = len(ids), len(arm), lo, len(pairs)
        numbers = np.zeros(_CD_COUNT)
        firsts, seconds = [i for i, _ in pairs], [j for _, j in pairs]
        columns = (firsts, seconds, ia, ib, rows_a, rows_b, [int(u) for u in unbounded])
        return cls(
            model=model,
            ids=ids,
            span=span,
            rows_a=rows_a,
            rows_b=rows_b,
            radius_a=radius_a,
            radius_b=radius_b,
            slack=slack,
            reach=reaches,
            arm=arm,
            coords=(3 * ids[:, None] + np.arange(3)).ravel(),
            buffer=np.zeros(size),
            reference=np.zeros(size),
            squares=np.zeros(groups),
            moves=np.zeros(groups),
            lower=np.full(len(pairs), -math.inf),
            near=np.zeros(len(pairs), dtype=np.int32),
            counts=memoryview(counts),
            numbers=memoryview(numbers),
            pair_ints=np.array(columns, dtype=np.int32).T.copy(),
            pair_doubles=np.array([radius_a, radius_b, slack, reaches]).T.copy(),
            ids32=np.ascontiguousarray(ids, dtype=np.int32),
            arm64=np.array(arm, dtype=np.float64),
            compiled=compiled,
            views=[None],
            arrays=(counts, numbers),
        )

    def views_for(self, data: mujoco.MjData) -> list[Any]:
        """:attr:`views` for ``data`` (the compiled sample ``[5]`` and its pointer block
        ``[6]``, or None: the Python sample runs)."""
        v = self.views
        if v[0] is not data:  # (the arrays are views of data's memory: asked once)
            out, n, (lo, hi) = self.buffer, 3 * len(self.ids), self.span
            v[:] = [data, data.geom_xpos.reshape(-1), data.xmat[lo:hi].reshape(-1)]
            v += [out[:n], out[n:], None, None]
            assert np.shares_memory(v[1], data.geom_xpos) and np.shares_memory(v[2], data.xmat)
            kernels = judge_kernels() if self.compiled else None
            if kernels is not None:
                block = (ctypes.c_void_p * _CA_COUNT)()
                arrays = {
                    _CA_INTS: self.arrays[0],
                    _CA_DOUBLES: self.arrays[1],
                    _CA_IDS: self.ids32,
                    _CA_ARM: self.arm64,
                    _CA_REFERENCE: self.reference,
                    _CA_POSES: out,
                    _CA_SQUARES: self.squares,
                    _CA_MOVES: self.moves,
                    _CA_PAIR_INTS: self.pair_ints,
                    _CA_PAIR_DOUBLES: self.pair_doubles,
                    _CA_LOWER: self.lower,
                    _CA_NEAR: self.near,
                }
                for k, array in arrays.items():
                    assert array.flags.c_contiguous
                    block[k] = array.ctypes.data
                block[_CA_MODEL] = self.model._address
                block[_CA_DATA] = data._address
                block[_CA_DISTANCE] = kernels.geom_distance
                v[5], v[6] = kernels.clearance_sample, block
        return v

    def sample(self, data: mujoco.MjData) -> tuple[float, float, list[float]]:
        """The poses now (in :attr:`buffer`) and how far they are from :attr:`reference`:
        the largest centre move [m], the largest move of any point (the centre's plus the
        bounding radius over √2 times ‖ΔR‖_F of its body) [m], and the squared moves (each
        centre's [m²], then each body's ‖ΔR‖_F² [-]). Plain floats, in the compiled sample's
        order: bit for bit its ``squares`` and its two moves."""
        now, ref = self.poses(data).tolist(), self.reference.tolist()
        n = len(self.ids)
        squares: list[float] = []
        moved2 = turn = 0.0
        for g in range(n + len(self.arm)):
            at, width = (3 * g, 3) if g < n else (3 * n + 9 * (g - n), 9)
            s = 0.0
            for k in range(at, at + width):
                d = now[k] - ref[k]
                s += d * d
            squares.append(s)
            if g < n:
                if s > moved2:
                    moved2 = s
            else:
                a = self.arm[g - n] * math.sqrt(s)
                if a > turn:
                    turn = a
        moved = math.sqrt(moved2)
        return moved, moved + turn, squares

    def poses(self, data: mujoco.MjData) -> np.ndarray:
        """The poses now (in :attr:`buffer`)."""
        v = self.views_for(data)
        np.take(v[1], self.coords, out=v[3])
        np.copyto(v[4], v[2])
        return self.buffer


class Clearance(Predicate):
    """Minimum distance between two groups' geoms below ``min`` [m] (mj_geomDistance)."""

    def __init__(self, spec: ClearanceSpec, model: mujoco.MjModel, compiled: bool = True) -> None:
        """``compiled``: whether a due sample may take the compiled common path (False: the
        Python one, its reference, always; both give the same numbers bit for bit)."""
        super().__init__(spec)
        a = _group_geoms(model, spec, "group_a", spec.group_a)
        b = _group_geoms(model, spec, "group_b", spec.group_b)
        body = model.geom_bodyid
        pairs = [(int(i), int(j)) for i in a for j in b if i != j and body[i] != body[j]]
        if not pairs:
            raise _fail(spec, "group_b", "the groups share all their geoms: no pair to measure")
        self.pairs = pairs
        self.model = model
        self.bound = spec.min
        self.every = spec.every
        self.distmax = max(2.0 * spec.min, spec.min + 0.1)
        # Broad phase (exact): |c_i − c_j| − r_i − r_j bounds a pair's distance from below
        # (c the geom centres, r their bounding-sphere radii, geom_rbound), so a pair whose
        # bound reaches distmax gets exactly distmax from mj_geomDistance and is not asked.
        # A zero radius (a plane: unbounded) is never skipped.
        first = np.array([i for i, _ in pairs], dtype=int)
        second = np.array([j for _, j in pairs], dtype=int)
        rb = model.geom_rbound
        self._first, self._second = first, second
        self._reach = rb[first] + rb[second] + _BROAD_SLACK
        self._unbounded = (rb[first] == 0.0) | (rb[second] == 0.0)
        self._reach2 = None
        """Unused (a key frame lists every attribute, skipped ones too: kept, so that key frames
        stay as they were)."""
        ids, where = np.unique(np.concatenate((first, second)), return_inverse=True)
        ends = (where[: len(pairs)], where[len(pairs) :])
        unbounded: list[bool] = self._unbounded.tolist()
        geoms = self._geoms = _ClearanceGeoms.of(
            model, pairs, ids, ends, self._reach, unbounded, compiled
        )
        """The geoms of the pairs (the pairs' ends index into them, ``_ends``), what bounds
        their moves, and the arrays of the samples."""
        self._ends = ends
        self._ends_a, self._ends_b = (e.tolist() for e in ends)
        self._rbound = rb[ids]
        self._unbounded_list = unbounded
        numbers = geoms.numbers
        numbers[_CD_DMAX], numbers[_CD_FAR] = self.distmax, _FAR * self.distmax
        numbers[_CD_SLACK], numbers[_CD_REBASE], numbers[_CD_NEAR] = _SLACK, _REBASE, _NEAR
        self._gate = _ClearanceGate(geoms)
        """The broad phase (it holds while no centre can have moved half its margin and the
        cap has not grown)."""
        self._bounds = _PairBounds(geoms.reference, geoms.lower)
        """The reference poses and the pairs' lower bounds (they let a pair be skipped while
        it is provably beyond the cap)."""
        self.next_t = -math.inf
        self.value = math.inf
        self._where: tuple[int, int, float] | str | None = None
        self.samples = 0

    @property
    def where(self) -> str | None:
        """Where the minimum clearance was measured: the two geoms (or bodies) and the time
        (formatted when asked: a run finds a new minimum often)."""
        w = self._where
        if w is None or isinstance(w, str):
            return w
        i, j, t = w
        m = self.model
        ni = m.geom(i).name or m.body(m.geom_bodyid[i]).name
        nj = m.geom(j).name or m.body(m.geom_bodyid[j]).name
        return f"{ni} to {nj} at t = {t:.3f} s"

    @where.setter
    def where(self, text: str | None) -> None:  # a key frame's (engine state) text
        self._where = text

    def _observe(self, data: mujoco.MjData, t: float, extra: Extra) -> None:
        # In the engine's block step the sample falls due at a block's last period; the slack
        # keeps rounding in the accumulated time from skipping a due sample.
        slack = 1e-9 if extra and "periods" in extra else 0.0
        if t < self.next_t - slack:
            return
        self.next_t = t + self.every
        self.samples += 1
        geoms = self._geoms
        v = geoms.views
        if v[0] is not data:
            v = geoms.views_for(data)
        numbers = geoms.numbers
        numbers[_CD_VALUE] = self.value
        done = self._sample(data) if v[5] is None else v[5](v[6])
        if done:
            self.value = numbers[_CD_VALUE]
            if done == _CLEAR_WHERE:
                counts = geoms.counts
                self._where = (counts[_CI_WHERE_I], counts[_CI_WHERE_J], t)

    def _sample(self, data: mujoco.MjData) -> int:
        """A due sample in Python, the reference of the compiled one (``_judge.c``'s
        ``hapto_clearance_sample``: the same operations in the same order, on the same
        arrays). The minimum so far comes in and goes out as ``numbers[_CD_VALUE]``, the
        nearest pair's geoms as ``counts[_CI_WHERE_*]``; returns a ``_CLEAR_*`` code.

        Only a pair nearer than the minimum so far can change the result: the broad phase's
        cap is the smaller of distmax and that minimum (exact). The broad phase still holds
        (exact) while the cap has not grown: every pair it found far was farther than its
        reach + cap by the margin, and no centre has moved by half of it since. Past that, or
        once a point may have moved :data:`_REBASE`, the poses now become the reference poses
        (the bounds carried to them less the moves until now) and the broad phase is redone.
        A near pair at least ``lower`` from the other at the reference poses is at least that
        less both geoms' moves since (|Δc| + r·‖ΔR‖_F/√2 each) now; while that stays beyond
        the cap it cannot change the result and is skipped, and while the near pairs' least
        bound less twice the largest point move does, every pair is (exact).
        """
        geoms = self._geoms
        counts, numbers, lower = geoms.counts, geoms.numbers, geoms.lower
        n = len(geoms.ids)
        moved, shift, squares = geoms.sample(data)  # no point moved farther than shift
        numbers[_CD_MOVED], numbers[_CD_SHIFT] = moved, shift
        geoms.squares[:] = squares
        value, dmax = numbers[_CD_VALUE], numbers[_CD_DMAX]
        cap = min(dmax, value)
        low_of = lower.tolist()
        if not counts[_CI_READY]:  # the first sample: no bounds yet
            low_of = [-math.inf] * len(low_of)
            counts[_CI_READY] = 1
        elif (
            cap > numbers[_CD_CAP]
            or 2.0 * moved + numbers[_CD_SLACK] >= numbers[_CD_MARGIN]
            or shift > numbers[_CD_REBASE]
        ):
            mv = list(map(math.sqrt, squares))
            geoms.moves[:] = mv
            ea, eb, ra, rb = self._ends_a, self._ends_b, geoms.rows_a, geoms.rows_b
            aa, ab = geoms.radius_a, geoms.radius_b
            low_of = [
                low - mv[ea[k]] - aa[k] * mv[ra[k]] - mv[eb[k]] - ab[k] * mv[rb[k]]
                for k, low in enumerate(low_of)
            ]
        elif numbers[_CD_FLOOR] - 2.0 * shift >= cap:  # every pair skipped at once
            if dmax < value:
                numbers[_CD_VALUE] = dmax
                return _CLEAR_VALUE
            return _CLEAR_SAME
        else:
            mv = list(map(math.sqrt, squares))
            geoms.moves[:] = mv
            return self._near_pairs(data, low_of, cap, mv)
        poses = geoms.buffer
        np.copyto(geoms.reference, poses)
        # The broad phase (exact): |c_i − c_j| − reach bounds a pair's distance from below
        # (reach: the bounding radii and a slack), so a pair whose bound reaches the cap gets
        # at least that from mj_geomDistance. Near: within reach + cap and _NEAR more (so
        # that the far pairs' margin, and with it the broad phase, lasts while the geoms move
        # up to _NEAR / 2). A zero radius (a plane: unbounded) is always near.
        pos = poses[: 3 * n].tolist()
        near: list[int] = []
        margin, far = 0.0, False
        wide_by = numbers[_CD_NEAR]
        for k, (a, b, reach, unbounded) in enumerate(
            zip(self._ends_a, self._ends_b, geoms.reach, self._unbounded_list, strict=True)
        ):
            r = reach + cap
            wide = r + wide_by
            d2 = 0.0
            for c in range(3):
                g = pos[3 * a + c] - pos[3 * b + c]
                d2 += g * g
            if d2 < wide * wide or unbounded:
                near.append(k)
                continue
            beyond = math.sqrt(d2) - r
            if not far:
                margin, far = beyond, True
            elif margin == margin and not margin <= beyond:  # (NaN stays, as numpy's minimum)
                margin = beyond
        geoms.near[: len(near)] = near
        counts[_CI_NEAR] = len(near)
        numbers[_CD_MARGIN], numbers[_CD_CAP] = margin, cap
        return self._near_pairs(data, low_of, cap, None)

    def _near_pairs(
        self, data: mujoco.MjData, low_of: list[float], cap: float, moves: list[float] | None
    ) -> int:
        """:meth:`_sample`'s near pairs one by one (``moves`` from the reference poses, None
        at them), from and into the bounds ``low_of`` (then written to the geoms' ``lower``)."""
        geoms = self._geoms
        counts, numbers = geoms.counts, geoms.numbers
        m, value, dmax = self.model, numbers[_CD_VALUE], numbers[_CD_DMAX]
        pairs, ends_a, ends_b, unbounded = (
            self.pairs,
            self._ends_a,
            self._ends_b,
            self._unbounded_list,
        )
        rows_a, rows_b, radius_a, radius_b = (
            geoms.rows_a,
            geoms.rows_b,
            geoms.radius_a,
            geoms.radius_b,
        )
        best, arg = dmax, None  # what every pair skipped by the broad phase measures
        floor = math.inf  # the least bound of the near pairs after this sample
        for k in geoms.near[: counts[_CI_NEAR]].tolist():
            if moves is None:  # at the reference poses
                ma = mb = 0.0
            else:
                ma = moves[ends_a[k]] + radius_a[k] * moves[rows_a[k]]
                mb = moves[ends_b[k]] + radius_b[k] * moves[rows_b[k]]
            low = low_of[k]
            if low - ma - mb >= cap:  # (−∞, no bound: never)
                if low < floor:
                    floor = low
                continue
            i, j = pairs[k]
            d = mujoco.mj_geomDistance(m, data, i, j, dmax, None)
            if unbounded[k]:
                floor = -math.inf
            else:
                far_d = d
                if d >= dmax:  # a better bound than distmax, for later
                    far_d = mujoco.mj_geomDistance(m, data, i, j, numbers[_CD_FAR], None)
                low = low_of[k] = far_d - geoms.slack[k] - ma - mb
                if low < floor:
                    floor = low
            if d < best:
                best, arg = d, (i, j)
        geoms.lower[:] = low_of
        numbers[_CD_FLOOR] = floor
        if not best < value:
            return _CLEAR_SAME
        numbers[_CD_VALUE] = best
        if arg is None or not best < dmax:
            return _CLEAR_VALUE
        counts[_CI_WHERE_I], counts[_CI_WHERE_J] = arg
        return _CLEAR_WHERE

    def holding(self) -> bool:
        return self.samples > 0 and self.value < self.distmax and self.value < self.bound

    def result(self) -> PredicateResult:
        s: ClearanceSpec = self.spec  # type: ignore[assignment]
        groups = f"{s.group_a.name!r} and {s.group_b.name!r}"
        if self.samples == 0:
            return self.not_reached(self.bound)
        if self.value >= self.distmax:
            return self._result(
                False, self.value, self.bound, f"clearance between {groups} >= {self.distmax:.3g} m"
            )
        holds = self.value < self.bound
        detail = (
            f"minimum clearance between {groups} {self.value * 1e3:.1f} mm "
            f"({self.where}; min {self.bound * 1e3:.1f} mm)"
        )
        return self._result(holds, self.value, self.bound, detail)


EVALUATORS: Mapping[type, type[Predicate]] = {
    JointDisplacementSpec: JointDisplacement,
    JointRotationSpec: JointRotation,
    BodyDistanceSpec: BodyDistance,
    BodyDisplacementSpec: BodyDisplacement,
    SiteNearSpec: SiteNear,
    CollisionSpec: Collision,
    ForbiddenEntrySpec: ForbiddenEntry,
    ValveSaturationSpec: ValveSaturation,
    TimeoutSpec: Timeout,
    ClearanceSpec: Clearance,
}


def make_predicate(spec: PredicateSpec, model: mujoco.MjModel) -> Predicate:
    """The evaluator of ``spec`` for ``model`` (names resolved to ids here).

    Raises:
        TaskFileError: If a name in the spec does not exist in the model.
    """
    cls = EVALUATORS.get(type(spec))
    if cls is None:
        raise TypeError(f"no predicate for {type(spec).__name__}")
    return cls(spec, model)  # type: ignore[call-arg]


def make_predicates(task: TaskSpec, model: mujoco.MjModel) -> list[Predicate]:
    """Evaluators of all success then failure predicates of ``task``."""
    return [make_predicate(p, model) for p in task.predicates]


def verdict(results: Sequence[PredicateResult]) -> bool:
    """True if every success predicate holds and no failure predicate does."""
    return all(r.passed for r in results)
