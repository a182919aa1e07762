"""hapto_sim.logs.export and ``hapto-sim export``: old .hslog → MCAP, one topic → CSV, the HDF5
demo layout, and one-line errors."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _hslog import SessionLogWriter as HslogWriter

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs import read_log
from hapto_sim.logs.export import ACTION_COLUMNS, DemoWriter, convert_hslog, export_csv
from hapto_sim.paths import ROOT

TASK_FILE = ROOT / "tasks" / "c_pull_upper_pin.toml"

N = 2500
OLD_CHANNELS = {
    "hand": 3, "button": 1, "clutch": 1, "phase": 1, "master": 3, "master_velocity": 3,
    "fixture_force": 3, "slave_target": 3, "desired_tip": 3, "tip": 3, "q_desired": 6, "q": 6,
    "valve": 6, "valve_saturated": 6, "pressures": 12, "objects": 2, "state": 7,
}  # fmt: skip


def _old_log(path: Path) -> dict[str, np.ndarray]:
    """A format-1 task-session log like the old runner wrote (clutch meant *engaged*)."""
    rng = np.random.default_rng(1)
    rows = {name: rng.standard_normal((N, w)) for name, w in OLD_CHANNELS.items()}
    rows["button"] = (np.arange(N) % 100 == 0).astype(float)[:, None]
    rows["clutch"] = (np.arange(N) < 2000).astype(float)[:, None]  # engaged, then pressed
    rows["phase"] = (np.arange(N) // 1000).astype(float)[:, None]
    rows["valve_saturated"] = (rows["valve_saturated"] > 1).astype(float)
    meta = {
        "task": "c_pull_upper_pin", "task_file": str(TASK_FILE), "seed": 3,
        "timestep": 0.001, "fixtures": True, "object_joints": ["a", "b"], "initial_objects": {},
        "state_layout": {"qpos": 3, "qvel": 3, "act": 1},
    }  # fmt: skip
    with HslogWriter(path, OLD_CHANNELS, meta) as w:
        for k in range(N):
            w.append(k * 1e-3, {name: v[k] for name, v in rows.items()})
            if k == 1000:
                w.event(k * 1e-3, "phase", {"phase": "task"})
        w.close({"completed": True})
    return rows


def test_hslog_converts_to_mcap(tmp_path: Path) -> None:
    rows = _old_log(tmp_path / "old.hslog")
    assert convert_hslog(tmp_path / "old.hslog", tmp_path / "new.mcap") == (N, 0)
    log = read_log(tmp_path / "new.mcap")
    assert log.complete and log.summary == {"completed": True}
    assert log.meta["seed"] == 3 and log.meta["converted_from"].endswith("old.hslog")
    assert log.attachments["task.toml"] == TASK_FILE.read_bytes()
    inputs = log["inputs"]
    np.testing.assert_array_equal(inputs["hand"], rows["hand"])
    # The old ``clutch`` meant engaged: pressed is its negation.
    np.testing.assert_array_equal(inputs["clutch_pressed"][:, 0], 1.0 - rows["clutch"][:, 0])
    np.testing.assert_array_equal(inputs["phase"][:, 0], rows["phase"][:, 0])
    assert len(log["slave"]) == N // 10
    np.testing.assert_allclose(log["slave"]["tip"], rows["tip"][::10], atol=1e-7)
    np.testing.assert_allclose(log["master"]["force"], rows["fixture_force"][::10], atol=1e-5)
    assert [k.step for k in log.keyframes] == [999, 1999, N - 1]
    np.testing.assert_array_equal(log.keyframes[-1].mujoco["qpos"], rows["state"][-1, :3])
    np.testing.assert_array_equal(log.keyframes[-1].mujoco["act"], rows["state"][-1, 6:])
    assert [(e.t, e.kind) for e in log.events] == [(1.0, "phase")]


def test_hslog_rows_a_replay_cannot_use_are_refused(tmp_path: Path) -> None:
    rows = _old_log(tmp_path / "old.hslog")
    for name, value, match in (("button", 2.0, "button must be 0 or 1"),
                               ("phase", 0.5, "phase 0.5 is not a phase index")):  # fmt: skip
        rows2 = {k: v.copy() for k, v in rows.items()}
        rows2[name][9, 0] = value
        path = tmp_path / f"bad_{name}.hslog"
        with HslogWriter(
            path, OLD_CHANNELS, {"state_layout": {"qpos": 3, "qvel": 3, "act": 1}}
        ) as w:
            for k in range(20):
                w.append(k * 1e-3, {c: v[k] for c, v in rows2.items()})
        with pytest.raises(InvalidInput, match=rf"bad_{name}\.hslog: row 9: {match}"):
            convert_hslog(path, tmp_path / "x.mcap")


def test_csv_of_one_topic(tmp_path: Path) -> None:
    rows = _old_log(tmp_path / "old.hslog")
    convert_hslog(tmp_path / "old.hslog", tmp_path / "new.mcap")
    assert export_csv(tmp_path / "new.mcap", "inputs", tmp_path / "inputs.csv") == N
    with open(tmp_path / "inputs.csv") as f:
        table = list(csv.reader(f))
    assert table[0] == ["t", "hand_0", "hand_1", "hand_2", "button", "clutch_pressed", "phase"]
    assert len(table) == N + 1
    np.testing.assert_array_equal(np.array(table[1:], dtype=float)[:, 1:4], rows["hand"])
    with pytest.raises(InvalidInput, match="no topic 'nope'"):
        export_csv(tmp_path / "new.mcap", "nope", tmp_path / "x.csv")


def test_demo_writer_layout_opens_in_h5py(tmp_path: Path) -> None:
    import h5py

    path = tmp_path / "demo.h5"
    rng = np.random.default_rng(0)
    actions, states = rng.standard_normal((5000, 5)), rng.standard_normal((5000, 9))
    with DemoWriter(
        path,
        state_size=9,
        obs={"slave_tip": 3, "phase": 1},
        attrs={"task": "name = 'x'", "model_file": "<mujoco/>", "meta": {"seed": 1}},
        env_args={"env_name": "hapto_sim/x"},
    ) as w:
        for k in range(5000):
            w.append(actions[k], states[k], {"slave_tip": states[k, :3], "phase": k // 1000})
    with h5py.File(path, "r") as f:
        demo = f["data/demo_0"]
        assert demo.attrs["num_samples"] == 5000 and f["data"].attrs["total"] == 5000
        assert demo.attrs["model_file"] == "<mujoco/>" and demo.attrs["meta"] == '{"seed": 1}'
        np.testing.assert_array_equal(demo["actions"][:], actions)
        np.testing.assert_array_equal(demo["states"][:], states)
        np.testing.assert_array_equal(demo["obs/phase"][:, 0], np.arange(5000) // 1000)
        assert demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0
    assert len(ACTION_COLUMNS) == 5


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "export", *args], capture_output=True, text=True
    )


def test_cli_export(tmp_path: Path) -> None:
    _old_log(tmp_path / "old.hslog")
    proc = _cli(str(tmp_path / "old.hslog"), "--format", "mcap", "--out", str(tmp_path / "n.mcap"))
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {N} control steps" in proc.stdout
    proc = _cli(str(tmp_path / "n.mcap"), "--format", "csv", "--topic", "slave",
                "--out", str(tmp_path / "s.csv"))  # fmt: skip
    assert proc.returncode == 0 and f"wrote {N // 10} rows" in proc.stdout
    for bad, match in (
        ([str(tmp_path / "n.mcap"), "--format", "csv", "--out", str(tmp_path / "x.csv")],
         "needs --topic"),
        ([str(tmp_path / "none.mcap"), "--format", "csv", "--topic", "slave", "--out",
          str(tmp_path / "x.csv")], "no such file"),
        ([str(tmp_path / "n.mcap"), "--format", "csv", "--topic", "slave", "--out",
          str(tmp_path / "no" / "x.csv")], "directory does not exist"),
        ([str(tmp_path / "n.mcap"), "--format", "mcap", "--out", str(tmp_path / "y.mcap")],
         "not a hapto_sim session log"),
    ):  # fmt: skip
        proc = _cli(*bad)
        assert proc.returncode == 2, (bad, proc.stderr)
        assert match in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def engine_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1.5 s session of the engine (hand moving, the button pressed once), finished."""
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import Inputs, Session
    from hapto_sim.tasks import load_task

    out = tmp_path_factory.mktemp("engine")
    session = Session(load_task(TASK_FILE), log_dir=out)
    session.start()
    try:
        with installed():
            for k in range(1500):
                hand = np.array([0.02 * np.sin(k * 3e-3), 0.01 * k / 1500, 0.0])
                session.step(Inputs(hand, button=400 <= k < 420))
            session.finish()
    finally:
        session.close()
    (path,) = out.glob("*.mcap")
    return path


def test_hdf5_export_states_replay_to_the_final_state_in_mujoco(
    engine_log: Path, tmp_path: Path
) -> None:
    """`export --format hdf5` writes the robomimic layout from a replay of the log: the states
    at the key frames' steps are the recorded key frames, and MuJoCo alone (the model XML of the
    attrs, the hydraulic actuators) stepped from ``states[0]`` with each next state's applied
    inputs (ctrl, applied forces) reaches the recorded final state bit for bit."""
    import json

    import h5py
    import mujoco

    from hapto_sim.hydraulics import compile_model, installed
    from hapto_sim.hydraulics.adapter import HydraulicActuators
    from hapto_sim.hydraulics.config import load_actuator_params
    from hapto_sim.kinematics.arm_model import ARM_ACTUATORS
    from hapto_sim.logs.keyframe import COMPONENTS, INTEGRATION
    from hapto_sim.paths import MODELS_DIR
    from hapto_sim.teleop.loop import ARM_HYDRAULICS_TOML

    out = tmp_path / "demo.h5"
    proc = _cli(str(engine_log), "--format", "hdf5", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "wrote 1500 samples" in proc.stdout
    log = read_log(engine_log)
    with h5py.File(out, "r") as f:
        demo = f["data/demo_0"]
        assert set(demo) == {"actions", "states", "obs", "dones"}
        assert {"slave_tip", "slave_q", "master_force", "slave_pressures", "phase"} <= set(
            demo["obs"]
        )
        states, actions = demo["states"][:], demo["actions"][:]
        final = np.array(json.loads(demo.attrs["final_state"]))
        assert demo.attrs["task"] == TASK_FILE.read_text()
        xml = demo.attrs["model_file"]
        env = json.loads(f["data"].attrs["env_args"])
        assert env["env_name"] == "c_pull_upper_pin"
        assert env["env_kwargs"]["seed"] == log.meta["seed"]
        np.testing.assert_allclose(demo["obs/slave_tip"][::10], log["slave"]["tip"], atol=1e-7)
    assert states.shape[0] == actions.shape[0] == 1500 and actions[400:420, 3].all()
    np.testing.assert_array_equal(actions[:, :3], log["inputs"]["hand"])
    spec = mujoco.MjSpec.from_string(xml)
    spec.meshdir = str(MODELS_DIR / "liveline")  # the XML names the scene's meshes
    model = compile_model(spec)
    slices, i = {}, 0
    for name, bit in COMPONENTS:
        n = mujoco.mj_stateSize(model, bit)
        slices[name], i = slice(i, i + n), i + n
    for frame in log.keyframes:  # states[k + 1] is the state after step k
        got = states[frame.step + 1] if frame.step + 1 < len(states) else final
        for name, values in frame.mujoco.items():
            if not (frame.final and name == "ctrl"):  # the run's end closed the valves
                np.testing.assert_array_equal(got[slices[name]], values)
    params = load_actuator_params(ARM_HYDRAULICS_TOML)
    hydraulics = HydraulicActuators(model, {n: params[n] for n in ARM_ACTUATORS})
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, states[0], INTEGRATION)
    applied = ("ctrl", "qfrc_applied", "xfrc_applied", "eq_active")
    state = np.empty(i)
    substeps = round(float(log.meta["control_rate"]) ** -1 / model.opt.timestep)
    with installed():
        for nxt in [*states[1:], final]:
            mujoco.mj_getState(model, data, state, INTEGRATION)
            for name in applied:
                state[slices[name]] = nxt[slices[name]]
            mujoco.mj_setState(model, data, state, INTEGRATION)
            hydraulics.step(data, substeps)
    hydraulics.close()
    mujoco.mj_getState(model, data, state, INTEGRATION)
    np.testing.assert_array_equal(state, final)
    assert not np.array_equal(states[0], final)
