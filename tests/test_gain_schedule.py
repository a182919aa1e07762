"""Payload-aware joint control (hapto_sim.control.gain_schedule) and the oscillation measure
(hapto_sim.teleop.oscillation)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hapto_sim.control.gain_schedule import GainScheduleParams, payload_scale
from hapto_sim.control.npi import NPIController
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.kinematics.arm_model import ARM_ACTUATORS
from hapto_sim.teleop import ARM_NPI_GAINS, TeleopConfig, TeleopLoop, compile_work_scene
from hapto_sim.teleop.oscillation import band_peak, error_spectrum

DT = 1e-3


def test_payload_scale_follows_the_inertia_and_only_lowers_the_gains() -> None:
    p = GainScheduleParams()
    assert payload_scale(10.0, 10.0) == pytest.approx(1.0)
    assert payload_scale(10.0, 40.0) == pytest.approx(0.5)  # (J_ref/J)^(1/2)
    assert payload_scale(10.0, 1e6) == pytest.approx(p.min_scale)  # the floor
    assert payload_scale(10.0, 5.0) == pytest.approx(1.0)  # never above the tuned gains
    assert payload_scale(10.0, 10.0, 0.7) == pytest.approx(0.49)  # a shorter moment arm
    assert payload_scale(10.0, 10.0, 1.5) == pytest.approx(1.0)  # a longer arm does not raise
    with pytest.raises(InvalidParameter):
        GainScheduleParams(joints=("knee",))
    with pytest.raises(InvalidParameter):
        GainScheduleParams(min_scale=1.5)


def test_set_scale_scales_the_gains_without_a_jump() -> None:
    g = ARM_NPI_GAINS["shoulder"]
    a, b = NPIController(g, DT), NPIController(g, DT)
    for _ in range(200):  # charge both integrators alike
        a.update(0.002, 0.0)
        b.update(0.002, 0.0)
    integral = a.integral
    a.set_scale(0.5)
    assert a.integral == integral  # the state [V] is kept: the output does not jump
    e = 0.05
    ua = a.update(e, 0.0).voltage - integral
    ub = b.update(e, 0.0).voltage - integral
    assert ua == pytest.approx(0.5 * ub, rel=1e-9)  # the P action halves
    with pytest.raises(InvalidParameter):
        a.set_scale(0.0)


@pytest.fixture(scope="module")
def loop():
    lp = TeleopLoop(compile_work_scene("hook"), None, config=TeleopConfig())
    yield lp
    lp.close()


def test_first_gains_unloaded_and_lowered_under_a_payload(loop: TeleopLoop) -> None:
    """At the reference pose, unloaded, the schedule keeps the first (unhalved) gains; 300 N
    pushed down on the tool tip (a 30 kg payload; not a sensor input: the schedule sees the
    pressures) is estimated within 10 % and lowers the pitch joints' gains, less than the
    inertia law would for the string."""
    sched = loop.schedule
    assert sched is not None
    assert np.allclose(sched.scales, 1.0, atol=0.02)
    assert ARM_NPI_GAINS["shoulder"].kp_large == 170.0  # the first gains, not halved
    m, d = loop.model, loop.data
    tip = m.site(loop.tool_tip_site).id
    body = int(m.site_bodyid[tip])
    hand = np.zeros(3)
    force = np.array([0.0, 0.0, -300.0])
    with loop:
        for _ in range(300):
            loop.step(hand)
        assert sched.payload < 1.0
        for _ in range(1200):
            d.qfrc_applied[:] = 0.0
            mujoco.mj_applyFT(m, d, force, np.zeros(3), d.site_xpos[tip], body, d.qfrc_applied)
            loop.step(hand)
    d.qfrc_applied[:] = 0.0
    expected = 300.0 / 9.81 - sched.params.noise_floor
    assert sched.payload == pytest.approx(expected, rel=0.1)
    scales = dict(zip(sched.params.joints, sched.scales, strict=True))
    assert all(scales[j] < 0.8 for j in ("shoulder", "elbow", "wrist_pitch"))
    ctrl = loop.controllers[ARM_ACTUATORS.index("shoulder")]
    assert ctrl.scale == pytest.approx(scales["shoulder"])
    assert loop.controllers[ARM_ACTUATORS.index("base")].scale == 1.0  # not scheduled


def test_spectrum_reads_a_sinusoid_amplitude_and_finds_the_peak() -> None:
    t = np.arange(20000) * DT
    rng = np.random.default_rng(0)
    z = 2e-3 * np.sin(2 * math.pi * 4.0 * t) + 1e-4 * rng.standard_normal(t.size) + 0.01 * t
    peak = band_peak(*error_spectrum(z, DT))
    assert peak.frequency == pytest.approx(4.0)
    assert peak.amplitude == pytest.approx(2e-3, rel=0.05)  # the trend is removed
    assert peak.is_peak
    # A decaying step (a load picked up) spreads over the band: no peak, the edge is largest.
    step = 5e-3 * np.exp(-t / 0.3) * (t > 5.0)
    edge = band_peak(*error_spectrum(np.where(t > 5.0, step, 0.0), DT))
    assert not edge.is_peak and edge.frequency == 2.0
    with pytest.raises(InvalidParameter):
        error_spectrum(z[:100], DT)
