"""The compiled whole-step fast path (hapto_sim.teleop.fast_step) against the Python step.

The C step repeats the Python reference's operations in the same order, so the two must agree
bitwise: every record field and the whole MuJoCo state (qpos, qvel, act) after every step, on
real tasks and on loops with every compiled fixture kind. Where the fast path does not apply it
must say why and leave the Python step to run.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hapto_sim.exceptions import SimulationDiverged
from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import ScriptedInputs, Session
from hapto_sim.tasks import load_task
from hapto_sim.teleop import TeleopConfig, TeleopLoop, compile_work_scene, fast_step
from hapto_sim.teleop.link import LinkParams
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    CirclePath,
    FixtureMode,
    FixtureSet,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    PolylinePath,
    SphereRegion,
)

pytestmark = pytest.mark.skipif(
    not fast_step.available(), reason=f"compiled step not built: {fast_step.load_error()}"
)

CFG = TeleopConfig()
PYTHON = dataclasses.replace(CFG, compiled_step=False)
START = np.array(CFG.start_tip)
LINE_VECTOR = np.array([0.25, -0.15, 0.0])


def hand_path(n: int, vector: np.ndarray = LINE_VECTOR, wobble: float = 0.0) -> np.ndarray:
    """Master hand targets: rest, along ``vector`` in 3 s (with a sideways wobble), rest."""
    t = np.arange(n) * CFG.control_period
    s = np.clip((t - 0.3) / 3.0, 0.0, 1.0)
    slave = START + np.outer(s, vector)
    slave[:, 2] += wobble * np.sin(2 * np.pi * 1.3 * t)
    return CFG.mapping.to_master(slave)


def state(loop: TeleopLoop) -> np.ndarray:
    d = loop.data
    return np.concatenate([d.qpos, d.qvel, d.act, [d.time]])


def assert_same_recording(a: object, b: object) -> None:
    for name, va in a.as_dict().items():  # type: ignore[attr-defined]
        vb = b.as_dict()[name]  # type: ignore[attr-defined]
        assert va.dtype == vb.dtype, name
        assert np.array_equal(va, vb), f"{name} differs first at step {np.argwhere(va != vb)[0]}"


#: One fixture of every compiled kind, in slave coordinates, near the hand path (so the
#: stylus is pushed by each at some point) and a box rotated off the axes.
ALL_KINDS = FixtureSet(
    (
        GuidanceFixture(LinePath(START, START + LINE_VECTOR), name="line"),
        GuidanceFixture(
            CirclePath(START + np.array([0.1, -0.06, 0.05]), 0.12, normal=(0.2, 0.1, 1.0)),
            name="circle",
        ),
        GuidanceFixture(
            PolylinePath([START, START + [0.1, 0.0, 0.02], START + LINE_VECTOR]), name="poly"
        ),
        ForbiddenRegionFixture(SphereRegion(START + [0.12, -0.07, 0.03], 0.02), name="sphere"),
        ForbiddenRegionFixture(
            CapsuleRegion(START + [0.18, -0.2, 0.0], START + [0.18, 0.0, 0.0], 0.015),
            name="capsule",
        ),
        ForbiddenRegionFixture(
            BoxRegion(START + [0.06, -0.035, -0.01], [0.02, 0.01, 0.03], (0.9, 0.1, 0.3, 0.3)),
            name="box",
        ),
    ),
    max_force=4.0,
)


def test_every_fixture_kind_bitwise_with_button_and_clutch() -> None:
    n = 4000
    hands = hand_path(n, wobble=0.01)
    buttons = np.zeros(n, bool)
    buttons[1500:1600] = True  # one press: a rising edge Python runs, then held in C
    clutch = np.zeros(n, bool)
    clutch[2500:2700] = True  # clutch open, then re-indexed: Python, then C again
    fast = TeleopLoop(compile_work_scene("hook"), ALL_KINDS, config=CFG)
    ref = TeleopLoop(compile_work_scene("hook"), ALL_KINDS, config=PYTHON)
    assert ref._fast is None
    rec_fast = fast.run(hands, buttons, clutch)
    rec_ref = ref.run(hands, buttons, clutch)
    assert_same_recording(rec_fast, rec_ref)
    assert np.array_equal(state(fast), state(ref))
    assert rec_fast.fixture_violated.sum() > 100  # the fixtures did act
    assert len(fast.device.presses) == len(ref.device.presses) == 1
    assert np.array_equal(fast.device.presses[0].position, ref.device.presses[0].position)
    assert fast._fast is not None and fast._fast.periods > 0.8 * n  # most periods ran in C


def test_step_by_step_api_matches_run_and_python() -> None:
    n = 1500
    hands = hand_path(n)
    fast = TeleopLoop(compile_work_scene("hook"), ALL_KINDS, config=CFG)
    ref = TeleopLoop(compile_work_scene("hook"), ALL_KINDS, config=PYTHON)
    with fast, ref:
        for k in range(n):
            a, b = fast.step(hands[k]), ref.step(hands[k])
            for name, va in a._asdict().items():
                assert np.array_equal(va, getattr(b, name)), (k, name)
            assert np.array_equal(state(fast), state(ref)), k
    assert np.array_equal(fast.device.position, ref.device.position)
    assert fast.device.heat == ref.device.heat
    assert fast._command == ref._command
    assert [c.integral for c in fast.controllers] == [c.integral for c in ref.controllers]
    assert fast._fast is not None and fast._fast.periods == n


@pytest.mark.parametrize("task_name", ["a_loosen_nut", "d_disconnect_lower"])
def test_real_task_step_by_step_bitwise(task_name: str) -> None:
    """A whole scripted task (circle and polyline guidance, capsule and box regions, phases, ramps,
    the string's contacts): the compiled session equals the Python one after every step."""
    task = load_task(TASKS_DIR / f"{task_name}.toml")
    sessions = [Session(task), Session(task)]
    sessions[1].run.loop._fast = None  # the reference
    for s in sessions:
        s.start()
    sources = [ScriptedInputs(s.run) for s in sessions]
    steps = 0
    with callbacks.installed():
        while True:
            inputs = [src(s.run) for src, s in zip(sources, sessions, strict=True)]
            if inputs[0] is None:
                assert inputs[1] is None
                break
            for s, i in zip(sessions, inputs, strict=True):
                s.step(i)
            a, b = (s.run for s in sessions)
            if a.last is not None:
                for name, va in a.last._asdict().items():
                    assert np.array_equal(va, getattr(b.last, name)), (steps, name)
            assert np.array_equal(state(a.loop), state(b.loop)), steps
            steps += 1
    fast = sessions[0].run.loop._fast
    assert fast is not None and fast.periods > 0.5 * steps
    results = [s.run.result(final=True) for s in sessions]
    assert results[0].completed and results[1].completed
    assert results[0].max_path_deviation == results[1].max_path_deviation
    for s in sessions:
        s.close()


def test_falls_back_with_a_reason() -> None:
    start = START.copy()
    mesh_free = GuidanceFixture(LinePath(start, start + LINE_VECTOR), mode=FixtureMode.PROJECTION)
    loop = TeleopLoop(compile_work_scene("hook"), mesh_free, config=CFG)
    assert loop._fast is not None
    with loop:
        assert loop._fast.why_not() == "an admittance fixture is active"
    linked = TeleopLoop(
        compile_work_scene("hook"), config=dataclasses.replace(CFG, link=LinkParams())
    )
    with linked:
        assert linked._fast is not None and linked._fast.why_not() == "a link is configured"
    noisy = TeleopLoop(
        compile_work_scene("hook"), config=dataclasses.replace(CFG, sensor_noise=1e-5)
    )
    with noisy:
        assert noisy._fast is not None and noisy._fast.why_not() == "sensor noise is on"
    bilateral = TeleopLoop(compile_work_scene("hook"), config=CFG)
    bilateral.enable_bilateral()
    with bilateral:
        assert bilateral._fast is not None
        assert bilateral._fast.why_not() == "bilateral force feedback is on"
    plain = TeleopLoop(compile_work_scene("hook"), config=CFG)
    assert plain._fast is not None
    assert plain._fast.why_not() == "the compiled hydraulic callback is not installed"
    with callbacks.installed(backend="python"):
        assert plain._fast.why_not() == "the compiled hydraulic callback is not installed"
    with plain:
        assert plain._fast.why_not() is None


def test_fixtures_ramping_in_bitwise() -> None:
    n = 2500
    hands = hand_path(n, wobble=0.01)
    loops = [TeleopLoop(compile_work_scene("hook"), config=c) for c in (CFG, PYTHON)]
    recs = []
    for loop in loops:
        first = loop.run(hands[:200])
        loop.set_fixtures(ALL_KINDS)  # ramps in over 1.5 s, violated ones drawn on
        assert loop._ramp_new is not None
        recs.append((first, loop.run(hands[200:])))
        assert loop._ramp_new is None  # the ramp ended within the run
    fast = loops[0]._fast
    assert fast is not None and fast.periods == n
    assert_same_recording(recs[0][0], recs[1][0])
    assert_same_recording(recs[0][1], recs[1][1])
    assert np.array_equal(state(loops[0]), state(loops[1]))


def test_divergence_raises_as_the_python_step() -> None:
    messages = []
    for cfg in (CFG, PYTHON):
        loop = TeleopLoop(compile_work_scene("hook"), config=cfg)
        loop.run(hand_path(50))
        loop.data.qvel[:6] = 1e3  # far beyond any actuator's speed bound
        with pytest.raises(SimulationDiverged) as err:
            loop.run(hand_path(10))
        messages.append(str(err.value))
    assert messages[0] == messages[1]


def test_gain_schedule_in_c_bitwise_under_a_payload() -> None:
    """A 300 N load hung on the tool tip (as a constant generalised force) while the arm moves:
    the gain schedule, run inside the compiled blocks, updates the payload estimate, the gain
    factors, the estimator's friction model and the NPI constants exactly as the Python step."""
    n = 2500
    hands = hand_path(n)
    loops = [
        TeleopLoop(compile_work_scene("hook"), None, config=CFG),
        TeleopLoop(compile_work_scene("hook"), None, config=PYTHON),
    ]
    for lp in loops:
        m, d = lp.model, lp.data
        tip = m.site(lp.tool_tip_site).id
        force = np.array([0.0, 0.0, -300.0])
        mujoco.mj_applyFT(
            m, d, force, np.zeros(3), d.site_xpos[tip], int(m.site_bodyid[tip]), d.qfrc_applied
        )
    fast, ref = loops
    recs = [[lp.run(hands[k : k + 700]) for k in range(0, n, 700)] for lp in loops]
    for a, b in zip(*recs, strict=True):
        assert_same_recording(a, b)
    assert np.array_equal(state(fast), state(ref))
    sf, sr = fast.schedule, ref.schedule
    assert sf is not None and sr is not None
    assert sr.payload > 20.0 and sr.scales.min() < 0.8  # the schedule did act
    assert sf.payload == sr.payload and sf.max_payload_seen == sr.max_payload_seen
    assert sf._count == sr._count
    assert np.array_equal(sf.scales, sr.scales) and np.array_equal(sf.min_scales, sr.min_scales)
    ef, er = sf.estimator, sr.estimator
    assert ef._bristle == er._bristle and ef._t_friction == er._t_friction
    assert np.array_equal(ef._f_fr, er._f_fr) and np.array_equal(ef._len_prev, er._len_prev)
    for cf, cr in zip(fast.controllers, ref.controllers, strict=True):
        assert cf.constants() == cr.constants() and cf.scale == cr.scale
    assert fast._fast is not None and fast._fast.periods == n  # every period ran in C
    assert fast._fast.sched[fast_step._G_UPDATES] == n // sf.params.period_steps


def test_recording_of_rows_views_or_copies_equal_the_records() -> None:
    """``TeleopRecording.from_rows`` (views, as ``run`` hands over its buffer, or copies) equals
    the recording stacked from the records those rows hold."""
    from hapto_sim.teleop.loop import TeleopRecording, _record_from_row

    loop = TeleopLoop(compile_work_scene("hook"), ALL_KINDS, config=CFG)
    buttons = np.zeros(300, bool)
    buttons[100:150] = True
    rows = np.empty((300, fast_step.RECORD_WIDTH))
    with loop:
        loop.run_rows(hand_path(300), buttons.astype(float), np.zeros(300), rows)
    stacked = TeleopRecording.from_records([_record_from_row(r.copy()) for r in rows])
    views = TeleopRecording.from_rows(rows, copy=False)
    copies = TeleopRecording.from_rows(rows)
    assert_same_recording(views, stacked)
    assert_same_recording(copies, stacked)
    assert views.button.sum() == 50
    assert np.shares_memory(views.q, rows) and not np.shares_memory(copies.q, rows)


def test_addresses_of_any_array() -> None:
    """The fast address lookup agrees with numpy's interface, also where it must fall back
    (read-only, empty, non-contiguous arrays)."""
    a = np.arange(12.0).reshape(4, 3)
    ro = a.copy()
    ro.flags.writeable = False
    for arr in (a, a[1:], ro, a[:0], a[:, 1]):
        assert fast_step._address(arr) == arr.__array_interface__["data"][0]


def _mutations() -> dict[str, object]:
    """Changes made between two calls of the compiled step, each as a function of the loop
    (applied alike to the compiled loop and the Python reference)."""

    def teleport(loop: TeleopLoop) -> None:  # public attributes, assigned from outside
        loop.device.position = loop.device.position + np.array([0.004, -0.002, 0.003])
        loop.device.velocity = np.array([0.01, 0.0, -0.02])

    def heat(loop: TeleopLoop) -> None:  # (no force: it only cools)
        loop.device.heat = 5.0

    def integrator(loop: TeleopLoop) -> None:
        loop.controllers[1].reset()
        loop.controllers[2]._integral = 0.3

    def gains(loop: TeleopLoop) -> None:
        loop.controllers[0].set_scale(0.5)

    def fixtures(loop: TeleopLoop) -> None:  # ramps in
        loop.set_fixtures(ALL_KINDS)

    def clutch(loop: TeleopLoop) -> None:  # the clutch's own methods, outside a step
        loop.clutched_mapping.set_engaged(False, loop.device.position)

    def held(loop: TeleopLoop) -> None:
        loop._command = (np.array(loop._command) + 0.001).tolist()
        loop.clutched_mapping._held = loop.clutched_mapping._held + 0.002

    def python_period(loop: TeleopLoop) -> None:  # one period of the Python step between
        loop._step_python(loop.device.position + 0.001, False, False)

    def no_callbacks(loop: TeleopLoop) -> None:  # the next call runs with Python callbacks
        loop._contexts.append(callbacks.installed(backend="python"))
        loop._contexts[-1].__enter__()  # type: ignore[attr-defined]

    return {
        f.__name__: f
        for f in (teleport, heat, integrator, gains, fixtures, clutch, held, python_period)
    } | {"no_callbacks": no_callbacks}


MUTATIONS = _mutations()


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_change_between_two_calls_is_seen_by_the_next(name: str) -> None:
    """The compiled step keeps the loop's state between calls and loads it again only when
    something changed it (identity of the objects it handed over, the loop's own change
    hooks, the clutch, the installed callback): every kind of change made between two
    ``run_rows`` calls gives, bitwise, what the Python step gives after the same change."""
    mutate = MUTATIONS[name]
    n = 400
    hands = hand_path(2 * n, wobble=0.01)
    buttons, clutch = np.zeros(2 * n), np.zeros(2 * n)
    loops = [TeleopLoop(compile_work_scene("hook"), config=c) for c in (CFG, PYTHON)]
    rows = [np.empty((2 * n, fast_step.RECORD_WIDTH)) for _ in loops]
    for loop, out in zip(loops, rows, strict=True):
        with loop:
            loop.run_rows(hands, buttons, clutch, out, 0, n)
            mutate(loop)  # type: ignore[operator]
            loop.run_rows(hands, buttons, clutch, out, n, 2 * n)
            while len(loop._contexts) > 1:  # no_callbacks' own context
                loop._contexts.pop().__exit__(None, None, None)  # type: ignore[attr-defined]
    assert np.array_equal(rows[0], rows[1])
    assert np.array_equal(state(loops[0]), state(loops[1]))
    a, b = loops
    assert a.device.heat == b.device.heat and a.device.time == b.device.time
    assert np.array_equal(a.device.position, b.device.position)
    assert [c.integral for c in a.controllers] == [c.integral for c in b.controllers]
    assert [c.constants() for c in a.controllers] == [c.constants() for c in b.controllers]
    fast = a._fast
    assert fast is not None
    if name == "no_callbacks":
        assert fast.periods == n  # Python stepped every period after it
    elif name == "clutch":
        assert fast.periods == 2 * n - 1  # Python engaged it again (an input released it)
    else:
        assert fast.periods == 2 * n  # C ran every period after the change


def test_inputs_written_in_place_between_calls_are_read() -> None:
    """The addresses of the call's arrays are asked once per array object: inputs written into
    the same arrays between two calls (as serve's and the session's buffers are) are the ones
    the next call reads."""
    n = 300
    loops = [TeleopLoop(compile_work_scene("hook"), config=c) for c in (CFG, PYTHON)]
    for loop in loops:
        hands, flags = hand_path(n), np.zeros(n)
        out = np.empty((n, fast_step.RECORD_WIDTH))
        with loop:
            loop.run_rows(hands, flags, flags, out)
            hands[:] = hand_path(n, vector=-LINE_VECTOR)
            loop.run_rows(hands, flags, flags, out)
        loop.recorded = out.copy()  # type: ignore[attr-defined]
    assert np.array_equal(loops[0].recorded, loops[1].recorded)  # type: ignore[attr-defined]
    assert np.array_equal(state(loops[0]), state(loops[1]))
    fast = loops[0]._fast
    assert fast is not None and fast.periods == 2 * n


def test_ready_is_why_not_cached() -> None:
    """``ready()`` agrees with ``why_not()`` (the callbacks aside, which C tests itself) after
    each change the loop makes: fixtures the compiled step does not do, and back."""
    loop = TeleopLoop(compile_work_scene("hook"), config=CFG)
    fast = loop._fast
    assert fast is not None
    with loop:
        assert fast.ready() and fast.why_not() is None
        loop.set_fixtures(
            GuidanceFixture(LinePath(START, START + LINE_VECTOR), mode=FixtureMode.PROJECTION)
        )
        assert not fast.ready() and fast.why_not() == "an admittance fixture is active"
        loop.set_fixtures(ALL_KINDS)
        assert fast.ready() and fast.why_not() is None
        loop.clutched_mapping.set_engaged(False, loop.device.position)
        assert not fast.ready() and fast.why_not() == "the clutch is open"
        loop.clutched_mapping.set_engaged(True, loop.device.position)  # re-indexed
        assert not fast.ready() and fast.why_not() == "the clutch is open"
        loop._remap_fixtures()  # as the Python step does on re-engaging
        assert fast.ready() and fast.why_not() is None
        loop.enable_bilateral()
        assert not fast.ready() and fast.why_not() == "bilateral force feedback is on"


def test_the_state_stays_in_c_between_calls(monkeypatch: pytest.MonkeyPatch) -> None:
    """A task stepped in blocks (one compiled call each; the gain schedule updating, the
    phases changing the fixtures, the hardware falling asleep and waking) loads the loop's
    state into C only when Python ran a period or the session changed the fixtures, not
    before every call."""
    from hapto_sim.session.headless import step_source

    counts = {"load": 0, "call": 0}
    load = fast_step.FastStep._load_state

    def counted_load(self: fast_step.FastStep) -> None:
        counts["load"] += 1
        load(self)

    monkeypatch.setattr(fast_step.FastStep, "_load_state", counted_load)
    task = load_task(TASKS_DIR / "b_insert_upper_pin.toml")
    session = Session(task, block_periods=10)
    session.start()
    call = session.run.loop._fast._c  # type: ignore[union-attr]
    fn = call.fn
    assert fn is not None

    def counted_call(*args: object) -> int:  # every compiled call (run_span's and held ones)
        counts["call"] += 1
        return fn(*args)  # type: ignore[arg-type]

    call.fn = counted_call
    source = ScriptedInputs(session.run)
    with callbacks.installed():
        while session.run.steps < 6000 and step_source(session, source):
            pass
    fast = session.run.loop._fast
    assert fast is not None and fast.periods > 0.99 * session.run.steps
    assert 590 <= counts["call"] <= 700  # ~ one per 10-period block
    assert counts["load"] <= 10  # the first call, phase changes (new fixtures)
    session.close()


def test_state_held_back_over_a_batch_is_handed_over_as_after_every_call(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The session's block loop lets C keep the loop's state over a batch's calls (``hold``)
    and hands it over once, after the batch: after every batch the engine's whole state (a key
    frame's walk: device, controllers, gain schedule, sleep record, in the key frame's bytes),
    MuJoCo's and the record rows are bitwise those of handing it over after every call, while
    the gain schedule updates and the hardware falls asleep and wakes (the sleep record's
    change is kept over a batch's calls, not only the last call's); so are the logs' key
    frames, written inside the block step."""
    from mcap.reader import make_reader

    from hapto_sim.logs import engine_state
    from hapto_sim.session.headless import step_source

    task = load_task(TASKS_DIR / "b_insert_upper_pin.toml")
    dirs = [tmp_path / "held", tmp_path / "eager"]
    sessions = [Session(task, log_dir=d, block_periods=10) for d in dirs]
    for s in sessions:
        s.start()
    sources = [ScriptedInputs(s.run) for s in sessions]
    span = fast_step.FastStep.run_span
    held = {"calls": 0, "changed": 0}

    def eager(self: fast_step.FastStep, *args: object) -> tuple[int, int]:
        return span(self, *args[:6])  # type: ignore[arg-type]

    fast = sessions[0].run.loop._fast
    assert fast is not None and fast._c.fn is not None
    fn = fast._c.fn

    def counted_call(*args: object) -> int:  # the held session's compiled calls
        was, held_back = fast.loop.hydraulics.sleep.asleep, fast._held_back
        out = fn(*args)  # type: ignore[arg-type]
        if held_back:  # (a call while C held the state back: the sleep record stays C's)
            held["calls"] += 1
            held["changed"] += fast.state[fast_step._S_SLEEP_CHANGED] != 0.0
            assert fast.loop.hydraulics.sleep.asleep is was
        return out

    fast._c.fn = counted_call

    asleep_seen = set()
    with callbacks.installed():
        while sessions[0].run.steps < 9000:
            for s, src, f in zip(sessions, sources, (span, eager), strict=True):
                monkeypatch.setattr(fast_step.FastStep, "run_span", f)
                assert step_source(s, src)
            a, b = (s.run for s in sessions)
            assert a.steps == b.steps
            assert np.array_equal(a._rows, b._rows)
            assert np.array_equal(state(a.loop), state(b.loop))
            assert engine_state.encode(a.engine_state()) == engine_state.encode(b.engine_state())
            asleep_seen.add(tuple(a.loop.hydraulics.sleep.asleep))
    assert held["calls"] > 500 and held["changed"] > 0 and len(asleep_seen) > 1
    for s in sessions:
        s.close()
    frames = []
    for d in dirs:
        (path,) = d.glob("*.mcap")
        with path.open("rb") as f:
            reader = make_reader(f)
            frames.append([m.data for _, c, m in reader.iter_messages() if c.topic == "/keyframe"])
    assert len(frames[0]) >= 9 and frames[0] == frames[1]


def test_a_change_while_the_state_is_held_back_is_refused() -> None:
    """Between calls that hold C's state back, an assignment to the loop's state would be
    overwritten by C's newer state: the hand-over refuses it (a change through the loop's
    own methods hands over first and is then seen, as between any two calls)."""
    n = 200
    hands, flags = hand_path(3 * n), np.zeros(3 * n)
    out = np.empty((3 * n, fast_step.RECORD_WIDTH))
    loops = [TeleopLoop(compile_work_scene("hook"), config=c) for c in (CFG, PYTHON)]
    rows = [np.empty((3 * n, fast_step.RECORD_WIDTH)) for _ in loops]
    for loop, r in zip(loops, rows, strict=True):  # fixtures set while held back
        with loop:
            loop.run_rows(hands, flags, flags, r, 0, n, hold=True)
            loop.set_fixtures(ALL_KINDS)
            loop.run_rows(hands, flags, flags, r, n, 2 * n, hold=True)
            loop.hand_over()
    assert np.array_equal(rows[0][: 2 * n], rows[1][: 2 * n])
    assert np.array_equal(state(loops[0]), state(loops[1]))
    assert np.array_equal(loops[0].device.position, loops[1].device.position)
    loop = loops[0]
    with loop:
        loop.run_rows(hands, flags, flags, out, 2 * n, 3 * n, hold=True)
        loop.device.position = loop.device.position + 0.001
        with pytest.raises(RuntimeError, match="held it back"):
            loop.hand_over()


def test_the_rows_runner_is_run_rows_with_hold() -> None:
    """TeleopLoop.rows_runner (the session's blocks: while C holds the state back, the
    compiled call alone) gives bitwise the rows and the state of run_rows with hold over the
    same ranges, and of the Python step, also where a range held back meets what C leaves to
    Python: a button press and a clutch press and release inside a range, and a hand target
    that is not finite (the divergence error, as run_rows raises it)."""
    n = 100
    hands = hand_path(6 * n, wobble=0.01)
    buttons, clutch = np.zeros(6 * n), np.zeros(6 * n)
    buttons[n + 37 : n + 60] = 1.0  # a press inside the second range
    clutch[3 * n + 11 : 3 * n + 70] = 1.0  # the clutch pressed and released inside the fourth
    ranges = [(k, k + n) for k in range(0, 6 * n, n)]

    def drive(loop: TeleopLoop, hands: np.ndarray, out: np.ndarray, runner: bool) -> None:
        run = loop.rows_runner(hands, buttons, clutch, out)
        for start, stop in ranges:
            if runner:
                run(start, stop)
            else:
                loop.run_rows(hands, buttons, clutch, out, start, stop, hold=True)

    outs = []
    for config, runner in ((CFG, True), (CFG, False), (PYTHON, False)):
        loop = TeleopLoop(compile_work_scene("hook"), config=config)
        out = np.empty((6 * n, fast_step.RECORD_WIDTH))
        with loop:
            drive(loop, hands, out, runner)
            loop.hand_over()
        outs.append((out, state(loop), loop.device.position.copy()))
        if runner:
            assert loop._fast is not None and loop._fast.periods > 4 * n
    for other in outs[1:]:
        for a, b in zip(outs[0], other, strict=True):
            assert np.array_equal(a, b)
    bad = hands.copy()
    bad[2 * n + 50] = np.nan
    errors = []
    for runner in (True, False):
        loop = TeleopLoop(compile_work_scene("hook"), config=CFG)
        out = np.full((6 * n, fast_step.RECORD_WIDTH), -1.0)
        with loop, pytest.raises(Exception) as error:
            drive(loop, bad, out, runner)
        errors.append((type(error.value), str(error.value), out))
    assert errors[0][:2] == errors[1][:2] and "finite" in errors[0][1]
    assert np.array_equal(errors[0][2], errors[1][2])
