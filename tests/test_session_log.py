"""hapto_sim.session_log, the reader of the old .hslog format (format 1): round trip with the
format-1 writer kept in tests/_hslog.py, events, torn files, corruption and errors."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from _hslog import SessionLogWriter

import hapto_sim
from hapto_sim.exceptions import InvalidInput
from hapto_sim.session_log import (
    AUTO_META_KEYS,
    ChannelSpec,
    Event,
    SessionLog,
    read_log,
)

RATE = 1000  # [Hz]
CHANNELS = {
    "hand_target": ChannelSpec(3, unit="m", description="commanded tool position"),
    "master_state": 6,
    "fixture_force": ChannelSpec(3, unit="N"),
    "joint_setpoints": ChannelSpec(6, unit="rad"),
    "joint_angles": ChannelSpec(6, unit="rad"),
    "valve_signals": ChannelSpec(6, unit="V"),
    "pressures": ChannelSpec(12, unit="Pa"),
    "object_states": ChannelSpec(7, allow_nonfinite=True),
    "phase": 1,
}
META = {
    "task": "insulator_swap",
    "seed": 7,
    "scene": "liveline",
    "tool": "gripper",
    "timestep": 0.001,
    "operator": {"id": "scripted", "gains": [1.5, 2.0]},
}


def _width(spec: int | ChannelSpec) -> int:
    return spec.width if isinstance(spec, ChannelSpec) else spec


def _data(n: int, seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    data = {name: rng.standard_normal((n, _width(s))) for name, s in CHANNELS.items()}
    data["phase"] = np.floor(t / 1.3)[:, None]
    return t, data


def _write(path: Path, n: int, *, close: bool = True, **kwargs: object) -> tuple[np.ndarray, dict]:
    t, data = _data(n)
    w = SessionLogWriter(path, CHANNELS, META, **kwargs)
    for i in range(n):
        w.append(t[i], **{name: col[i] for name, col in data.items()})
        if i % 500 == 0:
            w.event(t[i], "tick", {"i": i})
    if close:
        w.close({"success": True, "score": 0.93})
    return t, data


def _records(path: Path) -> list[tuple[int, str, int]]:
    """(start, kind, end) of every record, parsed independently, following docs/session-log.md."""
    raw = path.read_bytes()
    pos, records = 16, []
    while pos < len(raw):
        magic, kind, flags, _, length, crc = struct.unpack_from("<4sBBHII", raw, pos)
        assert magic == b"HSLR" and flags == 0
        payload = raw[pos + 16 : pos + 16 + length]
        assert zlib.crc32(payload, zlib.crc32(raw[pos + 4 : pos + 12])) == crc
        records.append((pos, chr(kind), pos + 16 + length))
        pos += 16 + length
    return records


def _record_ends(path: Path) -> list[int]:
    return [end for _, _, end in _records(path)]


# -- round trip -------------------------------------------------------------------------------


def test_round_trip_arrays_meta_and_summary(tmp_path: Path) -> None:
    path = tmp_path / "run.hslog"
    t, data = _write(path, 2345)
    log = SessionLog.read(path)
    assert log.complete and not log.truncated and log.tail_bytes == 0
    assert len(log) == 2345
    np.testing.assert_array_equal(log.t, t)
    assert list(log.channels) == list(CHANNELS)
    for name, col in data.items():
        assert log.channels[name].shape == col.shape
        np.testing.assert_array_equal(log.channels[name], col)
    for key, value in META.items():
        assert log.meta[key] == value
    assert set(AUTO_META_KEYS) <= set(log.meta)
    assert log.meta["hapto_sim_version"] == hapto_sim.__version__
    assert log.meta["mujoco_version"] == mujoco.__version__
    assert log.meta["numpy_version"] == np.__version__
    assert log.channel_specs["pressures"] == ChannelSpec(12, unit="Pa")
    assert log.channel_specs["object_states"].allow_nonfinite
    assert log.summary == {"success": True, "score": 0.93}
    assert log.aborted is None
    assert log.format_version == (1, 1)


def test_file_layout_matches_the_spec(tmp_path: Path) -> None:
    path = tmp_path / "run.hslog"
    _write(path, 2500)
    raw = path.read_bytes()
    assert raw[:8] == b"\x89HSL\r\n\x1a\n"
    assert struct.unpack_from("<HHI", raw, 8) == (1, 1, 0)
    records = _records(path)
    assert records[-1][2] == len(raw)
    kinds = "".join(kind for _, kind, _ in records)
    # Header, then (events, data) per flush, and the footer last; 2500 rows → 3 chunks.
    assert kinds == "HEDEDEDF"
    first_chunk = records[2][0]
    first_row, n_rows, _ = struct.unpack_from("<QII", raw, first_chunk + 16)
    assert (first_row, n_rows) == (0, 1000)
    t0, hand0 = struct.unpack_from("<dd", raw, first_chunk + 32)
    assert t0 == 0.0 and hand0 == _data(1)[1]["hand_target"][0, 0]


def test_row_dict_scalars_and_compression(tmp_path: Path) -> None:
    path = tmp_path / "run.hslog"
    with SessionLogWriter(path, {"x": 2, "phase": 1}, compress=True) as w:
        for k in range(1500):
            w.append(k * 1e-3, {"x": [k, -k], "phase": k // 100})
    log = read_log(path)
    assert log.complete and log.summary is None
    np.testing.assert_array_equal(log.channels["x"][:, 1], -np.arange(1500.0))
    np.testing.assert_array_equal(log.channels["phase"][:, 0], np.arange(1500) // 100)


def test_events_round_trip_in_order(tmp_path: Path) -> None:
    path = tmp_path / "run.hslog"
    with SessionLogWriter(path, {"x": 1}) as w:
        w.event(0.0, "phase", {"index": 0, "name": "approach"})
        for k in range(2200):
            w.append(k * 1e-3, x=k)
        w.event(1.2345, "button", {"id": np.int64(2), "pos": np.array([0.1, 0.2])})
        w.event(1.5, "clutch", True)
        w.event(2.1, "phase", None)
        w.close({"phases": 2})
    log = SessionLog.read(path)
    assert log.events == [
        Event(0.0, "phase", {"index": 0, "name": "approach"}),
        Event(1.2345, "button", {"id": 2, "pos": [0.1, 0.2]}),
        Event(1.5, "clutch", True),
        Event(2.1, "phase", None),
    ]
    assert [e.t for e in log.events_of("phase")] == [0.0, 2.1]


# -- crash safety -----------------------------------------------------------------------------


def test_torn_file_at_random_bytes_recovers_complete_chunks(tmp_path: Path) -> None:
    full = tmp_path / "full.hslog"
    t, data = _write(full, 3500)
    raw = full.read_bytes()
    records = _records(full)
    header_end = records[0][2]
    data_ends = [end for _, kind, end in records if kind == "D"]
    row_bytes = (1 + sum(_width(s) for s in CHANNELS.values())) * 8
    rng = np.random.default_rng(1)
    cuts = [header_end, len(raw) - 1, *data_ends[:-1], *rng.integers(header_end, len(raw), 30)]
    for cut in cuts:
        torn = tmp_path / "torn.hslog"
        torn.write_bytes(raw[:cut])
        log = SessionLog.read(torn)
        assert log.truncated and not log.complete and log.summary is None
        last_end = max(end for _, _, end in records if end <= cut)
        assert log.tail_bytes == cut - last_end
        n = len(log)
        assert n == min(3500, 1000 * sum(end <= cut for end in data_ends))  # every whole chunk
        np.testing.assert_array_equal(log.t, t[:n])
        np.testing.assert_array_equal(log.channels["pressures"], data["pressures"][:n])
        rows_before_cut = (cut - header_end) // row_bytes  # upper bound on rows in the bytes
        assert rows_before_cut - n <= 1000  # ≤ 1 s at 1 kHz lost


def test_cut_inside_header_is_a_clear_error(tmp_path: Path) -> None:
    full = tmp_path / "full.hslog"
    _write(full, 10)
    torn = tmp_path / "torn.hslog"
    torn.write_bytes(full.read_bytes()[: _record_ends(full)[0] - 3])
    with pytest.raises(InvalidInput, match=r"torn\.hslog.*header"):
        SessionLog.read(torn)


# -- corruption -------------------------------------------------------------------------------


def _corrupt_second_chunk(tmp_path: Path) -> Path:
    path = tmp_path / "bad.hslog"
    _write(path, 3500)
    raw = bytearray(path.read_bytes())
    ends = _record_ends(path)
    data_starts = [s for s in [16, *ends[:-1]] if raw[s + 4] == ord("D")]
    raw[data_starts[1] + 16 + 16 + 800] ^= 0xFF  # one byte of row 100 of chunk 2
    path.write_bytes(bytes(raw))
    return path


def test_corrupt_middle_chunk_raises_naming_file_and_record(tmp_path: Path) -> None:
    path = _corrupt_second_chunk(tmp_path)
    with pytest.raises(InvalidInput, match=r"bad\.hslog: record #\d+ at byte \d+ .*CRC mismatch"):
        SessionLog.read(path)


def test_corrupt_middle_chunk_can_be_skipped_and_is_flagged(tmp_path: Path) -> None:
    path = _corrupt_second_chunk(tmp_path)
    t, data = _data(3500)
    log = SessionLog.read(path, on_corrupt="skip")
    assert not log.complete and not log.truncated
    assert len(log.corrupt) == 1 and log.corrupt[0].reason == "CRC mismatch"
    keep = np.r_[0:1000, 2000:3500]
    np.testing.assert_array_equal(log.t, t[keep])
    np.testing.assert_array_equal(log.channels["joint_angles"], data["joint_angles"][keep])
    assert log.summary == {"success": True, "score": 0.93}


def test_unknown_record_kind_of_a_newer_minor_version_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "v1_7.hslog"
    _write(path, 1200)
    raw = bytearray(path.read_bytes())
    struct.pack_into("<H", raw, 10, 7)  # minor version 7
    payload = b'{"annotation": "future"}'
    head = struct.pack("<4sBBHI", b"HSLR", ord("A"), 0, 0, len(payload))
    record = head + struct.pack("<I", zlib.crc32(payload, zlib.crc32(head[4:12]))) + payload
    header_end = _record_ends(path)[0]
    path.write_bytes(bytes(raw[:header_end]) + record + bytes(raw[header_end:]))
    log = SessionLog.read(path)
    assert log.format_version == (1, 7)
    assert log.unknown_records == 1 and log.complete and len(log) == 1200


def test_other_major_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "v2.hslog"
    _write(path, 10)
    raw = bytearray(path.read_bytes())
    struct.pack_into("<H", raw, 8, 2)
    path.write_bytes(bytes(raw))
    with pytest.raises(InvalidInput, match=r"v2\.hslog: .*version 2\.1 is not supported"):
        SessionLog.read(path)


@pytest.mark.parametrize(
    "content", [b"", b"hello, world\n" * 10, bytes(range(256)), json.dumps(META).encode()]
)
def test_not_a_log_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "other.txt"
    path.write_bytes(content)
    with pytest.raises(InvalidInput, match=r"other\.txt: not a hapto_sim session log"):
        SessionLog.read(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidInput, match="no such file"):
        SessionLog.read(tmp_path / "nope.hslog")
