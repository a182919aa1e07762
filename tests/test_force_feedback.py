"""Bilateral mode of the arm (hapto_sim.teleop.force_feedback): the operator feels the work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.teleop.force_feedback import BilateralArmParams, ForceFeedback

TASKS = Path(__file__).resolve().parents[1] / "tasks"


class _Fixed:
    """A stand-in estimator returning a fixed tool force."""

    def __init__(self, force: np.ndarray) -> None:
        self.force = force

    def update(self, data: object) -> np.ndarray:
        return self.force


def test_felt_force_is_the_scaled_tool_force_in_master_axes() -> None:
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    fb = ForceFeedback(
        BilateralArmParams(force_scale=0.01, cutoff=0.0), _Fixed(np.array([100.0, 0, -50])), rot
    )
    fb.observe(None)
    np.testing.assert_allclose(fb.reflected, 0.01 * rot.T @ [100.0, 0.0, -50.0])
    # Against the motion (the operator pushes into the load): the port absorbs, no change.
    v = -np.sign(fb.reflected) * 0.05
    np.testing.assert_array_equal(fb.force(v, 1e-3), fb.reflected)
    assert np.all(fb.port_energy >= 0.0)


def test_passivity_controller_bounds_the_energy_given_to_the_operator() -> None:
    """A force that keeps pushing the hand along its motion would hand out energy without
    bound; the per-axis controller stops each axis at −E_max, and without it the energy runs
    away."""
    on = ForceFeedback(
        BilateralArmParams(energy_bound=0.01, cutoff=0.0),
        _Fixed(np.array([400.0, 0, 0])),
        np.eye(3),
    )
    off = ForceFeedback(
        BilateralArmParams(energy_bound=0.01, passivity=False, cutoff=0.0),
        _Fixed(np.array([400.0, 0, 0])),
        np.eye(3),
    )
    for fb in (on, off):
        fb.observe(None)
        for _ in range(5000):
            fb.force(np.array([0.05, 0.0, 0.0]), 1e-3)
    assert on.min_port_energy[0] == pytest.approx(-0.01)
    assert on.dissipated > 0.0
    assert off.min_port_energy[0] < -0.4
    with pytest.raises(InvalidParameter):
        BilateralArmParams(force_scale=-1.0)


def test_the_master_force_rises_when_the_hook_engages_the_string() -> None:
    """Disconnect the upper ball-and-socket joint in bilateral mode: nothing is felt on the
    approach; once the hook takes the string's weight the master is pulled down by K_fs·F, and
    the port energy stays above −E_max on every axis."""
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import ScriptedInputs, TaskRun
    from hapto_sim.tasks import load_tasks

    task = next(t for t in load_tasks(TASKS) if t.name == "d_disconnect_upper")
    run = TaskRun(task)
    fb = run.loop.enable_bilateral()
    source = ScriptedInputs(run)
    dt = 1.0 / task.control_rate
    approach, lifting = [], []
    try:
        with installed():
            for _ in range(int(13.5 / dt)):
                inputs = source(run)
                assert inputs is not None
                run.advance_to(inputs.phase)
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                if inputs.phase == "approach":
                    approach.append(np.linalg.norm(fb.reflected))
                elif np.linalg.norm(fb.environment_force) > 200.0:  # the string's weight
                    lifting.append(fb.reflected.copy())
    finally:
        run.close()
    assert max(approach) < 1e-6
    assert len(lifting) > 100
    lift = np.array(lifting)
    rot = run.loop.clutched_mapping.mapping.rotation
    in_slave_axes = lift @ rot.T  # R·F_felt = K_fs·F_env
    assert np.median(np.linalg.norm(lift, axis=1)) > 1.0  # 0.005 × the weight: > 1 N
    assert np.median(in_slave_axes[:, 2]) < -1.0  # the hand is pulled down
    assert np.all(fb.min_port_energy >= -fb.params.energy_bound - 1e-12)
