"""Nonlinear PI (NPI) joint controller: gains scheduled on the error (Section 4.1, ref. [70]).

Section 4.1 asks of each joint controller of the hydraulic arm: excellent tracking and
regulation, a quick response to set-point changes in spite of stiction and the valve's flow
dead-band, quick reversals without overshoot, and all of this for large and small moves; the NPI
of [70] improved tracking over a fixed-gain PI without losing regulation accuracy. The thesis
does not give the NPI's equations, so this module chooses a form (in the spirit of Seraji's
nonlinear PID, gains bounded and smooth in the error) and states it here.

With e = θ_d − θ [rad], the control period dt [s] and the valve voltage u [V]::

    w(e; e0)  = exp(−(e/e0)²)                                  ∈ (0, 1], 1 at e = 0
    K_p(e)    = K_pL + (K_pS − K_pL)·tanh(e/e_p)/(e/e_p)       [V/rad], K_pS at e = 0
    K_i(e)    = K_iL + (K_iS − K_iL)·w(e; e_i),  K_iS ≥ K_iL   [V/(rad·s)]
    u_db(e)   = U_db·sign(e)·σ((|e| − e_th)/e_th)              [V], σ(x) = x²(3 − 2x) on [0, 1]
    v         = K_p(e)·e + u_db(e) + I
    u         = sat(v, ±U_max)
    I         ← I + K_i(e)·e·dt     with the anti-windup of :mod:`hapto_sim.control.pi`
    I         ← I·exp(−dt/τ_r)      while e·I < 0 (reversal)

* **Gain schedule.** Both gains move smoothly and monotonically in |e| between their value at
  e = 0 ("S", small errors) and their limit for |e| ≫ e0 ("L", large errors); they are bounded by
  the two. The integral gain is high near the set point, where it must break stiction and cross
  the dead-band within a few tens of ms, and low for large errors, so that a big move does not
  charge the integrator (no windup, no overshoot). The P action is
  K_p(e)·e = K_pL·e + (K_pS − K_pL)·e_p·tanh(e/e_p): its *slope* is scheduled, from K_pS at the
  set point to K_pL far from it, so it is monotone in e for any positive K_pS, K_pL. For a
  valve-driven joint (a velocity-limited integrator) K_pS > K_pL: the loop is stiffest near the
  set point (small moves, dead-band, stiction), where K_pS is bounded by the loop's stability
  margin, and gentler on large errors, so that the deceleration from full valve speed starts
  earlier. K_pS ≤ K_pL (a gain rising with |e|) is allowed too. On the test joint
  (benchmarks/npi_vs_pi.py, 900 → 550 V/rad) a fixed 900 V/rad limit-cycles at the raised pose
  and a fixed 550 V/rad tracks worse; the reversal bleed and the dead-band compensation are
  the other large contributions (the benchmark's ablation keys).
* **Dead-band compensation** (optional, U_db > 0): a valve with spool overlap x_o passes no flow
  below |u| = x_o/k_sp; adding U_db ≈ x_o/k_sp in the direction of the error, faded in smoothly
  (C¹) between |e| = e_th and 2·e_th, removes that dead zone for real errors and leaves the
  integrator alone to settle the last e_th, so the compensation cannot chatter about the set
  point.
* **Reversals.** While the integrator opposes the error (e·I < 0: the set point has reversed, or
  the joint has crossed it) it is bled with time constant τ_r as well as integrated. The stale
  integral from the previous direction then neither delays the reversal nor pushes the joint
  past the set point. A τ_r of a few control periods makes this a soft integrator reset on a
  sign change of the error (cf. the Clegg integrator).
* **Anti-windup** against the ±10 V saturation: conditional integration and back-calculation
  (:func:`~hapto_sim.control.pi.antiwindup_update`), exactly as in the PI baseline.

Cost: about 1 µs per joint per call (one ``math.tanh``, one ``math.exp``, no numpy), so six
joints at 1 kHz take under 1 % of a core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hapto_sim.control.pi import (
    IntegratorState,
    ValveCommand,
    antiwindup_update,
    check_deadband,
    check_finite,
    check_period,
    check_positive,
    deadband_compensation,
)
from hapto_sim.exceptions import InvalidParameter


def error_weight(e: float, width: float) -> float:
    """w(e; e0) = exp(−(e/e0)²) [-]: 1 at e = 0, → 0 for |e| ≫ e0 (``width`` = e0 [rad])."""
    x = e / width
    return math.exp(-x * x)


def tanh_ratio(x: float) -> float:
    """tanh(x)/x [-], 1 at x = 0, even, decreasing in |x| towards 0."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 3.0
    return math.tanh(x) / x


@dataclass(frozen=True)
class NPIGains:
    """Gains of the NPI joint controller (the form in the module docstring)."""

    kp_small: float
    """K_pS, proportional gain at e = 0 [V/rad]."""
    kp_large: float
    """K_pL, proportional gain for |e| ≫ kp_width [V/rad]."""
    kp_width: float
    """e_p, error scale of the proportional schedule [rad]."""
    ki_small: float
    """K_iS, integral gain at e = 0 [V/(rad·s)]."""
    ki_large: float
    """K_iL, integral gain for |e| ≫ ki_width [V/(rad·s)]; ≤ ki_small."""
    ki_width: float
    """e_i, error scale of the integral schedule [rad]."""
    deadband_voltage: float = 0.0
    """U_db, valve dead-band compensation [V] (overlap / spool gain); 0 = off."""
    deadband_threshold: float = 1e-3
    """e_th [rad]: no compensation below |e| = e_th, all of it above 2·e_th."""
    reversal_time: float | None = 0.05
    """τ_r [s], bleed time constant of an integrator that opposes the error; None = off."""
    tracking_time: float = 0.05
    """T_t, back-calculation time constant [s]."""
    max_voltage: float = 10.0
    """U_max, the valve input saturation [V] (the MJCF ctrlrange)."""

    def __post_init__(self) -> None:
        check_finite(self)
        check_positive(
            self, "kp_small", "kp_large", "kp_width", "ki_width", "tracking_time", "max_voltage"
        )
        check_positive(self, "ki_small", "ki_large", allow_zero=True)
        check_deadband(self)
        if self.ki_small < self.ki_large:
            raise InvalidParameter(
                f"NPIGains.ki_small ({self.ki_small}) must be >= ki_large ({self.ki_large}): "
                "the integral gain is the high one near the set point"
            )
        if self.reversal_time is not None:
            check_positive(self, "reversal_time")

    def kp(self, e: float) -> float:
        """K_p(e) [V/rad]."""
        return self.kp_large + (self.kp_small - self.kp_large) * tanh_ratio(e / self.kp_width)

    def proportional(self, e: float) -> float:
        """The P action K_p(e)·e [V]."""
        return self.kp_large * e + (self.kp_small - self.kp_large) * self.kp_width * math.tanh(
            e / self.kp_width
        )

    def ki(self, e: float) -> float:
        """K_i(e) [V/(rad·s)]."""
        return self.ki_large + (self.ki_small - self.ki_large) * error_weight(e, self.ki_width)

    def deadband_compensation(self, e: float) -> float:
        """u_db(e) [V]: ±U_db faded in between |e| = e_th and 2·e_th."""
        return deadband_compensation(e, self.deadband_voltage, self.deadband_threshold)


class NPIController(IntegratorState):
    """Nonlinear PI position controller for one joint (the law in the module docstring).

    Args:
        gains: The gains.
        dt: Control period [s] (1e-3 for the 1 kHz loop).

    Raises:
        InvalidParameter: ``dt`` is not a positive finite number.
    """

    def __init__(self, gains: NPIGains, dt: float) -> None:
        if not isinstance(gains, NPIGains):
            raise InvalidParameter(f"NPIController needs NPIGains, got {type(gains).__name__}")
        self.gains = gains
        self.dt = check_period(dt)
        g = gains
        # Hot-loop constants.
        self._kpl, self._inv_ep = g.kp_large, 1.0 / g.kp_width
        self._dkp_ep = (g.kp_small - g.kp_large) * g.kp_width
        self._kil_dt = g.ki_large * self.dt
        self._dki_dt = (g.ki_small - g.ki_large) * self.dt
        self._inv_ei = 1.0 / g.ki_width
        self._udb, self._th = g.deadband_voltage, g.deadband_threshold
        self._bleed = 1.0 if g.reversal_time is None else math.exp(-self.dt / g.reversal_time)
        self._bc = min(1.0, self.dt / g.tracking_time)
        self._umax = g.max_voltage
        self._integral = 0.0
        self.scale = 1.0
        """Factor on every proportional and integral gain (a gain schedule's, :meth:`set_scale`)."""

    def set_scale(self, scale: float) -> None:
        """Multiply K_pS, K_pL, K_iS and K_iL by ``scale`` > 0 from the next call (a gain
        schedule). The integrator keeps its state [V], so the output does not jump; the
        dead-band compensation and the error scales stay."""
        if not scale > 0.0 or not math.isfinite(scale):
            raise InvalidParameter(f"NPI gain scale must be a finite number > 0, got {scale!r}")
        g, dt = self.gains, self.dt
        self.scale = s = float(scale)
        self._kpl = s * g.kp_large
        self._dkp_ep = s * (g.kp_small - g.kp_large) * g.kp_width
        self._kil_dt = s * g.ki_large * dt
        self._dki_dt = s * (g.ki_small - g.ki_large) * dt

    def constants(self) -> tuple[float, ...]:
        """The hot-loop constants of :meth:`update`, in the order of the compiled loop's NPI
        block (hapto_sim/teleop/_fast_step.c): K_pL, 1/e_p, (K_pS − K_pL)·e_p, K_iL·dt,
        (K_iS − K_iL)·dt, 1/e_i, U_db, e_th, the reversal bleed factor, dt/T_t, U_max."""
        return (
            self._kpl,
            self._inv_ep,
            self._dkp_ep,
            self._kil_dt,
            self._dki_dt,
            self._inv_ei,
            self._udb,
            self._th,
            self._bleed,
            self._bc,
            self._umax,
        )

    def update(self, setpoint: float, measured: float) -> ValveCommand:
        """One control period.

        Args:
            setpoint: Desired joint angle θ_d [rad].
            measured: Measured joint angle θ [rad].

        Returns:
            The valve voltage [V] and whether it saturated.
        """
        e = setpoint - measured
        v = self._kpl * e + self._dkp_ep * math.tanh(e * self._inv_ep)
        if self._udb:
            s = (abs(e) - self._th) / self._th
            if s > 0.0:
                s = 1.0 if s >= 1.0 else s * s * (3.0 - 2.0 * s)
                v += self._udb * s if e > 0.0 else -self._udb * s
        integral = self._integral
        if integral * e < 0.0:
            integral *= self._bleed
        v += integral
        umax = self._umax
        u = umax if v > umax else (-umax if v < -umax else v)
        x = e * self._inv_ei
        increment = (self._kil_dt + self._dki_dt * math.exp(-x * x)) * e
        self._integral = antiwindup_update(integral, increment, v, u, self._bc, umax)
        return ValveCommand(u, u != v)
