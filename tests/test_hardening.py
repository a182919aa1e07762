"""Regression tests of issue 16's examples: each hostile input gives exit 2 (or 1 for a diverged
simulation) with one clear line, never a traceback, a hang or a bogus result."""

from __future__ import annotations

import base64
import json
import os
import struct
import subprocess
import sys
import time
import tracemalloc
import zlib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from hapto_sim.cli import main
from hapto_sim.divergence import DivergenceGuard
from hapto_sim.exceptions import InvalidInput, SimulationDiverged
from hapto_sim.logs.topics import Topic, topic_from_schema, unpack_rows
from hapto_sim.paths import MODELS_DIR, TASKS_DIR
from hapto_sim.session_log import (
    _CHUNK,
    _PREAMBLE,
    _RECORD,
    FORMAT_MAJOR,
    FORMAT_MINOR,
    KIND_DATA,
    KIND_FOOTER,
    KIND_HEADER,
    MAX_RECORD_BYTES,
    RECORD_MAGIC,
    SIGNATURE,
    SessionLog,
)

RIG_SCENE = str(MODELS_DIR / "rig" / "scene.xml")
TASK = TASKS_DIR / "b_insert_upper_pin.toml"


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err.strip()


def _one_line(err: str) -> None:
    assert err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err


# ------------------------------------------------------------------------ crafted session logs
def _record(kind: int, payload: bytes, flags: int = 0) -> bytes:
    head = _RECORD.pack(RECORD_MAGIC, kind, flags, 0, len(payload), 0)
    crc = zlib.crc32(payload, zlib.crc32(head[4:12]))
    return head[:12] + struct.pack("<I", crc) + payload


def craft_log(
    path: Path,
    header: str | bytes,
    table: np.ndarray,
    *,
    footer: bool = True,
    chunk_rows: int = 1000,
) -> Path:
    """A session log written byte by byte (no writer-side validation): ``header`` is the raw
    JSON text of the header record, ``table`` the rows (time column first)."""
    body = [_PREAMBLE.pack(SIGNATURE, FORMAT_MAJOR, FORMAT_MINOR, 0)]
    body.append(_record(KIND_HEADER, header if isinstance(header, bytes) else header.encode()))
    table = np.ascontiguousarray(table, dtype="<f8")
    for first in range(0, len(table), chunk_rows):
        rows = table[first : first + chunk_rows]
        body.append(_record(KIND_DATA, _CHUNK.pack(first, len(rows), 0) + rows.tobytes()))
    if footer:
        foot = {"summary": None, "aborted": None, "n_rows": len(table), "n_events": 0,
                "n_chunks": 0, "end_time": ""}  # fmt: skip
        body.append(_record(KIND_FOOTER, json.dumps(foot).encode()))
    path.write_bytes(b"".join(body))
    return path


@pytest.fixture(scope="module")
def task_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, np.ndarray]:
    """A real 0.3 s task session log in the old format: (path, header dict, table)."""
    from _hslog import write_hslog

    from hapto_sim.tasks import load_task

    path = write_hslog(tmp_path_factory.mktemp("logs") / "run.hslog", load_task(TASK), 300)
    raw = path.read_bytes()
    _, _, _, _, length, _ = _RECORD.unpack_from(raw, _PREAMBLE.size)
    start = _PREAMBLE.size + _RECORD.size
    header = json.loads(raw[start : start + length])
    return path, header, SessionLog.read(path).table.copy()


def _column(header: dict, name: str) -> int:
    col = 1
    for ch in header["channels"]:
        if ch["name"] == name:
            return col
        col += ch["width"]
    raise KeyError(name)


def test_real_task_log_replays_identically(
    task_log: tuple[Path, dict, np.ndarray], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _cli(capsys, "replay", str(task_log[0]), "--json")
    assert code == 0 and json.loads(out)["identical"] is True


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("seed_text", "meta['seed']"),
        ("seed_nan", "not valid strict JSON"),
        ("seed_negative", "meta['seed']"),
        ("seed_400_digits", "meta['seed']"),
        ("phase_nan", "phase"),
        ("phase_out_of_range", "phase"),
        ("missing_channel", "no 'hand' channel"),
        ("time_nan", "time column"),
        ("time_backwards", "time column"),
        ("button_2", "button must be 0 or 1"),
        ("fixtures_text", "meta['fixtures']"),
        ("width_huge", "malformed channel"),
        ("not_utf8", "not valid strict JSON"),
    ],
)
def test_crafted_log_headers_and_channels_are_bad_input(
    what: str,
    message: str,
    task_log: tuple[Path, dict, np.ndarray],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, header, table = task_log
    header = json.loads(json.dumps(header))
    table = table.copy()
    meta = header["meta"]
    text = None
    if what == "seed_text":
        meta["seed"] = "seven"
    elif what == "seed_nan":
        text = json.dumps(header).replace(f'"seed": {meta["seed"]}', '"seed": NaN')
        assert "NaN" in text
    elif what == "seed_negative":
        meta["seed"] = -1
    elif what == "seed_400_digits":
        meta["seed"] = int("9" * 400)
    elif what == "phase_nan":
        table[5, _column(header, "phase")] = np.nan
        for ch in header["channels"]:
            if ch["name"] == "phase":
                ch["allow_nonfinite"] = True
    elif what == "phase_out_of_range":
        table[5, _column(header, "phase")] = 99.0
    elif what == "missing_channel":
        col = _column(header, "hand")
        header["channels"] = [c for c in header["channels"] if c["name"] != "hand"]
        table = np.delete(table, np.s_[col : col + 3], axis=1)
    elif what == "time_nan":
        table[7, 0] = np.nan
    elif what == "time_backwards":
        table[7, 0] = table[3, 0]
    elif what == "button_2":
        table[9, _column(header, "button")] = 2.0
    elif what == "fixtures_text":
        meta["fixtures"] = "yes"
    elif what == "width_huge":
        header["channels"][0]["width"] = 10**12
    elif what == "not_utf8":
        text = b"\xff\xfe" + json.dumps(header).encode()
    path = craft_log(tmp_path / "crafted.hslog", text if text is not None else json.dumps(header),
                     table)  # fmt: skip
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2, err
    _one_line(err)
    assert message in err, err


def test_a_611_kB_record_cannot_allocate_600_MB(tmp_path: Path) -> None:
    """A zlib bomb in a data record: refused while decompressing, memory stays bounded."""
    bomb = zlib.compress(bytes(600_000_000), 9)
    assert len(bomb) < 700_000
    header = json.dumps({"meta": {}, "channels": [{"name": "x", "width": 1}]})
    body = _PREAMBLE.pack(SIGNATURE, FORMAT_MAJOR, FORMAT_MINOR, 0)
    body += _record(KIND_HEADER, header.encode()) + _record(KIND_DATA, bomb, flags=1)
    path = tmp_path / "bomb.hslog"
    path.write_bytes(body)
    tracemalloc.start()
    try:
        with pytest.raises(InvalidInput, match="decompresses to more than"):
            SessionLog.read(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 3 * MAX_RECORD_BYTES, peak  # decompression stops at the limit, not 600 MB


@pytest.mark.parametrize("kind", ["fifo", "devzero", "dir"])
def test_replay_refuses_non_regular_files_at_once(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if kind == "fifo":
        path = tmp_path / "log.hslog"
        os.mkfifo(path)
    elif kind == "devzero":
        path = Path("/dev/zero")
    else:
        path = tmp_path
    t0 = time.monotonic()
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2 and time.monotonic() - t0 < 5.0
    _one_line(err)


def test_replay_salvage_recovers_a_log_corrupted_mid_file(
    task_log: tuple[Path, dict, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, header, table = task_log
    path = craft_log(tmp_path / "c.hslog", json.dumps(header), table, chunk_rows=100)
    raw = bytearray(path.read_bytes())
    # Damage the third data chunk (rows 200..299): one flipped byte in its payload.
    first_data = raw.index(RECORD_MAGIC, _PREAMBLE.size + 1)
    third = first_data
    for _ in range(2):
        third = raw.index(RECORD_MAGIC + bytes([KIND_DATA]), third + 1)
    raw[third + _RECORD.size + 40] ^= 0xFF
    path.write_bytes(bytes(raw))
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2 and "is corrupt" in err and "--salvage" in err
    _one_line(err)
    code, out, err = _cli(capsys, "replay", str(path), "--salvage", "--json")
    summary = json.loads(out)
    assert code == 0, err
    assert summary["identical"] is True and summary["steps"] == 200
    assert summary["skipped_records"] == 1


def test_free_practice_logs_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hapto_sim.hydraulics import installed
    from hapto_sim.paths import FREE_PRACTICE_TASK
    from hapto_sim.session import Inputs, Session
    from hapto_sim.tasks import load_task

    task = load_task(FREE_PRACTICE_TASK)
    session = Session(task, log_dir=tmp_path, meta={"free_practice": True})
    try:
        session.start()
        with installed():
            for k in range(200):
                session.step(Inputs(np.array([0.0, 1e-4 * k, 0.0])))
        session.finish()
        (path,) = session.log_paths
    finally:
        session.close("done")
    code, out, err = _cli(capsys, "replay", str(path), "--json")
    assert code == 0, err
    assert json.loads(out)["identical"] is True and json.loads(out)["reproduced"] is True


# ------------------------------------------------------------------------ crafted MCAP logs
@pytest.fixture(scope="module")
def mcap_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 0.3 s task session log of the engine, in small chunks (16 KiB, several chunks)."""
    import hapto_sim.logs.layout as layout
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import TaskRun
    from hapto_sim.tasks import load_task

    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    mp = pytest.MonkeyPatch()
    mp.setattr(layout, "CHUNK_SIZE", 16 * 1024)
    try:
        run = TaskRun(load_task(TASK), log_path=path)
        with installed():
            for k in range(300):
                run.step(np.array([0.0, 1e-4 * k, 0.0]))
        run.close()  # aborted "closed": no outcome to compare
    finally:
        mp.undo()
    return path


def rewrite_mcap(
    src: Path,
    dst: Path,
    *,
    meta: dict | None = None,
    meta_text: dict[str, str] | None = None,
    message: object = None,
    schema: object = None,
    unpack: bool = False,
) -> Path:
    """Copy a session log record by record with the ``mcap`` package, without the project's
    writer-side validation: ``meta`` replaces metadata values (``meta_text``: raw JSON text),
    ``message(topic, body) -> bytes | None`` rewrites (None: drops) each message's JSON,
    ``schema(topic, schema) -> schema | None`` each channel's JSON Schema (None: no channel).
    ``unpack``: the packed /inputs written as one JSON message per row first (the layout of
    the logs from before #14's fourth round)."""
    from mcap.writer import CompressionType, Writer

    from hapto_sim.logs.writer import CRC_KEY, META_RECORD, metadata_crc

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        records = list(reader.iter_messages(log_time_order=False))
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    with open(dst, "wb") as out:
        w = Writer(out, chunk_size=16 * 1024, compression=CompressionType.ZSTD)
        w.start()
        for m in metadata:
            entries = {k: v for k, v in m.metadata.items() if k != CRC_KEY}
            if m.name == META_RECORD:
                entries.update({k: json.dumps(v) for k, v in (meta or {}).items()})
                entries.update(meta_text or {})
                entries[CRC_KEY] = metadata_crc(entries)
                w.add_metadata(m.name, entries)
        for a in attachments:
            w.add_attachment(a.log_time, a.create_time, a.name, a.media_type, a.data)
        ids: dict[int, int | None] = {}
        packed: dict[int, Topic] = {}
        for cid, ch in summary.channels.items():
            sch = summary.schemas[ch.schema_id]
            body = json.loads(sch.data)
            if unpack and "rows_schema" in body:
                packed[cid] = topic_from_schema(body)
                body = body["rows_schema"]
            if schema is not None:
                body = schema(ch.topic, body)  # type: ignore[operator]
            if body is None:
                ids[cid] = None
                continue
            sid = w.register_schema(sch.name, sch.encoding, json.dumps(body).encode())
            ids[cid] = w.register_channel(ch.topic, ch.message_encoding, sid)
        seq = 0
        for _, ch, msg in records:
            new = ids[ch.id]
            items = [(msg.log_time, msg.data)]
            if ch.id in packed:  # its rows, each a message at its own time
                body = json.loads(msg.data)
                start = msg.log_time - round(body["t"] * 1e9)
                items = [
                    (start + round(r["t"] * 1e9), json.dumps(r).encode())
                    for r in unpack_rows(packed[ch.id], body)
                ]
            for log_time, raw in items:
                data = raw if message is None else message(ch.topic, json.loads(raw))  # type: ignore[operator]
                if new is not None and data is not None:
                    w.add_message(new, log_time, data, log_time, seq)
                    seq += 1
        for m in metadata:
            if m.name != META_RECORD:
                w.add_metadata(m.name, dict(m.metadata))
        w.finish()
    return dst


def _inputs(edit: object) -> object:
    """A message rewriter that applies ``edit(body)`` to the 6th /inputs message."""
    seen = {"n": 0}

    def rewrite(topic: str, body: dict) -> bytes | None:
        if topic == "/inputs":
            seen["n"] += 1
            if seen["n"] == 6:
                text = edit(body)  # type: ignore[operator]
                return text if isinstance(text, bytes) else json.dumps(body).encode()
        return json.dumps(body).encode()

    return rewrite


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("seed_text", "meta['seed']"),
        ("seed_nan", "not strict JSON"),
        ("seed_negative", "meta['seed']"),
        ("seed_400_digits", "meta['seed']"),
        ("fixtures_text", "meta['fixtures']"),
        ("phase_null", "phase None is not an integer"),
        ("phase_out_of_range", "phase 99 is not a phase index"),
        ("button_2", "button and clutch_pressed must be true or false"),
        ("hand_text", "malformed /inputs"),
        ("time_nan", "malformed message on /inputs"),
        ("time_backwards", "malformed message on /inputs"),
        ("missing_channel", "no /inputs channel"),
        ("width_huge", "no /inputs channel"),
        ("not_utf8", "damaged record"),
    ],
)
def test_crafted_mcap_logs_are_bad_input(
    what: str, message: str, mcap_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Hostile metadata, messages and schemas in an MCAP session log: `replay` exits 2 with one
    line naming the problem (a damaged message also names --salvage)."""
    kw: dict = {}
    if what == "seed_text":
        kw["meta"] = {"seed": "seven"}
    elif what == "seed_nan":
        kw["meta_text"] = {"seed": "NaN"}
    elif what == "seed_negative":
        kw["meta"] = {"seed": -1}
    elif what == "seed_400_digits":
        kw["meta_text"] = {"seed": "9" * 400}
    elif what == "fixtures_text":
        kw["meta"] = {"fixtures": "yes"}
    elif what == "phase_null":
        kw["message"] = _inputs(lambda b: b.update(phase=None))
    elif what == "phase_out_of_range":
        kw["message"] = _inputs(lambda b: b.update(phase=99))
    elif what == "button_2":
        kw["message"] = _inputs(lambda b: b.update(button=2))
    elif what == "hand_text":
        kw["message"] = _inputs(lambda b: b.update(hand=["a", 0, 0]))
    elif what == "time_nan":
        kw["message"] = _inputs(
            lambda b: json.dumps({**b, "t": "T"}).replace('"T"', "NaN").encode()
        )
    elif what == "time_backwards":
        kw["message"] = _inputs(lambda b: b.update(t=0.0))
    elif what == "missing_channel":
        kw["schema"] = lambda topic, s: None if topic == "/inputs" else s
    elif what == "width_huge":

        def huge(topic: str, s: dict) -> dict:
            if topic == "/inputs":
                s["properties"]["hand"].update(minItems=10**12, maxItems=10**12)
            return s

        kw["schema"] = huge
    elif what == "not_utf8":
        kw["meta"] = {"scene": "QQQQ"}
    path = rewrite_mcap(mcap_log, tmp_path / "crafted.mcap", unpack=True, **kw)
    if what == "not_utf8":
        raw = path.read_bytes()
        path.write_bytes(raw.replace(b"QQQQ", b"\xff\xfe\xff\xfe", 1))
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2, err
    _one_line(err)
    assert message in err, err
    if what.startswith("time_"):
        assert "--salvage" in err


def _packed_row(edit: object) -> object:
    """A message rewriter that applies ``edit(table)`` to the rows of the 2nd packed /inputs
    message (a (rows, 7) float64 table: t, hand, button, clutch_pressed, phase)."""
    seen = {"n": 0}

    def rewrite(topic: str, body: dict) -> bytes | None:
        if topic == "/inputs":
            seen["n"] += 1
            if seen["n"] == 2:
                raw = base64.b64decode(body["data"])
                table = np.frombuffer(raw, dtype="<f8").reshape(body["rows"], -1).copy()
                edit(table)  # type: ignore[operator]
                body["data"] = base64.b64encode(table.astype("<f8").tobytes()).decode()
        return json.dumps(body).encode()

    return rewrite


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("phase_out_of_range", "phase 99 is not a phase index"),
        ("button_2", "malformed message on /inputs"),
        ("hand_nan", "malformed message on /inputs"),
        ("time_backwards", "malformed message on /inputs"),
        ("rows_wrong", "malformed message on /inputs"),
    ],
)
def test_crafted_packed_inputs_are_bad_input(
    what: str, message: str, mcap_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Hostile rows in the packed /inputs (the layout since #14's fourth round): `replay`
    exits 2 with one line naming the problem."""

    def edit(table: np.ndarray) -> None:
        if what == "phase_out_of_range":
            table[3, 6] = 99.0
        elif what == "button_2":
            table[3, 4] = 2.0
        elif what == "hand_nan":
            table[3, 2] = np.nan
        elif what == "time_backwards":
            table[3, 0] = table[2, 0]

    rewrite = _packed_row(edit)
    if what == "rows_wrong":

        def rewrite(topic: str, body: dict) -> bytes | None:  # type: ignore[misc]
            if topic == "/inputs":
                body["rows"] += 1
            return json.dumps(body).encode()

    path = rewrite_mcap(mcap_log, tmp_path / "crafted.mcap", message=rewrite)
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2, err
    _one_line(err)
    assert message in err, err


def test_an_unmodified_rewrite_replays_identically(
    mcap_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The crafting above changes only what each case changes; a log with the old /inputs
    (one JSON message per step, before #14's fourth round) replays identically too."""
    for unpack in (False, True):
        path = rewrite_mcap(mcap_log, tmp_path / f"same{unpack}.mcap", unpack=unpack)
        code, out, err = _cli(capsys, "replay", str(path), "--json")
        summary = json.loads(out)
        assert code == 0, {k: v for k, v in summary.items() if k != "tasks"}
        assert summary["identical"] is True and summary["steps"] == 300
        assert summary["keyframes"] == 1


def test_a_zstd_bomb_chunk_cannot_allocate_600_MB(mcap_log: Path, tmp_path: Path) -> None:
    """A chunk whose zstd data inflates to 600 MB but declares 1 kB: refused while inflating,
    memory stays bounded, everything before it is read."""
    import zstandard
    from mcap.records import Chunk

    from hapto_sim.logs import LogStream
    from hapto_sim.logs.reader import MAX_CHUNK

    raw = mcap_log.read_bytes()
    bomb = zstandard.ZstdCompressor(level=19).compress(bytes(600_000_000))
    assert len(bomb) < 1_000_000
    chunk = Chunk(message_start_time=0, message_end_time=0, uncompressed_size=1000,
                  uncompressed_crc=0, compression="zstd", data=bomb)  # fmt: skip
    from mcap.data_stream import RecordBuilder

    rb = RecordBuilder()
    chunk.write(rb)
    with open(mcap_log, "rb") as f:
        index = make_reader(f).get_summary()
    assert index is not None
    first_chunk = index.chunk_indexes[0].chunk_start_offset
    path = tmp_path / "bomb.mcap"
    path.write_bytes(raw[:first_chunk] + rb.end() + raw[first_chunk:])
    tracemalloc.start()
    try:
        with LogStream(path) as s:
            n = sum(1 for _ in s.messages())
            damage = s.damage
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert n == 0 and "chunk inflates to 1001 bytes, 1000 declared" in str(damage)
    assert peak < 64 << 20 < MAX_CHUNK, peak


def test_mcap_salvage_replays_what_precedes_a_damaged_chunk(
    mcap_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One flipped byte inside the third chunk: replay names the damage and --salvage; with
    --salvage it replays the steps of the first two chunks identically."""

    from hapto_sim.logs import LogStream

    raw = bytearray(mcap_log.read_bytes())
    with open(mcap_log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 4
    third = summary.chunk_indexes[2]
    raw[third.chunk_start_offset + third.chunk_length - 100] ^= 0x40
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(raw))
    with LogStream(path) as s:
        before = sum(1 for m in s.messages({"inputs"}))
        assert s.corrupt and "damaged" in str(s.damage)
    assert 0 < before < 300
    code, _, err = _cli(capsys, "replay", str(path))
    assert code == 2 and "--salvage" in err and "damaged" in err
    _one_line(err)
    code, out, err = _cli(capsys, "replay", str(path), "--salvage", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["identical"] is True and result["steps"] == before
    assert result["skipped_records"] == 1 and result["damage"]


# ------------------------------------------------------------------------ divergence
def test_rig_ks_1e9_allow_unstable_exits_1_naming_the_divergence() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "rig", "--controller", "force", "--ks", "1e9",
         "--allow-unstable", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stdout == ""  # no result is reported
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1, proc.stderr
    assert "simulation diverged" in lines[0] and "'valve'" in lines[0] and "t = " in lines[0]
    assert "Traceback" not in proc.stderr and "WARNING: Nan" not in proc.stderr


def test_mujoco_warnings_are_caught_naming_the_joint() -> None:
    """A bad acceleration: MuJoCo resets the state to zero and carries on; the guard does not."""
    xml = """<mujoco><worldbody><body><joint name="slider" type="slide"/>
             <geom size=".1" mass="1"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    guard = DivergenceGuard(m, d)
    mujoco.mj_step(m, d)
    guard.check()  # a healthy step passes
    d.qfrc_applied[0] = 1e300
    mujoco.set_mju_user_warning(lambda message: None)
    mujoco.mj_step(m, d)  # MuJoCo resets the state and carries on
    with pytest.raises(SimulationDiverged, match=r"acceleration at joint 'slider' by t = "):
        guard.check()


def test_the_guard_costs_little() -> None:
    """Bounded overhead: a guard check is cheaper than the bare step it follows (relative, in
    this run's CPU time)."""
    from hapto_sim.scenes import load_scene

    scene = load_scene(MODELS_DIR / "arm" / "scene.xml")
    try:
        m, d = scene.model, scene.data
        guard = scene.hydraulics.guard(d)
        n = 2000
        t0 = time.thread_time()
        for _ in range(n):
            mujoco.mj_step(m, d)
        step = time.thread_time() - t0
        t0 = time.thread_time()
        for _ in range(n):
            guard.check()
        check = time.thread_time() - t0
    finally:
        scene.close()
    assert check < 0.5 * step, (check, step)


# ------------------------------------------------------------------------ CLI arguments
@pytest.mark.parametrize(
    "argv",
    [
        ["run", RIG_SCENE, "--seed", "-1"],
        ["run", RIG_SCENE, "--duration", "1e9"],
        ["run", RIG_SCENE, "--duration", "1e308"],
        ["run", RIG_SCENE, "--duration", "nan"],
        ["run", RIG_SCENE, "--duration", "4000"],  # above the 3600 s cap
        ["run", "/dev/zero"],
        ["rig", "--controller", "force", "--x0", "0.5,0,0,0,0,0"],  # outside the ±0.1 m stroke
        ["rig", "--controller", "force", "--duration", "inf"],
        ["rig", "--controller", "force", "--fh", "1e300"],
        ["rig", "--controller", "force", "--freq", "1e9"],
        ["rig", "--controller", "force", "--out", "/dev/full"],
        ["rig", "--controller", "force", "--out", "run.txt"],
        ["rig", "--controller", "force", "--plot", "fig.bmp"],
        ["rig", "--controller", "force", "--plot", "/nonexistent_hapto_sim_dir/fig.png"],
        ["rig", "--controller", "force", "--plot", "/proc/fig.png"],
        ["check", str(TASK), "--seed", "-1"],
        ["check", str(TASK), "--out", "/proc/hapto_sim_out"],
        ["check", "/dev/zero"],
        ["replay", "/dev/null", "--plot", "x.gif"],
        ["serve", "--duration", "nan"],
        ["serve", "--port", "-1"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _cli(capsys, *argv)
    assert code == 2, (out, err)
    _one_line(err)


def test_out_path_printed_is_the_path_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run.npz"
    code, text, err = _cli(capsys, "rig", "--controller", "force", "--duration", "0.2",
                           "--out", str(out))  # fmt: skip
    assert code == 0, err
    assert f"wrote arrays to {out}" in text and out.is_file()
    assert not (tmp_path / "run.npz.npz").exists()


def test_ps_1e6_refusal_does_not_contradict_itself(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(capsys, "rig", "--controller", "force", "--ps", "1e6")
    assert code == 2
    _one_line(err)
    # -4.4e-15 1/s is zero within the stated, relative tolerance: marginal, not "unstable".
    assert "marginal" in err and "unstable equilibrium" not in err
    assert "tolerance" in err and "1e-09·max|λ|" in err
    assert "P_s - P_r" in err  # the reason: the supply cannot give the load pressure


def test_long_runs_print_progress(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(capsys, "run", str(MODELS_DIR / "arm" / "scene.xml"), "--duration", "40",
                        "--json")  # fmt: skip
    assert code == 0
    code, _, err = _cli(capsys, "run", str(MODELS_DIR / "arm" / "scene.xml"), "--duration", "40")
    assert code == 0 and "run" in err and "100.0 %" in err


@pytest.mark.parametrize("command", ["check", "replay"])
def test_a_divergence_in_check_and_replay_exits_1_with_one_line(
    command: str,
    monkeypatch: pytest.MonkeyPatch,
    task_log: tuple[Path, dict, np.ndarray],
    capsys: pytest.CaptureFixture[str],
) -> None:
    import hapto_sim.session as runner  # the CLI imports the engine's drivers when it runs

    def diverge(*args: object, **kwargs: object) -> None:
        raise SimulationDiverged("simulation diverged: hydraulic actuator 'elbow' at t = 3 s")

    monkeypatch.setattr(runner, "run_task" if command == "check" else "replay_log", diverge)
    target = str(TASK) if command == "check" else str(task_log[0])
    code, out, err = _cli(capsys, command, target, "--json")
    assert code == 1 and out == ""
    _one_line(err)
    assert "failed: simulation diverged: hydraulic actuator 'elbow' at t = 3 s" in err
