"""Stability conditions of Chapter 5, evaluated honestly, and local (linearised) stability.

- :func:`force_mode_conditions`: gain positivity, ``k_s > 0`` (needed for (5.17) to be positive
  definite in e1) and the force-scaling relation (5.38).
- :func:`free_motion_conditions`: gain positivity and (5.95)–(5.97).
- :func:`combined_conditions`: gain positivity and (5.136)–(5.138).
- :func:`linear_stability`: eigenvalues of the closed loop (compact plant (3.13), F_fr = 0, plus
  the law, constant F_h) linearised at the controller's equilibrium, on BOTH sides of the
  switching surface x_sp = 0 (sgn(x_sp) = +1 and -1 in every square root).

Nothing here assumes that the thesis gains satisfy the conditions; they are evaluated with the
given :class:`~hapto_sim.rig.params.RigParams`. The conditions (5.96) and (5.137) are
*sufficient* conditions (they make the e5² coefficient of the thesis' V2 split positive); the
full quadratic forms (5.56) and (5.119) can be positive definite without them (see
:func:`hapto_sim.control.lyapunov.lyapunov_definiteness`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from hapto_sim.control.bilateral import (
    BilateralController,
    FreeMotionController,
    closed_loop_dynamics,
    equilibrium_vector,
)
from hapto_sim.control.bilateral_gains import (
    CombinedGains,
    ForceModeGains,
    FreeMotionGains,
    alpha_from_force_scaling,
)
from hapto_sim.control.rig_params import RigParams

EQUALITY_RTOL: float = 1e-4
"""Default relative tolerance of the equality conditions (5.97), (5.138), (5.38). The thesis
prints K_p4 to 5 significant digits (rounding error ≤ 3.3e-5 relative)."""

EIGENVALUE_TOL: float = 1e-9
"""Relative tolerance of the linear-stability verdict: a real part within ±EIGENVALUE_TOL·max|λ|
of zero counts as zero. ``stable`` needs every Re λ < −tol·max|λ|; ``unstable`` means some
Re λ > +tol·max|λ|; in between the linearisation is ``marginal`` (an eigenvalue on the imaginary
axis to within the finite-difference error, e.g. a valve that can pass no flow at the
equilibrium), which is not asymptotic stability either."""

STATE_SCALES: tuple[float, ...] = (1e-2, 1e-1, 1e6, 1e-4, 1e-2, 1e-1)
"""Typical magnitudes [m, m/s, Pa, m, m, m/s] for finite-difference steps and balancing."""


@dataclass(frozen=True)
class Condition:
    """One stability condition evaluated for given gains and plant parameters.

    Attributes:
        name: Thesis label, e.g. ``"(5.137)"`` or ``"K_p1 > 0"``.
        holds: Whether it is satisfied.
        value: The quantity tested (left-hand side).
        bound: What it is compared with (right-hand side).
        detail: Human-readable statement, with units and, for equalities, the tolerance.
    """

    name: str
    holds: bool
    value: float
    bound: float
    detail: str


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def gain_positivity(gains: ForceModeGains | FreeMotionGains | CombinedGains) -> list[Condition]:
    """One ``name > 0`` condition per gain (all three controllers require positive gains).

    Gains dataclasses already reject non-positive values; this re-states it as conditions
    so a report lists it.
    """
    out = []
    for f in fields(gains):
        v = float(getattr(gains, f.name))
        ok = math.isfinite(v) and v > 0.0
        out.append(Condition(f"{f.name} > 0", ok, v, 0.0, f"{f.name} = {_fmt(v)} > 0"))
    return out


def _strict_less(name: str, value: float, bound: float, what: str) -> Condition:
    ok = bool(value < bound)
    rel = "<" if ok else ">="
    return Condition(name, ok, value, bound, f"{what}: {_fmt(value)} {rel} {_fmt(bound)}")


def _equality(name: str, value: float, bound: float, what: str, rtol: float) -> Condition:
    err = abs(value - bound) / abs(bound) if bound != 0.0 else abs(value)
    ok = bool(err <= rtol)
    return Condition(
        name,
        ok,
        value,
        bound,
        f"{what}: {_fmt(value)} vs {_fmt(bound)}, relative error {err:.3g} "
        f"({'<=' if ok else '>'} rtol {rtol:g})",
    )


def force_mode_conditions(
    gains: ForceModeGains, params: RigParams, k_s: float | None = None, rtol: float = EQUALITY_RTOL
) -> list[Condition]:
    """Conditions of Section 5.2: positivity, ``k_s > 0`` and the scaling relation (5.38).

    The proof of (5.27) needs no gain inequality; (5.17) is positive definite iff k_p, k_s > 0.
    (5.38), ``α = 1/K_ps + K_fs k_s/k_h``, is a design relation (not needed for stability) and
    is reported as an equality with relative tolerance ``rtol``.

    Args:
        gains: Force-mode gains.
        params: Plant parameters.
        k_s: Environment stiffness [N/m]; ``None`` uses ``params.env_stiffness``.
        rtol: Relative tolerance of (5.38).
    """
    k = params.env_stiffness if k_s is None else k_s
    out = gain_positivity(gains)
    out.append(
        Condition("k_s > 0", k > 0.0, k, 0.0, f"(5.17) needs k_s > 0 [N/m]: k_s = {_fmt(k)}")
    )
    alpha = alpha_from_force_scaling(gains.K_ps, gains.K_fs, k, params.arm_stiffness)
    out.append(_equality("(5.38)", gains.alpha, alpha, "α vs 1/K_ps + K_fs k_s/k_h [-]", rtol))
    return out


def free_motion_conditions(
    gains: FreeMotionGains, params: RigParams, rtol: float = EQUALITY_RTOL
) -> list[Condition]:
    """Conditions (5.95)–(5.97) of Section 5.3, plus gain positivity.

    - (5.95) left:  ``C/A < K_p2/K_p1`` [m/Pa]
    - (5.95) right: ``K_p2/K_p1 < A/(2C)`` [m/Pa] (as printed; note A/(2C) has units Pa/m, so
      this side is dimensionally inconsistent and, with SI values, never binding)
    - (5.96): ``K_p3 < k_h C (K_p2 A - K_p1 C) / (3 K_p1 C² + A (K_p1 A - K_p2 C))`` [N/m]
    - (5.97): ``K_p4 = K_p3 C / A`` [m²], equality with relative tolerance ``rtol``

    Args:
        gains: Free-motion gains.
        params: Plant parameters.
        rtol: Relative tolerance of (5.97).
    """
    g, a, c, k_h = gains, params.piston_area, params.compliance, params.arm_stiffness
    ratio = g.K_p2 / g.K_p1
    out = gain_positivity(gains)
    out.append(_strict_less("(5.95) left", c / a, ratio, "C/A < K_p2/K_p1 [m/Pa]"))
    out.append(_strict_less("(5.95) right", ratio, a / (2.0 * c), "K_p2/K_p1 < A/(2C)"))
    bound = (
        k_h * c * (g.K_p2 * a - g.K_p1 * c) / (3.0 * g.K_p1 * c * c + a * (g.K_p1 * a - g.K_p2 * c))
    )
    what = "K_p3 < k_h C (K_p2 A - K_p1 C)/(3 K_p1 C² + A(K_p1 A - K_p2 C)) [as printed]"
    out.append(_strict_less("(5.96)", g.K_p3, bound, what))
    out.append(_equality("(5.97)", g.K_p4, g.K_p3 * c / a, "K_p4 = K_p3 C/A [m²]", rtol))
    return out


def combined_conditions(
    gains: CombinedGains, params: RigParams, rtol: float = EQUALITY_RTOL
) -> list[Condition]:
    """Conditions (5.136)–(5.138) of Section 5.4, plus gain positivity.

    - (5.136): ``9C/(7A) < K_p2/K_p1`` [m/Pa]
    - (5.137): ``K_p3 < k_h (K_p2 A - K_p1 C) / (7 K_p2 A - 5 K_p1 C)`` [N/m]
    - (5.138): ``K_p4 = K_p3 C / A`` [m²], equality with relative tolerance ``rtol``

    Args:
        gains: Combined-mode gains.
        params: Plant parameters.
        rtol: Relative tolerance of (5.138).
    """
    g, a, c, k_h = gains, params.piston_area, params.compliance, params.arm_stiffness
    out = gain_positivity(gains)
    out.append(
        _strict_less("(5.136)", 9.0 * c / (7.0 * a), g.K_p2 / g.K_p1, "9C/(7A) < K_p2/K_p1 [m/Pa]")
    )
    bound = k_h * (g.K_p2 * a - g.K_p1 * c) / (7.0 * g.K_p2 * a - 5.0 * g.K_p1 * c)
    out.append(
        _strict_less("(5.137)", g.K_p3, bound, "K_p3 < k_h (K_p2 A - K_p1 C)/(7 K_p2 A - 5 K_p1 C)")
    )
    out.append(_equality("(5.138)", g.K_p4, g.K_p3 * c / a, "K_p4 = K_p3 C/A [m²]", rtol))
    return out


def conditions(
    controller: BilateralController, k_s: float | None = None, rtol: float = EQUALITY_RTOL
) -> list[Condition]:
    """The conditions of ``controller``'s section, evaluated with its gains and params."""
    g, p = controller.gains, controller.params
    if isinstance(g, ForceModeGains):
        return force_mode_conditions(g, p, k_s, rtol)
    if isinstance(g, FreeMotionGains):
        return free_motion_conditions(g, p, rtol)
    if isinstance(g, CombinedGains):
        return combined_conditions(g, p, rtol)
    raise TypeError(f"no conditions for gains {type(g).__name__}")


@dataclass(frozen=True)
class LinearStability:
    """Eigenvalues of the closed loop linearised at its equilibrium, both sides of x_sp = 0.

    Attributes:
        stable: All eigenvalues on both sides have real part < -``tol``·max|λ|.
        max_real_eigenvalue: Largest real part over both sides [1/s].
        eigenvalues_pos: Eigenvalues with sgn(x_sp) = +1 [1/s].
        eigenvalues_neg: Eigenvalues with sgn(x_sp) = -1 [1/s].
        equilibrium: The plant state (3.12) linearised about.
        tol: Relative tolerance used for ``stable`` (:data:`EIGENVALUE_TOL`).
        threshold: ``tol``·max|λ| [1/s]: real parts within ± this are zero.
        verdict: ``"stable"``, ``"marginal"`` (largest Re λ zero within ``threshold``) or
            ``"unstable"``.
        note: Why, when the plant explains it (e.g. the equilibrium's load pressure is beyond
            what the supply can give), else ``""``.
    """

    stable: bool
    max_real_eigenvalue: float
    eigenvalues_pos: tuple[complex, ...]
    eigenvalues_neg: tuple[complex, ...]
    equilibrium: tuple[float, ...]
    tol: float
    threshold: float = 0.0
    verdict: str = "stable"
    note: str = ""

    def describe(self) -> str:
        """One sentence: the verdict, the largest real part and the stated tolerance."""
        lam = f"largest Re λ = {self.max_real_eigenvalue:.4g} 1/s"
        tol = f"tolerance ±{self.threshold:.2g} 1/s = {self.tol:g}·max|λ|"
        if self.verdict == "stable":
            text = f"locally stable equilibrium ({lam} < −{self.threshold:.2g} 1/s, {tol})"
        elif self.verdict == "marginal":
            text = (
                f"marginal equilibrium, not asymptotically stable ({lam} is zero within the {tol})"
            )
        else:
            text = f"locally unstable equilibrium ({lam} > {self.threshold:.2g} 1/s, {tol})"
        return text + (f"; {self.note}" if self.note else "")


def closed_loop_jacobian(
    controller: BilateralController,
    x0: list[float],
    F_h: float,
    k_s: float,
    side: float,
    rel_step: float = 1e-6,
) -> np.ndarray:
    """Central finite-difference Jacobian of :func:`closed_loop_dynamics` with sgn fixed.

    Args:
        controller: The controller.
        x0: Plant state to linearise about.
        F_h: Constant operator force [N].
        k_s: Plant (and law) stiffness [N/m].
        side: +1 or -1, the value of sgn(x_sp) in all square roots.
        rel_step: Step as a fraction of :data:`STATE_SCALES`.
    """
    J = np.zeros((6, 6))
    for j in range(6):
        h = rel_step * STATE_SCALES[j]
        xp = list(x0)
        xm = list(x0)
        xp[j] += h
        xm[j] -= h
        fp = closed_loop_dynamics(controller, xp, F_h, k_s, side=side)
        fm = closed_loop_dynamics(controller, xm, F_h, k_s, side=side)
        J[:, j] = (np.asarray(fp) - np.asarray(fm)) / (2.0 * h)
    return J


def linear_stability(
    controller: BilateralController,
    F_h: float,
    k_s: float | None = None,
    tol: float = EIGENVALUE_TOL,
    equilibrium: Mapping[str, float] | None = None,
) -> LinearStability:
    """Local stability of the controller's equilibrium (linearisation, both switching sides).

    The closed loop is smooth on each side of x_sp = 0 (f⁺, f⁻ of (5.9)/(5.10), (5.48)/(5.49),
    (5.106)/(5.107)); at the equilibrium x_sp = 0, so both one-sided Jacobians are computed
    (central differences, scaled steps) and their eigenvalues obtained with
    ``numpy.linalg.eigvals`` after diagonal balancing by :data:`STATE_SCALES`.

    Args:
        controller: The controller.
        F_h: Constant operator force [N].
        k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness`` (0 for "free").
        tol: ``stable`` requires ``Re λ < -tol · max|λ|`` for every eigenvalue.
        equilibrium: The plant state (3.12) to linearise about, by name; ``None`` uses the
            controller's closed form (the spring in contact from x_s = 0). With a contact point
            c the spring force k_s·(x_s − c) has the same Jacobian as k_s·x_s, but its rest
            point differs: pass the real one (``rig.experiment.static_equilibrium``), and
            k_s = 0 if it lies before the contact.
    """
    if isinstance(controller, FreeMotionController):
        k = 0.0 if k_s is None else k_s
    else:
        k = controller.params.env_stiffness if k_s is None else k_s
    eq = controller.equilibrium(F_h, k) if equilibrium is None else equilibrium
    x0 = equilibrium_vector(dict(eq))
    s = np.asarray(STATE_SCALES)
    eigs = []
    for side in (1.0, -1.0):
        J = closed_loop_jacobian(controller, x0, F_h, k, side)
        Jb = J * s[None, :] / s[:, None]  # S⁻¹ J S, same eigenvalues, balanced
        eigs.append(np.linalg.eigvals(Jb))
    allv = np.concatenate(eigs)
    mag = float(np.max(np.abs(allv)))
    max_re = float(np.max(allv.real))
    threshold = tol * mag
    if max_re < -threshold:
        verdict = "stable"
    elif max_re <= threshold:
        verdict = "marginal"
    else:
        verdict = "unstable"
    note = ""
    p = controller.params
    head = p.supply_pressure - p.tank_pressure
    if verdict != "stable" and abs(x0[2]) >= head:
        note = (
            f"the equilibrium needs |P_L| = {abs(x0[2]):.4g} Pa, at or beyond the supply's "
            f"P_s - P_r = {head:.4g} Pa, so the valve passes no flow there"
        )
    return LinearStability(
        stable=verdict == "stable",
        threshold=threshold,
        verdict=verdict,
        note=note,
        max_real_eigenvalue=max_re,
        eigenvalues_pos=tuple(complex(v) for v in sorted(eigs[0], key=lambda z: z.real)),
        eigenvalues_neg=tuple(complex(v) for v in sorted(eigs[1], key=lambda z: z.real)),
        equilibrium=tuple(x0),
        tol=tol,
    )
