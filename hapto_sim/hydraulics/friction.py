"""Tustin friction (3.9) with stiction at rest.

In MuJoCo the stiction is carried by a friction-loss constraint of F_S on the actuator's joint or
tendon (which holds at rest against any net force up to F_S, as (3.9) asks), and the actuator
adds back :func:`stribeck_relief` while sliding, so the total resisting force is
F_S − relief = F_C + (F_S − F_C)·exp(−(ẋ/ẋ_sv)²).
"""

from __future__ import annotations

import math

from hapto_sim.hydraulics.params import FrictionParams


def sliding_friction(velocity: float, friction: FrictionParams) -> float:
    """Tustin friction while sliding (3.9) [N]:
    F_fr = [F_C + (F_S − F_C)·exp(−(ẋ/ẋ_sv)²)]·sgn(ẋ); zero at ẋ = 0."""
    if velocity == 0.0:
        return 0.0
    r = velocity / friction.stribeck_velocity
    magnitude = friction.coulomb + (friction.static - friction.coulomb) * math.exp(-r * r)
    return math.copysign(magnitude, velocity)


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


def stribeck_relief(velocity: float, friction: FrictionParams) -> float:
    """(F_S − F_C)·(1 − exp(−(ẋ/ẋ_sv)²))·sgn(ẋ) [N]: what a friction-loss of F_S exceeds (3.9) by
    while sliding. Continuous, zero at rest, bounded by F_S − F_C."""
    if velocity == 0.0 or friction.static == friction.coulomb:
        return 0.0
    r = velocity / friction.stribeck_velocity
    return math.copysign((friction.static - friction.coulomb) * -math.expm1(-r * r), velocity)
