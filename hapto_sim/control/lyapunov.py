"""The thesis' Lyapunov functions (5.17), (5.56), (5.119), evaluated honestly.

Each V is a quadratic form ``V = eᵀ P e`` in the error state ``e`` of its section ((5.14),
(5.53), (5.116)); the functions here take the PLANT state (3.12) and convert internally. The
matrix ``P`` is built term by term from the printed V, so its definiteness can be checked
(:func:`definiteness`), and ``dV/dt = 2 eᵀ P ė`` along the closed loop can be compared with the
derivative the thesis prints ((5.27), (5.85), (5.135)): :func:`lyapunov_rate` and
:func:`thesis_lyapunov_rate`.

Typos in the printed text, resolved in favour of (5.56)/(5.67): the e5² coefficient of (5.59)
prints ``K_p1⁴ A⁴ K_p3`` and (5.75) ``K_p1 A⁴ K_p3``; (5.56) and (5.67) both print
``K_p1² A⁴ K_p3``, which is used. (5.60)/(5.123) write ``[e1 e2] Q [e1 e2]ᵀ`` for a form in
(e1, e3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hapto_sim.control.bilateral import (
    BilateralController,
    CombinedController,
    ForceModeController,
    FreeMotionController,
    closed_loop_dynamics,
)
from hapto_sim.control.bilateral_gains import CombinedGains, ForceModeGains, FreeMotionGains
from hapto_sim.control.rig_params import RigParams
from hapto_sim.exceptions import InvalidParameter

DEFAULT_ERROR_SCALES: tuple[float, ...] = (1e-2, 1e-1, 1e6, 1e-4, 1e-2, 1e-1)
"""Typical magnitudes of the error states [m, m/s, Pa, m, m, m/s] used to balance P before
computing its eigenvalues (definiteness is invariant under this diagonal scaling)."""


def _den(K_p1: float, K_p2: float, params: RigParams) -> float:
    """``K_p2 A - K_p1 C``, the denominator of (5.56) and (5.119) [V·m²/Pa^1.5]."""
    den = K_p2 * params.piston_area - K_p1 * params.compliance
    if den == 0.0:
        raise InvalidParameter("K_p2 A - K_p1 C = 0: (5.56)/(5.119) are undefined")
    return den


def force_mode_lyapunov_matrix(gains: ForceModeGains, params: RigParams, k_s: float) -> np.ndarray:
    """Symmetric ``P`` with ``V = eᵀ P e`` for (5.17), e the error state (5.14).

    (5.17): ``V = k_p k_s/2 e1² + k_p m_s/2 e2² + k_p C/2 e3² + τ c_d w/(2 k_sp sqrt(ρ)) e4²
    + (k_h/(2 m_m) + K_ps²/(8τ²)) e5² + ½ (K_ps/(2τ) e5 + e6)²``.

    Args:
        gains: Force-mode gains.
        params: Plant parameters.
        k_s: Plant stiffness [N/m].
    """
    p, g = params, gains
    tau = p.valve_time_constant
    b = g.K_ps / (2.0 * tau)
    P = np.zeros((6, 6))
    P[0, 0] = g.k_p * k_s / 2.0
    P[1, 1] = g.k_p * p.piston_mass / 2.0
    P[2, 2] = g.k_p * p.compliance / 2.0
    P[3, 3] = tau * p.orifice_gain / (2.0 * p.spool_gain)
    P[4, 4] = p.arm_stiffness / (2.0 * p.master_mass) + g.K_ps**2 / (8.0 * tau**2) + b * b / 2.0
    P[4, 5] = P[5, 4] = b / 2.0
    P[5, 5] = 0.5
    return P


def free_motion_lyapunov_matrix(gains: FreeMotionGains, params: RigParams) -> np.ndarray:
    """Symmetric ``P`` with ``V = eᵀ P e`` for (5.56), e the error state (5.53).

    With ``D = K_p2 A - K_p1 C``, ``β = K_p1 A²/(C D)``, ``γ = 2 K_p1 A / D``, (5.56) is
    ``[A(K_p1 A - K_p2 C) + K_p1 C²]/(2 C D) e1² + (2 K_p1 C + D)/(4 D) e3² + K_p1 A/D e1 e3
    + m_s/(2C) e2² + A c_d w τ/(2 k_sp C sqrt(ρ) D) e4² + ½(e1 - β e5)² + ¼(e3 - γ e5)²
    + [(K_p1 A² C K_p3 + K_p1 A² k_h C) D - 2 K_p1² A² C² K_p3 - K_p1² A⁴ K_p3]/(2 C² K_p3 D²) e5²
    + K_p1 A² m_m/(2 C K_p3 D) e6²``.

    Args:
        gains: Free-motion gains.
        params: Plant parameters.
    """
    p, g = params, gains
    a, c, k_h = p.piston_area, p.compliance, p.arm_stiffness
    d = _den(g.K_p1, g.K_p2, p)
    beta = g.K_p1 * a * a / (c * d)
    gamma = 2.0 * g.K_p1 * a / d
    P = np.zeros((6, 6))
    P[0, 0] = (a * (g.K_p1 * a - g.K_p2 * c) + g.K_p1 * c * c) / (2.0 * c * d) + 0.5
    P[2, 2] = (2.0 * g.K_p1 * c + d) / (4.0 * d) + 0.25
    P[0, 2] = P[2, 0] = g.K_p1 * a / d / 2.0
    P[1, 1] = p.piston_mass / (2.0 * c)
    P[3, 3] = a * p.orifice_gain * p.valve_time_constant / (2.0 * p.spool_gain * c * d)
    P[0, 4] = P[4, 0] = -beta / 2.0
    P[2, 4] = P[4, 2] = -gamma / 4.0
    # β²/2 + γ²/4 + c55, simplified by hand: the printed terms are ~1e41 and cancel to ~1e20
    # with the thesis gains, far below double precision, so they are not summed numerically.
    P[4, 4] = g.K_p1 * a * a * (g.K_p3 + k_h) / (2.0 * c * g.K_p3 * d)
    P[5, 5] = g.K_p1 * a * a * p.master_mass / (2.0 * c * g.K_p3 * d)
    return P


def combined_lyapunov_matrix(gains: CombinedGains, params: RigParams, k_s: float) -> np.ndarray:
    """Symmetric ``P`` with ``V = eᵀ P e`` for (5.119), e the error state (5.116).

    With ``D = K_p2 A - K_p1 C``, ``η = K_p1 A²/(16 C D)``, ``γ = 2 K_p1 A / D``, (5.119) is
    ``(7 K_p1 A²/(16 C D) + k_s/(2C)) e1² + (2 K_p1 C + D)/(4D) e3² + K_p1 A/D e1 e3
    + m_s/(2C) e2² + A c_d w τ/(2 k_sp C sqrt(ρ) D) e4² + η (e1 - 8 e5)² + ¼(e3 - γ e5)²
    + [(-7 K_p1 A² K_p3 + K_p1 A² k_h) D - 2 K_p1² A² C K_p3]/(2 C K_p3 D²) e5²
    + K_p1 A² m_m/(2 C K_p3 D) e6²``.

    Args:
        gains: Combined-mode gains.
        params: Plant parameters.
        k_s: Plant stiffness [N/m] (0 for free motion).
    """
    p, g = params, gains
    a, c, k_h = p.piston_area, p.compliance, p.arm_stiffness
    d = _den(g.K_p1, g.K_p2, p)
    eta = g.K_p1 * a * a / (16.0 * c * d)
    gamma = 2.0 * g.K_p1 * a / d
    P = np.zeros((6, 6))
    P[0, 0] = 7.0 * g.K_p1 * a * a / (16.0 * c * d) + k_s / (2.0 * c) + eta
    P[2, 2] = (2.0 * g.K_p1 * c + d) / (4.0 * d) + 0.25
    P[0, 2] = P[2, 0] = g.K_p1 * a / d / 2.0
    P[1, 1] = p.piston_mass / (2.0 * c)
    P[3, 3] = a * p.orifice_gain * p.valve_time_constant / (2.0 * p.spool_gain * c * d)
    P[0, 4] = P[4, 0] = -8.0 * eta
    P[2, 4] = P[4, 2] = -gamma / 4.0
    # 64η + γ²/4 + c55 simplified by hand (see free_motion_lyapunov_matrix): it equals the
    # (5.56) value, K_p1 A² (K_p3 + k_h) / (2 C K_p3 D).
    P[4, 4] = g.K_p1 * a * a * (g.K_p3 + k_h) / (2.0 * c * g.K_p3 * d)
    P[5, 5] = g.K_p1 * a * a * p.master_mass / (2.0 * c * g.K_p3 * d)
    return P


def lyapunov_matrix(controller: BilateralController, k_s: float | None = None) -> np.ndarray:
    """``P`` of the controller's thesis Lyapunov function, in its error state.

    Args:
        controller: A force, free or combined controller (gains and params are taken from it).
        k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness`` (0 for "free").
    """
    p = controller.params
    if isinstance(controller, ForceModeController):
        k = p.env_stiffness if k_s is None else k_s
        return force_mode_lyapunov_matrix(controller.gains, p, k)
    if isinstance(controller, FreeMotionController):
        return free_motion_lyapunov_matrix(controller.gains, p)
    if isinstance(controller, CombinedController):
        k = p.env_stiffness if k_s is None else k_s
        return combined_lyapunov_matrix(controller.gains, p, k)
    raise TypeError(f"no thesis Lyapunov function for {type(controller).__name__}")


def _k_s_of(controller: BilateralController, k_s: float | None) -> float:
    """Plant stiffness to use: ``None`` means 0 for "free", ``params.env_stiffness`` else.

    For the free controller with k_s > 0, (5.56) (which has no k_s) is evaluated about the
    actual equilibrium of that plant, (5.113)–(5.115) with the free gains; it is then NOT a
    Lyapunov function of the loop (it is (5.119) without its ``k_s/(2C) e1²`` term).
    """
    if k_s is not None:
        return k_s
    if isinstance(controller, FreeMotionController):
        return 0.0
    return controller.params.env_stiffness


def _quad(P: np.ndarray, e: Sequence[float]) -> float:
    v = 0.0
    for i in range(6):
        row = P[i]
        for j in range(6):
            v += e[i] * row[j] * e[j]
    return float(v)


def lyapunov(
    controller: BilateralController, x: Sequence[float], F_h: float, k_s: float | None = None
) -> float:
    """Thesis Lyapunov function of ``controller`` at plant state ``x`` (3.12).

    (5.17) for the force mode, (5.56) for free motion, (5.119) for the combined mode.

    Args:
        controller: The controller (supplies gains and params).
        x: Plant state (3.12).
        F_h: Constant operator force defining the equilibrium [N].
        k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness`` (0 for "free").
    """
    k = _k_s_of(controller, k_s)
    e = controller.error_state(x, F_h, k)
    return _quad(lyapunov_matrix(controller, k), e)


def lyapunov_along(
    controller: BilateralController,
    states: np.ndarray,
    F_h: np.ndarray,
    k_s: float | None = None,
) -> np.ndarray:
    """:func:`lyapunov` at every row of ``states`` (n, 6) (3.12), each about the equilibrium of
    its own ``F_h`` (n,) [N], as one array expression.

    The error states (5.14), (5.53), (5.116) are affine in the plant state and the equilibria
    (5.13), (5.52), (5.113)–(5.115) proportional to F_h, so ``e = x·Lᵀ − F_h·b`` with ``L`` and
    ``b`` read off :meth:`~hapto_sim.control.bilateral.BilateralController.error_state` at the
    unit vectors; then V = Σ e·(P e) row by row. Equal to the per-row :func:`lyapunov` to
    rounding (tests/test_lyapunov.py).
    """
    k = _k_s_of(controller, k_s)
    x = np.asarray(states, dtype=float)
    f = np.asarray(F_h, dtype=float).reshape(-1)
    if x.ndim != 2 or x.shape[1] != 6 or x.shape[0] != f.shape[0]:
        raise InvalidParameter(f"states must be (n, 6) and F_h (n,), got {x.shape}, {f.shape}")
    zero = [0.0] * 6
    offset = np.array(controller.error_state(zero, 0.0, k))
    b = offset - np.array(controller.error_state(zero, 1.0, k))
    eye = np.eye(6)
    lin = np.column_stack([np.array(controller.error_state(eye[i].tolist(), 0.0, k)) - offset
                           for i in range(6)])  # fmt: skip
    e = x @ lin.T + offset - np.outer(f, b)
    P = lyapunov_matrix(controller, k)
    return np.einsum("ni,ij,nj->n", e, P, e)


def force_mode_lyapunov(
    x: Sequence[float], gains: ForceModeGains, params: RigParams, F_h: float, k_s: float
) -> float:
    """(5.17) at plant state ``x`` (3.12), via the error state (5.14)."""
    return lyapunov(ForceModeController(gains, params), x, F_h, k_s)


def free_motion_lyapunov(
    x: Sequence[float], gains: FreeMotionGains, params: RigParams, F_h: float
) -> float:
    """(5.56) at plant state ``x`` (3.12), via the error state (5.53)."""
    return lyapunov(FreeMotionController(gains, params), x, F_h, 0.0)


def combined_lyapunov(
    x: Sequence[float], gains: CombinedGains, params: RigParams, F_h: float, k_s: float
) -> float:
    """(5.119) at plant state ``x`` (3.12), via the error state (5.116)."""
    return lyapunov(CombinedController(gains, params), x, F_h, k_s)


def _error_rate(
    controller: BilateralController, x: Sequence[float], F_h: float, k_s: float
) -> list[float]:
    """ė along the closed loop: e is affine in x, so ė = T ẋ."""
    xd = closed_loop_dynamics(controller, x, F_h, k_s)
    if isinstance(controller, ForceModeController):
        kps = controller.gains.K_ps
        return [xd[0], xd[1], xd[2], xd[3], kps * xd[4] - xd[0], kps * xd[5] - xd[1]]
    return xd


def lyapunov_rate(
    controller: BilateralController, x: Sequence[float], F_h: float, k_s: float | None = None
) -> float:
    """True ``dV/dt = 2 eᵀ P ė`` along the closed loop (compact plant (3.13), F_fr = 0).

    Args:
        controller: The controller.
        x: Plant state (3.12).
        F_h: Constant operator force [N].
        k_s: Plant stiffness [N/m] (also used by the law); ``None`` = ``params.env_stiffness``.
    """
    k = _k_s_of(controller, k_s)
    e = controller.error_state(x, F_h, k)
    ed = _error_rate(controller, x, F_h, k)
    P = lyapunov_matrix(controller, k)
    return float(2.0 * np.asarray(e) @ P @ np.asarray(ed))


def thesis_lyapunov_rate(
    controller: BilateralController, x: Sequence[float], F_h: float, k_s: float | None = None
) -> float:
    """The derivative the thesis PRINTS: (5.27), (5.85) or (5.135), at plant state ``x``.

    (5.27): ``-k_p d e2² - c_d w/(k_sp sqrt(ρ)) e4² - k_h K_ps/(2τ m_m) e5² - K_ps/(2τ) e6²``.
    (5.85) = (5.135): ``-d/C e2² - A c_d w/(k_sp C sqrt(ρ) D) e4² - k_d K_p1 A²/(C K_p3 D) e6²``.
    Compare with :func:`lyapunov_rate` to see whether the printed derivative is right.
    """
    p = controller.params
    k = _k_s_of(controller, k_s)
    e = controller.error_state(x, F_h, k)
    if isinstance(controller, ForceModeController):
        g = controller.gains
        tau = p.valve_time_constant
        return (
            -g.k_p * p.viscous_damping * e[1] ** 2
            - p.orifice_gain / p.spool_gain * e[3] ** 2
            - p.arm_stiffness * g.K_ps / (2.0 * tau * p.master_mass) * e[4] ** 2
            - g.K_ps / (2.0 * tau) * e[5] ** 2
        )
    g = controller.gains
    a, c = p.piston_area, p.compliance
    d = _den(g.K_p1, g.K_p2, p)
    return (
        -p.viscous_damping / c * e[1] ** 2
        - a * p.orifice_gain / (p.spool_gain * c * d) * e[3] ** 2
        - p.master_damping * g.K_p1 * a * a / (c * g.K_p3 * d) * e[5] ** 2
    )


@dataclass(frozen=True)
class Definiteness:
    """Whether a quadratic Lyapunov function ``eᵀ P e`` is positive definite.

    Attributes:
        positive_definite: Sylvester's criterion, evaluated EXACTLY (rational arithmetic on the
            float entries of P): every pivot of the LDLᵀ elimination of P is > 0.
        pivots: Those pivots (ratios of successive leading principal minors of ``S P S``).
        min_eigenvalue: Smallest eigenvalue of ``S P S`` (S = diag(scales)), for information.
        eigenvalues: All eigenvalues of ``S P S``, ascending.
        witness: Error state ``e`` (SI) along the eigenvector of the smallest eigenvalue of
            ``S P S``; ``V(witness) = min_eigenvalue`` (≤ 0 when V is not definite).
        scales: Diagonal scaling used [m, m/s, Pa, m, m, m/s].
    """

    positive_definite: bool
    pivots: tuple[float, ...]
    min_eigenvalue: float
    eigenvalues: tuple[float, ...]
    witness: tuple[float, ...]
    scales: tuple[float, ...]


def _exact_pivots(M: np.ndarray) -> list[Fraction]:
    """Pivots of Gaussian elimination without pivoting, in exact rational arithmetic."""
    n = M.shape[0]
    a = [[Fraction(float(M[i, j])) for j in range(n)] for i in range(n)]
    pivots: list[Fraction] = []
    for k in range(n):
        piv = a[k][k]
        pivots.append(piv)
        if piv == 0:
            break
        for i in range(k + 1, n):
            f = a[i][k] / piv
            if f:
                for j in range(k, n):
                    a[i][j] -= f * a[k][j]
    return pivots


def definiteness(P: np.ndarray, scales: Sequence[float] = DEFAULT_ERROR_SCALES) -> Definiteness:
    """Check positive definiteness of ``V = eᵀ P e``.

    Exact Sylvester test on ``S P S`` (``S = diag(scales)`` balances Pa against m; by
    Sylvester's law of inertia the answer does not depend on S), plus its eigenvalues.

    Args:
        P: Symmetric 6×6 matrix.
        scales: Typical magnitudes of the error states.
    """
    s = np.asarray(scales, dtype=float)
    M = (P * s[:, None]) * s[None, :]
    M = 0.5 * (M + M.T)
    pivots = _exact_pivots(M)
    lam, vec = np.linalg.eigh(M)
    witness = vec[:, 0] * s
    return Definiteness(
        positive_definite=len(pivots) == M.shape[0] and all(p > 0 for p in pivots),
        pivots=tuple(float(p) for p in pivots),
        min_eigenvalue=float(lam[0]),
        eigenvalues=tuple(float(v) for v in lam),
        witness=tuple(float(v) for v in witness),
        scales=tuple(float(v) for v in s),
    )


def lyapunov_definiteness(
    controller: BilateralController, k_s: float | None = None
) -> Definiteness:
    """Is the controller's thesis Lyapunov function positive definite? (honest check).

    Args:
        controller: The controller (its gains and params are used).
        k_s: Plant stiffness [N/m]; ``None`` uses ``params.env_stiffness`` (0 for "free").
    """
    return definiteness(lyapunov_matrix(controller, _k_s_of(controller, k_s)))


@dataclass(frozen=True)
class LyapunovIncrease:
    """Largest step increase of a sampled V(t).

    Attributes:
        max_increase: ``max_k (V[k+1] - V[k])`` (negative if V strictly decreases).
        relative: ``max_increase / max_k |V[k]|`` (0 if V is identically zero).
        index: The k at which the largest increase starts.
    """

    max_increase: float
    relative: float
    index: int


def largest_increase(values: Sequence[float]) -> LyapunovIncrease:
    """Largest increase ``max_k V[k+1] - V[k]`` along a run, absolute and relative.

    Args:
        values: V sampled along a trajectory (at least 2 samples).

    Raises:
        InvalidParameter: Fewer than 2 samples, or non-finite samples.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size < 2:
        raise InvalidParameter("largest_increase needs a 1-D sequence of at least 2 samples")
    if not np.all(np.isfinite(v)):
        raise InvalidParameter("largest_increase: V contains non-finite samples")
    dv = np.diff(v)
    k = int(np.argmax(dv))
    peak = float(np.max(np.abs(v)))
    inc = float(dv[k])
    return LyapunovIncrease(max_increase=inc, relative=inc / peak if peak > 0 else 0.0, index=k)
