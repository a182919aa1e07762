"""Tool-tip force from chamber pressures (hapto_sim.control.tool_force)."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hapto_sim.control.tool_force import ToolForceEstimator, tool_bodies, tool_contact_force
from hapto_sim.exceptions import InvalidInput
from hapto_sim.kinematics.arm_model import ARM_ACTUATORS
from hapto_sim.teleop import TeleopLoop, compile_work_scene


@pytest.fixture(scope="module")
def loop():
    lp = TeleopLoop(compile_work_scene("hook"), None)
    yield lp
    lp.close()


def test_a_known_force_at_the_tip_is_recovered_while_the_arm_moves(loop: TeleopLoop) -> None:
    """30 N down and 10 N sideways pushed on the hook's tip through qfrc_applied (not a sensor
    input: the estimator sees only pressures, q and q̇) while the arm carries it along a line."""
    m, d = loop.model, loop.data
    est = ToolForceEstimator(m, loop.hydraulics, loop.tool_tip_site)
    tip = m.site(loop.tool_tip_site).id
    body = int(m.site_bodyid[tip])
    force = np.array([0.0, 10.0, -30.0])
    start = np.array(loop.config.start_tip)
    mapping = loop.config.mapping
    errors, free = [], []
    with loop:
        for k in range(2500):
            s = min(max((k - 300) / 1500, 0.0), 1.0)
            hand = mapping.to_master(start + s * np.array([0.2, -0.1, 0.08]))
            d.qfrc_applied[:] = 0.0
            loaded = k >= 100
            if loaded:
                mujoco.mj_applyFT(m, d, force, np.zeros(3), d.site_xpos[tip], body, d.qfrc_applied)
            loop.step(hand)
            f = est.update(d)
            if k > 110:
                errors.append(np.linalg.norm(f - force))
            elif 2 < k < 100:
                free.append(np.linalg.norm(f))
    assert max(free) < 1e-6  # nothing pushes: nothing estimated
    # Exact up to the start-of-step position the applied force was computed at.
    assert max(errors) < 0.05 * np.linalg.norm(force)
    assert np.sqrt(np.mean(np.square(errors))) < 0.01 * np.linalg.norm(force)


def test_tool_bodies_are_the_head_on_the_stick(loop: TeleopLoop) -> None:
    names = {loop.model.body(b).name for b in tool_bodies(loop.model)}
    assert names == {"hook_hook"}
    assert np.all(tool_contact_force(loop.model, loop.data, tool_bodies(loop.model)) == 0.0)


def test_static_force_reads_a_hung_load() -> None:
    """The quasi-static estimate (MuJoCo's gravity, moments and Jacobian, Cramer's rule) reads
    a 300 N load hung at the tip, held at rest, within 5 %; its gravity torque is Pinocchio's."""
    loop = TeleopLoop(compile_work_scene("hook"), None)
    est = loop.tool_force_estimator
    m, d = loop.model, loop.data
    tip = m.site(loop.tool_tip_site).id
    force = np.array([0.0, 0.0, -300.0])
    mujoco.mj_applyFT(
        m, d, force, np.zeros(3), d.site_xpos[tip], int(m.site_bodyid[tip]), d.qfrc_applied
    )
    loop.run(np.repeat(loop.device.position[None, :], 3000, axis=0))
    estimate = loop.tool_force_estimator.static_force(loop.data)
    probe = mujoco.MjData(m)  # g(q) at the pose: MuJoCo's subtree form against Pinocchio's
    probe.qpos[est._qadr] = [0.3, 0.2, -0.4, 0.5, 0.2, 0.7]
    mujoco.mj_forward(m, probe)
    pinocchio_g = pin.computeGeneralizedGravity(est.pin_model, est.pin_data, probe.qpos[est._qadr])
    assert np.allclose(est.gravity_torque(probe), pinocchio_g, rtol=1e-12, atol=1e-9)
    assert estimate[2] == pytest.approx(-300.0, rel=0.05)
    assert abs(estimate[0]) < 15.0 and abs(estimate[1]) < 15.0


def test_measured_pressures_and_identified_friction_feed_the_estimate(loop: TeleopLoop) -> None:
    """A sensor model and identified friction parameters replace the simulator's own: the
    same pressures read back give the same estimate bit for bit; a shoulder chamber reading
    10 kPa high moves it; friction 10 % high moves it while the arm moves."""
    m, d = loop.model, loop.data
    hyd = loop.hydraulics
    shoulder = ARM_ACTUATORS.index("shoulder")

    def offset(data: mujoco.MjData) -> np.ndarray:
        p = hyd.pressures(data).copy()
        p[shoulder, 0] += 1e4
        return p

    high = [replace(p.friction, coulomb=1.1 * p.friction.coulomb, static=1.1 * p.friction.static)
            for p in hyd.params]  # fmt: skip
    plain = ToolForceEstimator(m, hyd, loop.tool_tip_site)
    same = ToolForceEstimator(m, hyd, loop.tool_tip_site, pressures=hyd.pressures)
    biased = ToolForceEstimator(m, hyd, loop.tool_tip_site, pressures=offset)
    rough = ToolForceEstimator(m, hyd, loop.tool_tip_site, friction=high)
    start = np.array(loop.config.start_tip)
    out = {id(e): [] for e in (plain, same, biased, rough)}
    with loop:
        for k in range(600):
            hand = loop.config.mapping.to_master(start + min(k / 400, 1.0) * np.array([0.1, 0, 0]))
            loop.step(hand)
            for e in (plain, same, biased, rough):
                out[id(e)].append(e.update(d))
    ref = np.array(out[id(plain)])
    assert np.array_equal(np.array(out[id(same)]), ref)
    assert np.abs(np.array(out[id(biased)])[5:] - ref[5:]).max() > 1.0
    assert np.abs(np.array(out[id(rough)]) - ref).max() > 1.0
    with pytest.raises(InvalidInput):
        ToolForceEstimator(m, hyd, loop.tool_tip_site, friction=high[:2])


def test_the_friction_level_is_learnt_while_the_tool_is_free() -> None:
    """Friction identified 10 % high, the arm moving freely with ``free=True``: each actuator
    that slides has its level adapted to the plant's (1/1.1), and the estimate of the nothing
    that pushes falls to a few per cent of the unadapted one's; a 200 N push on the tip during
    free steps is taken for a contact (those steps are left out, the levels stay)."""
    lp = TeleopLoop(compile_work_scene("hook"), None)
    m, d, hyd = lp.model, lp.data, lp.hydraulics
    high = [replace(p.friction, coulomb=1.1 * p.friction.coulomb, static=1.1 * p.friction.static)
            for p in hyd.params]  # fmt: skip
    fixed = ToolForceEstimator(m, hyd, lp.tool_tip_site, friction=high)
    adapted = ToolForceEstimator(m, hyd, lp.tool_tip_site, friction=high)
    tip = m.site(lp.tool_tip_site).id
    body = int(m.site_bodyid[tip])
    start = np.array(lp.config.start_tip)
    push = np.array([0.0, 0.0, -200.0])
    errors: dict[int, list[float]] = {id(fixed): [], id(adapted): []}
    try:
        with lp:
            for k in range(3000):
                s = 0.5 - 0.5 * np.cos(2 * np.pi * k / 1000)  # there and back, twice
                lp.step(lp.config.mapping.to_master(start + s * np.array([0.2, -0.15, 0.1])))
                fixed.update(d)
                f = adapted.update(d, free=True)
                if 1500 <= k < 2400:
                    errors[id(fixed)].append(float(np.linalg.norm(fixed.wrench[:3])))
                    errors[id(adapted)].append(float(np.linalg.norm(f)))
                if k == 2399:
                    learnt, used = adapted.friction_scale.copy(), adapted.free_steps[0]
                    assert adapted.free_steps[1] < 50  # free motion is not taken for contact
                    d.qfrc_applied[:] = 0.0
                    mujoco.mj_applyFT(m, d, push, np.zeros(3), d.site_xpos[tip], body,
                                      d.qfrc_applied)  # fmt: skip
    finally:
        lp.close()
    moved = learnt != 1.0
    assert moved.sum() >= 4
    np.testing.assert_allclose(learnt[moved], 1 / 1.1, rtol=0.01)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    assert rms[id(fixed)] > 10.0
    assert rms[id(adapted)] < 0.05 * rms[id(fixed)]
    assert adapted.free_steps[0] == used  # the pushed steps were all left out
    np.testing.assert_array_equal(adapted.friction_scale, learnt)
