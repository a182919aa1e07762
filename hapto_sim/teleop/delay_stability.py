"""Linearised stability of a Chapter 5 controller split across a delayed link (Padé delays).

The master and slave halves of :mod:`hapto_sim.teleop.bilateral_link` with a one-way delay T
each way and no passivity method:

    u(t)   = u_law(x_s, P_L, x_sp (t); x_m(t − T), F_h)                      (5.1)/(5.42)/(5.100)
    F_s(t) = F_slave(x_s, ẋ_s, ẍ_s, P_L (t); x_c = x_m(t − T))
    F_m(t) = F_s(t − T) + F_local(ẋ_m(t), F_h)                              (5.2)/(5.43)/(5.101)

Linearised at the controller's equilibrium (compact plant (3.13), F_fr = 0, constant F_h, one
side of the switching surface x_sp = 0 at a time, as :func:`~hapto_sim.control.linear_stability`),
with each delay e^(−sT) replaced by its (n, n) Padé approximant, this is a linear system whose
eigenvalues say whether the loop is locally stable for that T. :func:`critical_round_trip`
finds the smallest round trip 2T at which it stops being so. Sampling (the 1 kHz period) and
sample-and-hold are not modelled: the estimate is that of a continuous-time loop.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import tf2ss

from hapto_sim.control import BilateralController, RigMeasurement
from hapto_sim.control.bilateral import FreeMotionController, equilibrium_vector
from hapto_sim.control.stability import STATE_SCALES
from hapto_sim.rig.compact_model import compact_dynamics, piston_acceleration


def pade_delay(delay: float, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State space (A, B, C, D) of the (n, n) Padé approximant of e^(−s·delay).

    ``e^(−sT) ≈ Σ (−1)^k c_k (sT)^k / Σ c_k (sT)^k`` with
    ``c_k = (2n − k)!·n! / ((2n)!·k!·(n − k)!)``.
    """
    n = order
    c = [
        math.factorial(2 * n - k)
        * math.factorial(n)
        / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
        for k in range(n + 1)
    ]
    num = [((-1) ** k) * c[k] * delay**k for k in range(n, -1, -1)]
    den = [c[k] * delay**k for k in range(n, -1, -1)]
    a, b, cc, d = tf2ss(num, den)
    return a, b, cc, d


def _grad(f, x0: np.ndarray, scales: np.ndarray, rel: float = 1e-6) -> np.ndarray:
    g = np.zeros(len(x0))
    for j in range(len(x0)):
        h = rel * scales[j]
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        g[j] = (f(xp) - f(xm)) / (2 * h)
    return g


def delayed_eigenvalues(
    controller: BilateralController,
    round_trip: float,
    F_h: float,
    k_s: float | None = None,
    *,
    order: int = 6,
    side: float = 1.0,
) -> np.ndarray:
    """Eigenvalues [1/s] of the linearised loop with a one-way delay ``round_trip``/2 each way.

    Args:
        controller: The controller.
        round_trip: 2T [s]; 0 gives the undelayed split (the thesis' loop).
        F_h: Constant operator force [N].
        k_s: Plant stiffness [N/m]; ``None``: 0 for ``free``, else ``params.env_stiffness``.
        order: Padé order n.
        side: sgn(x_sp) in every square root (+1 or −1).
    """
    p = controller.params
    if k_s is None:
        k_s = 0.0 if isinstance(controller, FreeMotionController) else p.env_stiffness
    x0 = np.array(equilibrium_vector(controller.equilibrium(F_h, k_s)))
    law = controller.law
    scales = np.array(STATE_SCALES)

    def meas(x: np.ndarray, xm: float, xm_dot: float, fh: float) -> RigMeasurement:
        xl = x.tolist()
        return RigMeasurement(
            0.0, xl[0], xl[1], piston_acceleration(xl, p, k_s), xl[2], xl[3], xm, xm_dot, fh,
            k_s * xl[0], k_s,
        )  # fmt: skip

    def u_of(x: np.ndarray, xm: float) -> float:
        return law(meas(x, xm, 0.0, F_h), side)[0]

    def fs_of(x: np.ndarray, xc: float) -> float:
        return law(meas(x, xc, 0.0, 0.0), side)[1]

    def floc_of(x: np.ndarray) -> float:
        m = RigMeasurement(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x[5], F_h, 0.0, k_s)
        return law(m, side)[1]

    slave_only = np.array([1, 1, 1, 1, 0, 0], dtype=float)
    xm0 = float(x0[4])
    k_u = _grad(lambda x: u_of(x * slave_only + x0 * (1 - slave_only), xm0), x0, scales)
    k_u_xm = _grad(lambda z: u_of(x0, float(z[0])), np.array([xm0]), scales[4:5])[0]
    k_s_vec = _grad(lambda x: fs_of(x * slave_only + x0 * (1 - slave_only), xm0), x0, scales)
    k_s_xc = _grad(lambda z: fs_of(x0, float(z[0])), np.array([xm0]), scales[4:5])[0]
    k_loc = _grad(floc_of, x0, scales)
    u0 = u_of(x0, xm0)
    f0 = fs_of(x0, xm0) + floc_of(x0)

    def plant(z: np.ndarray) -> np.ndarray:
        x, u, f = z[:6], z[6], z[7]
        return np.array(compact_dynamics(x.tolist(), u, f, F_h, p, k_s, side))

    z0 = np.concatenate([x0, [u0, f0]])
    zs = np.concatenate([scales, [1.0, 1.0]])
    jac = np.column_stack([_grad(lambda z, i=i: plant(z)[i], z0, zs) for i in range(6)]).T  # 6 × 8
    a, b_u, b_f = jac[:, :6], jac[:, 6], jac[:, 7]

    half = 0.5 * round_trip
    if half == 0.0:
        m = a + np.outer(b_u, k_u) + np.outer(b_u, k_u_xm * np.eye(6)[4])
        m += np.outer(b_f, k_loc + k_s_vec + k_s_xc * np.eye(6)[4])
        return np.linalg.eigvals(m * scales[None, :] / scales[:, None])
    ap, bp, cp, dp = pade_delay(half, order)
    n = ap.shape[0]
    bp, cp, dp = bp[:, 0], cp[0], float(dp[0, 0])
    e4 = np.eye(6)[4]
    size = 6 + 2 * n
    m = np.zeros((size, size))
    i1, i2 = slice(6, 6 + n), slice(6 + n, 6 + 2 * n)
    # z1 = cp·p1 + dp·x_m  (x_m delayed T);  F_s = k_s_vec·x + k_s_xc·z1;  y2 = cp·p2 + dp·F_s
    z1_x, z1_p1 = dp * e4, cp
    fs_x, fs_p1 = k_s_vec + k_s_xc * z1_x, k_s_xc * z1_p1
    y2_x, y2_p1, y2_p2 = dp * fs_x, dp * fs_p1, cp
    # u = k_u·x + k_u_xm·z1;  F_m = k_loc·x + y2
    u_x, u_p1 = k_u + k_u_xm * z1_x, k_u_xm * z1_p1
    f_x, f_p1, f_p2 = k_loc + y2_x, y2_p1, y2_p2
    m[:6, :6] = a + np.outer(b_u, u_x) + np.outer(b_f, f_x)
    m[:6, i1] = np.outer(b_u, u_p1) + np.outer(b_f, f_p1)
    m[:6, i2] = np.outer(b_f, f_p2)
    m[i1, :6] = np.outer(bp, e4)
    m[i1, i1] = ap
    m[i2, :6] = np.outer(bp, fs_x)
    m[i2, i1] = np.outer(bp, fs_p1)
    m[i2, i2] = ap
    s = np.concatenate([scales, np.full(n, scales[4]), np.ones(n)])
    return np.linalg.eigvals(m * s[None, :] / s[:, None])


def max_real_part(
    controller: BilateralController, round_trip: float, F_h: float, k_s: float | None = None,
    *, order: int = 6,
) -> float:  # fmt: skip
    """Largest real part [1/s] over both sides of the switching surface."""
    return max(
        float(
            np.max(delayed_eigenvalues(controller, round_trip, F_h, k_s, order=order, side=s).real)
        )
        for s in (1.0, -1.0)
    )


def critical_round_trip(
    controller: BilateralController,
    F_h: float = 0.4,
    k_s: float | None = None,
    *,
    order: int = 6,
    upper: float = 2.0,
    tol: float = 1e-4,
) -> float | None:
    """Smallest round trip [s] at which the linearised loop is unstable (bisection on a
    log-spaced scan up to ``upper``), or None if it is stable up to ``upper`` (or already
    unstable without delay, then 0)."""
    if max_real_part(controller, 0.0, F_h, k_s, order=order) >= 0.0:
        return 0.0
    grid = np.geomspace(1e-4, upper, 60)
    lo = 0.0
    for rt in grid:
        if max_real_part(controller, float(rt), F_h, k_s, order=order) >= 0.0:
            hi = float(rt)
            break
        lo = float(rt)
    else:
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if max_real_part(controller, mid, F_h, k_s, order=order) >= 0.0:
            hi = mid
        else:
            lo = mid
    return hi
