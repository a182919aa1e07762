"""The session log's fast encodings agree with their references: the observation messages
with the rounded values (bit for bit) and their schemas, the engine-state walker's plans with
a plain walk, the orjson text with the json module's, the chunks' zstd level, and the
recorder's gathering of small blocks with one block per batch, the times' rounding with
Python's and the message indexes with mcap's."""

from __future__ import annotations

import io
import json
import math
import struct
from pathlib import Path
from typing import Any

import jsonschema
import mujoco
import numpy as np
import pytest
import zstandard
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import compile_model
from hapto_sim.logs import Field, SessionLogWriter, Topic, read_log
from hapto_sim.logs import engine_state as es
from hapto_sim.logs.layout import (
    MASTER,
    SLAVE,
    SessionRecorder,
    _MessageFormat,
    hardware_topic,
)
from hapto_sim.logs.topics import json_schema
from hapto_sim.logs.writer import CHUNK_LEVEL, round_times
from hapto_sim.paths import MODELS_DIR


def _bits(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


def test_observation_messages_hold_the_rounded_values_bit_for_bit() -> None:
    """_MessageFormat's messages (all rows at once) are strict JSON that validates against each
    topic's schema, and read back as the time rounded to 1 ns and each field rounded to its
    decimals (rint(x·10^d) / 10^d, never -0), bit for bit; booleans are true where the value
    is not 0. A non-finite row gives None (the validating path names it)."""
    topics = {"master": MASTER, "slave": SLAVE, "hardware": hardware_topic(["a", "b"])}
    fmt = _MessageFormat(topics)
    rng = np.random.default_rng(11)
    m = 9
    values = rng.normal(0.0, 0.4, (m, fmt.width)) * rng.choice([1e-6, 1.0, 1e6], (m, fmt.width))
    values[0, :] = -1e-12  # rounds to 0, written as 0 (not -0)
    sat = [c for c, (n, a, b) in _columns(fmt) if n == "slave.valve_saturated"][0]
    values[:, sat] = rng.choice([0.0, 1.0, 0.25], (m, sat.stop - sat.start))
    t = np.array([round(x, 9) for x in (np.arange(m) * 0.01 + 0.009).tolist()])
    ns = [round(x * 1e9) for x in t.tolist()]
    texts = fmt.encode_rows(ns, values)
    assert texts is not None and len(texts) == 3 * m
    schemas = {name: json_schema(name, topic) for name, topic in topics.items()}
    for i in range(m):
        for j, (name, topic) in enumerate(topics.items()):
            raw = texts[3 * i + j]
            msg = json.loads(raw, parse_constant=_refuse)
            jsonschema.validate(msg, schemas[name])
            assert _bits(msg["t"]) == _bits(round(float(t[i]), 9))
            a0 = fmt.parts[j][1]
            for field, a, b in fmt.fields[name]:
                f = topic.fields[field]
                got = np.atleast_1d(np.array(msg[field], dtype=object))
                x = values[i, a0 + a : a0 + b]
                if f.kind == "boolean":
                    assert got.tolist() == (x != 0.0).tolist()
                    continue
                want = np.rint(x * 10.0**f.decimals) / 10.0**f.decimals + 0.0
                assert [_bits(float(v)) for v in got] == [_bits(v) for v in want.tolist()]
    bad = values.copy()
    bad[2, 5] = np.nan
    assert fmt.encode_rows(ns, bad) is None


def _columns(fmt: _MessageFormat) -> list[tuple[slice, tuple[str, int, int]]]:
    out = []
    for topic, a0, _ in fmt.parts:
        for name, a, b in fmt.fields[topic]:
            out.append((slice(a0 + a, a0 + b), (f"{topic}.{name}", a, b)))
    return out


def _refuse(name: str) -> None:
    raise ValueError(f"not strict JSON: {name}")


def test_the_walkers_plans_give_the_plain_walk_and_orjson_the_json_text(tmp_path: Path) -> None:
    """A task run's engine state: the second snapshot of an engine (its attribute plans and
    immutable encodings reused from the first) is the first one's, after the engine moved; the
    orjson text of a snapshot reads back as the json module's (a generator's 128-bit state
    included); and restoring it into a fresh run gives the same snapshot again."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.session import Session
    from hapto_sim.session.headless import step_source
    from hapto_sim.session.run import _not_state

    session, src = _started(tmp_path)
    task = session.task
    try:
        run = session.run
        cache = es.SnapshotCache()
        with callbacks.installed():
            for _ in range(3):
                step_source(session, src)
            first = es.snapshot(run, skip=_not_state, cache=cache)
            assert cache.plans
            for _ in range(3):
                step_source(session, src)
        plain = es.snapshot(run, skip=_not_state, cache=es.SnapshotCache())  # fresh plans
        planned = es.snapshot(run, skip=_not_state, cache=cache)
        assert planned == plain and _without_ids(planned) != _without_ids(first)
        bare = es.snapshot(run, skip=_not_state)  # no cache: immutable objects shared by $ref
        assert json.loads(json.dumps(bare))["v"]["loop"]["v"]["device"] is not None
        text = es.encode(planned)
        assert json.loads(text, parse_constant=_refuse) == json.loads(json.dumps(planned))
        assert '"$rng"' in text.decode() and b"NaN" not in text
        fresh = Session(task, log_dir=tmp_path / "fresh", block_periods=10)
        try:
            fresh.start()
            fresh.run.restore_engine_state(json.loads(text))
            again = es.snapshot(fresh.run, skip=_not_state, cache=es.SnapshotCache())
            assert json.loads(es.encode(again)) == json.loads(es.encode(plain))
        finally:
            fresh.close()
    finally:
        session.close()


def _without_ids(e: object) -> object:
    if isinstance(e, dict):
        return {k: _without_ids(v) for k, v in e.items() if k not in ("id", "$ref")}
    if isinstance(e, list):
        return [_without_ids(v) for v in e]
    return e


def test_encode_tags_what_orjson_cannot_write() -> None:
    """encode() writes ints beyond 64 bits (through json) and refuses what is not JSON."""
    assert json.loads(es.encode({"a": 2**100, "b": [1.5]})) == {"a": 2**100, "b": [1.5]}
    with pytest.raises(InvalidInput, match="not strict JSON"):
        es.encode({"a": object(), "b": 2**100})


def test_chunks_are_zstd_at_the_chosen_level_and_other_mcap_writers_keep_theirs(
    tmp_path: Path,
) -> None:
    """A session log's chunks are zstd at CHUNK_LEVEL (1) or at compression_level; an mcap
    Writer of anyone else in the process still compresses at zstd's default (3)."""
    topics = {"a": Topic({"x": Field(3)})}
    rng = np.random.default_rng(0)
    for level in (CHUNK_LEVEL, 5):
        path = tmp_path / f"l{level}.mcap"
        with SessionLogWriter(path, topics, {}, compression_level=level) as w:
            assert w.compression_level == level
            for k in range(3000):
                w.append(k * 1e-3, "a", x=rng.standard_normal(3))
        chunks = _chunks(path.read_bytes())
        assert len(chunks) >= 3
        for c in chunks:
            raw = zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
            assert c.data == zstandard.ZstdCompressor(level=level).compress(raw)
    buf = io.BytesIO()
    other = Writer(buf, compression=CompressionType.ZSTD)
    other.start()
    cid = other.register_channel("/x", "json", 0)
    for k in range(2000):
        other.add_message(cid, k, json.dumps({"k": k, "v": math.sin(k)}).encode(), k)
    other.finish()
    (c,) = _chunks(buf.getvalue())
    raw = zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
    assert c.data == zstandard.compress(raw) != zstandard.compress(raw, 1)
    with pytest.raises(InvalidInput, match="compression_level"):
        SessionLogWriter(tmp_path / "bad.mcap", topics, {}, compression_level=30)


def _chunks(data: bytes) -> list[Chunk]:
    return [r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records
            if isinstance(r, Chunk)]  # fmt: skip


def test_append_encoded_rows_checks_topics_counts_and_times(tmp_path: Path) -> None:
    topics = {"a": Topic({"x": Field()}), "p": Topic({"x": Field()}, packed=True)}
    with SessionLogWriter(tmp_path / "r.mcap", topics, {}) as w:
        pay = [b'{"t":0.001,"x":1.0}', b'{"t":0.002,"x":2.0}']
        w.append_encoded_rows(("a",), np.array([0.001, 0.002]), pay)
        for topics_, times, n in (
            (("p",), [0.003], 1),  # packed
            (("nope",), [0.003], 1),  # unknown
            (("a",), [0.003, 0.004], 1),  # payload count
            (("a",), [0.002], 1),  # not after the last
            (("a",), [0.004, 0.003], 2),  # not increasing
            (("a",), [0.0030000001], 1),  # not rounded to 1 ns
        ):
            with pytest.raises(InvalidInput):
                w.append_encoded_rows(topics_, np.array(times), [b"{}"] * n)
        assert w.counts["a"] == 2
    log = read_log(tmp_path / "r.mcap")
    assert log["a"].t.tolist() == [0.001, 0.002] and log["a"]["x"].ravel().tolist() == [1.0, 2.0]


@pytest.mark.parametrize("wall", [1e9, 0.0])
def test_the_recorder_gathers_small_blocks_into_the_log_of_one_block_a_batch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, wall: float
) -> None:
    """serve's 20-period blocks and a check's 100-period batches give the same log (tables,
    key frames, events), and /inputs in as many messages: the recorder gathers a key frame's
    worth and writes it before the key frame; an event writes what is gathered first, so it
    follows its step's rows. With GATHER_WALL_TIME spent (a real-time run), every block is
    written at once, and the log's tables are the same."""
    from hapto_sim.logs import layout

    monkeypatch.setattr(layout, "GATHER_WALL_TIME", wall)
    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(2)
    n = 2000
    hands = rng.normal(0.0, 0.05, (n, 3))
    buttons = (np.arange(n) % 37 == 0).astype(float)
    fmt_width = _MessageFormat(
        {"master": MASTER, "slave": SLAVE, "hardware": hardware_topic(["a"])}
    ).width
    obs = rng.normal(0.0, 0.3, (n // 10, fmt_width))
    logs = {}
    for block in (20, 100):
        path = tmp_path / f"b{block}.mcap"
        rec = SessionRecorder(path, model=model, data=data, control_rate=1000.0,
                              object_joints=["a"], meta={})  # fmt: skip
        for k0 in range(0, n, block):
            sl = slice(k0, k0 + block)
            rec.steps(
                k0, np.arange(k0, k0 + block) * 1e-3, hand=hands[sl], button=buttons[sl],
                clutch_pressed=np.zeros(block), phase=k0 // 1000,
                observe=lambda k0=k0, block=block: obs[k0 // 10 : (k0 + block) // 10],
                engine=lambda k0=k0: {"k": k0},
            )  # fmt: skip
            if k0 == 1000:
                rec.event(1.1, "mark", {"k": k0})
        rec.close({"done": True})
        logs[block] = read_log(path)
    a, b = logs[20], logs[100]
    for topic in ("inputs", "master", "slave", "hardware"):
        np.testing.assert_array_equal(a[topic].table, b[topic].table)
    assert [k.step for k in a.keyframes] == [k.step for k in b.keyframes] == [999, 1999]
    assert a.events == b.events
    with open(tmp_path / "b20.mcap", "rb") as f:
        from mcap.reader import make_reader

        sizes = [json.loads(m.data)["rows"]
                 for _, _, m in make_reader(f).iter_messages(topics=["/inputs"])]  # fmt: skip
    assert sizes == ([1000, 20, 980] if wall else [20] * 100)  # the event wrote 1000..1019


def test_every_chunk_has_message_indexes_that_point_at_its_messages(tmp_path: Path) -> None:
    """The TypeScript reader Foxglove uses (@mcap/core's McapIndexedReader) refuses a chunk
    index without message indexes: each chunk of a session log has one per channel in it,
    and every entry points at a Message record of that channel and time in the chunk."""
    from mcap.reader import make_reader
    from mcap.records import MessageIndex
    from mcap.stream_reader import breakup_chunk

    path = tmp_path / "m.mcap"
    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    rec = SessionRecorder(path, model=model, data=mujoco.MjData(model), control_rate=1000.0,
                          object_joints=["a"], meta={})  # fmt: skip
    width = _MessageFormat(
        {"master": MASTER, "slave": SLAVE, "hardware": hardware_topic(["a"])}
    ).width
    obs = np.random.default_rng(0).normal(0.0, 0.1, (300, width))
    for k0 in range(0, 3000, 100):
        rec.steps(k0, np.arange(k0, k0 + 100) * 1e-3, hand=np.zeros((100, 3)),
                  button=np.zeros(100), clutch_pressed=np.zeros(100), phase=0,
                  observe=lambda k0=k0: obs[k0 // 10 : k0 // 10 + 10])  # fmt: skip
    rec.close({})
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 3
    total = 0
    for ci in summary.chunk_indexes:
        chunk = next(iter(StreamReader(io.BytesIO(data[ci.chunk_start_offset :]),
                                       skip_magic=True, emit_chunks=True).records))  # fmt: skip
        assert isinstance(chunk, Chunk)
        records = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        messages = {}
        offset = 0
        for r in breakup_chunk(chunk):
            size = 9 + struct.unpack_from("<Q", records, offset + 1)[0]
            if type(r).__name__ == "Message":
                messages[offset] = (r.channel_id, r.log_time)
            offset += size
        assert ci.message_index_offsets and set(ci.message_index_offsets) == {
            c for c, _ in messages.values()}  # fmt: skip
        for cid, at in ci.message_index_offsets.items():
            index = next(iter(StreamReader(io.BytesIO(data[at:]), skip_magic=True).records))
            assert isinstance(index, MessageIndex) and index.channel_id == cid
            for log_time, position in index.records:
                assert messages[position] == (cid, log_time)
                total += 1
    assert total == sum(summary.statistics.channel_message_counts.values())


def test_round_times_is_python_round_to_9_decimals_bit_for_bit() -> None:
    """round_times (numpy, no Python per value) gives round(t, 9) of every time, bit for bit:
    control-loop times, random times up to an hour and beyond its numpy range, values a hair
    on either side of a tie (k + 0.5) ns, negative ones (-0.0 kept), non-finite ones."""
    rng = np.random.default_rng(5)
    k = np.concatenate([rng.integers(0, 10**8, 20000), rng.integers(0, 4 * 10**12, 20000)])
    ties = (k + 0.5) / 1e9  # many are exactly (k + 0.5) ns once multiplied by 1e9
    times = np.concatenate([
        np.cumsum(np.full(5000, 5e-4)), rng.uniform(0.0, 3600.0, 20000), k / 1e9, ties,
        np.nextafter(ties, 0.0), np.nextafter(ties, 1e9), rng.uniform(-2.0, 2.0, 5000),
        10.0 ** rng.uniform(-13.0, 4.0, 5000), [0.0, -0.0, -1e-12, 5e-10, 1.5e-9, 2.5e-9, 3e4],
    ])  # fmt: skip
    beyond = np.array([1e300, np.inf, -np.inf, np.nan, 4e4])  # rounded by round itself
    for t in (times, beyond, np.concatenate([times[:100], beyond])):
        got = round_times(t)
        want = [round(x, 9) for x in t.tolist()]
        assert [_bits(x) for x in got.tolist()] == [_bits(x) for x in want]
    assert round_times(np.zeros(0)).shape == (0,)


def test_the_message_index_is_written_as_mcap_writes_it() -> None:
    """The writer's message index record (two struct calls) is mcap's MessageIndex.write,
    byte for byte, empty or with entries."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import MessageIndex

    from hapto_sim.logs.writer import _MessageIndex

    rng = np.random.default_rng(3)
    for n in (0, 1, 321):
        records = list(zip(rng.integers(0, 2**63, n).tolist(), rng.integers(0, 2**40, n).tolist(),
                           strict=True))  # fmt: skip
        out = []
        for cls in (MessageIndex, _MessageIndex):
            rb = RecordBuilder()
            cls(channel_id=7, records=list(records)).write(rb)
            out.append(rb.end())
        assert out[0] == out[1] and len(out[0]) == 15 + 16 * n


def _plain(e: object) -> object:
    """A snapshot with the walker's dict subclasses (cached encodings) as plain dicts, its
    generator states kept as they are."""
    if type(e) is es._Verbatim:
        return e
    if isinstance(e, dict):
        return {k: _plain(v) for k, v in e.items()}
    if isinstance(e, list):
        return [_plain(v) for v in e]
    return e


def _find(e: object, want: type, path: str = "root") -> list[tuple[str, object]]:
    """(path, encoding) of the cached encodings (``want``) in a snapshot."""
    out: list[tuple[str, object]] = []
    if type(e) is want:
        return [(path, e)]
    if isinstance(e, dict):
        for k, v in e.items():
            out += _find(v, want, f"{path}.{k}")
    elif isinstance(e, list):
        for i, v in enumerate(e):
            out += _find(v, want, f"{path}[{i}]")
    return out


def test_cached_encodings_are_written_as_orjson_writes_them_and_never_stale(
    tmp_path: Path,
) -> None:
    """A run's engine state with its cache: the immutable parameters' encodings carry their
    text, and encode() gives byte for byte the text of the same snapshot without them. The
    cache serves nothing stale: a frozen fixture that holds an array (walked every time, not
    cached) shows the array's new values, and after restore_engine_state, which writes into
    the frozen parameters in place, the next snapshot shows the restored values."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.session.headless import step_source

    session, src = _started(tmp_path)
    try:
        run = session.run
        with callbacks.installed():
            for _ in range(3):
                step_source(session, src)
        first = run.engine_state()
        again = run.engine_state()  # served from the cache
        cached = _find(again, es._Encoded)
        assert len(cached) > 10 and any(".config" in p for p, _ in cached)
        assert es.encode(again) == es.encode(_plain(again)) == es.encode(_plain(first))
        # A frozen fixture holding an array: its new values, not the last snapshot's.
        i, chain, arr = _frozen_array(run.loop.fixtures.fixtures)
        before = arr.copy()
        try:
            arr += 0.25
            e = json.loads(es.encode(run.engine_state()))
            e = e["v"]["loop"]["v"]["fixtures"]["v"]["fixtures"]["$t"][i]
            for name in chain:
                e = e["v"][name]
            assert e["v"] == (before + 0.25).ravel().tolist()
        finally:
            arr[...] = before
        # Restoring writes into the frozen parameters in place: no stale encoding after it.
        state = json.loads(es.encode(run.engine_state()))
        ik = state["v"]["loop"]["v"]["config"]["v"]["ik"]
        name = next(k for k, v in ik["v"].items() if type(v) is float)
        old = ik["v"][name]
        copies = [e for e in _objects(state) if e["$o"] == ik["$o"]]  # (the IK's own too)
        for e in copies:
            e["v"][name] = old + 0.5
        try:
            run.restore_engine_state(state)
            after = json.loads(es.encode(run.engine_state()))
            assert after["v"]["loop"]["v"]["config"]["v"]["ik"]["v"][name] == old + 0.5
        finally:
            for e in copies:
                e["v"][name] = old
            run.restore_engine_state(state)
        assert json.loads(es.encode(run.engine_state())) == json.loads(es.encode(_plain(first)))
    finally:
        session.close()


def test_the_writers_ns_grid_test_is_pythons_round_to_9_decimals() -> None:
    """append_encoded_rows' check that times are rounded to 1 ns (rint(t·1e9) / 1e9 gives t
    back) says what ``round(t, 9) == t`` says, time by time: on the grid, one ulp off it,
    half-way between two nanoseconds, and beyond the range numpy rounds (through round)."""
    from hapto_sim.logs.writer import _on_the_ns_grid

    rng = np.random.default_rng(5)
    on = [round(x, 9) for x in rng.uniform(0.0, 3600.0, 400).tolist()]
    on += [round(x, 9) for x in rng.uniform(0.0, 2e-6, 50).tolist()]
    times = on + [math.nextafter(x, math.inf) for x in on] + [math.nextafter(x, 0) for x in on]
    times += [(k + 0.5) * 1e-9 for k in range(40)] + [0.0, 5e4 + 1e-9, 5e4 + 1.5e-9, 4e4]
    for t in times:
        a = np.array([t])
        want = round(t, 9) == t
        assert _on_the_ns_grid(a, np.rint(a * 1e9), t) is want, t
    grid = np.array(sorted(on))
    assert _on_the_ns_grid(grid, np.rint(grid * 1e9), float(grid[-1]))


def _frozen_array(fixtures: Any) -> tuple[int, list[str], np.ndarray]:
    """A float array held by a frozen fixture (directly or by one of its objects): the
    fixture's index, the attribute names down to it, the array."""
    for i, f in enumerate(fixtures):
        if not es._frozen(type(f)) or es._immutable(f):
            continue
        for k, v in vars(f).items():
            if isinstance(v, np.ndarray) and v.dtype.kind == "f":
                return i, [k], v
            for k2, v2 in getattr(v, "__dict__", {}).items():
                if isinstance(v2, np.ndarray) and v2.dtype.kind == "f" and v2.flags.writeable:
                    return i, [k, k2], v2
    raise AssertionError("no frozen fixture holds an array")


def _objects(e: Any) -> list[dict[str, Any]]:
    """Every encoded object (``{"$o": ...}``) in a snapshot."""
    out = []
    if isinstance(e, dict):
        if "$o" in e:
            out.append(e)
        for v in e.values():
            out += _objects(v)
    elif isinstance(e, list):
        for v in e:
            out += _objects(v)
    return out


def test_the_compiled_splice_gives_the_references_records_bit_for_bit() -> None:
    """Splice.records (the compiled library) against records_reference (bytes.split, % and a
    struct head per record): the same record bytes and offsets, for the recorder's observation
    topics and for other layouts (one topic, one row, width-1 fields, booleans, long numbers),
    at several chunk offsets, sequences and times; a text that does not hold the rows is
    refused by both."""
    from hapto_sim.logs.splice import Splice, compiled

    if compiled() is None:
        pytest.skip("the compiled splice (_splice) is not built")
    rng = np.random.default_rng(3)
    cases = [
        {"master": MASTER, "slave": SLAVE, "hardware": hardware_topic(["a", "b", "c"])},
        {"hardware": hardware_topic([])},
        {"x": Topic({"v": Field(decimals=3), "ok": Field(kind="boolean")})},
    ]
    for topics in cases:
        fmt = _MessageFormat(topics)
        k = len(topics)
        for m in (1, 2, 37, 100):
            values = rng.normal(0.0, 1.0, (m, fmt.width)) * rng.choice([1e-7, 1.0, 1e9], (m, 1))
            values[rng.random((m, fmt.width)) < 0.2] = 0.0
            ns = np.cumsum(rng.integers(1, 10**9, m)) + 10**18
            text = fmt.encode_text(ns.tolist(), values)
            assert text is not None
            cids = rng.integers(1, 60000, k).tolist()
            seq0 = rng.integers(0, 2**31, k).tolist()
            base = int(rng.integers(0, 2**40))
            got = fmt.splice.records(text, m, cids, seq0, ns, base)
            want = fmt.splice.records_reference(text, m, cids, seq0, ns, base)
            assert got[0] == want[0] and got[1] == want[1]
            assert len(got[1]) == m * k and got[1][0] == base
            with pytest.raises(ValueError):
                fmt.splice.records(text[:-2], m, cids, seq0, ns, base)
            with pytest.raises(ValueError):
                fmt.splice.records_reference(text, m + 1, cids, seq0, ns, base)
            with pytest.raises(ValueError):
                fmt.splice.records(text, m + 1, cids, seq0, np.append(ns, ns[-1] + 1), base)
    with pytest.raises(ValueError, match="one %s"):
        Splice([b'{"t":%se-9}'], [[0]], 1)


def test_a_missing_splice_library_falls_back_with_one_warning(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Without the _splice library the recorder writes the same messages through the Python
    reference, after one warning that says so."""
    from hapto_sim import native
    from hapto_sim.logs import splice

    model = compile_model(MODELS_DIR / "liveline" / "scene_hook.xml")
    data = mujoco.MjData(model)
    with monkeypatch.context() as patch:  # (only the splice's loader: not cached)
        patch.setattr(native, "extension_path", lambda *_a: None)
        with pytest.warns(RuntimeWarning, match="compiled log records unavailable"):
            assert splice.compiled.__wrapped__() is None
    rng = np.random.default_rng(4)
    logs = []
    for name, lib in (("c", True), ("py", False)):
        rec = SessionRecorder(
            tmp_path / f"{name}.mcap", model=model, data=data, control_rate=1000.0,
            object_joints=["a"], meta={},
        )  # fmt: skip
        if not lib:
            rec._flat.splice._lib = None
        rng = np.random.default_rng(4)
        for k0 in range(0, 2000, 100):
            obs = rng.normal(0.0, 0.1, (10, rec._flat.width))
            t = np.arange(k0, k0 + 100) * 1e-3
            z = np.zeros(100)
            rec.steps(k0, t, hand=rng.normal(0, 0.1, (100, 3)), button=z, clutch_pressed=z,
                      phase=0, observe=lambda obs=obs: obs)  # fmt: skip
        rec.close({})
        logs.append(read_log(tmp_path / f"{name}.mcap"))
    for topic in ("master", "slave", "hardware"):
        a, b = logs[0][topic], logs[1][topic]
        assert a.t.tolist() == b.t.tolist() and len(a.t) == 200
        for field in a.fields:
            assert a[field].tobytes() == b[field].tobytes()


def test_a_key_frame_without_a_regions_float_tuple_restores_it() -> None:
    """Key frames written before the regions' plain-float tuple (``_floats``) existed restore
    it from the region's recorded attributes (Region.__setstate__), whether the region is
    restored into another one of its class or built anew (a region created during the run):
    the tuple of a region built from those parameters, and the same signed distances."""
    from hapto_sim.virtual_fixtures.regions import BoxRegion, CapsuleRegion, SphereRegion

    pairs = [
        (SphereRegion([0.1, 0.2, 0.3], 0.05), SphereRegion([1.0, 1.0, 1.0], 0.2)),
        (CapsuleRegion([0, 0, 0], [0.3, 0.1, 0.0], 0.04), CapsuleRegion([1, 2, 3], [1, 2, 4], 1)),
        (
            BoxRegion([0.2, 0, 0], [0.1, 0.2, 0.3], [1, 0, 0, 0]),
            BoxRegion([5, 5, 5], [1, 1, 1], [0, 1, 0, 0]),
        ),  # noqa: E501
    ]
    points = [[0.15, 0.22, 0.31], [0.0, 0.05, 0.0], [0.3, 0.3, 0.3]]
    for region, other in pairs:
        old = json.loads(es.encode(es.snapshot(region)))
        del old["v"]["_floats"]  # as written before it existed
        es.restore(other, old)
        built = es._Restorer(lambda _p: False).dec(None, old, "root")
        for got in (other, built):
            assert type(got) is type(region) and got._floats == region._floats
            assert got.signed_distance_list(points) == region.signed_distance_list(points)


def _started(tmp_path: Path) -> tuple[Any, Any]:
    """A started session of b_insert_upper_pin (block step) and its scripted operator."""
    from hapto_sim.paths import TASKS_DIR
    from hapto_sim.session import ScriptedInputs, Session
    from hapto_sim.tasks import load_task

    session = Session(load_task(TASKS_DIR / "b_insert_upper_pin.toml"), log_dir=tmp_path,
                      block_periods=10)  # fmt: skip
    session.start()
    return session, ScriptedInputs(session.run)
