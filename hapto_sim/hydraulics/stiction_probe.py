"""Measure how well an actuator's stick state holds: creep below breakaway, and the breakaway force.

The probe is the rig's piston (Table 3.1: m_s = 12.3 kg, d = 250 N·s/m) on a slide joint, driven
by a cylinder whose line volumes are so large (compliance 1e-9 m⁵/N) that the oil is soft (k ≈ 400
N/m): the net force on the piston is what the probe applies, not a hydraulic spring that would
take over the load as the piston moves. The valve stays closed.

* :func:`creep_velocity`: chamber pressures held so that A·P_L = ratio·F_S; the mean piston speed
  over ``window`` seconds after a settling time [m/s]. (3.9) asks for zero.
* :func:`breakaway_force`: an external force ramped slowly from zero; the force at which the
  piston first exceeds 1 mm/s [N]. (3.9) asks for F_S.

Used by ``benchmarks/stiction_hold.py`` and ``tests/test_hydraulics_adapter.py``.
"""

from __future__ import annotations

import mujoco

from hapto_sim import table_3_1 as t31
from hapto_sim.hydraulics.adapter import HydraulicActuators
from hapto_sim.hydraulics.callbacks import compile_model, installed
from hapto_sim.hydraulics.params import RIG_FRICTION, FrictionParams, rig_cylinder

#: The friction probed by default: the rig's (Section 5.4.3.2).
PROBE_FRICTION = RIG_FRICTION

_PROBE = """
<mujoco>
  <option timestep="{dt}" integrator="implicitfast"/>
  <worldbody>
    <body><joint name="x" type="slide" axis="1 0 0" damping="{damping}" range="-0.1 0.1"/>
      <geom type="box" size="0.05 0.02 0.02" mass="{mass}"/></body>
  </worldbody>
  <actuator>
    <general name="valve" joint="x" dyntype="user" actdim="6" gaintype="fixed" gainprm="1"
      biastype="none" ctrllimited="true" ctrlrange="-10 10" actearly="true"/>
  </actuator>
</mujoco>
"""


def _probe(
    friction: FrictionParams, dt: float
) -> tuple[mujoco.MjModel, mujoco.MjData, HydraulicActuators]:
    xml = _PROBE.format(dt=dt, damping=t31.VISCOUS_DAMPING, mass=t31.PISTON_MASS)
    model = compile_model(xml)
    ha = HydraulicActuators(model, {"valve": rig_cylinder(compliance=1e-9, friction=friction)})
    data = mujoco.MjData(model)
    ha.reset(data)
    return model, data, ha


def creep_velocity(
    ratio: float,
    friction: FrictionParams = PROBE_FRICTION,
    *,
    settle: float = 0.5,
    window: float = 2.0,
    dt: float = 1e-3,
) -> float:
    """Mean piston velocity [m/s] under a hydraulic force of ``ratio``·F_S, valve closed."""
    model, data, ha = _probe(friction, dt)
    area = ha.params[0].area_a
    mid = ha.params[0].supply.supply_pressure
    p_load = ratio * friction.static / area
    ha.set_state(data, "valve", p1=0.5 * (mid + p_load), p2=0.5 * (mid - p_load))
    n_settle, n_window = round(settle / dt), round(window / dt)
    try:
        with installed():
            ha.step(data, n_settle)
            x0 = float(data.qpos[0])
            ha.step(data, n_window)
    finally:
        ha.close()
    return (float(data.qpos[0]) - x0) / (n_window * dt)


def breakaway_force(
    friction: FrictionParams = PROBE_FRICTION,
    *,
    rate: float = 200.0,
    threshold: float = 1e-3,
    dt: float = 1e-3,
) -> float:
    """External force [N] at which the piston first moves faster than ``threshold`` [m/s]
    under a force ramp of ``rate`` [N/s] (valve closed, oil soft)."""
    model, data, ha = _probe(friction, dt)
    limit = round(2.0 * friction.static / rate / dt)
    try:
        with installed():
            for k in range(1, limit + 1):
                force = rate * k * dt
                data.qfrc_applied[0] = force
                ha.step(data)
                if abs(data.qvel[0]) > threshold:
                    return force
    finally:
        ha.close()
    return float("inf")
