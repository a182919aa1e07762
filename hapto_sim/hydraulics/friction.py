"""Piston friction: Tustin's law (3.9) and the stick–slip model that realises it in simulation.

(3.9) gives the friction while sliding, F_fr = [F_C + (F_S − F_C)·exp(−(ẋ/ẋ_sv)²)]·sgn(ẋ), and
at rest any force up to the breakaway force F_S. A simulation cannot switch on ẋ = 0 exactly, so
the actuators carry an elasto-plastic bristle state z (after Dupont et al., 2002) [m] or [rad]:

* stick: ż = ẋ and F_fr = σ0·z + σ1·ẋ, a stiff spring–damper anchored where the piston stopped.
  Under a steady net force below F_S the piston settles at z = F/σ0 and stays there: there is
  no creep, unlike a velocity-level (soft) friction constraint;
* slip: |z| is held at g(ẋ)/σ0, where g is the Stribeck curve of (3.9), so F_fr = g(ẋ)·sgn(ẋ),
  exactly (3.9), and the piston breaks away when the net force reaches σ0·z_max = F_S.

σ0 and σ1 are chosen from the actuator's effective mass m (see :meth:`FrictionParams.resolved`):
the stick resonance sqrt(σ0/m) sits at :data:`STICK_OMEGA_DT`/dt with damping ratio
:data:`STICK_DAMPING_RATIO`, which the explicit step of :mod:`hapto_sim.hydraulics.step`
integrates stably. The pre-sliding displacement at breakaway is F_S/σ0 (0.5 mm on the rig).
"""

from __future__ import annotations

import math

from hapto_sim.hydraulics.params import STICK_DAMPING_RATIO, STICK_OMEGA_DT, FrictionParams

__all__ = [
    "STICK_DAMPING_RATIO",
    "STICK_OMEGA_DT",
    "bristle_rate",
    "bristle_step",
    "sliding_friction",
    "stribeck_curve",
    "tustin_friction",
]


def stribeck_curve(velocity: float, friction: FrictionParams) -> float:
    """g(ẋ) = F_C + (F_S − F_C)·exp(−(ẋ/ẋ_sv)²) [N], the magnitude of (3.9); F_S at rest."""
    r = velocity / friction.stribeck_velocity
    return friction.coulomb + (friction.static - friction.coulomb) * math.exp(-r * r)


def sliding_friction(velocity: float, friction: FrictionParams) -> float:
    """Tustin friction while sliding (3.9) [N]:
    F_fr = [F_C + (F_S − F_C)·exp(−(ẋ/ẋ_sv)²)]·sgn(ẋ); zero at ẋ = 0."""
    if velocity == 0.0:
        return 0.0
    return math.copysign(stribeck_curve(velocity, friction), velocity)


def tustin_friction(
    velocity: float, net_force: float, friction: FrictionParams, rest_velocity: float = 1e-6
) -> float:
    """Friction force F_fr of (3.7) [N], resisting motion, with stiction at rest.

    Args:
        velocity: Piston velocity ẋ_s [m/s].
        net_force: Net force on the piston other than friction, A·P_L − d·ẋ_s − F_l [N].
        friction: F_C, F_S and ẋ_sv.
        rest_velocity: |ẋ_s| below which the piston counts as at rest [m/s].

    At rest the friction opposes the net force and takes any value in [−F_S, F_S] (it equals the
    net force until that reaches the breakaway force F_S); sliding, it follows (3.9).
    """
    if abs(velocity) < rest_velocity:
        return max(-friction.static, min(friction.static, net_force))
    return sliding_friction(velocity, friction)


def bristle_step(
    z: float, velocity: float, dt: float, friction: FrictionParams, scale: float = 1.0
) -> tuple[float, float]:
    """One step of the stick–slip bristle with ẋ held; returns (z' [m], F_fr' [N]).

    z' = clamp(z + dt·ẋ, ±s·g(ẋ)/σ0); F_fr' = σ0·z' + σ1·ẋ while sticking (z' not clamped),
    σ0·z' while slipping. ``scale`` s multiplies F_C and F_S (an estimator's adapted friction
    level, :class:`~hapto_sim.control.tool_force.ToolForceEstimator`). Frictionless
    parameters (F_S = 0) give (0, 0).
    """
    if friction.static == 0.0:
        return 0.0, 0.0
    k = friction.stick_stiffness
    z_max = scale * stribeck_curve(velocity, friction) / k  # type: ignore[operator]
    z_new = z + dt * velocity
    if z_new > z_max:
        return z_max, k * z_max  # type: ignore[operator]
    if z_new < -z_max:
        return -z_max, -k * z_max  # type: ignore[operator]
    return z_new, k * z_new + friction.stick_damping * velocity  # type: ignore[operator]


def bristle_rate(z: float, velocity: float, friction: FrictionParams) -> float:
    """ż of the bristle as a differential equation (for RK4) [m/s].

    ẋ in stick; at or beyond |z| = z_max = g(ẋ)/σ0, moving outward, it relaxes to z_max at the
    rate r = |ẋ|/z_max, capped at σ0/σ1 (about the stick resonance) so that RK4 stays stable at
    high sliding speeds: ż = −sgn(z)·r·(|z| − z_max).
    """
    if friction.static == 0.0:
        return 0.0
    k = friction.stick_stiffness
    z_max = stribeck_curve(velocity, friction) / k  # type: ignore[operator]
    if abs(z) < z_max or z * velocity <= 0.0:
        return velocity
    rate = abs(velocity) / z_max if z_max > 0.0 else math.inf  # C: x/0.0 = inf
    cap = k / friction.stick_damping if friction.stick_damping else rate  # type: ignore[operator]
    if rate > cap:
        rate = cap
    return -math.copysign(rate * (abs(z) - z_max), z)
