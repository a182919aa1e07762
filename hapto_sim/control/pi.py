"""Fixed-gain PI joint controller with anti-windup: the baseline for the NPI (Section 4.1).

The law, for one joint with error e = θ_d − θ [rad] and valve voltage u [V]::

    v = K_p·e + u_db(e) + I            (unsaturated output)
    u = sat(v, ±U_max)                 (the valve's input saturation, ±10 V)
    I ← I + K_i·e·dt                   unless u is saturated and e pushes v further out
    I ← I − sat(dt/T_t·(v − u))        back-calculation while saturated, shrinking |I| only
    |I| ≤ U_max

u_db(e) is the optional valve dead-band compensation (:func:`deadband_compensation`), the same
as the NPI's, so that the two differ in their gain schedules only.

The integrator state I [V] is the *integrated contribution* (∫K_i·e dt), so a gain that varies
with the error (the NPI, :mod:`hapto_sim.control.npi`) changes the integration rate and never
makes the output jump. :func:`antiwindup_update` holds the integrator rule above and is shared by
both controllers so that they differ in their gains only.

Anti-windup, in words: *conditional integration* stops the integrator from charging while the
output is saturated in the direction the error asks for, and *back-calculation* (time constant
T_t) bleeds a charged integrator down towards the value that just reaches the limit while the
output stays saturated. The back-calculation never drives the integrator through zero or
charges it in the opposite direction, so the integrator's magnitude never grows while the
output is saturated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple, Protocol

from hapto_sim.exceptions import InvalidParameter


class ValveCommand(NamedTuple):
    """One controller output."""

    voltage: float
    """Valve voltage u [V], within ±max_voltage."""
    saturated: bool
    """True if the unsaturated output exceeded ±max_voltage (and was clipped)."""


class JointController(Protocol):
    """What a per-joint position controller offers (PI and NPI alike)."""

    @property
    def integral(self) -> float:
        """Integrator state I [V]."""
        ...

    def reset(self, integral: float = 0.0) -> None:
        """Restart with the integrator at ``integral`` [V]."""
        ...

    def update(self, setpoint: float, measured: float) -> ValveCommand:
        """One control period: set point and measured joint angle [rad] → valve command."""
        ...


def check_finite(owner: object) -> None:
    """Raise :class:`InvalidParameter` if a numeric field of dataclass ``owner`` is not finite."""
    cls = type(owner).__name__
    for f in fields(owner):  # type: ignore[arg-type]
        value = getattr(owner, f.name)
        if value is None:
            continue
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise InvalidParameter(f"{cls}.{f.name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise InvalidParameter(f"{cls}.{f.name} must be finite, got {value!r}")


def check_positive(owner: object, *names: str, allow_zero: bool = False) -> None:
    """Raise :class:`InvalidParameter` unless every named field is > 0 (or ≥ 0)."""
    cls = type(owner).__name__
    for name in names:
        value = getattr(owner, name)
        if value < 0.0 or (value == 0.0 and not allow_zero):
            sign = ">= 0" if allow_zero else "> 0"
            raise InvalidParameter(f"{cls}.{name} must be {sign}, got {value!r}")


def check_period(dt: float) -> float:
    """The control period ``dt`` [s] as a float, or :class:`InvalidParameter`."""
    if not isinstance(dt, (int, float)) or isinstance(dt, bool) or not math.isfinite(dt):
        raise InvalidParameter(f"control period dt must be a finite number, got {dt!r}")
    if dt <= 0.0:
        raise InvalidParameter(f"control period dt must be > 0, got {dt!r}")
    return float(dt)


def smoothstep(x: float) -> float:
    """σ(x) = x²(3 − 2x) for x in [0, 1], 0 below and 1 above (C¹)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


def deadband_compensation(e: float, voltage: float, threshold: float) -> float:
    """u_db(e) = U_db·sign(e)·σ((|e| − e_th)/e_th) [V]: ``voltage`` = U_db [V] in the direction
    of the error e [rad], faded in (C¹) between |e| = e_th and 2·e_th (``threshold`` = e_th);
    0 for U_db = 0. A valve with spool overlap x_o passes no flow below |u| = x_o/k_sp; this
    removes that dead zone for real errors and leaves the last e_th to the integrator, so it
    cannot chatter about the set point."""
    if voltage == 0.0:
        return 0.0
    s = smoothstep((abs(e) - threshold) / threshold)
    return math.copysign(voltage * s, e) if s else 0.0


def check_deadband(owner: object) -> None:
    """Raise :class:`InvalidParameter` unless ``owner.deadband_voltage`` is in [0, max_voltage)
    and ``owner.deadband_threshold`` > 0."""
    cls = type(owner).__name__
    check_positive(owner, "deadband_threshold")
    check_positive(owner, "deadband_voltage", allow_zero=True)
    u, umax = owner.deadband_voltage, owner.max_voltage  # type: ignore[attr-defined]
    if u >= umax:
        raise InvalidParameter(f"{cls}.deadband_voltage ({u}) must be below max_voltage ({umax})")


def antiwindup_update(
    integral: float,
    increment: float,
    unsaturated: float,
    voltage: float,
    backcalc_rate: float,
    max_voltage: float,
) -> float:
    """The next integrator state [V] under conditional integration and back-calculation.

    Args:
        integral: Integrator state I [V] that produced ``unsaturated``.
        increment: This period's integration K_i(e)·e·dt [V].
        unsaturated: Controller output before the saturation, v [V].
        voltage: Output after the saturation, u = sat(v) [V].
        backcalc_rate: dt/T_t [-], the back-calculation gain per period (0 disables it).
        max_voltage: U_max [V]; the integrator is also kept within ±U_max.
    """
    if voltage != unsaturated:
        excess = unsaturated - voltage  # signed amount beyond the limit
        if increment * excess <= 0.0:  # integration pulls the output back in: allowed
            integral += increment
        if integral * excess > 0.0:  # charged in the saturating direction: bleed it
            bleed = backcalc_rate * excess
            integral = integral - bleed if abs(bleed) < abs(integral) else 0.0
    else:
        integral += increment
    if integral > max_voltage:
        return max_voltage
    if integral < -max_voltage:
        return -max_voltage
    return integral


class IntegratorState:
    """The integrator shared by :class:`PIController` and the NPI controller."""

    _integral: float
    _umax: float

    @property
    def integral(self) -> float:
        """Integrator state I [V]."""
        return self._integral

    def reset(self, integral: float = 0.0) -> None:
        """Restart with the integrator at ``integral`` [V] (clipped to ±max_voltage)."""
        self._integral = max(-self._umax, min(self._umax, float(integral)))


@dataclass(frozen=True)
class PIGains:
    """Gains of the fixed-gain PI joint controller."""

    kp: float
    """K_p, proportional gain [V/rad]."""
    ki: float
    """K_i, integral gain [V/(rad·s)]; 0 gives a P controller."""
    tracking_time: float = 0.05
    """T_t, back-calculation time constant [s]."""
    max_voltage: float = 10.0
    """U_max, the valve input saturation [V] (the MJCF ctrlrange)."""
    deadband_voltage: float = 0.0
    """U_db, valve dead-band compensation [V] (:func:`deadband_compensation`); 0 = off."""
    deadband_threshold: float = 1e-3
    """e_th [rad]: no compensation below |e| = e_th, all of it above 2·e_th."""

    def __post_init__(self) -> None:
        check_finite(self)
        check_positive(self, "kp", "tracking_time", "max_voltage")
        check_positive(self, "ki", allow_zero=True)
        check_deadband(self)


class PIController(IntegratorState):
    """Fixed-gain PI position controller for one joint, with anti-windup.

    Args:
        gains: The gains.
        dt: Control period [s] (1e-3 for the 1 kHz loop).

    Raises:
        InvalidParameter: ``dt`` is not a positive finite number.
    """

    def __init__(self, gains: PIGains, dt: float) -> None:
        if not isinstance(gains, PIGains):
            raise InvalidParameter(f"PIController needs PIGains, got {type(gains).__name__}")
        self.gains = gains
        self.dt = check_period(dt)
        self._kp = gains.kp
        self._ki_dt = gains.ki * self.dt
        self._bc = min(1.0, self.dt / gains.tracking_time)
        self._umax = gains.max_voltage
        self._udb, self._th = gains.deadband_voltage, gains.deadband_threshold
        self._integral = 0.0

    def update(self, setpoint: float, measured: float) -> ValveCommand:
        """One control period.

        Args:
            setpoint: Desired joint angle θ_d [rad].
            measured: Measured joint angle θ [rad].

        Returns:
            The valve voltage [V] and whether it saturated.
        """
        e = setpoint - measured
        v = self._kp * e + self._integral
        if self._udb:
            v += deadband_compensation(e, self._udb, self._th)
        umax = self._umax
        u = umax if v > umax else (-umax if v < -umax else v)
        self._integral = antiwindup_update(self._integral, self._ki_dt * e, v, u, self._bc, umax)
        return ValveCommand(u, u != v)
