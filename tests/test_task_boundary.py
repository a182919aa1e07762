"""The task-file input boundary (issue 16): hostile files are refused with one line, fast.

Every example of the hardening report has a regression test here: non-UTF-8 and binary files,
a 400-digit integer, a 5,000-deep array, ``/dev/zero``, FIFOs, a mesh ``file`` that is not a
mesh, numbers without physical sense, composite fan-out and cycles, and confinement to allowed
directories. A hypothesis fuzz test mutates a valid file and checks that the loader answers with
a spec or one :class:`TaskFileError` line, in bounded time and memory, and that the CLI exits
with 0, 1 or 2 and no traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hapto_sim.cli import main
from hapto_sim.exceptions import InvalidInput
from hapto_sim.tasks import TaskFileError, load_task
from hapto_sim.tasks.loader import MAX_TASK_BYTES

MINIMAL = """\
[task]
name = "pull_pin"
scene = "scene.xml"
tool = "hook"
timeout = 30.0
"""
FIXTURE = """
[[fixtures]]
name = "line"
type = "guidance"
kind = "line"
points = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]
"""
OPERATOR = """
[operator]
[[operator.waypoints]]
t = 0.0
master = [0.0, 0.0, 0.0]
"""
HANG = 20.0
"""Seconds after which a load counts as hung (a detector, not a speed target)."""


@pytest.fixture()
def models(tmp_path: Path) -> Path:
    d = tmp_path / "models"
    d.mkdir()
    (d / "scene.xml").write_text("<mujoco/>")
    return d


def refused(path: Path, models: Path, fragment: str, **kw: object) -> str:
    """Load ``path``: it must raise one TaskFileError line containing ``fragment``, quickly."""
    t0 = time.perf_counter()
    with pytest.raises(TaskFileError) as info:
        load_task(path, models_dir=models, **kw)  # type: ignore[arg-type]
    assert time.perf_counter() - t0 < HANG
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path)), message
    assert fragment in message, message
    return message


def cli_refuses(path: Path, fragment: str) -> None:
    """``hapto-sim check --validate PATH`` exits 2 with one line naming the problem."""
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "check", "--validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert fragment in lines[0], lines[0]


# -- bytes and TOML ------------------------------------------------------------------------
def test_non_utf8_file_is_refused(tmp_path: Path, models: Path) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes(MINIMAL.replace("pull_pin", "pull_pin").encode() + "# Zürich\n".encode("latin-1"))
    refused(p, models, "expected UTF-8 text, got byte 0xfc at")


def test_binary_file_is_refused(tmp_path: Path, models: Path) -> None:
    p = tmp_path / "binary.toml"
    p.write_bytes(b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4)
    refused(p, models, "expected UTF-8 text")
    q = tmp_path / "nul.toml"
    q.write_bytes(MINIMAL.encode() + b"\x00\x00")
    refused(q, models, "NUL byte")


def test_400_digit_integer_is_refused(tmp_path: Path, models: Path) -> None:
    p = tmp_path / "big.toml"
    p.write_text(MINIMAL + "seed = " + "9" * 400 + "\n")
    refused(p, models, "task.seed: expected an integer in [0, 4294967295], got an integer of 400")
    q = tmp_path / "bigger.toml"
    q.write_text(MINIMAL.replace("30.0", "1" + "0" * 400))
    refused(q, models, "task.timeout: expected a number in (0, ")
    r = tmp_path / "huge.toml"
    r.write_text(MINIMAL + "seed = " + "9" * 5000 + "\n")  # beyond Python's int-string limit
    refused(r, models, "invalid TOML")


def test_5000_deep_array_is_refused(tmp_path: Path, models: Path) -> None:
    p = tmp_path / "deep.toml"
    p.write_text(MINIMAL + "seed = " + "[" * 5000 + "]" * 5000 + "\n")
    refused(p, models, "nested deeper than 16 levels")
    q = tmp_path / "deep_tables.toml"
    q.write_text(MINIMAL + "[initial]\njoints = " + "{a = " * 40 + "1" + "}" * 40 + "\n")
    refused(q, models, "nested deeper than 16 levels")


def test_dev_zero_and_directories_are_refused(tmp_path: Path, models: Path) -> None:
    refused(Path("/dev/zero"), models, "not a regular file (a FIFO, device or socket)")
    refused(tmp_path, models, "is a directory, not a task file")


def test_fifo_is_refused_without_blocking(tmp_path: Path, models: Path) -> None:
    fifo = tmp_path / "task.toml"
    os.mkfifo(fifo)
    done: list[BaseException] = []

    def load() -> None:
        try:
            load_task(fifo, models_dir=models)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            done.append(exc)

    worker = threading.Thread(target=load, daemon=True)
    worker.start()
    worker.join(HANG)
    assert not worker.is_alive(), "load_task blocked on a FIFO"
    assert isinstance(done[0], TaskFileError) and "not a regular file" in str(done[0])


def test_oversized_file_is_refused(tmp_path: Path, models: Path) -> None:
    p = tmp_path / "big.toml"
    p.write_text(MINIMAL + "#" * (MAX_TASK_BYTES + 10) + "\n")
    refused(p, models, f"larger than the {MAX_TASK_BYTES}-byte limit of a task file")


def test_cli_refuses_each_bad_file_with_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[task]\n")
    cli_refuses(bad, "expected UTF-8 text")
    cli_refuses(Path("/dev/zero"), "not a regular file")
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    cli_refuses(fifo, "not a regular file")


# -- numbers with physical sense -------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            MINIMAL + FIXTURE + "tolerance = 1e300\n",
            "fixtures[0].tolerance: expected a number in [0, 0.5] [m], got 1e+300",
        ),
        (
            MINIMAL + "control_rate = 1e-6\n",
            "task.control_rate: expected a number in [10, 10000] [Hz], got 1e-06",
        ),
        (
            MINIMAL + OPERATOR.replace("[operator]", "[operator]\ntremor_amplitude = 1000.0"),
            "operator.tremor_amplitude: expected a number in [0, 0.01] [m], got 1000.0",
        ),
        (
            MINIMAL + OPERATOR.replace("[operator]", "[operator]\ntremor_frequency = 1e9"),
            "operator.tremor_frequency: expected a number in (0, 100] [Hz], got 1e+09",
        ),
        (
            MINIMAL + OPERATOR.replace("[operator]", "[operator]\ntremor_frequency = [8, 1e9]"),
            "operator.tremor_frequency[1]: expected a number in (0, 100] [Hz], got 1e+09",
        ),
        (
            MINIMAL + "[[failure]]\nkind = 'valve_saturation'\nmax_fraction = 0.1\n"
            "threshold_v = 1e300\n",
            "failure[0].threshold_v: expected a number in (0, 10] [V], got 1e+300",
        ),
        (
            MINIMAL.replace("30.0", "1e9"),
            "task.timeout: expected a number in (0, 3600] [s], got 1e+09",
        ),
        (
            MINIMAL + FIXTURE.replace("0.1, 0.0, 0.0", "1e12, 0.0, 0.0"),
            "fixtures[0].points[1][0]: expected a number in [-100, 100] [m], got 1e+12",
        ),
        (
            MINIMAL + OPERATOR.replace("t = 0.0", "t = 1e9"),
            "operator.waypoints[0].t: expected a number in [0, 3600] [s], got 1e+09",
        ),
        (
            MINIMAL + "[mapping]\nscale = 1e6\n",
            "mapping.scale: expected a number in (0, 100], got 1000000.0",
        ),
    ],
    ids=[
        "tolerance",
        "control_rate",
        "1 km tremor",
        "1 GHz tremor",
        "1 GHz tremor band",
        "threshold_v",
        "timeout",
        "point",
        "waypoint time",
        "scale",
    ],
)
def test_numbers_out_of_physical_range_name_the_range(
    tmp_path: Path, models: Path, text: str, fragment: str
) -> None:
    p = tmp_path / "task.toml"
    p.write_text(text)
    refused(p, models, fragment)


@pytest.mark.parametrize(
    "text",
    [
        MINIMAL + "seed = " + "9" * 400 + "\n",
        MINIMAL + "seed = " + "[" * 5000 + "]" * 5000 + "\n",
        MINIMAL + FIXTURE + "tolerance = 1e300\n",
        MINIMAL + "control_rate = 1e-6\n",
        MINIMAL + OPERATOR.replace("[operator]", "[operator]\ntremor_amplitude = 1000.0"),
        MINIMAL + OPERATOR.replace("[operator]", "[operator]\ntremor_frequency = 1e9"),
        MINIMAL
        + "[[failure]]\nkind = 'valve_saturation'\nmax_fraction = 0.1\nthreshold_v = 1e300\n",
    ],
    ids=["400 digits", "5000 deep", "tolerance", "control_rate", "1 km", "1 GHz", "threshold_v"],
)
def test_cli_exit_2_and_one_line_for_each_example(
    tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "task.toml"
    p.write_text(text.replace('"scene.xml"', '"liveline/scene_hook.xml"'))
    assert main(["check", "--validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(p) in err, err


# -- mesh files ------------------------------------------------------------------------------
MESH = """
[[fixtures]]
name = "block"
type = "forbidden"
kind = "mesh"
file = "{file}"
"""


@pytest.mark.parametrize(
    ("name", "content", "fragment"),
    [
        ("text.stl", b"this is not a mesh\n", "'text.stl'"),
        ("empty.obj", b"", "'empty.obj' holds no triangles"),
        ("random.ply", os.urandom(512), "'random.ply'"),
        ("scene2.xml", b"<mujoco/>", "expected a mesh file (.stl"),
    ],
)
def test_mesh_file_that_is_not_a_mesh_is_refused(
    tmp_path: Path, models: Path, name: str, content: bytes, fragment: str
) -> None:
    (models / name).write_bytes(content)
    p = tmp_path / "task.toml"
    p.write_text(MINIMAL + MESH.format(file=name))
    message = refused(p, models, fragment)
    assert "fixtures[0].file" in message


def test_a_real_mesh_file_loads(tmp_path: Path, models: Path) -> None:
    import trimesh

    trimesh.creation.box(extents=[0.1, 0.2, 0.3]).export(models / "box.stl")
    p = tmp_path / "task.toml"
    p.write_text(MINIMAL + MESH.format(file="box.stl"))
    task = load_task(p, models_dir=models)
    assert task.fixtures[0].file == (models / "box.stl").resolve()
    region = task.fixtures[0].build().region  # type: ignore[attr-defined]
    assert region.signed_distance([0.0, 0.0, 0.0]) == pytest.approx(-0.05)


# -- composite tasks -------------------------------------------------------------------------
def test_composite_fan_out_loads_each_step_once_and_is_bounded(
    tmp_path: Path, models: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """20 levels of ``steps = [next, next]`` would be 2^20 steps: refused after one read each."""
    (tmp_path / "base.toml").write_text(MINIMAL.replace("pull_pin", "base"))
    prev = "base"
    for level in range(20):
        name = f"level{level}"
        (tmp_path / f"{name}.toml").write_text(
            f'[task]\nname = "{name}"\nsteps = ["{prev}", "{prev}"]\n'
        )
        prev = name
    from hapto_sim.tasks import loader

    reads: list[Path] = []
    real = loader.read_text

    def counting(path: Path, **kw: object) -> str:
        reads.append(path.resolve())
        return real(path, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(loader, "read_text", counting)
    with pytest.raises(
        TaskFileError,
        match=r"level\d+.toml: task.steps\[1\]: the composite task "
        "expands to more than 64 steps",
    ):
        load_task(tmp_path / f"{prev}.toml", models_dir=models)
    assert len(reads) == len(set(reads)) <= 21  # each file read at most once
    # Below the limit, shared steps are loaded once and shared.
    reads.clear()
    task = load_task(tmp_path / "level4.toml", models_dir=models)
    assert len(task.steps) == 32 and all(s is task.steps[0] for s in task.steps)
    assert len(reads) == 6


def test_composite_cycles_are_refused(tmp_path: Path, models: Path) -> None:
    (tmp_path / "a.toml").write_text('[task]\nname = "a"\nsteps = ["b"]\n')
    (tmp_path / "b.toml").write_text('[task]\nname = "b"\nsteps = ["c"]\n')
    (tmp_path / "c.toml").write_text('[task]\nname = "c"\nsteps = ["a.toml"]\n')
    with pytest.raises(
        TaskFileError, match=r"c.toml: task.steps\[0\]: step 'a.toml' includes itself"
    ):
        load_task(tmp_path / "a.toml", models_dir=models)


def test_composite_step_that_is_binary_is_refused(tmp_path: Path, models: Path) -> None:
    (tmp_path / "bin.toml").write_bytes(b"\x00\xff\x00")
    (tmp_path / "c.toml").write_text('[task]\nname = "c"\nsteps = ["bin"]\n')
    with pytest.raises(TaskFileError, match="bin.toml: expected UTF-8 text"):
        load_task(tmp_path / "c.toml", models_dir=models)


# -- confinement -----------------------------------------------------------------------------
def test_roots_confine_scene_mesh_and_steps(tmp_path: Path) -> None:
    allowed = tmp_path / "allowed"
    (allowed / "tasks").mkdir(parents=True)
    (allowed / "models").mkdir()
    (allowed / "models" / "scene.xml").write_text("<mujoco/>")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.xml").write_text("<mujoco/>")
    (outside / "step.toml").write_text(MINIMAL.replace("pull_pin", "step"))
    models = allowed / "models"
    roots = [allowed]
    tasks = allowed / "tasks"

    ok = tasks / "ok.toml"
    ok.write_text(MINIMAL)
    assert load_task(ok, models_dir=models, roots=roots).name == "pull_pin"
    scene = tasks / "scene.toml"
    scene.write_text(MINIMAL.replace("scene.xml", "../../outside/secret.xml"))
    refused(
        scene,
        models,
        "task.scene: scene '../../outside/secret.xml' is outside the allowed",
        roots=roots,
    )
    assert load_task(scene, models_dir=models).scene == (outside / "secret.xml").resolve()
    link = models / "link.xml"
    link.symlink_to(outside / "secret.xml")
    via_link = tasks / "link.toml"
    via_link.write_text(MINIMAL.replace("scene.xml", "link.xml"))
    refused(via_link, models, "is outside the allowed", roots=roots)  # compared by resolved path
    mesh = tasks / "mesh.toml"
    mesh.write_text(MINIMAL + MESH.format(file="../../outside/x.stl"))
    refused(
        mesh, models, "fixtures[0].file: mesh file '../../outside/x.stl' is outside", roots=roots
    )
    steps = tasks / "steps.toml"
    steps.write_text('[task]\nname = "c"\nsteps = ["../../outside/step"]\n')
    refused(
        steps,
        models,
        "task.steps[0]: step '../../outside/step' is outside the allowed",
        roots=roots,
    )
    refused(outside / "step.toml", models, "task file outside the allowed", roots=roots)
    (outside / "frag.toml").write_text("[mapping]\nscale = 2.0\n")
    include = tasks / "include.toml"
    include.write_text('include = ["../../outside/frag.toml"]\n' + MINIMAL)
    refused(
        include, models, "include[0]: fragment '../../outside/frag.toml' is outside", roots=roots
    )
    assert load_task(include, models_dir=models).mapping.scale == 2.0


# -- fuzz ------------------------------------------------------------------------------------
VALID = MINIMAL + FIXTURE + "\n[[phases]]\nname = 'task'\nfixtures = ['line']\n" + OPERATOR
HOSTILE_VALUES = st.one_of(
    st.integers(min_value=-(10**500), max_value=10**500).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda x: "nan" if x != x else ("inf" if x == float("inf") else repr(x))
    ),
    st.sampled_from(["nan", "-inf", "true", "''", "[]", "{}", "[[]]", "'x' ", "1979-05-27"]),
    st.integers(min_value=1, max_value=3000).map(lambda n: "[" * n + "]" * n),
    st.text(max_size=40).map(lambda s: '"' + s.replace("\\", "").replace('"', "") + '"'),
)


def _mutate(text: str, line: int, value: str, cut: int | None, junk: bytes) -> bytes:
    lines = text.splitlines()
    i = line % len(lines)
    if "=" in lines[i]:
        key = lines[i].split("=", 1)[0]
        lines[i] = f"{key}= {value}"
    else:
        lines.insert(i, f"extra_key = {value}")
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    return data + junk


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    line=st.integers(min_value=0, max_value=200),
    value=HOSTILE_VALUES,
    cut=st.none() | st.integers(min_value=0, max_value=10_000),
    junk=st.sampled_from([b"", b"\xff", b"\x00", b"\n[task]\n", b"\n[[fixtures]]\n"]),
)
def test_fuzz_task_files_give_a_spec_or_one_line(
    tmp_path: Path, models: Path, line: int, value: str, cut: int | None, junk: bytes
) -> None:
    p = tmp_path / "fuzz.toml"
    p.write_bytes(_mutate(VALID, line, value, cut, junk))
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        load_task(p, models_dir=models)
    except InvalidInput as exc:
        assert isinstance(exc, TaskFileError)
        assert "\n" not in str(exc) and str(exc).startswith(str(p))
    finally:
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert elapsed < HANG
    assert peak < 64 * 1024 * 1024  # [bytes]


@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    line=st.integers(min_value=0, max_value=200),
    value=HOSTILE_VALUES,
    junk=st.sampled_from([b"", b"\xff", b"\x00"]),
)
def test_fuzz_cli_exit_code_and_no_traceback(
    tmp_path: Path, line: int, value: str, junk: bytes, capsys: pytest.CaptureFixture[str]
) -> None:
    """``check --validate`` (in process, so a few examples stay cheap): exit 0 or 2, one line."""
    p = tmp_path / "fuzz.toml"
    p.write_bytes(
        _mutate(VALID.replace('"scene.xml"', '"liveline/scene_hook.xml"'), line, value, None, junk)
    )
    code = main(["check", "--validate", str(p)])
    out, err = capsys.readouterr()
    assert code in (0, 1, 2)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
