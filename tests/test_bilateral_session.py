"""The arm's bilateral mode in sessions: the task-file key, --bilateral, the scripted hand that
holds against the felt force, the check JSON's port energy, and exact replays."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hapto_sim.session.inputs as inputs_module
from hapto_sim.hydraulics import installed
from hapto_sim.logs.reader import read_log
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import ScriptedInputs, Session, TaskRun, replay_log
from hapto_sim.session.inputs import HOLD_TIME_CONSTANT
from hapto_sim.session.log_poses import LogPoses
from hapto_sim.tasks import load_task
from hapto_sim.tasks.bilateral_spec import BilateralSpec
from hapto_sim.tasks.spec import TaskFileError
from hapto_sim.teleop.force_feedback import BilateralArmParams

PIN = TASKS_DIR / "c_pull_upper_pin.toml"


def _task_with(tmp_path: Path, table: str) -> Path:
    """c_pull_upper_pin with its own ``[bilateral]`` table (the file's last) replaced by
    ``table``, in a copy of tasks/ (its includes)."""
    shutil.copytree(TASKS_DIR / "shared", tmp_path / "shared", dirs_exist_ok=True)
    path = tmp_path / "pin.toml"
    text = PIN.read_text()
    assert "\n[bilateral]" in text
    path.write_text(text.split("\n[bilateral]")[0] + "\n" + table)
    return path


def test_bilateral_table_defaults_are_the_modes() -> None:
    assert BilateralSpec().params() == BilateralArmParams()


def test_the_task_file_key_sets_and_validates_the_mode(tmp_path: Path) -> None:
    task = load_task(_task_with(tmp_path, "[bilateral]\nforce_scale = 0.01\n"))
    assert task.bilateral is not None and task.bilateral.enabled
    assert task.bilateral.params().force_scale == 0.01
    assert load_task(_task_with(tmp_path, "")).bilateral is None
    own = load_task(PIN).bilateral  # the pin tasks' own: off, a scale the hand can feel
    assert own is not None and not own.enabled and own.force_scale == 0.1
    for bad, what in (
        ("[bilateral]\nforce_scal = 0.01\n", "did you mean 'force_scale'"),
        ("[bilateral]\nforce_scale = -1\n", "bilateral.force_scale"),
        ("[bilateral]\npassivity = 1\n", "bilateral.passivity"),
    ):
        with pytest.raises(TaskFileError, match=what):
            load_task(_task_with(tmp_path, bad))


def test_session_resolves_the_mode_per_step(tmp_path: Path) -> None:
    off = load_task(_task_with(tmp_path, "[bilateral]\nenabled = false\nforce_scale = 0.02\n"))
    on = load_task(_task_with(tmp_path, "[bilateral]\nforce_scale = 0.02\n"))
    plain = load_task(_task_with(tmp_path, ""))
    cases = [
        (off, None, None),
        (off, True, 0.02),  # --bilateral: the table's settings
        (on, None, 0.02),
        (on, False, None),  # --no-bilateral
        (plain, True, BilateralArmParams().force_scale),  # no table: the defaults
        (plain, None, None),
    ]
    for task, flag, scale in cases:
        session = Session(task, bilateral=flag)
        try:
            got = session.run.bilateral
            assert (got is None) == (scale is None), (task.bilateral, flag)
            if scale is not None:
                assert got.force_scale == scale
                assert session.run.loop.feedback is not None
            else:
                assert session.run.loop.feedback is None
        finally:
            session.close()


def test_the_scripted_hand_holds_the_stylus_against_the_felt_force() -> None:
    """A steady felt force of 0.3 N sideways on the stylus (no fixtures, away from the
    workspace's walls): with the hold, after a few τ_h the stylus is within a few mm of where
    the unilateral run has it, the hand pushing back by F/k_h; the felt force alone would have
    moved it F/k_h = 30 mm."""
    task = load_task(PIN)
    felt = np.array([0.3, 0.0, 0.0])  # below the device's 0.88 N continuous limit
    uni = TaskRun(task, fixtures=False)
    bil = TaskRun(task, fixtures=False, bilateral=BilateralArmParams(passivity=False, cutoff=0.0))
    fb = bil.loop.feedback
    assert fb is not None

    def weight(data: object, dt: float = 1e-3) -> None:
        fb.reflected = felt

    fb.observe = weight  # type: ignore[method-assign]
    try:
        sources = {id(r): ScriptedInputs(r) for r in (uni, bil)}
        hands = {}
        with installed():
            for _ in range(int(8 * HOLD_TIME_CONSTANT / 1e-3)):
                for r in (uni, bil):
                    inputs = sources[id(r)](r)
                    r.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                    hands[id(r)] = inputs.hand
        k_h = bil.loop.config.device.stiffness
        drift = np.linalg.norm(bil.loop.device.position - uni.loop.device.position)
        assert drift < 0.15 * np.linalg.norm(felt) / k_h  # 30 mm without the hold
        np.testing.assert_allclose(hands[id(bil)] - hands[id(uni)], -felt / k_h, atol=0.003)
    finally:
        uni.close()
        bil.close()


def test_the_log_holds_the_felt_force_apart_from_the_total(tmp_path: Path) -> None:
    """/master logs the total haptic force and its felt part (bilateral mode) apart, and the
    page's replay samples both (it draws the fixture arrow as the difference)."""
    task = load_task(PIN)
    felt = np.array([0.3, 0.0, -0.2])  # below the device's 0.88 N continuous limit
    run = TaskRun(task, bilateral=BilateralArmParams(passivity=False, cutoff=0.0))
    fb = run.loop.feedback
    assert fb is not None

    def weight(data: object, dt: float = 1e-3) -> None:
        fb.reflected = felt

    fb.observe = weight  # type: ignore[method-assign]
    log = tmp_path / "felt.mcap"
    try:
        run.open_log(log, {})
        source = ScriptedInputs(run)
        with installed():
            for _ in range(300):
                inputs = source(run)
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
        run.close_log(None)
        model = run.loop.model
    finally:
        run.close()
    master = read_log(log)["master"]
    assert len(master) == 30  # 100 Hz
    np.testing.assert_allclose(master["felt_force"][1:], np.tile(felt, (29, 1)), atol=1e-5)
    assert np.abs(master["force"][1:] - master["felt_force"][1:]).max() < 1e-4  # no fixture yet
    poses = LogPoses(log, model)
    t = float(master.t[-1])
    np.testing.assert_allclose(poses.sample("felt_force", t), felt, atol=1e-5)
    np.testing.assert_allclose(poses.sample("force", t), master["force"][-1])


def test_a_bilateral_log_replays_identically(tmp_path: Path) -> None:
    """The log header holds the mode's settings; the replay re-enables it and reproduces the
    states bit for bit (the held hand is the recorded input)."""
    task = load_task(TASKS_DIR / "d_disconnect_upper.toml")
    session = Session(task, bilateral=True, log_dir=tmp_path)
    session.start()
    source = ScriptedInputs(session.run)
    with installed():
        for _ in range(1500):
            session.step(source(session.run))  # type: ignore[arg-type]
    felt_seen = session.run.max_felt_force
    session.close("closed")
    log = next(tmp_path.glob("*.mcap"))
    replayed = replay_log(log)
    assert replayed.meta["bilateral"] == {
        "force_scale": 0.005,
        "passivity": True,
        "energy_bound": 0.01,
        "cutoff": 10.0,
    }
    assert replayed.identical and replayed.max_state_difference == 0.0
    assert replayed.result.bilateral is not None
    assert replayed.result.bilateral["max_felt_force_n"] == felt_seen


def test_check_bilateral_reports_the_master_port_energy(tmp_path: Path) -> None:
    """``check --bilateral --json``: the upper disconnect (the reflected string weight pushed
    last round's scripted hand off its path) completes, the felt force is the string's weight
    scaled, and the energy delivered to the operator stays within E_max on every axis."""
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "check", str(TASKS_DIR / "d_disconnect_upper.toml"),
         "--bilateral", "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (entry,) = json.loads(proc.stdout)["tasks"]
    assert entry["completed"], entry["failure_reason"]
    b = entry["bilateral"]
    assert b["force_scale"] == 0.005 and b["passivity"] is True
    assert 1.0 < b["max_felt_force_n"] <= 7.9 + 1e-9  # the string's weight scaled; device peak
    assert 0.0 <= b["max_energy_delivered_j"] <= b["energy_bound_j"] + 1e-12
    assert all(e >= -b["energy_bound_j"] - 1e-12 for e in b["min_port_energy_j"])
    assert entry["gain_schedule"]["max_payload_kg"] > 30.0  # the string was carried


def _captures(tmp_path: Path, bilateral: bool) -> tuple[list[np.ndarray], np.ndarray, float]:
    """Run c_pull_upper_pin with a button press at 1.5 s (the hand at rest since 0) up to 3 s,
    a felt force of 0.5 N across the stylus from 1.2 to 1.4 s in the bilateral run: (captured
    points [m, slave], the point the operator means at the press (the script's hand and drift
    at 1.5 s) [m, slave], time waited before presses [s])."""
    shutil.copytree(TASKS_DIR / "shared", tmp_path / "shared", dirs_exist_ok=True)
    path = tmp_path / "press.toml"
    first = "[[operator.waypoints]]\nt = 0.0\nmaster = [0.0, 0.0, 0.0]\n"
    text = PIN.read_text()
    assert first in text
    path.write_text(text.replace(first, first + "\n" + first.replace("0.0\n", "1.5\n", 1)
                                 + "button = true\n"))  # fmt: skip
    task = load_task(path)
    params = BilateralArmParams(passivity=False, cutoff=0.0) if bilateral else None
    run = TaskRun(task, fixtures=False, bilateral=params)
    fb = run.loop.feedback

    def jolt(data: object, dt: float = 1e-3) -> None:
        assert fb is not None
        fb.reflected = np.array([0.5, 0.0, 0.0]) if 1.2 <= run.time < 1.4 else np.zeros(3)

    if fb is not None:
        fb.observe = jolt  # type: ignore[method-assign]
    try:
        source = ScriptedInputs(run)
        op = source.operator
        meant = run.loop.clutched_mapping.mapping.to_slave(op.waypoint_target(1.5) + op.drift(1.5))
        with installed():
            while run.time < 3.0 and (inputs := source(run)) is not None:
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
        points = [np.array(e["data"]["slave"]) for e in run.events if e["kind"] == "capture"]
        return points, meant, source.waited
    finally:
        run.close()


def test_the_scripted_operator_presses_on_a_settled_stylus(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A felt-force jolt just before a scripted button press: the bilateral operator's script
    stops until the stylus has settled back where he means it (the script's hand then) and
    the press captures that point; pressing on the clock captures the jolted stylus. Without
    feedback the press is on the clock."""
    (_,), _, waited = _captures(tmp_path, bilateral=False)
    assert waited == 0.0
    (settled,), meant, waited = _captures(tmp_path, bilateral=True)
    assert 0.0 < waited < inputs_module.PRESS_MAX_WAIT
    monkeypatch.setattr(inputs_module, "PRESS_MAX_WAIT", 0.0)
    (clock,), _, no_wait = _captures(tmp_path, bilateral=True)
    assert no_wait == 0.0
    scale = load_task(PIN).mapping.scale
    assert np.linalg.norm(settled - meant) < scale * 3e-4  # 0.3 mm at the stylus
    assert np.linalg.norm(clock - meant) > scale * 1e-3  # jolted: over 1 mm
