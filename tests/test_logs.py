"""hapto_sim.logs: MCAP session logs round trip, open in the mcap library, survive SIGKILL,
truncation and byte flips, bound what they allocate, and restore the MuJoCo state exactly."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import mujoco
import numpy as np
import orjson
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import compile_model
from hapto_sim.logs import Field, LogStream, SessionLogWriter, Topic, read_log
from hapto_sim.logs import keyframe as kf
from hapto_sim.logs.reader import MAGIC
from hapto_sim.logs.splice import Splice
from hapto_sim.paths import MODELS_DIR

TOPICS = {
    "inputs": Topic(
        {
            "hand": Field(3, unit="m", description="hand target"),
            "button": Field(kind="boolean"),
            "phase": Field(kind="integer"),
        },
        description="every step",
    ),
    "slave": Topic(
        {
            "q": Field(6, unit="rad", decimals=6),
            "pressure": Field(unit="Pa", decimals=0),
            "obj": Field(2, allow_nonfinite=True),
        }
    ),
}
META = {"task": "c_pull_upper_pin", "seed": 7, "gains": [1.5, 2.0], "nested": {"a": None}}


def _write(path: Path, n: int = 3000, *, close: bool = True, **kw: object) -> SessionLogWriter:
    rng = np.random.default_rng(0)
    w = SessionLogWriter(path, TOPICS, META, attachments={"task.toml": "a = 1\n"}, **kw)
    for k in range(n):
        t = k * 1e-3
        w.append(t, "inputs", hand=rng.standard_normal(3), button=k % 7 == 0, phase=k // 1000)
        if k % 10 == 0:
            obj = [np.nan, 1.0] if k == 20 else [0.5, 1.0]
            w.append(t, "slave", q=rng.standard_normal(6), pressure=1e7 + k, obj=obj)
        if k % 1000 == 999:
            w.keyframe(t, {"qpos": np.arange(3.0) + k, "act": [0.1 * k]}, step=k, engine={"k": k})
        if k == 1500:
            w.event(t, "phase", {"phase": "task"})
    if close:
        w.close({"completed": True, "score": 87.5})
    return w


def _inputs(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    rows = []
    for k in range(n):
        rows.append(rng.standard_normal(3))
        if k % 10 == 0:
            rng.standard_normal(6)
    return np.array(rows)


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    log = read_log(path)
    assert log.complete and not log.truncated and log.damage is None
    assert {k: log.meta[k] for k in META} == META
    assert log.meta["format_version"] == "2.0" and log.meta["mujoco_version"] == mujoco.__version__
    assert log.attachments == {"task.toml": b"a = 1\n"}
    assert log.summary == {"completed": True, "score": 87.5}
    inputs = log["inputs"]
    assert len(inputs) == 3000
    np.testing.assert_array_equal(inputs["hand"], _inputs(3000))  # exact float64
    np.testing.assert_array_equal(inputs.t, np.round(np.arange(3000) * 1e-3, 9))  # 1 ns
    assert inputs["button"][:, 0].tolist() == [float(k % 7 == 0) for k in range(3000)]
    slave = log["slave"]
    assert len(slave) == 300 and slave["q"].shape == (300, 6)
    assert np.all(np.abs(slave["q"] - np.round(slave["q"], 6)) == 0)  # stored rounded
    assert np.isnan(slave["obj"][2, 0]) and slave["obj"][3, 0] == 0.5
    assert [e.kind for e in log.events] == ["phase"] and log.events[0].t == 1.5
    assert [k.step for k in log.keyframes] == [999, 1999, 2999]
    np.testing.assert_array_equal(log.keyframes[1].mujoco["qpos"], [1999.0, 2000.0, 2001.0])
    assert log.keyframes[2].engine == {"k": 2999}


def test_mcap_library_reads_channels_schemas_and_messages(tmp_path: Path) -> None:
    """The mcap package's own seeking reader lists the channels with their JSON Schemas, and
    every message validates against its channel's schema."""
    import jsonschema

    path = tmp_path / "run.mcap"
    _write(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {"/inputs", "/slave", "/events", "/keyframe"}
        schemas = {}
        for topic, ch in channels.items():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
            schemas[topic] = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(schemas[topic])
        assert schemas["/inputs"]["properties"]["hand"]["maxItems"] == 3
        assert schemas["/slave"]["properties"]["q"]["unit"] == "rad"
        counts: dict[str, int] = {}
        for _schema, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            jsonschema.validate(body, schemas[channel.topic])
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert counts == {"/inputs": 3000, "/slave": 300, "/events": 1, "/keyframe": 3}
        assert [m.name for m in reader.iter_metadata()] == [
            "hapto_sim.session",
            "hapto_sim.summary",
        ]
        assert [a.name for a in reader.iter_attachments()] == ["task.toml"]


def test_sigkill_keeps_every_complete_chunk(tmp_path: Path) -> None:
    """A writer killed mid-run leaves a log that reads up to its last complete chunk."""
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(
        f"""
        import sys, time
        from hapto_sim.logs import Field, SessionLogWriter, Topic
        w = SessionLogWriter({str(path)!r}, {{"inputs": Topic({{"x": Field(3)}})}},
                             {{"task": "k"}}, flush_interval=0.05)
        k = 0
        while True:
            w.append(k * 1e-3, "inputs", x=[k, 2.0 * k, 3.0 * k])
            if k == 200:
                print("ready", flush=True)
            k += 1
            time.sleep(0.0002)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    log = read_log(path)
    assert log.truncated and not log.complete
    assert log.damage is not None and "killed.mcap" in log.damage and "up to t=" in log.damage
    x = log["inputs"]["x"]
    assert len(x) > 200
    np.testing.assert_array_equal(x[:, 1], 2.0 * np.arange(len(x)))


def test_chunks_flush_on_the_wall_clock(tmp_path: Path) -> None:
    """A slow session's messages reach the file within flush_interval of wall-clock time,
    though its chunk is far from full: a concurrent reader sees them."""
    path = tmp_path / "slow.mcap"
    w = SessionLogWriter(path, TOPICS, flush_interval=0.1)
    w.append(0.0, "inputs", hand=[1.0, 2.0, 3.0], button=False, phase=0)
    assert "inputs" not in read_log(path).topics  # still in the open chunk
    time.sleep(0.15)
    w.append(0.001, "inputs", hand=[1.0, 2.0, 3.0], button=False, phase=0)
    log = read_log(path)
    assert len(log["inputs"]) == 2 and log.truncated
    w.close()


def test_chunks_flush_on_simulated_time(tmp_path: Path) -> None:
    path = tmp_path / "sim.mcap"
    w = SessionLogWriter(path, TOPICS, flush_interval=0.5)
    for k in range(1100):
        w.append(k * 1e-3, "inputs", hand=[0.0, 0.0, 0.0], button=False, phase=0)
    assert w.n_chunks == 2  # at t = 0.5 and about 1.0, long before a wall-clock second
    w.close()


_ORIGINAL: dict[str, object] = {}


def _original(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, np.ndarray]:
    if not _ORIGINAL:
        path = tmp_path_factory.mktemp("orig") / "orig.mcap"
        _write(path, 3000, chunk_size=4096)
        _ORIGINAL["bytes"] = path.read_bytes()
        _ORIGINAL["hand"] = read_log(path)["inputs"]["hand"]
    return _ORIGINAL["bytes"], _ORIGINAL["hand"]  # type: ignore[return-value]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), max_size=3),
)
def test_truncation_and_byte_flips_give_a_clear_error_or_a_prefix(
    tmp_path_factory: pytest.TempPathFactory, cut: float, flips: list[tuple[float, int]]
) -> None:
    """Any truncation plus up to three flipped bytes: either InvalidInput naming the file, or a
    log whose messages are exactly a prefix of the original's (damage reported when short)."""
    data, hand = _original(tmp_path_factory)
    buf = bytearray(data[: int(cut * len(data))])
    for where, xor in flips:
        if buf:
            buf[min(int(where * len(buf)), len(buf) - 1)] ^= xor
    path = tmp_path_factory.mktemp("bad") / "bad.mcap"
    path.write_bytes(bytes(buf))
    try:
        log = read_log(path)
    except InvalidInput as exc:
        assert "bad.mcap" in str(exc)
        return
    got = log["inputs"]["hand"] if "inputs" in log.topics else np.zeros((0, 3))
    np.testing.assert_array_equal(got, hand[: len(got)])
    if len(got) < len(hand):
        assert log.damage is not None or log.truncated
        assert not log.complete


def test_record_lengths_are_bounded_before_allocation(tmp_path: Path) -> None:
    """A record claiming 2^60 bytes, and one claiming more than the file holds, are refused
    without allocating; so is a chunk claiming a 1 TB inflated size."""
    good = tmp_path / "good.mcap"
    _write(good, 200)
    data = good.read_bytes()
    # First record after the magic is the header; put a giant length on the second record.
    hlen = struct.unpack_from("<Q", data, len(MAGIC) + 1)[0]
    second = len(MAGIC) + 9 + hlen
    for length in (1 << 60, len(data)):
        bad = bytearray(data)
        struct.pack_into("<Q", bad, second + 1, length)
        p = tmp_path / "huge.mcap"
        p.write_bytes(bytes(bad))
        with pytest.raises(InvalidInput, match=r"huge\.mcap: .*(declares|implausible)"):
            read_log(p)
    # A chunk's uncompressed size (8 bytes after its start and end times) set to 1 TB.
    pos, chunk_at = len(MAGIC), None
    while pos < len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            chunk_at = pos
            break
        pos += 9 + n
    assert chunk_at is not None
    bad = bytearray(data)
    struct.pack_into("<Q", bad, chunk_at + 9 + 16, 1 << 40)
    p = tmp_path / "inflate.mcap"
    p.write_bytes(bytes(bad))
    log = read_log(p)
    assert log.damage is not None and "uncompressed bytes" in log.damage


@pytest.mark.parametrize("what", ["dir", "fifo", "devzero", "empty", "text", "missing"])
def test_not_a_log_is_one_clear_error(tmp_path: Path, what: str) -> None:
    path = tmp_path / "x.mcap"
    if what == "dir":
        path.mkdir()
    elif what == "fifo":
        os.mkfifo(path)
    elif what == "devzero":
        path = Path("/dev/zero")
    elif what == "empty":
        path.write_bytes(b"")
    elif what == "text":
        path.write_text("hello\n" * 100)
    with pytest.raises(InvalidInput, match=str(path.name)):
        read_log(path)


def test_other_major_version_and_foreign_mcap_are_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    with pytest.raises(InvalidInput, match="not a hapto_sim session log"):
        read_log(path)


def test_damaged_metadata_is_caught_by_its_crc(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    _write(path, 10)
    data = bytearray(path.read_bytes())
    i = data.index(b'"c_pull_upper_pin"')
    data[i + 1] ^= 0x01  # still valid JSON, different task name
    path.write_bytes(bytes(data))
    with pytest.raises(InvalidInput, match=r"m\.mcap: .*CRC"):
        read_log(path)


def test_stream_reads_a_long_log_chunk_by_chunk(tmp_path: Path) -> None:
    """LogStream yields messages before the whole file is parsed (bounded memory)."""
    path = tmp_path / "long.mcap"
    _write(path, 5000, chunk_size=4096)
    with LogStream(path) as s:
        assert s.meta["seed"] == 7 and set(s.topics) == {"inputs", "slave"}
        first = next(s.messages({"inputs"}))
        assert first.topic == "inputs" and first.t == 0.0
        assert s.n_messages == 1 and s.file_position < s.size / 4


def test_writer_refuses_bad_input(tmp_path: Path) -> None:
    p = tmp_path / "w.mcap"
    w = SessionLogWriter(p, TOPICS)
    with pytest.raises(InvalidInput, match="missing fields"):
        w.append(0.0, "inputs", hand=[1, 2, 3], button=True)
    with pytest.raises(InvalidInput, match="unknown fields"):
        w.append(0.0, "inputs", hand=[1, 2, 3], button=True, phase=0, extra=1)
    with pytest.raises(InvalidInput, match="'hand' needs 3 number"):
        w.append(0.0, "inputs", hand=[1, 2], button=True, phase=0)
    with pytest.raises(InvalidInput, match=r"non-finite values in \['hand'\]"):
        w.append(0.0, "inputs", hand=[1, np.inf, 3], button=True, phase=0)
    with pytest.raises(InvalidInput, match="'phase' needs 1 integer"):
        w.append(0.0, "inputs", hand=[1, 2, 3], button=True, phase=0.5)
    with pytest.raises(InvalidInput, match="unknown topic"):
        w.append(0.0, "nope", x=1)
    w.append(0.0, "inputs", hand=[1, 2, 3], button=True, phase=0)
    with pytest.raises(InvalidInput, match="increasing"):
        w.append(0.0, "inputs", hand=[1, 2, 3], button=True, phase=0)
    with pytest.raises(InvalidInput, match="not strict JSON"):
        w.event(0.1, "bad", {"x": float("nan")})
    with pytest.raises(InvalidInput, match="not strict JSON"):
        w.close({"score": float("nan")})
    w.close()
    with pytest.raises(InvalidInput, match="closed"):
        w.append(1.0, "inputs", hand=[1, 2, 3], button=True, phase=0)
    assert read_log(p).complete and len(read_log(p)["inputs"]) == 1
    with pytest.raises(InvalidInput, match="file exists"):
        SessionLogWriter(p, TOPICS)
    with pytest.raises(InvalidInput, match="reserved"):
        SessionLogWriter(tmp_path / "r.mcap", {"events": TOPICS["inputs"]})
    with pytest.raises(InvalidInput, match="filled in by the writer"):
        SessionLogWriter(tmp_path / "r.mcap", TOPICS, {"mujoco_version": "1"})
    with pytest.raises(InvalidInput, match="not strict JSON"):
        SessionLogWriter(tmp_path / "r.mcap", TOPICS, {"x": float("inf")})
    assert not (tmp_path / "r.mcap").exists()


def test_exception_in_the_run_closes_the_log_with_the_reason(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    with pytest.raises(RuntimeError), SessionLogWriter(p, TOPICS) as w:
        w.append(0.0, "inputs", hand=[1, 2, 3], button=True, phase=0)
        raise RuntimeError("diverged")
    log = read_log(p)
    assert log.complete and log.aborted == "RuntimeError: diverged"


def test_keyframe_restores_the_state_bit_for_bit() -> None:
    """Capture the integration state mid-run, restore it into fresh MjData: stepping both
    with the same controls stays identical (warm start and act included)."""
    from hapto_sim.teleop import TeleopLoop

    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    # MuJoCo's state components (mjtState) do not include island sleep: a tree asleep at the
    # capture (here the live-line hardware, untouched) is awake in the restored MjData.
    model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    loop = TeleopLoop(model, None)
    hand = np.zeros(3)
    with loop:
        for k in range(300):
            hand[0] = 0.02 * np.sin(k * 0.01)
            loop.step(hand)
        frame = kf.capture(model, loop.data)
        ctrl_steps = []
        for _ in range(50):
            mujoco.mj_step(model, loop.data)
            ctrl_steps.append(kf.capture(model, loop.data))
        other = mujoco.MjData(model)
        kf.restore(model, other, frame)
        assert set(frame) >= {"time", "qpos", "qvel", "act", "warmstart", "ctrl"}
        for expected in ctrl_steps:
            mujoco.mj_step(model, other)
            got = kf.capture(model, other)
            for name in expected:
                np.testing.assert_array_equal(got[name], expected[name])
    with pytest.raises(InvalidInput, match="'qpos' has 2 values"):
        kf.restore(model, other, {**frame, "qpos": np.zeros(2)})


def test_engine_state_and_keyframe_resume_a_teleop_loop_bit_for_bit() -> None:
    """Snapshot a TeleopLoop mid-run (device, clutch, IK, NPI, fixtures, noise generator) with
    its MuJoCo key frame; a freshly built loop restored from the JSON continues exactly as the
    original did, through clutch and button use."""
    from hapto_sim.logs.engine_state import restore as restore_engine
    from hapto_sim.logs.engine_state import snapshot
    from hapto_sim.teleop import TeleopConfig, TeleopLoop
    from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath

    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")

    def make() -> TeleopLoop:
        cfg = TeleopConfig(seed=3, sensor_noise=1e-5)
        start = np.array(cfg.start_tip)
        line = GuidanceFixture(LinePath(start, start + np.array([0.25, -0.15, 0.0])))
        return TeleopLoop(model, line, config=cfg)

    def drive(loop: TeleopLoop, ks: range) -> list[np.ndarray]:
        out = []
        for k in ks:
            hand = np.array([0.03 * np.sin(k * 2e-3), 0.02 * np.sin(k * 1.3e-3), 0.0])
            rec = loop.step(hand, button=k % 400 < 20, clutch_pressed=1000 < k < 1100)
            out.append(np.concatenate([rec.tip, rec.force, rec.valve]))
        return out

    a, b = make(), make()
    with a:
        drive(a, range(900))
        text = json.dumps(snapshot(a, skip=lambda p: p.endswith(".records")), allow_nan=False)
        frame = kf.capture(model, a.data)
        expected = drive(a, range(900, 1800))
    with b:
        restore_engine(b, json.loads(text))
        kf.restore(model, b.data, frame)
        got = drive(b, range(900, 1800))
    np.testing.assert_array_equal(np.array(got), np.array(expected))
    c = make()
    with c:  # without the engine state the same key frame does not continue the run
        kf.restore(model, c.data, frame)
        assert not np.array_equal(np.array(drive(c, range(900, 1800))), np.array(expected))


def test_task_session_layout_replay_items_and_task_copy(tmp_path: Path) -> None:
    """A recorder log yields each step's inputs and the key frames in recorded order; the
    state difference to a key frame is 0 exactly when the state is the same; the task file
    travels in the log and is used when the one on disk changed."""
    from hapto_sim.logs.layout import (
        KEYFRAME_INTERVAL,
        SessionRecorder,
        StepInputs,
        replay_items,
        state_difference,
        task_from_log,
    )
    from hapto_sim.logs.reader import KeyFrame

    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    data = mujoco.MjData(model)
    task = tmp_path / "t.toml"
    task.write_text("name = 'x'\n")
    path = tmp_path / "s.mcap"
    rec = SessionRecorder(
        path, model=model, data=data, control_rate=1000.0, object_joints=["a"],
        meta={"task_file": str(task)},
        attachments={"task.toml": ("application/toml", task.read_bytes())},
    )  # fmt: skip
    n = 2500
    for k in range(n):
        mujoco.mj_step(model, data)
        rec.step(k, k * 1e-3, hand=[k, 0.0, 1.0], button=k == 7, clutch_pressed=k > 2000,
                 phase=k // 1000, observe=lambda: {"hardware": {"objects": [0.0]}})  # fmt: skip
    rec.close({"done": True})
    with LogStream(path) as s:
        items = list(replay_items(s))
        meta, attachments = s.meta, s.attachments
    steps = [i for i in items if isinstance(i, StepInputs)]
    frames = [(j, i) for j, i in enumerate(items) if isinstance(i, KeyFrame)]
    assert len(steps) == n and steps[7].button and steps[2001].clutch_pressed
    assert [f.step for _, f in frames] == [999, 1999, n - 1] and KEYFRAME_INTERVAL == 1.0
    # Each key frame comes right after the inputs of the step it follows.
    assert [j - sum(isinstance(i, KeyFrame) for i in items[:j]) for j, _ in frames] == [
        1000, 2000, n]  # fmt: skip
    last = frames[-1][1]
    assert state_difference(model, data, last) == 0.0
    data.qvel[3] += 1e-9
    assert state_difference(model, data, last) == pytest.approx(1e-9)
    assert meta["attachments"]["task.toml"] == __import__("hashlib").sha256(
        task.read_bytes()).hexdigest()  # fmt: skip
    assert task_from_log(meta, attachments, tmp_path / "copy") == (task, None)
    task.write_text("name = 'changed'\n")
    (tmp_path / "copy").mkdir()
    used, note = task_from_log(meta, attachments, tmp_path / "copy")
    assert used.read_text() == "name = 'x'\n" and "has changed since the run" in str(note)
    task.unlink()
    assert "is gone" in str(task_from_log(meta, attachments, tmp_path / "copy")[1])


def test_tool_poses_are_foxglove_poses_in_frame(tmp_path: Path) -> None:
    """The recorder's /tool_poses channel carries Foxglove's PosesInFrame schema (its 3D panel
    draws it) at 20 Hz, and every message validates against it; our reader skips it."""
    from types import SimpleNamespace

    import jsonschema

    from hapto_sim.logs.layout import SessionRecorder, observations

    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    data = mujoco.MjData(model)
    rec = SimpleNamespace(
        master=np.zeros(3), force=np.zeros(3), slave_target=np.array([1.0, 2.0, 3.0]),
        desired_tip=np.ones(3), tip=np.array([0.5, 0.25, 2.0]), q_desired=np.zeros(6),
        q=np.zeros(6), valve=np.zeros(6), valve_saturated=np.zeros(6, bool),
    )  # fmt: skip
    path = tmp_path / "p.mcap"
    r = SessionRecorder(path, model=model, data=data, control_rate=1000.0,
                        object_joints=[], meta={})  # fmt: skip
    obs = observations(rec, master_velocity=np.zeros(3), pressures=np.zeros(12), objects=[0.0])
    for k in range(1000):
        r.step(k, k * 1e-3, hand=np.zeros(3), button=False, clutch_pressed=False, phase=0,
               observe=lambda: obs)  # fmt: skip
    r.close()
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages(topics=["/tool_poses"]))
    assert len(msgs) == 20
    schema = json.loads(msgs[0][0].data)
    assert msgs[0][0].name == "foxglove.PosesInFrame" and msgs[0][0].encoding == "jsonschema"
    for _, _, m in msgs:
        body = json.loads(m.data)
        jsonschema.validate(body, schema)
        assert body["frame_id"] == "world"
        assert body["poses"][0]["position"] == {"x": 0.5, "y": 0.25, "z": 2.0}
    assert "tool_poses" not in read_log(path).topics


def test_engine_state_keeps_enums_and_shared_objects() -> None:
    """Enums come back as the enum (a StrEnum is not flattened to its string), and an object
    reached twice is restored once and shared."""
    from hapto_sim.logs.engine_state import restore as restore_engine
    from hapto_sim.logs.engine_state import snapshot
    from hapto_sim.tasks.spec import Role
    from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath

    line = GuidanceFixture(LinePath(np.zeros(3), np.ones(3)))
    holder = _Holder(role=Role.FAILURE, fixtures=[line], cache=([line], []))
    state = json.loads(json.dumps(snapshot(holder), allow_nan=False))
    fresh = _Holder(role=Role.SUCCESS, fixtures=[], cache=([], []))
    restore_engine(fresh, state)
    assert fresh.role is Role.FAILURE
    assert isinstance(fresh.fixtures[0], GuidanceFixture)
    assert fresh.cache[0][0] is fresh.fixtures[0]


class _Holder:
    def __init__(self, **attrs: object) -> None:
        self.__dict__.update(attrs)


_Holder.__module__ = "hapto_sim.logs.engine_state"  # the walker takes only hapto_sim's classes
import hapto_sim.logs.engine_state as _es  # noqa: E402

_es._Holder = _Holder  # type: ignore[attr-defined]  # so that its name resolves on restore
_Holder.__qualname__ = "_Holder"


def test_the_writers_fast_message_path_writes_what_mcap_add_message_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The writer adds messages to the ``mcap`` writer's chunk builder itself (a control loop
    writes one per step); the chunks, their indexes and the statistics are those of
    ``Writer.add_message``."""
    from hapto_sim.logs import writer as writer_mod

    monkeypatch.setattr(writer_mod.time, "time_ns", lambda: 1_700_000_000_123_456_789)
    topics = {"a": Topic({"x": Field(3)}), "b": Topic({"y": Field()})}
    summaries = []
    for fast in (True, False):
        path = tmp_path / f"{fast}.mcap"
        w = SessionLogWriter(path, topics, {"k": 1}, chunk_size=4096)
        assert w._fast is not None
        if not fast:
            w._fast = None
        for k in range(3000):
            w.append(k * 1e-3, "a", x=[k, 0.5, -1.0])
            if k % 7 == 0:
                w.append(k * 1e-3, "b", y=k / 7)
        w.append_encoded_rows(("b",), [3.5, 3.6], [b'{"t":3.5,"y":1.0}', b'{"t":3.6,"y":2.0}'])
        rows = [np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), np.array([38, 39])]
        text = orjson.dumps(rows, option=orjson.OPT_SERIALIZE_NUMPY)
        splice = Splice([b'{"t":%se-1,"x":[%s]}'], [[0]], 1)  # compiled where built
        w.append_spliced_rows(("a",), [3.8, 3.9], text, splice)
        w.event(3.9, "done")
        w.close({"ok": True})
        with open(path, "rb") as f:
            reader = make_reader(f)
            s = reader.get_summary()
            assert s is not None
            msgs = [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
        chunks = [
            (c.message_start_time, c.message_end_time, c.uncompressed_size, c.compressed_size,
             sorted(c.message_index_offsets))
            for c in s.chunk_indexes
        ]  # fmt: skip
        st = s.statistics
        assert st is not None
        summaries.append((msgs, chunks, st.message_count, dict(st.channel_message_counts),
                          st.message_start_time, st.message_end_time))  # fmt: skip
    assert summaries[0] == summaries[1]
    assert len(summaries[0][1]) > 10 and summaries[0][2] == 3000 + 429 + 2 + 2 + 1
    assert [m[3] for m in summaries[0][0] if m[0] == "/a"][-1] == b'{"t":39e-1,"x":[4.0,5.0,6.0]}'


def test_a_packed_topic_reads_back_as_its_rows_and_as_the_old_json_rows(tmp_path: Path) -> None:
    """A packed topic (the session log's /inputs since #14's fourth round) gives back every
    row exactly, as the same messages an unpacked topic (the old, per-row JSON /inputs) gives
    (replay_items, read_log): old logs read as before. Its schema validates the packed
    message, and keeps the rows' schema. Malformed packed messages end the read as damage."""
    import jsonschema

    from hapto_sim.logs.layout import INPUTS, replay_items
    from hapto_sim.logs.topics import json_schema, topic_from_schema

    rng = np.random.default_rng(4)
    n = 250
    rows = np.zeros((n, 7))
    rows[:, 0] = np.arange(n) * 1e-3 + 1e-4 * rng.random(n)
    rows[:, 1:4] = rng.standard_normal((n, 3)) * 0.1
    rows[:, 4] = np.arange(n) % 3 == 0
    rows[:, 5] = np.arange(n) % 5 == 0
    rows[:, 6] = np.arange(n) // 100
    old = Topic(dict(INPUTS.fields), description=INPUTS.description)  # unpacked
    paths = {}
    for name, topic in (("packed", INPUTS), ("json", old)):
        paths[name] = tmp_path / f"{name}.mcap"
        with SessionLogWriter(paths[name], {"inputs": topic}, META) as w:
            if topic.packed:
                for k0 in range(0, n, 30):
                    w.append_rows("inputs", rows[k0 : k0 + 30])
            else:
                for r in rows:
                    w.append_encoded(
                        float(r[0]),
                        "inputs",
                        json.dumps(
                            {"t": float(r[0]), "hand": r[1:4].tolist(), "button": bool(r[4]),
                             "clutch_pressed": bool(r[5]), "phase": int(r[6])}
                        ).encode(),
                    )  # fmt: skip
    items = {}
    for name, path in paths.items():
        with LogStream(path) as stream:
            items[name] = [(s.t, s.hand.tolist(), s.button, s.clutch_pressed, s.phase)
                           for s in replay_items(stream)]  # fmt: skip
    assert items["packed"] == items["json"]
    assert [i[0] for i in items["packed"]] == rows[:, 0].tolist()  # the times as given
    a, b = read_log(paths["packed"])["inputs"], read_log(paths["json"])["inputs"]
    np.testing.assert_array_equal(a.table, b.table)
    np.testing.assert_array_equal(a.table, rows)
    schema = json_schema("inputs", INPUTS)
    assert topic_from_schema(schema) == INPUTS
    with paths["packed"].open("rb") as f:
        msgs = [(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/inputs"])]
    assert len(msgs) == 9
    for data in msgs:
        jsonschema.validate(json.loads(data), schema)
    # Malformed: rows that disagree with "rows", bad base64, non-increasing times.
    for i, bad in enumerate(
        (b'{"t":0.0,"rows":2,"data":"AAAAAAAAAAA="}', b'{"t":0.0,"rows":1,"data":"not base64!"}')
    ):
        p = tmp_path / f"bad{i}.mcap"
        with SessionLogWriter(p, {"inputs": INPUTS}, META) as w:
            w._write("inputs", 0.0, bad)  # past the writer's checks
        with LogStream(p) as stream:
            assert list(stream.messages()) == [] and stream.damage is not None
    with pytest.raises(InvalidInput, match="increasing"):
        with SessionLogWriter(tmp_path / "t.mcap", {"inputs": INPUTS}, META) as w:
            w.append_rows("inputs", rows[[1, 0]])
    with pytest.raises(InvalidInput, match="non-finite"):
        with SessionLogWriter(tmp_path / "f.mcap", {"inputs": INPUTS}, META) as w:
            w.append_rows("inputs", np.where(rows == rows[3, 2], np.nan, rows)[:5])
