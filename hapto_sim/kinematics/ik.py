"""Position IK of the arm with the hot stick held horizontal (Section 3.1, Fig. 3.3).

The thesis uses four of the six joints: the roll about z5 (θ6 here) is locked, the wrist yaw θ5
is held at 0, the wrist pitch θ4 is computed from θ2 and θ3 so that the hot stick stays
horizontal, and θ1–θ3 position the end-effector (Section 3.1). This module solves for θ1–θ3
given a tool-tip target position.

**The horizontal rule in this model.** At q = 0 every body frame of ``arm.xml`` is aligned with
the world; θ1 turns about z and θ2, θ3, θ4 all turn about parallel axes (−y of their bodies),
θ5 about the wrist's z, θ6 about the stick axis x. So the stick axis in the world is
``Rz(θ1)·Ry(−α)·Rz(θ5)·x̂`` with α = θ2 + θ3 + θ4, whose vertical component is
``sin α · cos θ5``: the stick is horizontal iff α = 0 (for |θ5| < 90°), i.e.

    θ4 = −(θ2 + θ3),       θ5 = 0,       θ6 = held,

and then the stick's orientation is Rz(θ1)·Rx(θ6), "orientation fixed" up to the base yaw
(tested in tests/test_ik.py against Pinocchio's frame rotations).

**Problem.** With x = (θ1, θ2, θ3) the tool tip is p(x) = FK(θ1, θ2, θ3, −(θ2+θ3), 0, θ6). The
solver minimises ½|t − p(x)|² over the feasible set

    lower_i ≤ x_i ≤ upper_i (i = 1..3),     −upper_4 ≤ θ2 + θ3 ≤ −lower_4,

(the last pair is θ4's range seen through the rule: the stick stays horizontal and θ4 within its
limits, at the price of reach) by damped Gauss–Newton steps with the reduced Jacobian

    J_r = [J_1,  J_2 − J_4,  J_3 − J_4]       (J_k: column k of the tool tip's position Jacobian)

and a primal active-set treatment of the limits: constraints at their bound are kept as
equalities while their KKT multiplier says they push outward; a ratio test keeps every iterate
feasible (so joint limits are respected at every iteration, not only at the end). The step is
capped at :attr:`IKParams.max_step` per joint and backtracked until the error decreases (a
Gauss–Newton step can overshoot when the target is out of reach). Inside the limits,
θ3 ∈ [−160°, −40°] keeps the elbow away from straight and folded, so J_r is well conditioned
over the whole feasible set and the (elbow-up) solution is unique.

**Out of reach.** If the target cannot be reached the iteration converges to a stationary point
of the distance over the feasible set — the nearest reachable point for the targets tested
(tests/test_ik.py compares with a dense sampling) — reported as :attr:`IKResult.clamped_target`
with ``reached = False``. It is a local result: for a target behind the base (outside the
±60° yaw range, on the arm's plane of symmetry) the iteration can stop on the saddle at θ1 = 0
instead of the nearer yaw limit. NaN is never returned; NaN/inf inputs raise
:class:`~hapto_sim.exceptions.InvalidParameter`.

**The tool tip.** By default the ``tool_mount`` site (the stick's far end, +x along the stick);
a tool head's ``tool_tip`` is a fixed offset [m] in the ``tool_mount`` frame (e.g. the hook's
(0.12, 0, −0.025), ``models/tools/hook.xml``), added to the Pinocchio model as a frame.

**Closed form first.** With the rule, the joints after θ3 keep their orientation in the
turret frame, so the tool tip is

    p = P1 + Rz(θ1)·(s + R(θ2)·a + R(θ2 + θ3)·b + c + Rx(θ6)·e)

(P1 the turret joint, s, a, b the shoulder, upper-arm and forearm vectors, c the wrist's fixed
chain to the roll joint, e the tool tip in the roll frame, R(θ) the rotation about −y, all read
from the model at q = 0). θ1 follows from the lateral offset d = (s + a + b + c + Rx·e)_y
(θ1 = atan2(t_y, t_x) − atan2(d, √(ρ² − d²))), θ2 and θ3 from the planar two-link problem in the
turret's x–z plane (elbow down relative to the upper arm, θ3 < 0, the only branch inside θ3's
range). If that solution is inside every limit (θ2 + θ3 included) it is returned with
``iterations = 0``; otherwise (out of reach, or a limit active) the Gauss–Newton solver below
takes over from the warm start. At construction the closed form is checked against Pinocchio's
forward kinematics at sample configurations and turned off (Newton only) if the model does not
have this structure; tests/test_ik.py checks it against Newton to 1e-9 rad.

**Cost**: the closed form about 2–3 µs per call in plain Python floats. Newton (warm-started
1 kHz tracking, one Gauss–Newton step plus the check; the tool-tip position and Jacobian of the
previous solution are cached, so a warm start costs one forward kinematics pass): about 12–20 µs
per call. The 3×3 (or at most 6×6 KKT) systems are solved in plain Python floats: numpy's
per-call overhead (~13 µs for ``np.linalg.solve`` on 3×3) would dominate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.kinematics.arm_model import ARM_JOINTS, ArmKinematics

FloatArray = NDArray[np.float64]

#: Site the tool-tip offset is expressed in (the hot stick's far end, +x along the stick).
TOOL_MOUNT_SITE = "tool_mount"
_TIP_FRAME = "ik_tool_tip"


@dataclass(frozen=True)
class IKParams:
    """Settings of :class:`StickIK`."""

    tolerance: float = 1e-8
    """Position error at which the target counts as reached [m]."""
    max_iterations: int = 100
    """Iteration cap per call (a cold start from ``home`` to any work-area target needs < 15)."""
    damping: float = 1e-4
    """λ of the damped least-squares step [m] (J_rᵀJ_r + λ²I)."""
    max_step: float = 0.3
    """Largest change of a free joint per iteration [rad] (a trust region for cold starts)."""
    stall_step: float = 1e-12
    """A step smaller than this [rad] with the target unreached ends the iteration (stationary
    point over the feasible set: the target is out of reach)."""
    limit_margin: float = 0.0
    """Joint limits are tightened by this much [rad] on each side (0 = the MJCF ranges)."""
    closed_form: bool = True
    """Try the closed-form solution first (module docstring); False: Gauss–Newton only."""

    def __post_init__(self) -> None:
        if not isinstance(self.closed_form, bool):
            raise InvalidParameter(f"IKParams.closed_form must be a bool, got {self.closed_form!r}")
        for f in fields(self):
            if f.name == "closed_form":
                continue
            value = getattr(self, f.name)
            if (
                not isinstance(value, (int, float))
                or isinstance(value, bool)
                or not math.isfinite(value)
            ):
                raise InvalidParameter(f"IKParams.{f.name} must be a finite number, got {value!r}")
        for name in ("tolerance", "damping", "max_step", "stall_step"):
            if getattr(self, name) <= 0.0:
                raise InvalidParameter(f"IKParams.{name} must be > 0")
        if self.limit_margin < 0.0:
            raise InvalidParameter("IKParams.limit_margin must be >= 0")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise InvalidParameter("IKParams.max_iterations must be an integer >= 1")


class IKResult(NamedTuple):
    """One inverse-kinematics solution."""

    q: FloatArray
    """Joint angles θ1…θ6 [rad], Pinocchio (= MuJoCo ``arm.xml``) order, within the limits."""
    reached: bool
    """True if the tool tip is within :attr:`IKParams.tolerance` of the target."""
    clamped_target: FloatArray
    """Tool-tip position the solution achieves [m]: the target if reached, else the nearest
    reachable point found."""
    error: float
    """|target − clamped_target| [m]."""
    iterations: int
    """Gauss–Newton iterations used (0: the closed form, or the initial guess, reached the
    target)."""
    wrist_limited: bool
    """True if the horizontal rule put θ4 at one of its limits (θ2 + θ3 constrained)."""
    joint_limited: bool
    """True if θ1, θ2 or θ3 ends at one of its limits."""


_ACTIVE_EPS = 1e-12
_LIMIT_EPS = 1e-9


def _floats(v: ArrayLike, n: int) -> list[float]:
    """``v`` as a list of ``n`` floats (a float64 array of shape (n,) takes the quick path)."""
    if type(v) is np.ndarray and v.shape == (n,) and v.dtype == np.float64:
        return v.tolist()
    return np.asarray(v, dtype=float).reshape(n).tolist()


def _slacks(x: list[float], b: tuple[float, ...]) -> tuple[float, ...]:
    """b − n·x for the 8 constraints of :class:`StickIK` (≥ 0 when feasible)."""
    s = x[1] + x[2]
    return (
        b[0] - x[0],
        b[1] + x[0],
        b[2] - x[1],
        b[3] + x[1],
        b[4] - x[2],
        b[5] + x[2],
        b[6] - s,
        b[7] + s,
    )


def _rates(dx: list[float]) -> tuple[float, ...]:
    """n·dx for the 8 constraints of :class:`StickIK`."""
    s = dx[1] + dx[2]
    return (dx[0], -dx[0], dx[1], -dx[1], dx[2], -dx[2], s, -s)


def _solve3(h: tuple[tuple[float, ...], ...], g: tuple[float, ...]) -> list[float]:
    """Solve the symmetric 3×3 system h·x = g (Cramer's rule; h is positive definite)."""
    (a, b_, c), (_, d, e), (_, _, f) = h
    co0 = d * f - e * e
    co1 = c * e - b_ * f
    co2 = b_ * e - c * d
    det = a * co0 + b_ * co1 + c * co2
    inv = 1.0 / det
    g0, g1, g2 = g
    return [
        (co0 * g0 + co1 * g1 + co2 * g2) * inv,
        (co1 * g0 + (a * f - c * c) * g1 + (b_ * c - a * e) * g2) * inv,
        (co2 * g0 + (b_ * c - a * e) * g1 + (a * d - b_ * b_) * g2) * inv,
    ]


def _solve(a: list[list[float]], b: list[float]) -> list[float] | None:
    """Solve a small dense system by Gaussian elimination with partial pivoting (in place).

    Returns None if the matrix is singular to working precision.
    """
    n = len(b)
    for k in range(n):
        piv = max(range(k, n), key=lambda i: abs(a[i][k]))
        if abs(a[piv][k]) < 1e-300:
            return None
        if piv != k:
            a[k], a[piv] = a[piv], a[k]
            b[k], b[piv] = b[piv], b[k]
        inv = 1.0 / a[k][k]
        rowk = a[k]
        for i in range(k + 1, n):
            f = a[i][k] * inv
            if f != 0.0:
                rowi = a[i]
                for j in range(k + 1, n):
                    rowi[j] -= f * rowk[j]
                b[i] -= f * b[k]
    x = [0.0] * n
    for k in range(n - 1, -1, -1):
        s = b[k]
        rowk = a[k]
        for j in range(k + 1, n):
            s -= rowk[j] * x[j]
        x[k] = s / rowk[k]
    return x


class StickIK:
    """Tool-tip position IK with θ4 = −(θ2 + θ3), θ5 = 0 and θ6 held (module docstring).

    Args:
        kinematics: The arm's Pinocchio model (a private copy is made; default: ``arm.xml``).
        tip_offset: Tool-tip offset in the ``tool_mount`` frame [m] (default: the site itself).
        params: Solver settings.

    Raises:
        InvalidParameter: the offset is not a finite 3-vector, or the model lacks the arm's joints
            or the ``tool_mount`` site.
    """

    def __init__(
        self,
        kinematics: ArmKinematics | None = None,
        *,
        tip_offset: ArrayLike = (0.0, 0.0, 0.0),
        params: IKParams | None = None,
    ) -> None:
        kin = ArmKinematics() if kinematics is None else kinematics
        self.params = IKParams() if params is None else params
        offset = np.array(tip_offset, dtype=float).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InvalidParameter(f"tip_offset must be a finite 3-vector [m], got {tip_offset!r}")
        self.tip_offset: FloatArray = offset
        if kin.joint_names != ARM_JOINTS:
            raise InvalidParameter(
                f"StickIK needs the arm's joints {ARM_JOINTS} in this order, got {kin.joint_names}"
            )
        if TOOL_MOUNT_SITE not in kin.site_names:
            raise InvalidParameter(f"the model has no site {TOOL_MOUNT_SITE!r}")
        model = pin.Model(kin.model)
        mount = model.frames[model.getFrameId(TOOL_MOUNT_SITE)]
        placement = mount.placement * pin.SE3(np.eye(3), offset)
        self._fid = model.addFrame(
            pin.Frame(_TIP_FRAME, mount.parentJoint, placement, pin.FrameType.OP_FRAME)
        )
        self.model: pin.Model = model
        self.data: pin.Data = model.createData()
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        margin = self.params.limit_margin
        lo = np.array(model.lowerPositionLimit) + margin
        hi = np.array(model.upperPositionLimit) - margin
        if np.any(lo > hi):
            raise InvalidParameter("IKParams.limit_margin leaves an empty joint range")
        self.lower: FloatArray = lo
        """Joint lower limits used [rad]."""
        self.upper: FloatArray = hi
        """Joint upper limits used [rad]."""
        self._last: tuple[list[float], float, list[float], np.ndarray] | None = None
        self._lo: list[float] = lo.tolist()
        self._hi: list[float] = hi.tolist()
        # Feasible set of x = (θ1, θ2, θ3) as n·x ≤ b (outward normals).
        s_lo, s_hi = -hi[3], -lo[3]
        if s_lo > hi[1] + hi[2] or s_hi < lo[1] + lo[2]:
            raise InvalidParameter("θ4's range cannot keep the stick horizontal in θ2/θ3's range")
        self._normals: tuple[tuple[float, float, float], ...] = (
            (1.0, 0.0, 0.0),
            (-1.0, 0.0, 0.0),
            (0.0, 1.0, 0.0),
            (0.0, -1.0, 0.0),
            (0.0, 0.0, 1.0),
            (0.0, 0.0, -1.0),
            (0.0, 1.0, 1.0),
            (0.0, -1.0, -1.0),
        )
        self._bounds: tuple[float, ...] = (
            float(hi[0]),
            float(-lo[0]),
            float(hi[1]),
            float(-lo[1]),
            float(hi[2]),
            float(-lo[2]),
            float(s_hi),
            float(-s_lo),
        )
        if not (lo[4] <= 0.0 <= hi[4]):
            raise InvalidParameter("θ5 = 0 is outside the wrist yaw's range")
        self._geometry: tuple[float, ...] | None = None
        if self.params.closed_form:
            self._geometry = self._closed_form_geometry()

    # ---------------------------------------------------------------------------- closed form
    def _closed_form_geometry(self) -> tuple[float, ...] | None:
        """The constants of the closed form (module docstring), or None if the model does not
        match it (checked against Pinocchio's forward kinematics at sample configurations)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, np.zeros(model.nq))
        pin.updateFramePlacements(model, data)
        if any(not np.allclose(data.oMi[j].rotation, np.eye(3)) for j in range(1, 7)):
            return None
        p1, p2, p3, p4, _, p6 = (np.array(data.oMi[j].translation) for j in range(1, 7))
        tip = np.array(data.oMf[self._fid].translation)
        s, a, b, c, e = p2 - p1, p3 - p2, p4 - p3, p6 - p4, tip - p6
        big_a, big_b = math.hypot(a[0], a[2]), math.hypot(b[0], b[2])
        if big_a <= 0.0 or big_b <= 0.0:
            return None
        geometry = (
            *p1.tolist(),
            s[0] + c[0] + e[0],
            s[1] + a[1] + b[1] + c[1],
            s[2] + c[2],
            e[1],
            e[2],
            big_a,
            big_b,
            math.atan2(a[2], a[0]),
            math.atan2(b[2], b[0]),
        )
        self._geometry = geometry
        rng = np.random.default_rng(0)
        checked = 0
        for _ in range(200):
            x = self._project(rng.uniform(self.lower[:3], self.upper[:3]).tolist())
            slack = _slacks(x, self._bounds)
            if min(slack) < 1e-3:  # near a limit: the closed form may rightly decline
                continue
            r = float(rng.uniform(self.lower[5], self.upper[5]))
            t = self.tip_position(self.full_configuration(x, r))
            sol = self._closed_form(*t.tolist(), r)
            if sol is None or max(abs(sol[k] - x[k]) for k in range(3)) > 1e-9:
                break
            checked += 1
            if checked == 8:
                return geometry
        self._geometry = None
        return None

    def _closed_form(self, tx: float, ty: float, tz: float, r: float) -> list[float] | None:
        """θ1–θ3 [rad] putting the tool tip at t with θ6 = r, if that solution is inside every
        limit (θ2 + θ3 included); None otherwise (out of reach, or a limit is in the way)."""
        g = self._geometry
        if g is None:
            return None
        p1x, p1y, p1z, kx, ky, kz, ey, ez, big_a, big_b, al_a, al_b = g
        cr, sr = math.cos(r), math.sin(r)
        d = ky + ey * cr - ez * sr  # lateral offset in the turret frame [m]
        vx, vy = tx - p1x, ty - p1y
        rho2 = vx * vx + vy * vy - d * d
        if rho2 <= 0.0:
            return None
        ux = math.sqrt(rho2)
        q1 = math.atan2(vy, vx) - math.atan2(d, ux)
        wx = ux - kx
        wz = tz - p1z - kz - ey * sr - ez * cr
        cg = (wx * wx + wz * wz - big_a * big_a - big_b * big_b) / (2.0 * big_a * big_b)
        if not -1.0 < cg < 1.0:
            return None
        gamma = -math.acos(cg)
        q2 = math.atan2(wz, wx) - math.atan2(big_b * math.sin(gamma), big_a + big_b * cg) - al_a
        q3 = gamma + al_a - al_b
        if q2 > math.pi:
            q2 -= 2.0 * math.pi
        elif q2 <= -math.pi:
            q2 += 2.0 * math.pi
        lo, hi = self._lo, self._hi
        sum23 = q2 + q3
        b = self._bounds
        if (
            lo[0] < q1 < hi[0]
            and lo[1] < q2 < hi[1]
            and lo[2] < q3 < hi[2]
            and -b[7] < sum23 < b[6]
        ):
            return [q1, q2, q3]
        return None

    def closed_form_constants(self) -> tuple[tuple[float, ...], ...] | None:
        """(geometry (12), lower limits (6), upper limits (6), bounds of n·x ≤ b (8)) of
        :meth:`_closed_form`, for the compiled loop (hapto_sim/teleop/_fast_step.c); None if
        the closed form is off."""
        if self._geometry is None:
            return None
        return self._geometry, tuple(self._lo), tuple(self._hi), self._bounds

    def clip_roll(self, roll: float) -> float:
        """θ6 clipped to its range [rad], as :meth:`solve` holds it."""
        return min(max(float(roll), self._lo[5]), self._hi[5])

    # ---------------------------------------------------------------------------- helpers
    @staticmethod
    def wrist_pitch(q2: float, q3: float) -> float:
        """θ4 [rad] that keeps the hot stick horizontal: −(θ2 + θ3)."""
        return -(q2 + q3)

    def full_configuration(self, x: ArrayLike, roll: float = 0.0) -> FloatArray:
        """q (6,) [rad] from x = (θ1, θ2, θ3) [rad] and θ6 = ``roll`` by the horizontal rule."""
        x1, x2, x3 = (float(v) for v in x)
        return np.array([x1, x2, x3, -(x2 + x3), 0.0, float(roll)])

    def tip_position(self, q: ArrayLike) -> FloatArray:
        """World position of the tool tip [m] at configuration q (6,) [rad]."""
        q = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.model, self.data, q)
        return np.array(pin.updateFramePlacement(self.model, self.data, self._fid).translation)

    def _project(self, x: list[float]) -> list[float]:
        """Nearest-ish feasible x: clip to the box, then share a θ2 + θ3 violation."""
        lo, hi = self._lo, self._hi
        x0, x1, x2 = x[0], x[1], x[2]
        x = [
            lo[0] if x0 < lo[0] else (hi[0] if x0 > hi[0] else x0),
            lo[1] if x1 < lo[1] else (hi[1] if x1 > hi[1] else x1),
            lo[2] if x2 < lo[2] else (hi[2] if x2 > hi[2] else x2),
        ]
        s_hi, s_lo = self._bounds[6], -self._bounds[7]
        s = x[1] + x[2]
        if s > s_hi or s < s_lo:
            c = s_hi if s > s_hi else s_lo
            d = 0.5 * (c - s)
            x2 = min(max(x[1] + d, lo[1]), hi[1])
            x3 = min(max(c - x2, lo[2]), hi[2])
            x2 = min(max(c - x3, lo[1]), hi[1])
            x = [x[0], x2, x3]
        return x

    def _eval(self, x: list[float], roll: float) -> tuple[list[float], np.ndarray]:
        q = np.array([x[0], x[1], x[2], -(x[1] + x[2]), 0.0, roll])
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._fid, self._lwa)
        pos = pin.updateFramePlacement(self.model, self.data, self._fid).translation
        return pos.tolist(), jac

    # ---------------------------------------------------------------------------- solve
    def solve(
        self,
        target: ArrayLike,
        q_init: ArrayLike,
        *,
        roll: float | None = None,
    ) -> IKResult:
        """Joint angles that put the tool tip at ``target`` with the stick horizontal.

        Args:
            target: Tool-tip target, world frame [m].
            q_init: Initial guess (6,) [rad]: the previous solution for tracking (warm start),
                or the measured joint angles. θ4, θ5 of the guess are ignored; it is moved into
                the feasible set first.
            roll: θ6 to hold [rad]; default ``q_init[5]`` (the roll stays where it is). Clipped
                to its range.

        Returns:
            The solution; never NaN.

        Raises:
            InvalidParameter: ``target`` or ``q_init`` is not finite or has the wrong shape.
        """
        isfinite = math.isfinite
        try:
            tx, ty, tz = _floats(target, 3)
        except (TypeError, ValueError) as exc:
            raise InvalidParameter(f"IK target must be a 3-vector [m], got {target!r}") from exc
        if not (isfinite(tx) and isfinite(ty) and isfinite(tz)):
            raise InvalidParameter(f"IK target must be finite [m], got {target!r}")
        try:
            q0 = _floats(q_init, 6)
        except (TypeError, ValueError) as exc:
            raise InvalidParameter(f"q_init must be a 6-vector [rad], got {q_init!r}") from exc
        if not isfinite(q0[0] + q0[1] + q0[2] + q0[3] + q0[4] + q0[5]):
            raise InvalidParameter(f"q_init must be finite [rad], got {q_init!r}")
        r = float(q0[5] if roll is None else roll)
        if not math.isfinite(r):
            raise InvalidParameter(f"roll must be finite, got {roll!r}")
        r = min(max(r, self._lo[5]), self._hi[5])
        if self._geometry is not None:
            x = self._closed_form(tx, ty, tz, r)
            if x is not None:
                self._last = None
                slack = _slacks(x, self._bounds)
                return IKResult(
                    q=np.array([x[0], x[1], x[2], -(x[1] + x[2]), 0.0, r]),
                    reached=True,
                    clamped_target=np.array([tx, ty, tz]),
                    error=0.0,
                    iterations=0,
                    wrist_limited=bool(min(slack[6], slack[7]) <= _LIMIT_EPS),
                    joint_limited=bool(min(slack[:6]) <= _LIMIT_EPS),
                )
        p = self.params
        tol2 = p.tolerance * p.tolerance
        lam2 = p.damping * p.damping
        max_step, stall = p.max_step, p.stall_step
        b = self._bounds
        x = self._project(q0[:3])
        last = self._last
        if last is not None and last[0] == x and last[1] == r:
            pos, jac = last[2], last[3]  # warm start from the previous solution: FK known
        else:
            pos, jac = self._eval(x, r)
        ex, ey, ez = tx - pos[0], ty - pos[1], tz - pos[2]
        err2 = ex * ex + ey * ey + ez * ez
        it = 0
        blocked = -1
        while err2 > tol2 and it < p.max_iterations:
            it += 1
            j = jac[:3, :4].tolist()
            j0, j1, j2 = j
            # Reduced Jacobian columns: θ1; θ2 and θ3, each with θ4 = −(θ2 + θ3) moving along.
            c0 = (j0[0], j1[0], j2[0])
            c1 = (j0[1] - j0[3], j1[1] - j1[3], j2[1] - j2[3])
            c2 = (j0[2] - j0[3], j1[2] - j1[3], j2[2] - j2[3])
            h00 = c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2] + lam2
            h01 = c0[0] * c1[0] + c0[1] * c1[1] + c0[2] * c1[2]
            h02 = c0[0] * c2[0] + c0[1] * c2[1] + c0[2] * c2[2]
            h11 = c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2] + lam2
            h12 = c1[0] * c2[0] + c1[1] * c2[1] + c1[2] * c2[2]
            h22 = c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2] + lam2
            g = (
                c0[0] * ex + c0[1] * ey + c0[2] * ez,
                c1[0] * ex + c1[1] * ey + c1[2] * ez,
                c2[0] * ex + c2[1] * ey + c2[2] * ez,
            )
            slack = _slacks(x, b)
            active = [k for k in range(8) if slack[k] <= _ACTIVE_EPS or k == blocked]
            h = ((h00, h01, h02), (h01, h11, h12), (h02, h12, h22))
            dx = _solve3(h, g) if not active else self._kkt_step(h, g, active)
            # Trust region, then the ratio test on every constraint the step moves toward.
            big = max(abs(dx[0]), abs(dx[1]), abs(dx[2]))
            alpha = 1.0 if big <= max_step else max_step / big
            rates = _rates(dx)
            blocked = -1
            for k in range(8):
                rate = rates[k]
                if rate > 0.0 and k not in active:  # active rows: n·dx = 0 up to rounding
                    room = slack[k] if slack[k] > 0.0 else 0.0
                    if room < alpha * rate:
                        alpha = room / rate
                        blocked = k
            # Backtracking: a Gauss–Newton step may overshoot when the target is out of reach.
            # A step cut short by a constraint is taken even if tiny; that constraint is then
            # held active in the next iteration (no jamming on a bound).
            while True:
                if alpha * big < stall and blocked < 0:
                    alpha = 0.0
                    break
                xn = [x[0] + alpha * dx[0], x[1] + alpha * dx[1], x[2] + alpha * dx[2]]
                pn, jn = self._eval(xn, r)
                fx, fy, fz = tx - pn[0], ty - pn[1], tz - pn[2]
                e2 = fx * fx + fy * fy + fz * fz
                if e2 < err2 or (blocked >= 0 and e2 <= err2):
                    break
                alpha *= 0.25
                blocked = -1
            if alpha == 0.0:
                break  # stationary over the feasible set: out of reach
            x, pos, jac, err2, ex, ey, ez = xn, pn, jn, e2, fx, fy, fz
        self._last = (x, r, pos, jac)
        q = np.array([x[0], x[1], x[2], -(x[1] + x[2]), 0.0, r])
        slack = _slacks(x, b)
        return IKResult(
            q=q,
            reached=bool(err2 <= tol2),
            clamped_target=np.array(pos),
            error=math.sqrt(err2),
            iterations=it,
            wrist_limited=bool(min(slack[6], slack[7]) <= _LIMIT_EPS),
            joint_limited=bool(min(slack[:6]) <= _LIMIT_EPS),
        )

    def _kkt_step(
        self, h: tuple[tuple[float, ...], ...], g: tuple[float, ...], active: list[int]
    ) -> list[float]:
        """Damped GN step with the active constraints held (n·dx = 0), dropping any whose KKT
        multiplier is negative (it would pull the iterate inside: release it)."""
        normals = self._normals
        active = list(active)
        while True:
            m = len(active)
            n = 3 + m
            a = [[0.0] * n for _ in range(n)]
            b = [0.0] * n
            for i in range(3):
                a[i][:3] = list(h[i])
                b[i] = g[i]
            for k, row in enumerate(active):
                nk = normals[row]
                for i in range(3):
                    a[i][3 + k] = nk[i]
                    a[3 + k][i] = nk[i]
            sol = _solve(a, b)
            if sol is None:  # dependent active rows (e.g. both bounds of one joint): drop one
                if not active:
                    return [0.0, 0.0, 0.0]
                active.pop()
                continue
            if not active:
                return sol[:3]
            mu = sol[3:]
            worst = min(range(m), key=lambda k: mu[k])
            if mu[worst] >= 0.0:
                return sol[:3]
            active.pop(worst)
