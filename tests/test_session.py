"""The session engine: honest outcomes, strict JSON, one score, replay, bounded memory."""

from __future__ import annotations

import json
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from _hslog import SessionLogWriter

from hapto_sim.cli import main
from hapto_sim.hydraulics import installed
from hapto_sim.logs import LogStream
from hapto_sim.logs.export import convert_hslog
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import (
    Command,
    Inputs,
    LogInputs,
    Session,
    SessionState,
    replay_log,
    score_result,
)
from hapto_sim.session.report import measures_markdown, score_markdown
from hapto_sim.tasks import TaskFileError, load_task
from hapto_sim.tasks.rubric import DEFAULT_RUBRIC

#: A task the operator fails by touching the insulator string with the hook.
TOUCH_TOML = """\
[task]
name = "touch_string"
title = "Touch the string"
description = "Drive the hook into the insulator string."
scene = "liveline/scene_hook.xml"
tool = "hook"
timeout = {timeout}

[mapping]
scale = 5.0
rotation = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
offset = [2.35, 0.0, 1.6]

[groups]
arm = ["turret_link", "upper_arm_link", "forearm_link", "wrist_pitch_link", "wrist_yaw_link",
       "tool_roll_link", "hotstick_link", "hook_hook"]
energised = ["string", "yoke", "liveline"]

[[phases]]
name = "reach"
instructions = "Reach for the string."

[[phases]]
name = "back"
instructions = "Back away."

[[success]]
name = "backed_away"
kind = "site_near"
site_a = "hook_tool_tip"
site_b = "hook_tool_tip"
max = 1.0
when = "end"
phase = "back"

[[failure]]
kind = "collision"
name = "arm_hits_energised"
group_a = "arm"
group_b = "energised"
"""


def strict_loads(text: str) -> object:
    """json.loads that rejects NaN and Infinity (as a browser's or CI's parser does)."""

    def reject(constant: str) -> None:
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=reject)


@pytest.fixture
def touch_task(tmp_path: Path) -> Path:
    path = tmp_path / "touch_string.toml"
    path.write_text(TOUCH_TOML.format(timeout=20))
    return path


def reach_for_the_string(session: Session, steps: int = 6000) -> None:
    """Move the hand forward (world +x) until the session ends."""
    with installed():
        for k in range(steps):
            session.step(Inputs(np.array([0.0, 0.06 * min(k / 3000, 1.0), 0.0])))
            if session.ended:
                return


# -- honest outcomes ---------------------------------------------------------------------------


def test_time_out_is_failed_with_the_phase_and_strict_json(tmp_path: Path) -> None:
    """c_pull_upper_pin with a 5 s timeout: failed (exit 1), 'time-out in phase approach',
    the never-reached predicate is null, the JSON is strict, the score is below the pass mark;
    its log replays to exactly the same outcome."""
    text = (
        (TASKS_DIR / "c_pull_upper_pin.toml").read_text().replace("timeout = 30.0", "timeout = 5")
    )
    task = tmp_path / "short.toml"
    task.write_text(text)
    out = tmp_path / "logs"
    cmd = [sys.executable, "-m", "hapto_sim.cli", "check", str(task), "--json", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    (entry,) = strict_loads(proc.stdout)["tasks"]  # type: ignore[index]
    assert entry["completed"] is False and entry["passed"] is False
    assert entry["failure_reason"].startswith("time-out in phase 'approach' after 5.0 s")
    pin = next(p for p in entry["predicates"] if p["name"] == "pin_out")
    assert pin["value"] is None and pin["detail"] == "not reached (phase 'task' never ran)"
    score = entry["score"]
    assert score["total"] < score["pass_mark"] and score["parts"]["completion"]["points"] == 0
    assert set(score["parts"]["time"]) >= {"points", "max", "measured"}
    assert any(e["kind"] == "failure" for e in entry["events"])
    # The replay gives the same outcome, strict JSON too.
    log = out / "c_pull_upper_pin.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "replay", str(log), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    replayed = strict_loads(proc.stdout)
    assert replayed["identical"] and replayed["reproduced"]  # type: ignore[index]
    (again,) = replayed["tasks"]  # type: ignore[index]
    for key in ("completed", "failure_reason", "score", "duration", "max_path_deviation"):
        assert again[key] == entry[key], key


def test_collision_is_the_reason_and_the_log_rescores_to_the_page(
    touch_task: Path, tmp_path: Path
) -> None:
    """A browser-like session (inputs every period) touches the string: failed with the
    collision of the two groups; its log re-scored headless gives exactly the score and report
    the session showed."""
    session = Session(load_task(touch_task), log_dir=tmp_path, log_prefix="page_")
    session.start()
    reach_for_the_string(session)
    try:
        assert session.state is SessionState.FAILED
        assert session.reason.startswith("arm_hits_energised: contact between 'arm' and ")
        assert "hook_hook vs string" in session.reason
        shown = session.score()
        assert shown is not None and shown.total < shown.pass_mark
        page_score, page_table = shown.as_dict(), score_markdown(session)
        assert session.result is not None
        page_report = measures_markdown(session.result)
    finally:
        session.close()
    (log,) = tmp_path.glob("page_touch_string.mcap")
    replayed = replay_log(log)
    assert replayed.identical and replayed.reproduced
    assert replayed.result.score is not None
    assert replayed.result.score.as_dict() == page_score
    assert replayed.result.score.markdown() == page_table
    assert measures_markdown(replayed.result) == page_report


def test_no_score_before_the_start_and_a_failed_run_cannot_pass(touch_task: Path) -> None:
    session = Session(load_task(touch_task))
    try:
        assert session.score() is None and "–" in score_markdown(session)
        session.start()
        with installed():
            session.step(Inputs(np.zeros(3)))
        live = session.score()
        assert live is not None and not live.passed  # running: completion not earned yet
        session.command(Command.FINISH)  # the success predicate's phase never ran
        assert session.state is SessionState.FAILED
        assert "backed_away: not reached (phase 'back' never ran)" in session.reason
        score = session.score()
        assert score is not None and not score.passed
        assert score.part("completion").points == 0.0
        assert score.total <= DEFAULT_RUBRIC.total_points - DEFAULT_RUBRIC.completion
    finally:
        session.close()


def test_phases_to_the_end_pass_and_pause_freezes_time(touch_task: Path) -> None:
    session = Session(load_task(touch_task))
    try:
        session.start()
        with installed():
            for _ in range(50):
                session.step(Inputs(np.zeros(3)))
            session.pause()
            t = session.elapsed
            assert not session.step(Inputs(np.zeros(3))) and session.elapsed == t
            session.step(Inputs(np.zeros(3), commands=(Command.START,)))  # resume
            session.step(Inputs(np.zeros(3), commands=(Command.NEXT_PHASE,)))
            assert session.phase == "back"
            session.step(Inputs(np.zeros(3), commands=(Command.NEXT_PHASE,)))
        assert session.state is SessionState.PASSED, session.reason
        assert session.result is not None and session.result.completed
        assert session.result.score is not None and session.result.score.passed
    finally:
        session.close()


# -- the check command -------------------------------------------------------------------------


def test_check_on_a_folder_without_tasks_and_a_bad_seed_are_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", str(tmp_path)]) == 2
    assert "no task files" in capsys.readouterr().err
    assert main(["check", str(TASKS_DIR), "--seed", "-1"]) == 2  # before any run starts
    err = capsys.readouterr().err
    assert "--seed" in err and len(err.strip().splitlines()) == 1


# -- the score ---------------------------------------------------------------------------------


def test_the_rubric_comes_from_the_task_file(touch_task: Path, tmp_path: Path) -> None:
    text = TOUCH_TOML.format(timeout=20) + "\n[score]\npass_mark = 65\ncollisions = { zero = 2 }\n"
    path = tmp_path / "rubric.toml"
    path.write_text(text)
    task = load_task(path)
    assert task.score.pass_mark == 65 and task.score.collisions.zero == 2
    assert task.score.collisions.points == DEFAULT_RUBRIC.collisions.points  # the default kept
    session = Session(task)
    session.start()
    reach_for_the_string(session)
    try:
        assert session.result is not None
        score = score_result(session.result, task.score, task.timeout)
        default = score_result(session.result, DEFAULT_RUBRIC, task.timeout)
        assert score.part("collisions").points < default.part("collisions").points
        assert "lost" in score.part("collisions").why
    finally:
        session.close()
    bad = tmp_path / "bad.toml"
    bad.write_text(TOUCH_TOML.format(timeout=20) + "\n[score]\ncompletion = 5\npass_mark = 50\n")
    with pytest.raises(TaskFileError, match=r"bad\.toml: score: completion \(5 points\) must gate"):
        load_task(bad)
    bad.write_text(TOUCH_TOML.format(timeout=20) + '\n[score]\npass_mark = "high"\n')
    with pytest.raises(TaskFileError, match=r"score\.pass_mark: expected a number"):
        load_task(bad)
    bad.write_text(TOUCH_TOML.format(timeout=20) + "\n[score]\ntime = { ful = 0.2 }\n")
    with pytest.raises(TaskFileError, match=r"score\.time\.ful: unknown key 'ful'.*'full'"):
        load_task(bad)


# -- logs --------------------------------------------------------------------------------------


def test_old_logs_read_the_clutch_as_engaged(tmp_path: Path) -> None:
    """Session format 1 logged ``clutch`` = engaged; converted to MCAP it is read as
    clutch_pressed = not it."""
    path = tmp_path / "old.hslog"
    meta = {"task": "x", "timestep": 0.001, "state_layout": {"qpos": 1, "qvel": 1, "act": 0}}
    with SessionLogWriter(
        path, {"hand": 3, "button": 1, "clutch": 1, "phase": 1, "state": 2}, meta
    ) as w:
        for k, engaged in enumerate((1.0, 0.0, 1.0)):
            w.append(k * 1e-3, hand=np.zeros(3), button=0.0, clutch=engaged, phase=0.0,
                     state=np.zeros(2))  # fmt: skip
        w.close({})
    convert_hslog(path, tmp_path / "old.mcap")
    with LogStream(tmp_path / "old.mcap") as stream:
        source = LogInputs(stream)
        pressed = [source(None).clutch_pressed for _ in range(3)]  # type: ignore[arg-type, union-attr]
        assert source(None) is None  # type: ignore[arg-type]
    assert pressed == [False, True, False]


def test_replay_from_a_key_frame_matches_the_run_and_the_task_travels_in_the_log(
    touch_task: Path, tmp_path: Path
) -> None:
    """`replay --from T` resumes at the last key frame at or before T (the full MuJoCo and
    engine state restored there) and matches the original from there: every later key frame,
    the final state, the outcome and the measures. The log carries its task file: replay says
    when the file on disk has changed or is gone, and replays the copy."""
    logs = tmp_path / "logs"
    session = Session(load_task(touch_task), log_dir=logs)
    session.start()
    reach_for_the_string(session)
    session.close()
    assert session.state is SessionState.FAILED
    (log,) = logs.glob("*.mcap")
    full = replay_log(log)
    assert full.identical and full.reproduced and full.start == 0.0 and full.task_note is None
    end = full.result.duration
    assert end > 2.0 and full.keyframes == int(end) + 1  # one a second and the final one

    def outcome(r: object) -> dict:
        d = r.result.as_dict()  # type: ignore[attr-defined]
        d.pop("wall_time")
        return d

    for t in (1.5, end - 0.05):
        part = replay_log(log, start=t)
        assert part.start == pytest.approx(np.floor(t), abs=1e-9), t
        assert part.identical and part.reproduced, t
        assert part.keyframes == full.keyframes - round(part.start)
        assert part.steps == full.steps - round(part.start * 1000)
        assert outcome(part) == outcome(full)
    assert main(["replay", str(log), "--from", "nan"]) == 2
    touch_task.write_text(touch_task.read_text() + "# edited after the run\n")
    changed = replay_log(log)
    assert "has changed since the run" in str(changed.task_note) and changed.identical
    touch_task.unlink()
    gone = replay_log(log, start=1.2)
    assert "is gone" in str(gone.task_note) and gone.identical and gone.reproduced


# -- memory ------------------------------------------------------------------------------------


def test_a_running_session_keeps_nothing_per_step(touch_task: Path, tmp_path: Path) -> None:
    """Python allocations do not grow with the steps of a running, logged session."""
    session = Session(load_task(touch_task), log_dir=tmp_path)
    session.start()
    try:
        with installed():
            hand = np.array([0.0, 0.0, 0.01])
            for _ in range(1500):  # warm up: caches, the log's buffer
                session.step(Inputs(hand))
            tracemalloc.start()
            for _ in range(500):
                session.step(Inputs(hand))
            assert session.run.log is not None
            session.run.log.flush()  # the open chunk (up to 1 s of records) is written out
            first, _ = tracemalloc.get_traced_memory()
            for _ in range(3000):
                session.step(Inputs(hand))
            session.run.log.flush()
            second, _ = tracemalloc.get_traced_memory()
            tracemalloc.stop()
        assert session.state is SessionState.RUNNING
        # < 21 B per step: what stays is MCAP's index entry of each chunk (one a second)
        assert second - first < 64_000, second - first
    finally:
        session.close()


# -- ui/ only renders --------------------------------------------------------------------------


def test_ui_only_renders_and_forwards() -> None:
    """Nothing in hapto_sim/ui writes data.ctrl, steps the model or the hydraulics, walks
    contacts, maps between master and world, or looks up model names; panel does not import
    the app (no import circle)."""
    import ast

    ui = Path(__file__).resolve().parents[1] / "hapto_sim" / "ui"
    forbidden_attrs = {"ctrl", "mj_step", "contact", "ncon", "to_master", "to_slave",
                       "mj_name2id", "hydraulics", "set_engaged"}  # fmt: skip
    for path in sorted(ui.glob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                assert node.attr not in forbidden_attrs, f"{path.name}:{node.lineno} .{node.attr}"
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert not node.value.endswith("_joint"), f"{path.name}:{node.lineno}"
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("hapto_sim.hydraulics"), path.name
                if path.name == "panel.py":
                    assert node.module != "hapto_sim.ui.app", "panel imports app: a circle"
