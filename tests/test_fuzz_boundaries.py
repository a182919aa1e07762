"""Fuzz tests of the input boundaries (hypothesis, bounded examples): CLI arguments, output
paths and session logs. The property at every boundary: an exit code in {0, 1, 2} (or, for the
library, a result or :class:`InvalidInput`), one line on error, no traceback, an answer within a
stated time, and bounded memory."""

from __future__ import annotations

import json
import time
import tracemalloc
import types
import zlib
from pathlib import Path

import numpy as np
import pytest
from _hslog import SessionLogWriter
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hapto_sim.cli import main
from hapto_sim.exceptions import InvalidInput
from hapto_sim.paths import MODELS_DIR, TASKS_DIR
from hapto_sim.session_log import MAX_RECORD_BYTES, ChannelSpec, SessionLog

#: Longest answer to one hostile input [s] (in-process; a valid rig run is 0.05 s simulated).
ANSWER_WITHIN = 20.0

SETTINGS = settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

#: Hostile numbers as text: NaN, infinities, huge, tiny, negative, 400 digits, junk.
hostile_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**400), max_value=10**400).map(str),
    st.sampled_from(
        [
            "nan",
            "-nan",
            "inf",
            "-inf",
            "1e308",
            "1e-320",
            "-0",
            "0x10",
            "1_000",
            "",
            " ",
            "1e",
            "٣",
            "1,5",
            "--1",
        ]
    ),  # fmt: skip
    st.text(max_size=12),
)


def _check(capsys: pytest.CaptureFixture[str], argv: list[str]) -> int:
    t0 = time.monotonic()
    try:
        code = main(argv)
    except SystemExit as exc:  # pragma: no cover - main() returns, never exits
        pytest.fail(f"main() raised SystemExit({exc.code}) for {argv}")
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err.strip()
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if code != 0:
        lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
        assert len(lines) == 1, (argv, err)
    assert elapsed < ANSWER_WITHIN, (argv, elapsed)
    return code


# ------------------------------------------------------------------------------ CLI arguments
RIG_NUMERIC = ["--fh", "--freq", "--ks", "--ps", "--contact-at", "--duration", "--max-duration",
               "--delay", "--jitter", "--loss", "--burst", "--wave-impedance", "--tdpa-damping",
               "--wave-drift-stiffness", "--link-seed"]  # fmt: skip


@SETTINGS
@given(option=st.sampled_from(RIG_NUMERIC), value=hostile_numbers)
def test_rig_numeric_options(capsys: pytest.CaptureFixture[str], option: str, value: str) -> None:
    # A valid value runs at most 0.05 s of simulated time (the cap bounds --duration).
    base = ["rig", "--controller", "force", "--duration", "0.05", "--max-duration", "0.05"]
    _check(capsys, [*base, "--json", f"{option}={value}"])


@SETTINGS
@given(values=st.lists(hostile_numbers, min_size=0, max_size=8))
def test_rig_initial_state(capsys: pytest.CaptureFixture[str], values: list[str]) -> None:
    text = ",".join(v.replace(",", "") for v in values)
    argv = ["rig", "--controller", "free", "--duration", "0.05", "--json", f"--x0={text}"]
    _check(capsys, argv)


@SETTINGS
@given(option=st.sampled_from(["--seed", "--duration", "--max-duration"]), value=hostile_numbers)
def test_run_numeric_options(capsys: pytest.CaptureFixture[str], option: str, value: str) -> None:
    scene = str(MODELS_DIR / "rig" / "scene.xml")
    base = ["run", scene, "--duration", "0.02", "--max-duration", "0.05", "--json"]
    _check(capsys, [*base, f"{option}={value}"])


@SETTINGS
@given(
    option=st.sampled_from(["--port", "--duration", "--host"]),
    value=hostile_numbers,
)
def test_serve_start_up_options(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    option: str,
    value: str,
) -> None:
    """Every start-up check runs; a setup that passes them reaches a stand-in server."""
    import hapto_sim.ui.app as app_module

    class _App:
        url, log_dir, pacer, diverged = "http://127.0.0.1:0/", tmp_path, None, []

        def __init__(self, *args: object, **kwargs: object) -> None:
            pass

        def start(self) -> _App:
            return self

        def stop(self) -> None:
            pass

    import hapto_sim.cli.serve as serve_module

    clock = iter(range(0, 10**9, 10**6))  # every reading a million seconds on: no waiting
    fake_time = types.SimpleNamespace(monotonic=lambda: float(next(clock)), sleep=lambda s: None)
    monkeypatch.setattr(app_module, "ServeApp", _App)
    monkeypatch.setattr(serve_module, "time", fake_time)
    argv = ["serve", "--port", "0", "--duration", "0.01", "--log-dir", str(tmp_path / "logs")]
    if option == "--host":  # names that need no DNS: addresses, absent or malformed ones
        value = HOSTS[abs(hash(value)) % len(HOSTS)]
    _check(capsys, [*argv, f"{option}={value}"])
    capsys.readouterr()


#: Hosts for --host: this machine's, one it does not have, malformed and oversized ones.
HOSTS = ["127.0.0.1", "::1", "0.0.0.0", "10.99.99.99", "256.1.1.1", "", "1e308", "nan",
         "a" * 300, "no-such-host.invalid", "127.0.0.1:80", "[::1]"]  # fmt: skip


# ------------------------------------------------------------------------------ output paths
#: Directories to write into: devices, a pseudo file system, missing ones, a regular file, and
#: the test's own directory (never the repository, /, or /dev itself, which root could write).
path_parts = st.sampled_from(
    ["/dev/full", "/dev/null", "/proc", "{tmp}/missing/deeper", "{tmp}", "{tmp}/file.txt"]
)
names = st.one_of(
    st.sampled_from(["x", "x.npz", "x.png", "x.pdf", "x.svg", "x.NPZ", "x.png.npz", ".npz",
                     "x.gif", "x.", "x" * 300 + ".png"]),
    st.text(min_size=1, max_size=20).filter(lambda s: "\x00" not in s and ".." not in s),
)  # fmt: skip


@SETTINGS
@given(folder=path_parts, name=names, which=st.sampled_from(["--out", "--plot"]))
def test_rig_output_paths(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, folder: str, name: str, which: str
) -> None:
    (tmp_path / "file.txt").write_text("x")
    base = folder.replace("{tmp}", str(tmp_path))
    target = f"{base}/{name}" if base else name
    argv = ["rig", "--controller", "force", "--duration", "0.05", which, target]
    before = set(Path("/dev").iterdir())
    code = _check(capsys, argv)
    if code == 0:
        assert Path(target).is_file()  # the path written is the path given
    assert set(Path("/dev").iterdir()) <= before  # nothing is created beside devices


@SETTINGS
@given(folder=path_parts, name=names)
def test_check_and_replay_output_paths(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, folder: str, name: str
) -> None:
    (tmp_path / "file.txt").write_text("x")
    target = folder.replace("{tmp}", str(tmp_path)) + "/" + name
    # The outputs are checked before any work: a missing log is the only other problem.
    code = _check(capsys, ["replay", str(tmp_path / "missing.hslog"), "--plot", target])
    assert code == 2
    code = _check(capsys, ["check", str(tmp_path / "missing.toml"), "--out", target])
    assert code == 2


# ------------------------------------------------------------------------------ session logs
CHANNELS = {"hand": ChannelSpec(3, unit="m"), "phase": 1, "state": ChannelSpec(4)}


@pytest.fixture(scope="module")
def good_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("fuzz") / "good.hslog"
    with SessionLogWriter(path, CHANNELS, {"seed": 3, "timestep": 0.001}, chunk_rows=50,
                          compress=True) as w:  # fmt: skip
        for k in range(400):
            w.append(k * 1e-3, hand=np.full(3, k), phase=float(k // 100), state=np.arange(4.0))
            if k % 90 == 0:
                w.event(k * 1e-3, "phase", {"index": k // 100})
    return path.read_bytes()


mutations = st.lists(
    st.one_of(
        st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(1, 255)),
        st.tuples(st.just("cut"), st.integers(0, 10**6), st.just(0)),
        st.tuples(st.just("insert"), st.integers(0, 10**6), st.integers(0, 6)),
    ),
    min_size=1,
    max_size=4,
)

#: Crafted records a hostile file may hold (kind, payload, flags).
_CRAFTED = [
    (ord("D"), zlib.compress(bytes(64 << 20), 9), 1),  # a zlib bomb (4 × the record limit)
    (ord("H"), b'{"meta": {"seed": NaN}, "channels": []}', 0),
    (ord("D"), (1 << 60).to_bytes(8, "little") + (1 << 31).to_bytes(4, "little") + bytes(4), 0),
    (ord("E"), b'{"events": [[NaN, "x", null]]}', 0),
    (ord("E"), b"[" * 100_000 + b"]" * 100_000, 0),
    (ord("H"), json.dumps({"meta": {}, "channels": [{"name": "x", "width": 10**9}]}).encode(), 0),
    (ord("F"), b'{"n_rows": 1e400}', 0),
]


def _record(kind: int, payload: bytes, flags: int) -> bytes:
    import struct

    head = struct.pack("<4sBBHII", b"HSLR", kind, flags, 0, len(payload), 0)
    crc = zlib.crc32(payload, zlib.crc32(head[4:12]))
    return head[:12] + struct.pack("<I", crc) + payload


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(ops=mutations, salvage=st.booleans())
def test_hostile_session_logs(
    tmp_path_factory: pytest.TempPathFactory, good_log: bytes, ops: list, salvage: bool
) -> None:
    data = bytearray(good_log)
    for op, at, arg in ops:
        at %= max(len(data), 1)
        if op == "flip" and data:
            data[at] ^= arg
        elif op == "cut":
            del data[at:]
        elif op == "insert":
            data[at:at] = _record(*_CRAFTED[arg])
    path = tmp_path_factory.mktemp("hostile") / "x.hslog"
    path.write_bytes(bytes(data))
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        log = SessionLog.read(path, on_corrupt="skip" if salvage else "raise")
    except InvalidInput as exc:
        assert "\n" not in str(exc)
    else:
        assert np.isfinite(log.t).all() and (np.diff(log.t) > 0).all()
        assert json.dumps(log.meta, allow_nan=False)
        assert log.contiguous_rows <= len(log)
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert time.monotonic() - t0 < ANSWER_WITHIN
    assert peak < 3 * MAX_RECORD_BYTES + 4 * len(data), peak


@pytest.fixture(scope="module")
def engine_mcap(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, int]:
    """A real 0.6 s session log of the engine in small chunks (16 KiB): its bytes, its steps."""
    import hapto_sim.logs.layout as layout
    from hapto_sim.hydraulics import installed
    from hapto_sim.session import Inputs, Session
    from hapto_sim.tasks import load_task

    out = tmp_path_factory.mktemp("mcap")
    mp = pytest.MonkeyPatch()
    mp.setattr(layout, "CHUNK_SIZE", 16 * 1024)
    session = Session(load_task(TASKS_DIR / "c_pull_upper_pin.toml"), log_dir=out)
    try:
        session.start()
        with installed():
            for k in range(600):
                session.step(Inputs(np.array([0.01 * np.sin(k * 1e-2), 0.0, 0.0])))
            session.finish()
    finally:
        session.close()
        mp.undo()
    (path,) = out.glob("*.mcap")
    return path.read_bytes(), 600


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    cut=st.none() | st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=3),
    salvage=st.booleans(),
)
def test_truncated_or_flipped_mcap_logs_replay_partly_or_fail_clearly(
    tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str],
    engine_mcap: tuple[bytes, int],
    cut: float | None,
    flips: list[tuple[float, int]],
    salvage: bool,
) -> None:
    """Random truncations and byte flips of a real engine log: `replay` exits 2 with one clear
    line, or replays a prefix identically (never more steps than recorded, the damage named),
    never a traceback."""
    good, steps = engine_mcap
    data = bytearray(good)
    for where, mask in flips:
        data[int(where * (len(data) - 1))] ^= mask
    if cut is not None:
        del data[int(cut * len(data)) :]
    path = tmp_path_factory.mktemp("bad") / "x.mcap"
    path.write_bytes(bytes(data))
    code = main(["replay", str(path), "--json", *(["--salvage"] if salvage else [])])
    out = capsys.readouterr()
    assert code in (0, 2), out.err  # what is read of it is the recorded run (CRC-checked)
    assert "Traceback" not in out.err and "internal error" not in out.err, out.err
    if code == 2:
        assert len(out.err.strip().splitlines()) == 1, out.err
    else:
        result = json.loads(out.out)
        assert result["identical"] is True and 0 <= result["steps"] <= steps
        if result["steps"] < steps:
            assert result["damage"] and (result["truncated"] or salvage)
