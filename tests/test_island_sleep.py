"""MuJoCo's island sleep in the work scenes (hapto_sim.island_sleep): only the resting hardware
sleeps, and a run resumed from a key frame taken while it slept continues bit for bit."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from hapto_sim import island_sleep
from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import replay_log
from hapto_sim.session.headless import _resume_frame, run_task
from hapto_sim.tasks import load_task
from hapto_sim.teleop import TeleopConfig, TeleopLoop, compile_work_scene

TASK = TASKS_DIR / "b_insert_upper_pin.toml"
ASLEEP_AT = 1.0  # [s] the hardware has settled on its seats and sleeps; the tool is on its way


def _sleep_records(engine: Any) -> Iterator[dict[str, Any]]:
    """The :class:`~hapto_sim.island_sleep.SleepRecord` values in a key frame's engine state."""
    if isinstance(engine, dict):
        if engine.get("$o") == "hapto_sim.island_sleep:SleepRecord":
            yield engine["v"]
        for v in engine.values():
            yield from _sleep_records(v)
    elif isinstance(engine, list):
        for v in engine:
            yield from _sleep_records(v)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    task = load_task(TASK)
    out = tmp_path_factory.mktemp("sleep")
    assert run_task(task, out_dir=out).completed
    return out / f"{task.name}.mcap"


@pytest.mark.parametrize("tool", ["hook", "u_tool", "socket_wrench"])
def test_only_the_resting_hardware_sleeps(tool: str) -> None:
    """Sleep is on in every work scene; the arm (actuated) may never sleep, the hardware may, and
    held still it does, while the arm stays awake."""
    model = compile_work_scene(tool)
    assert island_sleep.enabled(model)
    arm = model.body_treeid[model.body("turret_link").id]
    hardware = model.body_treeid[model.body("string").id]
    assert arm != hardware and model.ntree == 2
    assert model.tree_sleep_policy[arm] == mujoco.mjtSleepPolicy.mjSLEEP_AUTO_NEVER
    assert model.tree_sleep_policy[hardware] == mujoco.mjtSleepPolicy.mjSLEEP_AUTO_ALLOWED
    loop = TeleopLoop(model, config=TeleopConfig())
    hold = np.tile(loop.device.position, (500, 1))
    loop.run(hold)
    d = loop.data
    assert d.tree_asleep[hardware] >= 0 and d.tree_asleep[arm] < 0
    rec = loop.hydraulics.sleep
    assert rec.time == d.time and rec.asleep == d.tree_asleep.tolist()
    loop.close()


@pytest.mark.parametrize("compiled", [True, False])
def test_a_step_leaves_a_running_loop_alone(compiled: bool) -> None:
    """In a run stepped on (no key frame set back), :meth:`SleepRecord.resume` never acts: the
    Python step asks it before every step, the compiled step makes the same test in C and
    never asks it."""
    config = TeleopConfig(compiled_step=compiled)
    loop = TeleopLoop(compile_work_scene("hook"), config=config)
    calls = []
    rec = loop.hydraulics.sleep
    original = rec.resume
    rec.resume = lambda m, d: calls.append(original(m, d)) or False  # type: ignore[method-assign]
    hold = np.tile(loop.device.position, (300, 1))
    with callbacks.installed():
        loop.run(hold)
        for k in range(50):
            loop.step(hold[k])
    assert loop.data.tree_asleep.max() >= 0  # the hardware slept
    assert not any(calls)
    if compiled:
        assert loop._fast is not None and loop._fast.periods == 350 and not calls
    else:
        assert len(calls) == 350
    loop.close()


def test_a_replay_from_a_key_frame_taken_while_the_hardware_slept_is_bitwise(
    log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frame = _resume_frame(log, ASLEEP_AT)
    assert frame is not None
    records = list(_sleep_records(frame.engine))
    assert len(records) == 1 and max(records[0]["asleep"]["$l"]) >= 0  # a tree slept
    part = replay_log(log, start=ASLEEP_AT)
    assert part.identical and part.reproduced and part.start == pytest.approx(ASLEEP_AT)
    assert replay_log(log).identical
    # Without putting the trees back to sleep, the resumed run wakes the hardware and differs.
    monkeypatch.setattr(island_sleep.SleepRecord, "resume", lambda self, m, d: False)
    assert not replay_log(log, start=ASLEEP_AT).identical


def test_a_log_from_before_the_scenes_slept_replays_awake(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run with island sleep off (as every run before the work scenes slept) records
    ``island_sleep: false`` and replays bit for bit with its trees awake; replayed with sleep it
    would differ. A header without the key (every older log) replays awake."""
    from hapto_sim.logs import LogStream
    from hapto_sim.session import ScriptedInputs, Session, SessionState, headless

    task = load_task(TASK)
    session = Session(task, log_dir=tmp_path, block_periods=10, island_sleep=False)
    assert not island_sleep.enabled(session.run.model)
    session.start()
    source = ScriptedInputs(session.run)
    with callbacks.installed():
        while session.state is SessionState.RUNNING:
            if headless.step_source(session, source) == 0:  # the script ran dry
                session.end_step()
    assert session.result is not None and session.result.completed
    session.close()
    log = tmp_path / f"{task.name}.mcap"
    with LogStream(log) as stream:
        assert stream.meta["island_sleep"] is False
    assert replay_log(log).identical
    assert headless._replay_sleep(TASK, {}) is False
    assert headless._replay_sleep(TASK, {"island_sleep": True}) is True
    with pytest.raises(Exception, match="island_sleep"):
        headless._replay_sleep(TASK, {"island_sleep": 1})
    monkeypatch.setattr(headless, "_replay_sleep", lambda path, meta: True)
    assert not replay_log(log).identical
