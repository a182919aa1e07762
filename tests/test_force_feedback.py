"""Bilateral mode of the arm (hapto_sim.teleop.force_feedback): the operator feels the work."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.teleop.force_feedback import BilateralArmParams, ForceFeedback

TASKS = Path(__file__).resolve().parents[1] / "tasks"


def _approach_and_loaded(
    run: Any, periods: int, loaded: Callable[[], bool], felt: Callable[[], np.ndarray]
) -> tuple[list[float], np.ndarray]:
    """Run ``periods`` control periods of the task's scripted operator in bilateral mode:
    |felt()| over the approach, and felt() after the periods where ``loaded()`` (the run is
    closed after)."""
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import ScriptedInputs

    source = ScriptedInputs(run)
    approach, working = [], []
    try:
        with installed():
            for _ in range(periods):
                inputs = source(run)
                assert inputs is not None
                run.advance_to(inputs.phase)
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                if inputs.phase == "approach":
                    approach.append(float(np.linalg.norm(felt())))
                elif loaded():
                    working.append(felt().copy())
    finally:
        run.close()
    return approach, np.array(working)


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
    from hapto_sim.session import TaskRun
    from hapto_sim.tasks import load_tasks

    task = next(t for t in load_tasks(TASKS) if t.name == "d_disconnect_upper")
    run = TaskRun(task)
    fb = run.loop.enable_bilateral()
    dt = 1.0 / task.control_rate
    approach, lift = _approach_and_loaded(
        run, int(13.5 / dt), lambda: np.linalg.norm(fb.environment_force) > 200.0,  # the string
        lambda: fb.reflected,
    )  # fmt: skip
    assert max(approach) < 1e-6
    assert len(lift) > 100
    rot = run.loop.clutched_mapping.mapping.rotation
    in_slave_axes = lift @ rot.T  # R·F_felt = K_fs·F_env
    assert np.median(np.linalg.norm(lift, axis=1)) > 1.0  # 0.005 × the weight: > 1 N
    assert np.median(in_slave_axes[:, 2]) < -1.0  # the hand is pulled down
    assert np.all(fb.min_port_energy >= -fb.params.energy_bound - 1e-12)


def test_a_trainee_pulling_the_key_feels_its_friction() -> None:
    """Pull the upper cotter key bilaterally with the task file's own force scale: nothing is
    felt on the approach; while the hook drags the key out against its friction the stylus
    feels a force the hand can perceive (> 0.05 N; the default K_fs = 0.005 gives ~0.005 N),
    resisting the pull (the key is drawn along −x, its friction pushes the tool along +x)."""
    from hapto_sim.session import TaskRun
    from hapto_sim.tasks import load_task

    task = load_task(TASKS / "c_pull_upper_pin.toml")
    assert task.bilateral is not None
    params = task.bilateral.params()
    assert params.force_scale > BilateralArmParams().force_scale
    run = TaskRun(task, bilateral=params)
    fb = run.loop.feedback
    assert fb is not None
    # The hook takes the key at ~8.5 s and has it out by ~12 s, dragging it with about 1 N
    # (spikes to 17 N as it catches and slips): the reflected force, low-passed, over 0.05 N.
    approach, felt = _approach_and_loaded(
        run, 12_000, lambda: np.linalg.norm(fb.reflected) > 0.05, lambda: fb.felt
    )
    assert max(approach) < 1e-6
    assert run.object_positions()["upper_pin_slide"] > 0.05  # the key came out
    assert len(felt) > 500  # felt for over half a second (0.005 × 1 N would not be)
    assert np.median(np.linalg.norm(felt, axis=1)) > 0.05
    in_slave_axes = felt @ run.loop.clutched_mapping.mapping.rotation.T
    assert np.median(in_slave_axes[:, 0]) > 0.0
