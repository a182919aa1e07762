"""PHANTOM-Desktop-like 3-DOF haptic stylus coupled to the operator's arm (Section 3.2, (3.1)).

Device figures are the nominal ones of the SensAble (now 3D Systems) PHANTOM Desktop data sheet:
usable workspace > 160 W × 120 H × 120 D mm, maximum exertable force at the nominal (orthogonal
arms) position 7.9 N, continuous exertable force (24 h) 0.88 N, 3-DOF force output, a stylus
button. They are nominal catalogue values, not measurements of the thesis' unit (Fig. 3.6), and
every one of them is a parameter here.

Master axes (used by the whole ``master`` and ``fixtures`` packages): x to the operator's right
(width, W), y away from the operator (depth, D), z up (height, H). The horizontal plane of Section
4.2 ("a circle ... in horizontal XY plane") is therefore the master xy plane.

Dynamics, per axis, of the stylus and the operator's arm together, (3.1):

    m_m ẍ + k_d ẋ + k_h (x − r) = F_h + F_m,

with the rest position ``r`` (workspace centre). The operator is modelled by a hand target ``h``:
``F_h = k_h (h − r)``, so that with ``F_m = 0`` the stylus settles at ``x = h``. ``F_m`` is the
fixture force, limited to what the device can exert (see :class:`HapticDeviceParams`).

Integration: exact zero-order-hold discretisation of the linear ODE (hand target and ``F_m``
held constant over the step). The 2×2 transition matrix ``exp(A·dt)`` is computed in closed form
and cached per step size, so the scheme is unconditionally stable and exact for the linear part
at any rate (1 kHz by default). Workspace limits are a hard clamp: after each step the position
is clipped to the box and any velocity component pushing further out is zeroed (a perfectly
inelastic, infinitely stiff wall; the real device's mechanical stops are not modelled beyond
that).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapto_sim import table_3_1 as t31
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.master.mapping import as_vector3

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HapticDeviceParams:
    """Nominal PHANTOM Desktop figures and the operator-arm model of (3.1), Table 3.1."""

    mass: float = t31.MASTER_MASS
    """m_m, stylus + arm inertia [kg], Table 3.1."""
    damping: float = t31.MASTER_DAMPING
    """k_d, stylus + arm viscous coefficient [N·s/m], Table 3.1."""
    stiffness: float = t31.ARM_STIFFNESS
    """k_h, stylus + arm stiffness [N/m], Table 3.1."""
    workspace_width: float = 0.160
    """Workspace extent along x [m] (data sheet: > 160 mm W)."""
    workspace_depth: float = 0.120
    """Workspace extent along y [m] (data sheet: > 120 mm D)."""
    workspace_height: float = 0.120
    """Workspace extent along z [m] (data sheet: > 120 mm H)."""
    peak_force: float = 7.9
    """Maximum exertable force [N] (data sheet, at the nominal position)."""
    continuous_force: float = 0.88
    """Continuous exertable force [N] (data sheet, 24 h)."""
    peak_duration: float = 1.0
    """Time the peak force may be held from cold [s]; the data sheet gives none, this is an
    assumption. 0 limits the force to ``continuous_force`` at all times."""
    control_period: float = 1e-3
    """Servo period [s] (1 kHz haptic loop)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if (
                not isinstance(value, (int, float))
                or isinstance(value, bool)
                or not math.isfinite(value)
            ):
                raise InvalidParameter(
                    f"HapticDeviceParams.{f.name} must be a finite number, got {value!r}"
                )
        for name in (
            "mass",
            "stiffness",
            "workspace_width",
            "workspace_depth",
            "workspace_height",
            "continuous_force",
            "control_period",
        ):
            if getattr(self, name) <= 0.0:
                raise InvalidParameter(f"HapticDeviceParams.{name} must be > 0")
        for name in ("damping", "peak_duration"):
            if getattr(self, name) < 0.0:
                raise InvalidParameter(f"HapticDeviceParams.{name} must be >= 0")
        if self.peak_force < self.continuous_force:
            raise InvalidParameter(
                "HapticDeviceParams.peak_force must be >= continuous_force "
                f"({self.peak_force} < {self.continuous_force})"
            )

    @property
    def half_extents(self) -> FloatArray:
        """Half of the workspace extents (x, y, z) [m]."""
        return 0.5 * np.array([self.workspace_width, self.workspace_depth, self.workspace_height])

    @property
    def heat_capacity(self) -> float:
        """I²t budget ``(F_peak² − F_cont²) · t_peak`` [N²·s] of the force limiter."""
        return (self.peak_force**2 - self.continuous_force**2) * self.peak_duration


class ButtonPress(NamedTuple):
    """One press of the stylus button (rising edge): where and when (Section 4.2 point capture)."""

    time: float
    """Device time of the press [s]."""
    position: FloatArray
    """Stylus position at the press [m], master coordinates."""


class HapticDevice:
    """Stylus + operator arm of (3.1) with force limit, workspace clamp and a button.

    Force limiting (documented model, not a data-sheet curve): the commanded force vector is
    scaled down, direction kept, to at most ``peak_force``. An I²t "heat" state
    ``H ≥ 0, dH/dt = |F|² − F_cont²`` tracks the thermal load; once ``H`` reaches
    :attr:`HapticDeviceParams.heat_capacity` the limit drops to ``continuous_force`` until ``H``
    falls below it again (i.e. until the demand drops under the continuous rating). From cold the
    full peak force is thus available for ``peak_duration`` seconds.

    Per-step cost: a handful of 3-vector operations (~10 µs in CPython).
    """

    def __init__(
        self,
        params: HapticDeviceParams | None = None,
        *,
        rest_position: ArrayLike = (0.0, 0.0, 0.0),
        position: ArrayLike | None = None,
    ) -> None:
        """Create the device at rest.

        Args:
            params: Device and arm parameters (defaults: data sheet + Table 3.1).
            rest_position: r, the workspace centre and the arm's rest position [m].
            position: Initial stylus position [m] (``rest_position`` if ``None``); clipped into
                the workspace.
        """
        self.params = HapticDeviceParams() if params is None else params
        self.rest_position = as_vector3(rest_position, "rest_position")
        half = self.params.half_extents
        self._lower = self.rest_position - half
        self._upper = self.rest_position + half
        self._lower_list: list[float] = self._lower.tolist()
        self._upper_list: list[float] = self._upper.tolist()
        start = self.rest_position if position is None else as_vector3(position, "position")
        self.position = np.clip(np.array(start, dtype=np.float64), self._lower, self._upper)
        self.velocity = np.zeros(3)
        self.time = 0.0
        self.heat = 0.0
        self.applied_force = np.zeros(3)
        self.button = False
        self.presses: list[ButtonPress] = []
        self._dt_cache: dict[float, tuple[float, float, float, float]] = {}

    # -- workspace --------------------------------------------------------------------------
    @property
    def workspace_lower(self) -> FloatArray:
        """Lower corner of the workspace box [m]."""
        return self._lower.copy()

    @property
    def workspace_upper(self) -> FloatArray:
        """Upper corner of the workspace box [m]."""
        return self._upper.copy()

    def in_workspace(self, point: ArrayLike, tol: float = 0.0) -> bool:
        """True if ``point`` [m] lies in the workspace box (inflated by ``tol`` [m])."""
        p = np.asarray(point, dtype=np.float64)
        return bool(np.all(p >= self._lower - tol) and np.all(p <= self._upper + tol))

    # -- force limit ------------------------------------------------------------------------
    @property
    def force_limit(self) -> float:
        """Force magnitude the device can exert now [N] (peak or continuous, I²t model)."""
        p = self.params
        if p.peak_duration <= 0.0 or self.heat >= p.heat_capacity:
            return p.continuous_force
        return p.peak_force

    def saturate(self, force: ArrayLike) -> FloatArray:
        """Scale ``force`` [N] down (direction kept) to the current :attr:`force_limit`."""
        f = np.array(force, dtype=np.float64).reshape(3)
        fx, fy, fz = f.tolist()
        mag2 = fx * fx + fy * fy + fz * fz
        if not math.isfinite(mag2):
            raise InvalidParameter(f"fixture force must be finite, got {f!r}")
        limit = self.force_limit
        if mag2 > limit * limit:
            f *= limit / math.sqrt(mag2)
        return f

    # -- dynamics ---------------------------------------------------------------------------
    def _transition(self, dt: float) -> tuple[float, float, float, float]:
        """Entries of ``exp(A·dt)`` for ``A = [[0, 1], [−k_h/m_m, −k_d/m_m]]`` (cached per dt).

        Closed form for a 2×2 matrix: with ``s = tr(A)/2`` and ``q² = s² − det(A)``,
        ``exp(A t) = e^{s t} [C(t) I + S(t) (A − s I)]``, where ``C = cosh(q t)``,
        ``S = sinh(q t)/q`` (cos/sin for q² < 0, ``C = 1, S = t`` for q² = 0).
        """
        coeffs = self._dt_cache.get(dt)
        if coeffs is None:
            p = self.params
            a = p.stiffness / p.mass
            b = p.damping / p.mass
            s = -0.5 * b
            q2 = s * s - a
            if q2 > 0.0:
                q = math.sqrt(q2)
                c, sn = math.cosh(q * dt), math.sinh(q * dt) / q
            elif q2 < 0.0:
                q = math.sqrt(-q2)
                c, sn = math.cos(q * dt), math.sin(q * dt) / q
            else:
                c, sn = 1.0, dt
            g = math.exp(s * dt)
            coeffs = (g * (c + 0.5 * b * sn), g * sn, -g * a * sn, g * (c - 0.5 * b * sn))
            self._dt_cache[dt] = coeffs
        return coeffs

    def equilibrium(
        self, hand_target: ArrayLike, fixture_force: ArrayLike = (0, 0, 0)
    ) -> FloatArray:
        """Static equilibrium of (3.1): ``x = h + F_m / k_h`` [m] (unclipped)."""
        return (
            np.asarray(hand_target, dtype=np.float64)
            + np.asarray(fixture_force, dtype=np.float64) / self.params.stiffness
        )

    def hand_force(self, hand_target: ArrayLike) -> FloatArray:
        """F_h = k_h·(h − r) of (3.1) [N]: the force the operator's hand applies to the stylus
        at its current position r when it would put it at ``hand_target`` h [m]."""
        h = np.asarray(hand_target, dtype=np.float64)
        return self.params.stiffness * (h - self.position)

    def step(
        self,
        hand_target: ArrayLike,
        fixture_force: ArrayLike = (0.0, 0.0, 0.0),
        dt: float | None = None,
    ) -> FloatArray:
        """Advance (3.1) by one control period with ``F_h = k_h (h − r)`` and saturated ``F_m``.

        Args:
            hand_target: h, where the operator's hand would put the stylus [m].
            fixture_force: F_m requested by the fixtures [N]; saturated to :attr:`force_limit`.
            dt: Step [s]; ``params.control_period`` if ``None``.

        Returns:
            The force actually applied to the stylus [N] (also in :attr:`applied_force`).
        """
        step = self.params.control_period if dt is None else float(dt)
        if not step > 0.0 or not math.isfinite(step):
            raise InvalidParameter(f"dt must be finite and > 0, got {dt!r}")
        # Plain floats: this runs at 1 kHz inside the teleoperation loop.
        try:
            if type(hand_target) is np.ndarray and hand_target.shape == (3,):
                hx, hy, hz = hand_target.tolist()  # the loop's case: no per-element float()
            else:
                hx, hy, hz = (float(v) for v in hand_target)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise InvalidParameter(
                f"hand_target must be a finite 3-vector, got {hand_target!r}"
            ) from None
        if not math.isfinite(hx + hy + hz):
            raise InvalidParameter(f"hand_target must be a finite 3-vector, got {hand_target!r}")
        f = self.saturate(fixture_force)
        fx, fy, fz = f.tolist()
        p00, p01, p10, p11 = self._transition(step)
        k = self.params.stiffness
        x_eq = (hx + fx / k, hy + fy / k, hz + fz / k)
        pos = self.position.tolist()
        vel = self.velocity.tolist()
        lower, upper = self._lower_list, self._upper_list
        new_x, new_v = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            e = pos[i] - x_eq[i]
            v = vel[i]
            x = x_eq[i] + p00 * e + p01 * v
            v = p10 * e + p11 * v
            # Hard workspace clamp: clip and kill the outward velocity component.
            if x < lower[i]:
                x = lower[i]
                v = v if v > 0.0 else 0.0
            elif x > upper[i]:
                x = upper[i]
                v = v if v < 0.0 else 0.0
            new_x[i], new_v[i] = x, v
        self.position = np.array(new_x)
        self.velocity = np.array(new_v)
        # I²t thermal state of the force limiter.
        heat = self.heat + (fx * fx + fy * fy + fz * fz - self.params.continuous_force**2) * step
        self.heat = heat if heat > 0.0 else 0.0
        self.applied_force = f
        self.time += step
        return f

    # -- button -----------------------------------------------------------------------------
    def set_button(self, pressed: bool) -> ButtonPress | None:
        """Set the stylus button state; a press (rising edge) records the stylus position.

        Returns:
            The recorded :class:`ButtonPress` on a rising edge, otherwise ``None``.
        """
        pressed = bool(pressed)
        press = None
        if pressed and not self.button:
            press = ButtonPress(time=self.time, position=self.position.copy())
            self.presses.append(press)
        self.button = pressed
        return press

    def click(self) -> ButtonPress:
        """Press and release the button once, capturing the current position."""
        press = self.set_button(True)
        self.set_button(False)
        assert press is not None
        return press

    def captured_points(self) -> list[FloatArray]:
        """Positions [m] of all recorded presses, oldest first."""
        return [p.position.copy() for p in self.presses]

    def pop_captures(self) -> list[FloatArray]:
        """Return the captured positions [m] and clear the record."""
        points = self.captured_points()
        self.presses.clear()
        return points
