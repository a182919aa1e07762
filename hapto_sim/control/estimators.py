"""Measurement options of Section 5.2.3.2 (what the real rig could not measure directly).

- :class:`OperatorForceEstimator`: the rig had no force sensor on the operator side, so F_h was
  "approximated ... by its steady-state value, using (5.13), i.e. F_h = α k_h K_ps x_m".
- :class:`RegressionDifferentiator`: ẋ_s and ẍ_s "computed from x_s using a 20-point
  regression" — here a least-squares quadratic fit over the last 20 samples at the control
  period, differentiated at the newest sample (causal, as a real-time loop needs).
- :class:`StiffnessEstimator`: k_s "obtained by continuously dividing the interaction force
  measured by the force sensor ... by its displacement", with the division guarded near
  x_s = 0 (the last estimate is held).

All per-sample work is plain Python floats (no numpy), for a 1 kHz loop.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hapto_sim.control.bilateral_gains import ForceModeGains
from hapto_sim.control.rig_params import RigParams
from hapto_sim.exceptions import InvalidParameter


@dataclass(frozen=True)
class OperatorForceEstimator:
    """Steady-state operator-force estimate ``F̂_h = gain · x_m``.

    For the force mode the thesis uses (5.13): ``gain = α k_h K_ps`` (from ``x_s = F_h/(α k_h)``
    and ``K_ps x_m = x_s`` at equilibrium); build it with :meth:`for_force_mode`. Note that
    feeding an estimate instead of the true F_h changes the closed loop (5.5): the analysis of
    Section 5.2.2 assumes the true F_h in (5.1) and (5.2).

    Attributes:
        gain: ``F̂_h / x_m`` [N/m].
    """

    gain: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain > 0.0):
            raise InvalidParameter(f"OperatorForceEstimator.gain must be > 0, got {self.gain!r}")

    @classmethod
    def for_force_mode(cls, gains: ForceModeGains, params: RigParams) -> OperatorForceEstimator:
        """The thesis' estimate (5.13): ``F̂_h = α k_h K_ps x_m``."""
        return cls(gains.alpha * params.arm_stiffness * gains.K_ps)

    def __call__(self, x_m: float) -> float:
        """Estimated operator force [N] for master position ``x_m`` [m]."""
        return self.gain * x_m


def _derivative_weights(n: int, dt: float) -> tuple[list[float], list[float], list[float]]:
    """Weights w0, w1, w2 with x̂(0)=Σw0·x, ẋ(0)=Σw1·x, ẍ(0)=Σw2·x for a LS quadratic.

    Samples are at t_k = (k - n + 1)·dt, k = 0..n-1 (oldest first, newest at t = 0). With fewer
    than 3 samples the fit degrades to a line (2 samples) or a constant (1 sample).
    """
    t = (np.arange(n) - (n - 1)) * dt
    deg = min(2, n - 1)
    V = np.vander(t, deg + 1, increasing=True)  # columns 1, t, t²
    pinv = np.linalg.pinv(V)  # (deg+1) × n, rows: c0, c1, c2
    w0 = [float(v) for v in pinv[0]]
    w1 = [float(v) for v in pinv[1]] if deg >= 1 else [0.0] * n
    w2 = [float(2.0 * v) for v in pinv[2]] if deg >= 2 else [0.0] * n
    return w0, w1, w2


class RegressionDifferentiator:
    """Velocity and acceleration from positions by an N-point least-squares quadratic fit.

    Section 5.2.3.2 (20-point regression, [94]). Each :meth:`update` appends one sample taken at
    the fixed period ``dt`` and fits ``x(t) ≈ c0 + c1 t + c2 t²`` to the last ``n`` samples
    (t = 0 at the newest); it returns ``(c1, 2 c2)`` = (ẋ, ẍ) at the newest sample. The fit is
    exact for quadratics; for smooth signals the error is O(dt²·n²·x⃛) in ẋ and the estimate
    lags by roughly a fraction of the window. The weights are precomputed, so an update costs
    2n multiply-adds.

    Args:
        n: Window length (the thesis uses 20). Must be ≥ 3.
        dt: Sample period [s] (the control period).
    """

    def __init__(self, n: int = 20, dt: float = 1e-3) -> None:
        if not isinstance(n, int) or isinstance(n, bool) or n < 3:
            raise InvalidParameter(f"RegressionDifferentiator.n must be an int >= 3, got {n!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise InvalidParameter(f"RegressionDifferentiator.dt must be > 0, got {dt!r}")
        self.n = n
        self.dt = float(dt)
        self._weights = {m: _derivative_weights(m, self.dt) for m in range(1, n + 1)}
        self._buf: deque[float] = deque(maxlen=n)

    def reset(self) -> None:
        """Forget all samples."""
        self._buf.clear()

    @property
    def count(self) -> int:
        """Number of samples currently in the window."""
        return len(self._buf)

    def update(self, x: float) -> tuple[float, float]:
        """Add the newest position sample ``x`` [m]; return ``(ẋ [m/s], ẍ [m/s²])``.

        Until ``n`` samples are in, the fit uses those available (line for 2, zero for 1).
        """
        buf = self._buf
        buf.append(float(x))
        _, w1, w2 = self._weights[len(buf)]
        v = 0.0
        a = 0.0
        for xi, a1, a2 in zip(buf, w1, w2, strict=True):
            v += a1 * xi
            a += a2 * xi
        return v, a

    def smoothed(self) -> float:
        """Fitted position at the newest sample [m] (NaN before the first sample)."""
        if not self._buf:
            return math.nan
        w0 = self._weights[len(self._buf)][0]
        return sum(a0 * xi for xi, a0 in zip(self._buf, w0, strict=True))


class StiffnessEstimator:
    """Online environment stiffness ``k̂_s = F_l / (x_s - x_contact)`` (Section 5.2.3.2).

    The quotient is only formed when the compression exceeds ``min_compression``; below it (and
    whenever the quotient is not positive and finite) the previous estimate is held, starting
    from ``initial``.

    Args:
        initial: Estimate before contact is established [N/m] (e.g. the nominal 125 kN/m).
        min_compression: Smallest spring compression used for the division [m].
        contact_position: x_s at which the spring starts to be compressed [m].
    """

    def __init__(
        self,
        initial: float = 125e3,
        min_compression: float = 0.5e-3,
        contact_position: float = 0.0,
    ) -> None:
        if not (math.isfinite(initial) and initial >= 0.0):
            raise InvalidParameter(f"StiffnessEstimator.initial must be >= 0, got {initial!r}")
        if not (math.isfinite(min_compression) and min_compression > 0.0):
            raise InvalidParameter(
                f"StiffnessEstimator.min_compression must be > 0, got {min_compression!r}"
            )
        if not math.isfinite(contact_position):
            raise InvalidParameter("StiffnessEstimator.contact_position must be finite")
        self.min_compression = float(min_compression)
        self.contact_position = float(contact_position)
        self._initial = float(initial)
        self.value = float(initial)
        """Current estimate [N/m]."""

    def reset(self) -> None:
        """Return to the initial estimate."""
        self.value = self._initial

    def update(self, F_l: float, x_s: float) -> float:
        """Update with force ``F_l`` [N] and position ``x_s`` [m]; return the estimate [N/m]."""
        dx = x_s - self.contact_position
        if abs(dx) >= self.min_compression:
            k = F_l / dx
            if k > 0.0 and math.isfinite(k):
                self.value = k
        return self.value
