"""Every task in tasks/ completes headless with its scripted operator, the fixtures help, and the
session logs replay identically (`hapto-sim check`, `hapto-sim replay`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from hapto_sim.cli import main
from hapto_sim.logs import read_log
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import replay_log

TASK_FILES = sorted(TASKS_DIR.glob("*.toml"))


@pytest.fixture(scope="module")
def with_and_without(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, Path]:
    """One `check tasks/` run with fixtures (writing logs) and one without."""
    out = tmp_path_factory.mktemp("logs")
    runs = []
    for extra in (["--out", str(out)], ["--no-fixtures"]):
        proc = subprocess.run(
            [sys.executable, "-m", "hapto_sim.cli", "check", str(TASKS_DIR), "--json", *extra],
            capture_output=True,
            text=True,
        )
        assert proc.returncode in (0, 1), proc.stderr
        runs.append({t["task"]: t for t in json.loads(proc.stdout)["tasks"]})
    return runs[0], runs[1], out


def test_there_is_a_task_for_each_thesis_task() -> None:
    """Fig. 4.3 (a)–(d) on both joints, and the full sequence."""
    names = {p.stem for p in TASK_FILES}
    for joint in ("upper", "lower"):
        assert {f"c_pull_{joint}_pin", f"b_insert_{joint}_pin"} <= names
        assert {f"d_disconnect_{joint}", f"d_reconnect_{joint}"} <= names
    assert {"a_loosen_nut", "a_tighten_nut", "change_insulator"} <= names


def test_every_task_completes(with_and_without: tuple[dict, dict, Path]) -> None:
    fixtures, _, _ = with_and_without
    assert set(fixtures) == {p.stem for p in TASK_FILES}
    failed = {k: v["failure_reason"] for k, v in fixtures.items() if not v["completed"]}
    assert not failed


def test_fixtures_reduce_the_path_deviation(with_and_without: tuple[dict, dict, Path]) -> None:
    fixtures, without, _ = with_and_without
    for name, run in fixtures.items():
        if run["max_path_deviation"] is None:
            continue
        assert without[name]["max_path_deviation"] > run["max_path_deviation"], name
        assert without[name]["fixtures"] is False and run["fixtures"] is True


def test_json_entries_hold_the_score(with_and_without: tuple[dict, dict, Path]) -> None:
    fixtures, _, _ = with_and_without
    for run in fixtures.values():
        for key in (
            "task", "completed", "failure_reason", "duration", "phase_times",
            "max_path_deviation", "max_master_deviation", "max_haptic_force", "collisions",
            "min_clearance", "valve_saturation_fraction", "score", "events", "passed",
        ):  # fmt: skip
            assert key in run
        assert run["passed"] and run["score"]["total"] >= run["score"]["pass_mark"]
        assert set(run["score"]["parts"]) == {
            "completion", "time", "path_deviation", "force", "collisions", "clearance"
        }  # fmt: skip
        assert run["valve_saturation_fraction"] <= 0.05
        assert run["collisions"] == 0


def test_logs_replay_identically(
    with_and_without: tuple[dict, dict, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, _, out = with_and_without
    log = out / "c_pull_upper_pin.mcap"
    read = read_log(log)
    assert read.complete and read.meta["task"] == "c_pull_upper_pin"
    assert read.meta["mujoco_version"] and read.meta["hapto_sim_version"]
    assert set(read.attachments) == {"task.toml", "model.xml", "hydraulics.toml"}
    assert read.attachments["task.toml"] == (TASKS_DIR / "c_pull_upper_pin.toml").read_bytes()
    assert {"hand", "button", "clutch_pressed", "phase"} == set(read["inputs"].fields)
    assert {"position", "velocity", "force", "felt_force"} == set(read["master"].fields)
    assert {"tip", "q_desired", "q", "valve", "pressures"} <= set(read["slave"].fields)
    assert "objects" in read["hardware"].fields and read.keyframes[-1].final
    png = tmp_path / "fig.png"
    assert main(["replay", str(log), "--json", "--plot", str(png)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result == {**result, "identical": True, "reproduced": True, "max_state_difference": 0.0}
    assert result["keyframes"] == len(read.keyframes) and result["steps"] == len(read["inputs"])
    (entry,) = result["tasks"]
    assert entry["score"] == read.summary["score"] and entry["completed"] is True
    assert png.stat().st_size > 50_000


def test_check_out_writes_mcap_that_the_mcap_reader_lists(
    with_and_without: tuple[dict, dict, Path],
) -> None:
    """`check tasks/ --out DIR` writes one .mcap per task (per step of a composite task); the
    ``mcap`` package's own reader lists their channels with JSON Schemas, and every log resumed
    at its last-but-one key frame replays identically to the end with the recorded outcome (the
    whole of one log replays in test_logs_replay_identically)."""
    _, _, out = with_and_without
    logs = sorted(out.glob("*.mcap"))
    names = {p.name.split(".")[0] for p in logs}
    assert names == {p.stem for p in TASK_FILES} and not list(out.glob("*.hslog"))
    for path in logs:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert {"/inputs", "/master", "/slave", "/hardware", "/keyframe", "/events"} <= set(topics)
        assert all(s.encoding == "jsonschema" and json.loads(s.data) for s in topics.values())
        with open(path, "rb") as f:
            kf = [m for _, _, m in make_reader(f).iter_messages(topics=["/keyframe"])]
        start = json.loads(kf[-2].data)["t"] - 0.5
        replayed = replay_log(path, start=start)
        assert replayed.identical and replayed.reproduced, path.name
        assert replayed.keyframes >= 1 and replayed.start <= start


def test_a_killed_run_keeps_its_log(tmp_path: Path) -> None:
    """Crash safety: SIGKILL mid-run loses at most the last second of the recording, and the
    log replays identically up to its last complete chunk."""
    task = TASKS_DIR / "c_pull_upper_pin.toml"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hapto_sim.cli", "check", str(task), "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    log = tmp_path / "c_pull_upper_pin.mcap"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if log.exists() and log.stat().st_size > 400_000:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    read = read_log(log)
    assert read.truncated and read.summary is None and "torn" in str(read.damage)
    assert len(read["inputs"]) >= 1000 and read["inputs"].t[-1] > 1.0
    replayed = replay_log(log)
    assert replayed.identical and replayed.truncated and replayed.reproduced is None
    assert replayed.steps == len(read["inputs"]) and replayed.keyframes >= 2


def test_malformed_task_file_is_exit_2_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = (TASKS_DIR / "c_pull_upper_pin.toml").read_text()
    bad.write_text(text.replace("tolerance = 0.003", "tolerence = 0.003"))
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "check", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "bad.toml" in err and "tolerence" in err and "did you mean 'tolerance'" in err


def test_replay_of_a_missing_log_is_exit_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "replay", str(tmp_path / "none.mcap")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_fixture_from_points_captured_with_the_stylus_button(tmp_path: Path) -> None:
    """A line fixture captured with two button presses during the approach (Section 4.2)."""
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import ScriptedInputs, TaskRun
    from hapto_sim.tasks import load_task
    from hapto_sim.virtual_fixtures import GuidanceFixture

    text = (TASKS_DIR / "c_pull_upper_pin.toml").read_text()
    text = text.replace(
        'kind = "sloped_line"\nsites = ["upper_pin_axis"]\nheading = 3.14159265          '
        "# along -x, towards the arm\nlength = 0.10\nslope = 0.03                  "
        '# "slightly sloped" [rad]\n',
        'kind = "line"\ncapture = true\ncapture_phase = "approach"\n',
    )
    text = text.replace(
        't = 3.0\nsite = "upper_pin_axis"\noffset = [-0.05, 0.0, 0.04]\n',
        't = 3.0\nsite = "upper_pin_axis"\noffset = [-0.05, 0.0, 0.04]\nbutton = true\n',
    )
    text = text.replace(
        't = 5.0\nsite = "upper_pin_axis"\noffset = [0.0, 0.0, 0.04]\n',
        't = 5.0\nsite = "upper_pin_axis"\noffset = [0.0, 0.0, 0.04]\nbutton = true\n',
    )
    assert text.count("button = true") == 2 and "capture = true" in text
    path = tmp_path / "capture.toml"
    path.write_text(text)
    task = load_task(path)
    run = TaskRun(task)
    source = ScriptedInputs(run)
    try:
        with installed():
            for _ in range(7600):  # into the task phase (t = 7.5 s)
                inputs = source(run)
                assert inputs is not None
                run.advance_to(inputs.phase)
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
        captured = [e["data"]["slave"] for e in run.events if e["kind"] == "capture"]
        assert run.phase == "task" and len(captured) == 2 and run.failure is None
        line = run.built_fixtures["pull_line"]
        assert isinstance(line, GuidanceFixture)
        for point in captured:  # both captured points lie on the built line
            assert line.evaluate(point).distance < 1e-9
    finally:
        run.close()
