"""The thesis' three Lyapunov bilateral controllers for the 1-DOF rig (Chapter 5), as pure math.

- :class:`ForceModeController` (``name="force"``): force mode for constrained motion,
  laws (5.1)/(5.2), equilibrium (5.13), error states (5.3) and (5.14).
- :class:`FreeMotionController` (``name="free"``): displacement mode for free motion,
  laws (5.42)/(5.43), equilibrium (5.52), error states (5.53).
- :class:`CombinedController` (``name="combined"``): displacement mode for free and
  constrained motion, laws (5.100)/(5.101), equilibrium (5.112)–(5.115), error states (5.116).

Every controller maps a :class:`RigMeasurement` to ``(u [V], F_m [N])`` with plain floats and
the ``math`` module, cheap enough for a 1 kHz loop.

Sign convention of the square root: the laws use ``sqrt(P_s - sgn(x_sp) P_L)`` with the *spool
position* x_sp (the fourth state of (3.12)), exactly as (5.1), (5.42), (5.100) print it — not the
sign of u. ``sgn(0) = 0`` (then the factor is ``sqrt(P_s)``). The argument is clipped at zero.
As in :mod:`hapto_sim.rig.compact_model`, ``P_s - P_r`` is used for P_s (identical for the
thesis' ``P_r = 0``), so that the law's root cancels the plant's, which is what the Lyapunov
derivations (5.26), (5.83) rely on.

Equilibria are returned in the PLANT states of (3.12) as dicts keyed
``xs, xs_dot, PL, xsp, xm, xm_dot`` [m, m/s, Pa, m, m, m/s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from hapto_sim.control.bilateral_gains import CombinedGains, ForceModeGains, FreeMotionGains
from hapto_sim.control.compact_model import compact_dynamics, piston_acceleration, sgn
from hapto_sim.control.rig_params import RigParams
from hapto_sim.exceptions import InvalidInput, InvalidParameter

STATE_KEYS: tuple[str, ...] = ("xs", "xs_dot", "PL", "xsp", "xm", "xm_dot")
"""Names of the plant states (3.12), in order, as used in the equilibrium dicts."""

FORCE_MODE_INITIAL_STATE_5_40: tuple[float, ...] = (5.0e-3, 0.0, 98.7e4, 0.0, -5.0e-3, 0.0)
"""Initial state (5.40), in the states (5.3) ``[x_s, ẋ_s, P_L, x_sp, K_ps x_m - x_s,
K_ps ẋ_m - ẋ_s]`` (the thesis simulated (5.4), which is written in these states). With K_ps = 1
it is the plant state ``x_m = 0``: master at rest at the origin, piston at 5 mm with
``P_L = k_s x_s / A`` (98.7e4 Pa)."""

ZERO_INITIAL_STATE: tuple[float, ...] = (0.0,) * 6
"""Initial state (5.98)/(5.140): all zero (plant states (3.12))."""


@dataclass(frozen=True, slots=True)
class RigMeasurement:
    """What a controller sees at one control instant. All SI.

    Attributes:
        t: Time [s].
        xs: Piston position x_s [m].
        xs_dot: Piston velocity ẋ_s [m/s] (measured or regressed, Section 5.2.3.2).
        xs_ddot: Piston acceleration ẍ_s [m/s²] (only the force mode uses it).
        PL: Load pressure P_L = P_1 - P_2 [Pa].
        xsp: Spool position x_sp [m]; only sgn(x_sp) is used, in the square roots.
        xm: Haptic (master) position x_m [m].
        xm_dot: Haptic velocity ẋ_m [m/s].
        Fh: Operator force F_h [N] (true, or estimated as in (5.13), see ``estimators``).
        Fl: Interaction force F_l from the rod-end force sensor [N] (force mode only).
        k_s: Environment stiffness the law uses [N/m] (nominal or estimated F_l/x_s).
    """

    t: float
    xs: float
    xs_dot: float
    xs_ddot: float
    PL: float
    xsp: float
    xm: float
    xm_dot: float
    Fh: float
    Fl: float
    k_s: float

    @classmethod
    def from_state(
        cls,
        x: Sequence[float],
        F_h: float,
        k_s: float,
        params: RigParams,
        t: float = 0.0,
        k_s_law: float | None = None,
    ) -> RigMeasurement:
        """Ideal measurement of the compact plant (3.13) (F_fr = 0) in plant state ``x``.

        ``F_l = k_s x_s`` (3.8) and ``ẍ_s`` from (3.13).

        Args:
            x: Plant state (3.12).
            F_h: Operator force [N].
            k_s: True plant stiffness [N/m].
            params: Plant parameters.
            t: Time [s].
            k_s_law: Stiffness given to the law; ``None`` uses the true ``k_s``.
        """
        return cls(
            t=t,
            xs=x[0],
            xs_dot=x[1],
            xs_ddot=piston_acceleration(x, params, k_s),
            PL=x[2],
            xsp=x[3],
            xm=x[4],
            xm_dot=x[5],
            Fh=F_h,
            Fl=k_s * x[0],
            k_s=k_s if k_s_law is None else k_s_law,
        )


def plant_to_force_state(x: Sequence[float], K_ps: float) -> list[float]:
    """Plant state (3.12) → force-mode state (5.3).

    ``[x_s, ẋ_s, P_L, x_sp, x_m, ẋ_m]`` → ``[x_s, ẋ_s, P_L, x_sp, K_ps x_m - x_s,
    K_ps ẋ_m - ẋ_s]``.

    Args:
        x: Plant state (3.12).
        K_ps: Position scaling [-].
    """
    return [x[0], x[1], x[2], x[3], K_ps * x[4] - x[0], K_ps * x[5] - x[1]]


def force_state_to_plant(z: Sequence[float], K_ps: float) -> list[float]:
    """Force-mode state (5.3) → plant state (3.12); inverse of :func:`plant_to_force_state`.

    Args:
        z: State (5.3).
        K_ps: Position scaling [-].
    """
    return [z[0], z[1], z[2], z[3], (z[4] + z[0]) / K_ps, (z[5] + z[1]) / K_ps]


def _eq_dict(values: Sequence[float]) -> dict[str, float]:
    return dict(zip(STATE_KEYS, (float(v) for v in values), strict=True))


def equilibrium_vector(eq: dict[str, float]) -> list[float]:
    """Equilibrium dict → plant-state list in the order of (3.12)."""
    return [eq[k] for k in STATE_KEYS]


class BilateralController:
    """Common interface of the three controllers.

    Subclasses define ``name``, :meth:`law`, :meth:`equilibrium`.

    Args:
        gains: The controller's gains.
        params: The plant parameters the controller assumes (Table 3.1 by default).
    """

    name: ClassVar[str] = ""

    def __init__(self, gains: object, params: RigParams | None = None) -> None:
        self.gains = gains
        self.params = RigParams() if params is None else params
        self._ps = self.params.supply_pressure - self.params.tank_pressure

    def _root(self, s: float, p_load: float) -> float:
        arg = self._ps - s * p_load
        return math.sqrt(arg) if arg > 0.0 else 0.0

    def law(self, m: RigMeasurement, side: float | None = None) -> tuple[float, float]:
        """Control law: ``(u [V], F_m [N])``.

        Args:
            m: Measurement.
            side: Force ``sgn(x_sp)`` in the square root to +1 or -1 (a side of the switching
                surface); ``None`` uses ``sgn(m.xsp)``.
        """
        raise NotImplementedError

    def control(self, m: RigMeasurement) -> tuple[float, float]:
        """``(u [V], F_m [N])`` for measurement ``m`` (the 1 kHz entry point)."""
        return self.law(m)

    def control_from_state(
        self,
        x: Sequence[float],
        F_h: float,
        k_s: float,
        side: float | None = None,
        k_s_law: float | None = None,
    ) -> tuple[float, float]:
        """Law evaluated on ideal measurements of the compact plant (3.13) in state ``x``.

        Args:
            x: Plant state (3.12).
            F_h: Operator force [N].
            k_s: True plant stiffness [N/m].
            side: See :meth:`law`.
            k_s_law: Stiffness given to the law; ``None`` uses ``k_s``.
        """
        m = RigMeasurement.from_state(x, F_h, k_s, self.params, k_s_law=k_s_law)
        return self.law(m, side)

    def equilibrium(self, F_h: float, k_s: float | None = None) -> dict[str, float]:
        """Closed-form equilibrium for constant F_h, in plant states (3.12)."""
        raise NotImplementedError

    def error_state(self, x: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Error state ``e`` of the controller's Lyapunov analysis, from plant state ``x``.

        (5.14) for the force mode (which is (5.3) minus (5.13)), (5.53) and (5.116) for the
        displacement modes.
        """
        raise NotImplementedError

    def plant_state(self, e: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Inverse of :meth:`error_state`: plant state (3.12) from error state ``e``."""
        raise NotImplementedError


class ForceModeController(BilateralController):
    """Force-mode controller for constrained motion, Section 5.2.

    Laws (5.1), (5.2)::

        u   = -k_p (P_L - k_s F_h/(α A k_h)) sqrt(P_s - sgn(x_sp) P_L)
        F_m = k_h F_l/(K_ps k_s) - (K_ps m_m/τ - k_d) ẋ_m + (m_m/τ) ẋ_s + (m_m/K_ps) ẍ_s - F_h

    k_s is the stiffness in the measurement (``m.k_s``); if it is not positive (no contact
    estimate) the term ``F_l/k_s`` is taken as 0. The closed loop is (5.5) only when the law's
    k_s, ẍ_s and F_l = k_s x_s are exact.
    """

    name: ClassVar[str] = "force"
    gains: ForceModeGains

    def __init__(self, gains: ForceModeGains | None = None, params: RigParams | None = None):
        super().__init__(ForceModeGains() if gains is None else gains, params)
        p, g = self.params, self.gains
        self._c_fh = 1.0 / (g.alpha * p.piston_area * p.arm_stiffness)
        self._c_fl = p.arm_stiffness / g.K_ps
        self._c_xm = g.K_ps * p.master_mass / p.valve_time_constant - p.master_damping
        self._c_xs = p.master_mass / p.valve_time_constant
        self._c_acc = p.master_mass / g.K_ps

    def law(self, m: RigMeasurement, side: float | None = None) -> tuple[float, float]:
        """Laws (5.1) and (5.2): ``(u [V], F_m [N])``."""
        s = sgn(m.xsp) if side is None else side
        u = -self.gains.k_p * (m.PL - m.k_s * m.Fh * self._c_fh) * self._root(s, m.PL)
        fl_term = self._c_fl * m.Fl / m.k_s if m.k_s > 0.0 else 0.0
        f_m = (
            fl_term - self._c_xm * m.xm_dot + self._c_xs * m.xs_dot + self._c_acc * m.xs_ddot - m.Fh
        )
        return u, f_m

    def _k_s(self, k_s: float | None) -> float:
        k = self.params.env_stiffness if k_s is None else k_s
        if not k > 0.0:
            raise InvalidInput(
                f"the force mode (Section 5.2) needs contact, k_s > 0; got k_s = {k!r}"
            )
        return k

    def equilibrium(self, F_h: float, k_s: float | None = None) -> dict[str, float]:
        """Equilibrium (5.13) in plant states.

        ``x_s = F_h/(α k_h)``, ``P_L = k_s F_h/(α A k_h)``, ``x_sp = 0``, and (5.3)'s
        ``K_ps x_m - x_s = 0`` gives ``x_m = x_s / K_ps``; velocities zero.

        Args:
            F_h: Constant operator force [N].
            k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness``. Must be > 0.

        Raises:
            InvalidInput: ``k_s <= 0`` (x_s is then undetermined: (5.5) has a line of
                equilibria).
        """
        k = self._k_s(k_s)
        p, g = self.params, self.gains
        xs = F_h / (g.alpha * p.arm_stiffness)
        return _eq_dict([xs, 0.0, k * xs / p.piston_area, 0.0, xs / g.K_ps, 0.0])

    def error_state(self, x: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Error state (5.14) = state (5.3) minus equilibrium (5.13)."""
        z = plant_to_force_state(x, self.gains.K_ps)
        eq = self.equilibrium(F_h, k_s)
        return [z[0] - eq["xs"], z[1], z[2] - eq["PL"], z[3], z[4], z[5]]

    def plant_state(self, e: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Plant state (3.12) from error state (5.14)."""
        eq = self.equilibrium(F_h, k_s)
        z = [e[0] + eq["xs"], e[1], e[2] + eq["PL"], e[3], e[4], e[5]]
        return force_state_to_plant(z, self.gains.K_ps)


class _DisplacementController(BilateralController):
    """Shared laws of (5.42)/(5.43) and (5.100)/(5.101) (they are the same equations)::

    u   = [-K_p1 (x_s - x_m) - K_p2 P_L] sqrt(P_s - sgn(x_sp) P_L)
    F_m = K_p3 (x_s - x_m) + K_p4 P_L
    """

    gains: FreeMotionGains | CombinedGains

    def law(self, m: RigMeasurement, side: float | None = None) -> tuple[float, float]:
        """Laws (5.42)/(5.43) = (5.100)/(5.101): ``(u [V], F_m [N])``."""
        g = self.gains
        s = sgn(m.xsp) if side is None else side
        err = m.xs - m.xm
        u = (-g.K_p1 * err - g.K_p2 * m.PL) * self._root(s, m.PL)
        return u, g.K_p3 * err + g.K_p4 * m.PL

    def _general_equilibrium(self, F_h: float, k_s: float) -> dict[str, float]:
        """(5.113)–(5.115); reduces to (5.52) for k_s = 0."""
        g, p = self.gains, self.params
        a, k_h = p.piston_area, p.arm_stiffness
        den = g.K_p2 * g.K_p3 * k_s - g.K_p1 * g.K_p4 * k_s + g.K_p1 * k_h * a + g.K_p2 * k_h * k_s
        if den == 0.0:
            raise InvalidParameter("denominator of (5.113)-(5.115) is zero: no unique equilibrium")
        x1 = F_h * g.K_p1 * a / den
        x3 = F_h * g.K_p1 * k_s / den
        x5 = (F_h * g.K_p1 * a + F_h * g.K_p2 * k_s) / den
        return _eq_dict([x1, 0.0, x3, 0.0, x5, 0.0])

    def error_state(self, x: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Error state (5.53)/(5.116): ``x - x_eq``."""
        eq = self.equilibrium(F_h, k_s)
        return [xi - eq[k] for xi, k in zip(x, STATE_KEYS, strict=True)]

    def plant_state(self, e: Sequence[float], F_h: float, k_s: float | None = None) -> list[float]:
        """Plant state (3.12) from error state (5.53)/(5.116): ``e + x_eq``."""
        eq = self.equilibrium(F_h, k_s)
        return [ei + eq[k] for ei, k in zip(e, STATE_KEYS, strict=True)]


class FreeMotionController(_DisplacementController):
    """Displacement-mode controller for free motion, Section 5.3, laws (5.42)/(5.43)."""

    name: ClassVar[str] = "free"
    gains: FreeMotionGains

    def __init__(self, gains: FreeMotionGains | None = None, params: RigParams | None = None):
        super().__init__(FreeMotionGains() if gains is None else gains, params)

    def equilibrium(self, F_h: float, k_s: float | None = 0.0) -> dict[str, float]:
        """Equilibrium (5.52): ``x_s = x_m = F_h/k_h``, all else zero.

        Args:
            F_h: Constant operator force [N].
            k_s: Plant stiffness [N/m]; 0 or ``None`` for free motion, the case of (5.52).
                For k_s > 0 (this controller used in contact, outside the design of Section
                5.3) the laws are those of Section 5.4, so (5.113)–(5.115) with these gains
                are returned instead.
        """
        if k_s is None or k_s == 0.0:
            xs = F_h / self.params.arm_stiffness
            return _eq_dict([xs, 0.0, 0.0, 0.0, xs, 0.0])
        return self._general_equilibrium(F_h, k_s)


class CombinedController(_DisplacementController):
    """Displacement-mode controller for free and constrained motion, Section 5.4.

    Laws (5.100)/(5.101), identical in form to (5.42)/(5.43) but with the combined gains and
    the environment spring in the plant (5.102).
    """

    name: ClassVar[str] = "combined"
    gains: CombinedGains

    def __init__(self, gains: CombinedGains | None = None, params: RigParams | None = None):
        super().__init__(CombinedGains() if gains is None else gains, params)

    def equilibrium(self, F_h: float, k_s: float | None = None) -> dict[str, float]:
        """Equilibrium (5.112) with (5.113)–(5.115)::

            den  = K_p2 K_p3 k_s - K_p1 K_p4 k_s + K_p1 k_h A + K_p2 k_h k_s
            x_1ss = F_h K_p1 A / den,  x_3ss = F_h K_p1 k_s / den,
            x_5ss = (F_h K_p1 A + F_h K_p2 k_s) / den

        For k_s = 0 this is (5.52)/(5.141): x_s = x_m = F_h/k_h.

        Args:
            F_h: Constant operator force [N].
            k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness``.
        """
        k = self.params.env_stiffness if k_s is None else k_s
        return self._general_equilibrium(F_h, k)


CONTROLLERS: dict[str, type[BilateralController]] = {
    ForceModeController.name: ForceModeController,
    FreeMotionController.name: FreeMotionController,
    CombinedController.name: CombinedController,
}
"""Controller classes keyed by ``name``."""


def make_controller(
    name: str, gains: object | None = None, params: RigParams | None = None
) -> BilateralController:
    """Build the controller called ``name`` (``"force"``, ``"free"``, ``"combined"``).

    Args:
        name: Controller name.
        gains: Gains of the matching type; ``None`` uses the thesis defaults.
        params: Plant parameters the controller assumes; ``None`` uses Table 3.1.

    Raises:
        InvalidInput: Unknown name, or gains of the wrong type.
    """
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise InvalidInput(
            f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}"
        ) from None
    expected = {"force": ForceModeGains, "free": FreeMotionGains, "combined": CombinedGains}[name]
    if gains is not None and not isinstance(gains, expected):
        raise InvalidInput(
            f"controller {name!r} needs {expected.__name__}, got {type(gains).__name__}"
        )
    return cls(gains, params)  # type: ignore[arg-type]


def closed_loop_dynamics(
    controller: BilateralController,
    x: Sequence[float],
    F_h: float,
    k_s: float,
    side: float | None = None,
    k_s_law: float | None = None,
) -> list[float]:
    """Closed loop: compact plant (3.13) without friction driven by ``controller``'s law.

    This is (5.5) (in plant coordinates), (5.44) or (5.102), with ideal measurements.

    Args:
        controller: The controller.
        x: Plant state (3.12).
        F_h: Constant operator force [N].
        k_s: True plant stiffness [N/m].
        side: Force ``sgn(x_sp)`` to +1/-1 in BOTH the plant's and the law's square root
            (one side of the switching surface, as f⁺/f⁻ in (5.9)/(5.10)); ``None`` = actual.
        k_s_law: Stiffness given to the law; ``None`` uses ``k_s``.

    Returns:
        ``ẋ`` as a list of 6 floats.
    """
    u, f_m = controller.control_from_state(x, F_h, k_s, side=side, k_s_law=k_s_law)
    return compact_dynamics(x, u, f_m, F_h, controller.params, k_s, side)
