"""The session engine's block step (TaskRun.step_block) against the period-by-period reference:
the vectorised pieces it is built from, the same outcome of a task, replays in the log's mode."""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from hapto_sim.hydraulics import callbacks, compile_model
from hapto_sim.logs import LogStream, read_log
from hapto_sim.logs.layout import observation_vector, observations
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import Session, SessionState, replay_log
from hapto_sim.session.headless import _replay_block, run_task
from hapto_sim.session.inputs import ScriptedInputs
from hapto_sim.session.run import _TIP, TaskRun
from hapto_sim.tasks import load_task
from hapto_sim.tasks.operator import ScriptedOperator
from hapto_sim.tasks.predicates import ForbiddenEntry, ValveSaturation
from hapto_sim.tasks.spec import ForbiddenEntrySpec, ValveSaturationSpec
from hapto_sim.teleop.loop import _record_from_row
from hapto_sim.virtual_fixtures import CapsuleRegion, CirclePath, LinePath, PolylinePath

TASK = TASKS_DIR / "b_insert_upper_pin.toml"


@pytest.mark.parametrize("name", sorted(p.stem for p in TASKS_DIR.glob("*.toml")))
def test_the_script_of_a_block_is_bitwise_the_scripts_periods(name: str) -> None:
    """ScriptedOperator.hands / buttons / clutches / phase_indices give, for a whole block of
    times, bitwise what hand / button / clutch_pressed / phase give one time at a time."""
    task = load_task(TASKS_DIR / f"{name}.toml")
    for spec in task.steps or (task,):
        if spec.operator is None:
            continue
        run = TaskRun(spec)
        try:
            op = ScriptedOperator(
                spec.operator, run.loop.clutched_mapping.mapping, run.resolve_site, run.seed
            )
            end = op.end_time + 12.0  # past the noise table too
            t = np.arange(int(end * 1000)) * 1e-3
            t = t[::7]
            hands = op.hands(t)
            assert np.array_equal(hands, np.array([op.hand(float(x)) for x in t]))
            # a window within the noise table (as the session's 1000-period windows mostly
            # are: no masks), one across a waypoint
            for window in (t[(t > 1.0) & (t < 2.0)], t[(t > 0.5) & (t < op.times[1] + 0.5)]):
                want = np.array([op.hand(float(x)) for x in window])
                assert np.array_equal(op.hands(window), want)
            assert op.buttons(t).tolist() == [op.button(float(x)) for x in t]
            assert op.clutches(t).tolist() == [op.clutch_pressed(float(x)) for x in t]
            tags = [None if i < 0 else op.phase_starts[i][0] for i in op.phase_indices(t)]
            assert tags == [op.phase(float(x)) for x in t]
        finally:
            run.close()


def test_path_distances_match_the_closest_point_queries() -> None:
    rng = np.random.default_rng(3)
    paths = [
        LinePath([0.0, 0.0, 0.0], [0.1, 0.02, -0.01]),
        CirclePath([0.0, 0.1, 0.0], 0.05, normal=[0.2, 0.1, 1.0]),
        PolylinePath([[0, 0, 0], [0.05, 0, 0], [0.05, 0.04, 0.01], [0.1, 0.04, 0.0]]),
    ]
    points = rng.normal(0.0, 0.08, (200, 3))
    points[0] = [0.0, 0.1, 0.0]  # a circle's centre: every circle point is closest
    for path in paths:
        one = []
        for a in points:
            delta = path.closest(a)[0] - a
            one.append(math.sqrt(float(delta @ delta)))
        assert np.allclose(path.distances(points), one, rtol=0.0, atol=1e-14), type(path)


def test_block_predicates_count_every_period() -> None:
    model = compile_model(load_task(TASK).scene)
    """The valve saturation and the forbidden entry take a block's rows: every period counts
    (the Lipschitz bound skips only tips that cannot change the outcome)."""
    valves = np.zeros((10, 6))
    valves[[2, 7], 3] = 10.0
    block = ValveSaturation(ValveSaturationSpec(name="v", max_fraction=0.1), model)
    block.update(None, 0.0, {"valve_voltages": valves})  # type: ignore[arg-type]
    one = ValveSaturation(ValveSaturationSpec(name="v", max_fraction=0.1), model)
    for row in valves:
        one.update(None, 0.0, {"valve_voltages": row})  # type: ignore[arg-type]
    assert (block.samples, block.saturated) == (one.samples, one.saturated) == (10, 2)
    assert block.holding() == one.holding() and block.result() == one.result()

    region = CapsuleRegion([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1)
    spec = ForbiddenEntrySpec(name="keep_out", fixtures=["r"])
    tips = np.column_stack([np.full(10, 0.5), np.linspace(0.3, 0.05, 10), np.zeros(10)])
    times = np.arange(10) * 1e-3
    block_fe, one_fe = ForbiddenEntry(spec, model), ForbiddenEntry(spec, model)
    extra = {"regions": {"r": region}, "times": times}
    block_fe.update(None, 0.009, {**extra, "tool_tip": tips})  # type: ignore[arg-type]
    for tip, t in zip(tips, times, strict=True):
        one_fe.update(None, float(t), {**extra, "tool_tip": tip})  # type: ignore[arg-type]
    assert block_fe.holding() and one_fe.holding()
    assert block_fe.first == one_fe.first and block_fe.depth == one_fe.depth
    far = ForbiddenEntry(spec, model)
    far.update(None, 0.0, {**extra, "tool_tip": tips + [0.0, 0.5, 0.0]})  # type: ignore[arg-type]
    assert not far.holding() and far.depth == pytest.approx(-(0.55 - 0.1))


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, object]:
    task = load_task(TASK)
    out = {}
    for block in (1, 10):
        logs = tmp_path_factory.mktemp(f"block{block}")
        out[block] = (run_task(task, out_dir=logs, block_periods=block), logs / f"{task.name}.mcap")
    return out


def test_a_task_in_blocks_matches_the_period_by_period_run(two_runs: dict) -> None:
    """The same completion and score, phase times within one block (a phase ended by its
    duration ends at its exact period), the per-period maxima and sums within 1 %."""
    (per, _), (blk, _) = two_runs[1], two_runs[10]
    assert per.completed and blk.completed
    assert blk.duration == pytest.approx(per.duration, abs=0.0105)
    for name, t in per.phase_times.items():
        assert blk.phase_times[name] == pytest.approx(t, abs=0.0105), name
    for key in ("max_path_deviation", "max_master_deviation", "max_haptic_force"):
        assert getattr(blk, key) == pytest.approx(getattr(per, key), rel=0.01), key
    assert blk.mean_haptic_force == pytest.approx(per.mean_haptic_force, rel=0.02)
    assert blk.valve_saturation_fraction == pytest.approx(per.valve_saturation_fraction, abs=1e-3)
    assert blk.min_clearance == pytest.approx(per.min_clearance, abs=1e-3)
    assert blk.score is not None and per.score is not None
    assert blk.score.total == pytest.approx(per.score.total, abs=0.5)


def test_logs_record_their_block_size_and_replay_in_it(two_runs: dict, tmp_path: Path) -> None:
    """A log records the block size it ran with and replays in it (bitwise, key frame by key
    frame, also from a key frame); a log without the key replays period by period."""
    for block in (1, 10):
        result, log = two_runs[block]
        with LogStream(log) as stream:
            assert stream.meta["block_periods"] == block
        replayed = replay_log(log)
        assert replayed.identical and replayed.reproduced, block
        assert replayed.keyframes == int(result.duration) + 1
        assert replayed.result.max_haptic_force == result.max_haptic_force
    part = replay_log(two_runs[10][1], start=7.3)
    assert part.identical and part.reproduced and part.start == pytest.approx(7.0)
    assert _replay_block(TASK, {}) == 1
    with pytest.raises(Exception, match="block_periods"):
        _replay_block(TASK, {"block_periods": 0})


def test_a_block_session_is_stepped_in_blocks() -> None:
    """A session that steps in blocks refuses the per-period step (its log would not replay);
    the bilateral mode steps period by period whatever is asked."""
    task = load_task(TASK)
    session = Session(task, block_periods=10)
    try:
        session.start()
        src = ScriptedInputs(session.run)
        with pytest.raises(Exception, match="step_block"):
            session.step(src(session.run))  # type: ignore[arg-type]
    finally:
        session.close()
    bilateral = Session(task, block_periods=10, bilateral=True)
    try:
        assert bilateral.run.block_periods == 1
    finally:
        bilateral.close()


def test_the_recorder_writes_a_block_as_its_steps(tmp_path: Path) -> None:
    """SessionRecorder.steps writes the same /inputs as step() per period, observations (from
    an observation_vector) with the numbers observations() gives, rounded as the topics say,
    and key frames at the same steps."""
    task = load_task(TASK)
    rng = np.random.default_rng(5)
    rows = rng.normal(0.0, 0.3, (2000, 66))
    rows[:, 49:55] = rows[:, 49:55] > 0.0
    hands = rng.normal(0.0, 0.05, (2000, 3))
    buttons = (np.arange(2000) % 13 == 0).astype(float)
    pressures, objects, felt = np.full(12, 1.5e6), np.array([0.01]), np.zeros(3)

    def as_dict(row: np.ndarray) -> dict:
        return observations(
            _record_from_row(row), master_velocity=row[55:58], pressures=pressures,
            objects=objects, felt_force=felt,
        )  # fmt: skip

    def as_vector(row: np.ndarray) -> np.ndarray:
        return observation_vector(row, pressures=pressures, objects=objects, felt_force=felt)

    logs = {}
    for block in (1, 10):
        run = TaskRun(task, block_periods=block, log_path=tmp_path / f"b{block}.mcap")
        rec = run.log
        assert rec is not None
        try:
            for k0 in range(0, 2000, block):
                t = np.arange(k0, k0 + block) * 1e-3
                sl = slice(k0, k0 + block)
                if block == 1:
                    rec.step(
                        k0, float(t[0]), hand=hands[k0], button=bool(buttons[k0]),
                        clutch_pressed=False, phase=1, observe=partial(as_dict, rows[k0]),
                    )  # fmt: skip
                else:
                    rec.steps(
                        k0, t, hand=hands[sl], button=buttons[sl],
                        clutch_pressed=np.zeros(block), phase=1,
                        observe=partial(as_vector, rows[k0 + block - 1]),
                    )  # fmt: skip
        finally:
            run.close_log({})
            run.close()
        logs[block] = read_log(tmp_path / f"b{block}.mcap")
    per, blk = logs[1], logs[10]
    for key in ("hand", "button", "clutch_pressed", "phase"):
        np.testing.assert_array_equal(per["inputs"][key], blk["inputs"][key])
    np.testing.assert_array_equal(per["inputs"].t, blk["inputs"].t)
    assert [k.step for k in per.keyframes] == [k.step for k in blk.keyframes]
    # Observations: period by period at k % 10 == 0, in blocks at the block's last period.
    assert len(per["slave"]) == len(blk["slave"]) == 200
    np.testing.assert_array_equal(blk["slave"]["tip"], np.round(rows[9::10, 19:22], 7))
    np.testing.assert_array_equal(per["slave"]["tip"], np.round(rows[0::10, 19:22], 7))
    np.testing.assert_array_equal(blk["master"]["velocity"], np.round(rows[9::10, 55:58], 6))
    np.testing.assert_array_equal(blk["slave"]["pressures"][0], pressures)


def _drive(task, logs: Path, room: str) -> object:
    """The scripted operator through Session.step_block, each call given up to
    ``Session.<room>()`` periods (block_room: one block; batch_room: a batch)."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.session import SessionState

    session = Session(task, log_dir=logs, block_periods=10)
    try:
        session.start()
        src = ScriptedInputs(session.run)
        with callbacks.installed():
            while session.state is SessionState.RUNNING:
                block = src.block(session.run, getattr(session, room)())
                if block is None:
                    session.end_step()
                    break
                src.consume(session.step_block(block))
        return session.result
    finally:
        session.close()


def _timed_phases(tmp_path: Path) -> Path:
    """b_insert_upper_pin with its approach ended by a duration (not at a block boundary) and
    its return by a success predicate."""
    text = TASK.read_text()
    text = text.replace('include = ["', f'include = ["{TASKS_DIR}/')
    text = text.replace(
        'fixtures = ["conductor_keepout"]\n',
        'fixtures = ["conductor_keepout"]\nuntil = "duration"\nduration = 4.9876\n',
        1,
    )
    text = text.replace(
        'instructions = "Lift the hook out of the eye and back away."',
        'instructions = "Lift."\nuntil = "predicate"\npredicate = "lifted"',
    )
    text += """
[[success]]
name = "lifted"
kind = "joint_displacement"
joint = "upper_pin_slide"
min = -0.05
when = "any"
"""
    path = tmp_path / "timed.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["b_insert_upper_pin", "a_loosen_nut", "timed"])
def test_a_batch_of_blocks_is_bitwise_its_blocks_one_by_one(name: str, tmp_path: Path) -> None:
    """Session.step_block given a batch (up to BATCH_PERIODS, the headless drivers) runs
    exactly what it runs given one block at a time (serve): the same result, bit for bit, and
    the same log (inputs, observations, key frames with the engine's state). Also with phases
    ended by a duration and by a success predicate, and with button captures."""
    path = _timed_phases(tmp_path) if name == "timed" else TASKS_DIR / f"{name}.toml"
    task = load_task(path)
    out = {}
    for room in ("block_room", "batch_room"):
        (tmp_path / room).mkdir()
        res = _drive(task, tmp_path / room, room)
        out[room] = (res, read_log(tmp_path / room / f"{task.name}.mcap"))
    (one, log1), (many, log2) = out["block_room"], out["batch_room"]
    a, b = one.as_dict(), many.as_dict()  # type: ignore[attr-defined]
    for d in (a, b):
        d.pop("wall_time"), d.pop("log")
    assert a == b
    for topic in ("inputs", "master", "slave", "hardware"):
        np.testing.assert_array_equal(log1[topic].table, log2[topic].table, err_msg=topic)
    assert [k.step for k in log1.keyframes] == [k.step for k in log2.keyframes]
    for k1, k2 in zip(log1.keyframes, log2.keyframes, strict=True):
        assert k1.engine == k2.engine
        for c in k1.mujoco:
            np.testing.assert_array_equal(k1.mujoco[c], k2.mujoco[c])
    assert [(e.t, e.kind) for e in log1.events] == [(e.t, e.kind) for e in log2.events]


def _script_to_its_end(session: Session) -> None:
    """Start ``session`` and step it with its task's script as the headless tools do
    (``step_source``) until the script or the session ends."""
    from hapto_sim.session import SessionState
    from hapto_sim.session.headless import step_source

    session.start()
    src = ScriptedInputs(session.run)
    with callbacks.installed():
        while session.state is SessionState.RUNNING and step_source(session, src):
            pass


@pytest.mark.parametrize("timeout", [5, 5.0005, 4.9995])
def test_a_time_out_at_a_batchs_end_fails_the_run_as_period_by_period(
    timeout: float, tmp_path: Path
) -> None:
    """A time-out that falls in a batch's last period (5 s: 5000 periods), one period into
    the next batch and one period before its end: the block step fails the run after the same
    period, with the same result, as the period-by-period engine."""
    text = (TASKS_DIR / "c_pull_upper_pin.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(text.replace("timeout = 30.0", f"timeout = {timeout}"))
    task = load_task(path)
    results = []
    for block in (1, 10):
        session = Session(task, block_periods=block)
        try:
            _script_to_its_end(session)
            res = session.result.as_dict()  # type: ignore[union-attr]
            timeout_result = next(p for p in res["predicates"] if p["kind"] == "timeout")
            keys = ("completed", "failure_reason", "duration", "phase_times", "events")
            results.append(({k: res[k] for k in keys}, timeout_result))
        finally:
            session.close()
    assert results[0] == results[1]  # (the other predicates: per block against per period)
    assert results[0][0]["failure_reason"].startswith("time-out")


def test_regions_signed_distances_are_the_pointwise_ones() -> None:
    """Region.signed_distances (forbidden entry's closest approach, once per batch) equals
    signed_distance point by point, for the vectorised shapes and the default."""
    from hapto_sim.virtual_fixtures import BoxRegion, SphereRegion

    rng = np.random.default_rng(8)
    pts = rng.normal(0.0, 0.3, (64, 3))
    regions = [
        CapsuleRegion([0.1, -0.2, 0.0], [0.0, 0.3, 0.1], 0.05),
        CapsuleRegion([0.1, 0.1, 0.1], [0.1, 0.1, 0.1], 0.05),  # a sphere
        SphereRegion([0.0, 0.1, -0.1], 0.2),
        BoxRegion([0.0, 0.0, 0.1], [0.1, 0.2, 0.05]),
    ]
    for region in regions:
        want = np.array([region.signed_distance(p) for p in pts])
        np.testing.assert_allclose(region.signed_distances(pts), want, rtol=0, atol=1e-15)


def test_regions_signed_distance_lists_are_bitwise_the_vectorised_ones() -> None:
    """Region.signed_distance_list (plain floats, forbidden entry's once-a-batch closest
    approach of a few tips) is bit for bit Region.signed_distances, also at a capsule's ends
    (the projection clamped, or exactly on an end's plane) and at its axis."""
    from hapto_sim.virtual_fixtures import BoxRegion, SphereRegion

    rng = np.random.default_rng(9)
    start, end = np.array([2.6, -1.0, 1.192]), np.array([2.6, 1.0, 1.192])
    pts = np.concatenate(
        (
            rng.normal(0.0, 0.3, (200, 3)),
            start + rng.normal(0.0, 0.1, (50, 3)),
            rng.uniform(start, end, (50, 3)),
            start + [[0.0, 0.0, 0.05], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]],  # t exactly 0
            end + [[0.0, 0.0, -0.05], [0.0, 0.0, 0.0]],  # t exactly 1
        )
    )
    regions = [
        CapsuleRegion(start, end, 0.08),
        CapsuleRegion([0.1, -0.2, 0.0], [0.0, 0.3, 0.1], 0.05),
        CapsuleRegion([0.1, 0.1, 0.1], [0.1, 0.1, 0.1], 0.05),  # a sphere
        SphereRegion([0.0, 0.1, -0.1], 0.2),
        BoxRegion([0.0, 0.0, 0.1], [0.1, 0.2, 0.05]),
    ]
    for region in regions:
        got = region.signed_distance_list(pts.tolist())
        assert got == region.signed_distances(pts).tolist()
        assert all(type(x) is float for x in got)


def test_a_batchs_block_cuts_are_the_blocks_own(tmp_path: Path) -> None:
    """TaskRun._next_block (the block lengths from one _batch_cuts per batch) gives every
    block of a batch the length _block_length gives it from the block's own inputs: input
    changes (also on a block boundary), a phase asked for, a button press, a phase's duration
    and the time-out running out, from any period of the block grid."""
    run = TaskRun(load_task(_timed_phases(tmp_path)), block_periods=10)
    try:
        rng = np.random.default_rng(5)
        plan = run._plan()
        assert plan.duration == pytest.approx(4.9876)
        for trial in range(300):
            room = int(rng.integers(1, 101))
            buttons, clutch = np.zeros(room), np.zeros(room)
            phase = np.full(room, -1, dtype=int)
            for arr, values in (
                (buttons, (0.0, 1.0)),
                (clutch, (0.0, 1.0)),
                (phase, (-1, 0, 1, 2)),
            ):
                for _ in range(int(rng.integers(0, 4))):  # changes, some on the block grid
                    k = int(rng.choice([rng.integers(0, room), 10 * rng.integers(0, 11)]))
                    arr[min(k, room - 1) :] = rng.choice(values)
            run.steps = int(rng.integers(0, 10))
            run.phase_started = float(run.data.time) - 4.9876 + float(rng.uniform(0.0, 0.012))
            if trial % 7 == 0:
                run.phase_started = float(run.data.time)  # the duration is far
            b, c, p = buttons.tolist(), clutch.tolist(), phase.tolist()
            cuts = run._batch_cuts(b, c, p, room)
            steps0 = run.steps
            for j in range(room):
                run.steps = steps0 + j
                if j:  # the device's button as period j - 1 left it (its input)
                    run.loop.device.button = b[j - 1] != 0.0
                want = run._block_length(buttons[j:room], clutch[j:room], phase[j:room])
                assert run._next_block(j, room, b, cuts, plan) == want, (trial, j)
    finally:
        run.close()


def test_the_saturation_room_keeps_every_predicate_within_its_bound() -> None:
    """_saturation_room: up to that many more periods, all saturated, no valve-saturation
    predicate can hold (the engine then skips its check); a few more and one can."""
    from hapto_sim.session.run import _saturation_room

    model = compile_model(load_task(TASK).scene)
    rng = np.random.default_rng(11)
    for _ in range(500):
        f = float(rng.choice([0.0, 0.01, 0.05, 0.3, 0.9, rng.uniform(0.0, 0.99)]))
        p = ValveSaturation(ValveSaturationSpec(name="v", max_fraction=f), model)
        p.samples = int(rng.integers(0, 200_000))
        p.saturated = int(rng.integers(0, p.samples + 1))
        room = _saturation_room([p])
        for n in range(max(room - 3, 0), room + 1):
            assert not p.saturated + n > p.max_fraction * (p.samples + n)
        if room >= 0:
            n = room + 4
            assert p.saturated + n > p.max_fraction * (p.samples + n)
    assert _saturation_room([]) > 10**9


#: Extra predicates for test_the_block_judge_judges_every_kind_as_the_predicates_own on
#: b_insert_upper_pin's scene and script: every state predicate class and verdict rule (the
#: approach ends when the first holds) and a forbidden-entry predicate on one region twice and
#: another; with "zone" a region at the pin's eye, which the tip enters at the approach's end;
#: with "contact" two collision predicates between the pin and the hook (the contacts name the
#: hook first), which pushes it; with "saturation" a valve-saturation predicate that fires.
_EVERY_KIND = {
    "plain": """
[groups]
hook = ["hook_hook"]
pin = ["upper_pin"]

[[success]]
name = "hook_at_eye"
kind = "site_near"
site_a = "hook_tool_tip"
site_b = "upper_pin_eye"
max = 0.02
when = "any"

[[success]]
name = "pin_moved"
kind = "joint_displacement"
joint = "upper_pin_slide"
min = 0.01
abs = true
when = "any"

[[success]]
name = "yaw_turned"
kind = "joint_rotation"
joint = "wrist_yaw_joint"
min_deg = 0.5
abs = true
when = "any"

[[success]]
name = "hook_near_eye"
kind = "body_distance"
body_a = "hook_hook"
site = "upper_pin_eye"
max = 0.03
when = "any"

[[success]]
name = "hook_by_pin"
kind = "body_distance"
body_a = "hook_hook"
body_b = "upper_pin"
min = 0.01
max = 0.5
phase = "task"

[[success]]
name = "stick_moved"
kind = "body_displacement"
body = "hotstick_link"
min = 0.05
when = "any"

[[success]]
name = "stick_back"
kind = "body_displacement"
body = "hotstick_link"
axis = [1.0, 0.0, 0.0]
min = -0.01
when = "any"

[[fixtures]]
name = "far_zone"
type = "forbidden"
kind = "sphere"
points = [[2.2, 0.4, 1.5]]
radius = 0.05

[[failure]]
name = "tip_keeps_out"
kind = "forbidden_entry"
fixtures = ["conductor_keepout", "far_zone", "conductor_keepout"]
margin = 0.002
""",
    "zone": """
[[fixtures]]
name = "eye_zone"
type = "forbidden"
kind = "sphere"
points = [[2.443, -0.008, 1.78]]
radius = 0.02
""",
    "contact": """
[[failure]]
name = "pin_under_hook"
kind = "collision"
group_a = "pin"
group_b = "hook"

[[failure]]
name = "hook_deep_in_pin"
kind = "collision"
group_a = "hook"
group_b = "pin"
min_depth = 0.0005
""",
    "saturation": """
[[failure]]
name = "valves_busy"
kind = "valve_saturation"
threshold_v = 0.5
max_fraction = 0.3
""",
}


def _every_kind(tmp_path: Path, variant: str):  # type: ignore[no-untyped-def]
    """b_insert_upper_pin with _EVERY_KIND's "plain" predicates and ``variant``'s."""
    text = TASK.read_text().replace(
        '"shared/liveline.toml"', f'"{TASK.parent}/shared/liveline.toml"'
    )
    text = text.replace(
        'name = "approach"\n', 'name = "approach"\nuntil = "predicate"\npredicate = "hook_at_eye"\n'
    )
    path = tmp_path / f"every_kind_{variant}.toml"
    extra = _EVERY_KIND["plain"] + (_EVERY_KIND[variant] if variant != "plain" else "")
    if variant == "zone":
        extra = extra.replace('"far_zone", "conductor', '"eye_zone", "far_zone", "conductor')
    path.write_text(text + extra)
    return load_task(path)


_LOADED: list = []  # type: ignore[type-arg]


def _compiled_judging() -> bool:
    """Whether the compiled judging with its block judge is built (kept in _LOADED)."""
    from hapto_sim.tasks import predicates

    if not _LOADED:
        _LOADED.append(predicates.judge_kernels())
    return _LOADED[0] is not None and _LOADED[0].judge_block is not None


def _plain(x: object) -> object:
    """``x`` (a predicate's attributes) with arrays as lists and other objects (regions, the
    model, specs) as their class's name, for comparing two runs' predicates."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return type(x).__name__


def _judged(monkeypatch: pytest.MonkeyPatch, task, mode: str, periods: int) -> list[object]:  # type: ignore[no-untyped-def]
    """Every predicate's attributes (its state, the forbidden regions' anchors, ...) after
    every batch, and the results, of ``task`` run ``periods`` periods with the judging
    ``mode``: "block" the compiled block judge, "box" the library without it (the predicates'
    own _observe with the compiled tip box), "none" no library (the references)."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.session.headless import step_source
    from hapto_sim.tasks import predicates

    kernels = _LOADED[0]
    use = {"block": kernels, "box": kernels._replace(judge_block=None), "none": None}[mode]
    monkeypatch.setattr(predicates, "_kernels", [use])
    session = Session(task, block_periods=10)
    session.start()
    run, out = session.run, []
    source = ScriptedInputs(run)
    with callbacks.installed():
        while session.state is SessionState.RUNNING and run.steps < periods:
            if not step_source(session, source):
                break
            out.append((run.steps, run.failure, [_plain(vars(p)) for p in run.predicates]))
    out.append([dataclasses.astuple(r) for r in run.results()])
    session.close()
    return out


def test_the_compiled_judging_judges_as_its_references(monkeypatch: pytest.MonkeyPatch) -> None:
    """On a real task, the engine's compiled judging (tasks/_judge.c: the block judge, or
    without it the tips' box, and the saturated count, clearance's moves) leaves the
    predicates where their references do: after every batch the run's engine state (every
    predicate's attributes), the anchors and the results are bit for bit those of a run
    without the library; every block's tips' box is the tips' own."""
    from hapto_sim.tasks import predicates

    if not _compiled_judging():
        pytest.skip("the compiled judging is not built")
    boxes = {"box": 0, "block": 0}
    observe, block = ForbiddenEntry._observe_block, predicates.BlockJudge.block

    def checked(self, tips, times, regions, t, box=None):  # type: ignore[no-untyped-def]
        if box is not None:
            assert list(box) == [*tips.min(0).tolist(), *tips.max(0).tolist(), *tips[-1].tolist()]
            boxes["box"] += 1
        return observe(self, tips, times, regions, t, box)

    def judged(self, row, n):  # type: ignore[no-untyped-def]
        seen = block(self, row, n)
        tips = self._keep[2][row : row + n, _TIP]
        want = [*tips.min(0).tolist(), *tips.max(0).tolist(), *tips[-1].tolist()]
        assert self.out[:9] == want and self.time == self._keep[2][row + n - 1, 0]
        boxes["block"] += 1
        return seen

    monkeypatch.setattr(ForbiddenEntry, "_observe_block", checked)
    monkeypatch.setattr(predicates.BlockJudge, "block", judged)
    task = load_task(TASK)
    ref = _judged(monkeypatch, task, "none", 6000)
    assert _judged(monkeypatch, task, "block", 6000) == ref
    assert _judged(monkeypatch, task, "box", 6000) == ref
    assert boxes["box"] > 500 and boxes["block"] > 500


@pytest.mark.parametrize("variant", ["plain", "zone", "contact", "saturation"])
def test_the_block_judge_judges_every_kind_as_the_predicates_own(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, variant: str
) -> None:
    """The compiled block judge on every predicate kind it takes (_EVERY_KIND: each state
    predicate class and verdict rule, a phase ended by a predicate, regions the tip stays out
    of or enters, collisions with contacts): after every batch the engine state, the anchors
    and the results are bit for bit those of the predicates' own ``_observe``, and the paths
    of the judge were taken (references, contacts, regions skipped, kept for the batch,
    measured)."""
    from hapto_sim.tasks import predicates

    if not _compiled_judging():
        pytest.skip("the compiled judging is not built")
    task = _every_kind(tmp_path, variant)
    seen: set[tuple[str, int]] = set()
    settle = predicates.BlockJudge.settle

    def counted(self, flags, rows, tip, time):  # type: ignore[no-untyped-def]
        seen.update(("flag", f) for f in (1, 2, 4, 8) if flags & f)
        seen.update(("code", c) for c in self.code[: len(self.slots)])
        return settle(self, flags, rows, tip, time)

    monkeypatch.setattr(predicates.BlockJudge, "settle", counted)
    ref = _judged(monkeypatch, task, "none", 30000)
    assert _judged(monkeypatch, task, "block", 30000) == ref
    results = {r[0]: r for r in ref[-1]}  # (name, kind, role, holds, value, bound, detail)
    failure = ref[-2][1]
    if variant == "plain":  # the whole run: some hold, some not
        assert failure is None
        holding = {name for name, r in results.items() if r[3]}
        assert {
            "pin_in",
            "hook_at_eye",
            "pin_moved",
            "hook_by_pin",
            "stick_moved",
            "stick_back",
        } <= holding
        assert not {"yaw_turned", "hook_near_eye"} & holding
        assert {("flag", 2), ("flag", 4), ("code", 1), ("code", 2)} <= seen
    elif variant == "zone":
        assert failure.startswith("keep_out: tool tip entered forbidden region 'eye_zone'")
        assert {("flag", 2), ("code", 0), ("code", 1), ("code", 2)} <= seen
    elif variant == "contact":
        assert failure.startswith("pin_under_hook: contact between 'pin' and 'hook'")
        assert ("flag", 1) in seen
    else:
        assert failure.startswith("valves_busy: valves at |u| >= 0.5 V in 30.")
        assert ("flag", 8) in seen


def test_the_compiled_saturation_count_takes_the_batchs_valve_columns() -> None:
    """TaskRun._flush_saturation's compiled count reads rows pending … done − 1 of the record
    rows at the valve columns: on random rows (each column its own values) it counts what the
    predicate counts from those rows' voltages."""
    from types import SimpleNamespace

    from hapto_sim.session.run import _VALVE, RECORD_WIDTH, _saturation_room
    from hapto_sim.tasks import predicates

    kernels = predicates.judge_kernels()
    if kernels is None:
        pytest.skip("the compiled judging is not built")
    rng = np.random.default_rng(12)
    model = compile_model(load_task(TASK).scene)
    spec = ValveSaturationSpec(name="sat", max_fraction=0.5)
    for trial in range(40):
        rows = rng.normal(0.0, 8.0, (100, RECORD_WIDTH))
        fake = SimpleNamespace(_rows=rows, data=None)
        fast, ref = ValveSaturation(spec, model), ValveSaturation(spec, model)
        plan = SimpleNamespace(
            kernels=kernels,
            judge=None,
            rows_at=rows.ctypes.data,
            saturation=[fast],
            saturation_room=0,
        )
        pending, done = sorted(rng.choice(101, 2, replace=False).tolist())
        assert TaskRun._flush_saturation(fake, plan, pending, done) == done  # type: ignore[arg-type]
        ref.update(None, 0.0, {"valve_voltages": rows[pending:done, _VALVE]})  # type: ignore[arg-type]
        assert (fast.samples, fast.saturated) == (ref.samples, ref.saturated), trial
        assert plan.saturation_room == _saturation_room([ref])


def test_the_compiled_measures_are_the_numpy_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    """TaskRun._measure_rows's compiled call (fast_step.record_measures) gives bit for bit
    what its numpy reference gives: the haptic force's maximum and its sum in period order and
    the saturated count, on random rows (saturated valves, equal and zero forces, batches of
    every length) and on every batch of a real task."""
    from hapto_sim.teleop import fast_step

    assert fast_step.available()
    task = load_task(TASK)
    run = TaskRun(task, block_periods=10)
    try:
        rng = np.random.default_rng(3)
        rows = np.zeros((100, fast_step.RECORD_WIDTH))
        rows[:, 0] = np.arange(100) * 1e-3
        rows[:, 10:13] = rng.normal(0.0, 2.0, (100, 3)) * rng.random((100, 1)) ** 4
        rows[40:50, 10:13] = rows[40, 10:13]  # equal norms
        rows[60:70, 10:13] = 0.0
        rows[:, 49:55] = rng.random((100, 6)) < 0.05
        got = []
        for reference in (False, True):
            run.max_force, run.force_sum, run.saturated_steps = 0.5, 1.25, 3
            for k in range(1, 101, 7):
                run._measure_rows(rows[:k], reference)
            got.append((run.max_force.hex(), run.force_sum.hex(), run.saturated_steps))
            for i in range(100):  # each row's norm alone (a sum hides one that is 1 ulp off)
                run.max_force, run.force_sum, run.saturated_steps = 0.0, 0.0, 0
                run._measure_rows(rows[i : i + 1], reference)
                got.append((run.max_force.hex(), run.force_sum.hex(), run.saturated_steps))
        assert got[:101] == got[101:]
        assert got[0][2] > 3 and float.fromhex(got[0][0]) > 0.5
    finally:
        run.close()
    measure = TaskRun._measure_rows
    names = ("max_force", "force_sum", "saturated_steps", "max_path_deviation")
    batches = []

    def both(self: TaskRun, rows: np.ndarray, reference: bool = False) -> None:
        before = [getattr(self, n) for n in names]
        measure(self, rows, True)
        want = [getattr(self, n) for n in names]
        for n, v in zip(names, before, strict=True):
            setattr(self, n, v)
        measure(self, rows)
        assert [getattr(self, n) for n in names] == want
        batches.append(rows.shape[0])

    monkeypatch.setattr(TaskRun, "_measure_rows", both)
    session = Session(task, block_periods=10)
    try:
        _script_to_its_end(session)
        run = session.run
        assert len(batches) >= 150 and run.max_force > 0.0 and run.max_path_deviation
    finally:
        session.close()


def test_a_batch_that_raises_leaves_the_block_judges_state_in_the_result(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A batch that raises in its middle (here a diverged simulation after a batch's fifth
    block) ends the session with the predicates' state as the references leave it: the
    compiled block judge's held state of the blocks judged until then is written back for the
    result (the saturation counts as of their last update, as the references'), bit for
    bit."""
    from hapto_sim.exceptions import SimulationDiverged
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.session.headless import step_source
    from hapto_sim.tasks import predicates

    if not _compiled_judging():
        pytest.skip("the compiled judging is not built")
    judge_block = TaskRun._judge_block

    def diverging(self, rows, plan, pending, done):  # type: ignore[no-untyped-def]
        pending = judge_block(self, rows, plan, pending, done)
        if self.steps >= 5050:
            raise SimulationDiverged("simulation diverged: on purpose")
        return pending

    monkeypatch.setattr(TaskRun, "_judge_block", diverging)
    results = []
    task = _every_kind(tmp_path, "plain")
    for use in (_LOADED[0], None):
        monkeypatch.setattr(predicates, "_kernels", [use])
        session = Session(task, block_periods=10)
        session.start()
        source = ScriptedInputs(session.run)
        with callbacks.installed():
            while session.state is SessionState.RUNNING and step_source(session, source):
                pass
        assert session.run.steps == 5050 and session.reason.endswith("on purpose")
        results.append(session.result.predicates)
        session.close()
    assert results[0] == results[1]
    values = {r["name"]: r["value"] for r in results[0]}
    assert values["stick_moved"] is not None and values["hook_by_pin"] is not None
