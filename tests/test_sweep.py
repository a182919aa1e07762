"""Sweeps: the sweep file, its expansion, operator models, variations, results and report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import load_actuator_params
from hapto_sim.paths import MODELS_DIR
from hapto_sim.sweep import PRESETS, OperatorModel, Variation, expand, load_sweep
from hapto_sim.sweep.expand import by_task, parameter_points
from hapto_sim.sweep.report import tornado, write_report
from hapto_sim.sweep.results import ResultStore
from hapto_sim.tasks import load_task
from hapto_sim.tasks.operator_models import apply_operator

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _minimal(tmp_path: Path, extra: str = "", seeds: str = "[0, 1, 2]") -> Path:
    return _write(
        tmp_path,
        f"""[sweep]
tasks = ["{TASKS / "c_pull_upper_pin.toml"}", "{TASKS / "b_insert_upper_pin.toml"}"]
seeds = {seeds}
{extra}""",
    )


# ------------------------------------------------------------------------------ the file
def test_the_smallest_sweep_file_works_as_it_is(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    spec = load_sweep(ROOT / "examples/sweeps/minimal.toml")
    runs = expand(spec)
    assert len(runs) == 6
    assert spec.operators == ("script",) and spec.fixtures == (True,)
    assert {r.task_path.name for r in runs} == {"c_pull_upper_pin.toml", "b_insert_upper_pin.toml"}
    assert sorted(r.seed for r in runs) == [0, 0, 1, 1, 2, 2]


def test_the_operators_example_has_330_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    runs = expand(load_sweep(ROOT / "examples/sweeps/operators.toml"))
    assert len(runs) == 11 * 3 * 10
    assert len({r.run_id for r in runs}) == len(runs)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ('operators = ["wizard"]', "unknown operator 'wizard'"),
        ('sampling = "lhs"', "needs [parameters.*]"),
        ("fixtures = []", "sweep.fixtures"),
        ('[parameters.x]\ntarget = "hydraulics.bulk"\nlow = 0.8\nhigh = 1.2', "unknown target"),
        ("[parameters.friction.static]\nlow = 1.2\nhigh = 0.8", "parameters.friction"),
        ('[parameters.bulk]\ntarget = "hydraulics.bulk_modulus"\ndistribution = "normal"', "std"),
        ("colour = 3", "colour"),
        ('operators = ["tired"]\n[operators.tired]\nspeed = 50', "operators.tired.speed"),
        ('operators = ["tired"]\n[operators.tired]\nsped = 1', "operators.tired.sped"),
        ('operators = ["tired"]\n[operators.tired]\nbase = "wizard"', "unknown preset"),
        ("links = [{delay = 0.1, loss = 0.9}]", "sweep.links"),
    ],
)
def test_bad_sweep_files_name_the_key(tmp_path: Path, extra: str, needle: str) -> None:
    with pytest.raises(InvalidInput) as err:
        load_sweep(_minimal(tmp_path, extra))
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_task_and_bad_seeds_are_bad_input(tmp_path: Path) -> None:
    p = _write(tmp_path, '[sweep]\ntasks = ["nope.toml"]\nseeds = [0]\n')
    with pytest.raises(InvalidInput, match="no such task file"):
        load_sweep(p)
    with pytest.raises(InvalidInput, match="seeds"):
        load_sweep(_minimal(tmp_path, seeds="[-1]"))
    with pytest.raises(InvalidInput, match="repeated seeds"):
        load_sweep(_minimal(tmp_path, seeds="[1, 1]"))
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InvalidInput, match="UTF-8"):
        load_sweep(tmp_path / "bin.toml")


# ------------------------------------------------------------------------------ expansion
def test_grid_is_the_cartesian_product(tmp_path: Path) -> None:
    spec = load_sweep(
        _minimal(
            tmp_path,
            'operators = ["novice", "expert"]\nfixtures = [true, false]\n'
            '[parameters.bulk]\ntarget = "hydraulics.bulk_modulus"\nlevels = [0.8, 1.0, 1.2]\n'
            '[parameters.payload]\ntarget = "payload.mass"\nlow = 0.8\nhigh = 1.2\ngrid_points = 2',
        )
    )
    runs = expand(spec)
    assert len(runs) == 2 * 2 * 2 * 3 * 2 * 3
    points = {tuple(sorted(r.parameters.items())) for r in runs}
    assert len(points) == 6
    assert {r.parameters["hydraulics.bulk_modulus"] for r in runs} == {0.8, 1.0, 1.2}
    assert sorted({r.parameters["payload.mass"] for r in runs}) == pytest.approx([0.9, 1.1])


@pytest.mark.parametrize("sampling", ["lhs", "sobol"])
def test_seeded_samples_are_reproducible_and_fill_the_range(tmp_path: Path, sampling: str) -> None:
    text = (
        f'sampling = "{sampling}"\nsamples = 16\nsample_seed = 3\n'
        '[parameters.bulk]\ntarget = "hydraulics.bulk_modulus"\nlow = 0.8\nhigh = 1.2\n'
        '[parameters.f]\ntarget = "friction.all"\ndistribution = "lognormal"\n'
        "median = 1.0\nsigma = 0.3\n"
    )
    a = parameter_points(load_sweep(_minimal(tmp_path, text)))
    b = parameter_points(load_sweep(_minimal(tmp_path, text)))
    assert a == b and len(a) == 16
    bulk = np.array([p["hydraulics.bulk_modulus"] for p in a])
    assert bulk.min() >= 0.8 and bulk.max() <= 1.2
    if sampling == "lhs":  # one sample per sixteenth of the range
        bins = np.floor((bulk - 0.8) / 0.4 * 16).astype(int)
        assert sorted(bins.tolist()) == list(range(16))
    other = parameter_points(load_sweep(_minimal(tmp_path, text.replace("= 3", "= 4"))))
    assert other != a
    assert all(p["friction.all"] > 0.0 for p in a)


def test_run_ids_are_stable_and_follow_the_task_file(tmp_path: Path) -> None:
    src = (TASKS / "c_pull_upper_pin.toml").read_text(encoding="utf-8")
    task = tmp_path / "c_pull_upper_pin.toml"
    task.write_text(src, encoding="utf-8")
    p = _write(tmp_path, f'[sweep]\ntasks = ["{task}"]\nseeds = 2\n')
    first = [r.run_id for r in expand(load_sweep(p))]
    assert first == [r.run_id for r in expand(load_sweep(p))]
    task.write_text(src + "\n# edited\n", encoding="utf-8")
    assert set(first).isdisjoint(r.run_id for r in expand(load_sweep(p)))


def test_batches_hold_one_task_each(tmp_path: Path) -> None:
    runs = expand(load_sweep(_minimal(tmp_path, seeds="5")))
    batches = list(by_task(runs, 3))
    assert [len(b) for b in batches] == [3, 2, 3, 2]
    assert all(len({r.task_path for r in b}) == 1 for b in batches)
    assert sorted(r.run_id for b in batches for r in b) == sorted(r.run_id for r in runs)


# ------------------------------------------------------------------------------ operators
def test_operator_model_retimes_the_script() -> None:
    task = load_task(TASKS / "c_pull_upper_pin.toml")
    op = task.operator
    assert op is not None
    model = OperatorModel(speed=0.5, reaction_time=0.2, tremor_amplitude=1e-3)
    slow = apply_operator(op, model)
    t = np.array([w.t for w in op.waypoints])
    t2 = np.array([w.t for w in slow.waypoints])
    expected = t[0] + (t - t[0]) / 0.5 + 0.2 * np.arange(t.size)
    np.testing.assert_allclose(t2, expected)
    assert slow.tremor_amplitude == 1e-3
    assert [w.phase for w in slow.waypoints] == [w.phase for w in op.waypoints]
    assert [w.button for w in slow.waypoints] == [w.button for w in op.waypoints]
    assert apply_operator(op, OperatorModel()).waypoints == op.waypoints


def test_presets_order_from_novice_to_expert() -> None:
    n, a, e = PRESETS["novice"], PRESETS["average"], PRESETS["expert"]
    assert n.tremor_amplitude > a.tremor_amplitude > e.tremor_amplitude
    assert n.speed < a.speed <= e.speed
    assert n.reaction_time > a.reaction_time >= e.reaction_time


# ------------------------------------------------------------------------------ variation
def test_variation_scales_hydraulics_and_friction() -> None:
    params = load_actuator_params(MODELS_DIR / "arm" / "hydraulics.toml")
    v = Variation(
        {"hydraulics.bulk_modulus": 0.8, "hydraulics.valve_gain": 1.1, "friction.all": 2.0}
    )
    out = v.actuator_params(params)
    for name, p in params.items():
        q = out[name]
        assert q.bulk_modulus == pytest.approx(0.8 * p.bulk_modulus)
        assert q.valve.area_gradient == pytest.approx(1.1 * p.valve.area_gradient)
        assert q.friction.static == pytest.approx(2.0 * p.friction.static)
        assert q.valve.spool_gain == p.valve.spool_gain
    assert Variation().actuator_params(params) == dict(params)


def test_variation_scales_the_fixtures_and_applies_the_operator() -> None:
    task = load_task(TASKS / "c_pull_upper_pin.toml")
    v = Variation({"fixture.stiffness": 0.5, "operator.reaction_time": 0.1}, PRESETS["novice"])
    t2 = v.task(task)
    for f, g in zip(task.fixtures, t2.fixtures, strict=True):
        assert g.spring.stiffness == pytest.approx(0.5 * f.spring.stiffness)
        assert g.spring.tolerance == f.spring.tolerance
    assert t2.operator.tremor_amplitude == PRESETS["novice"].tremor_amplitude
    assert t2.operator.waypoints[-1].t > task.operator.waypoints[-1].t
    assert Variation().task(task) is task


def test_variation_scales_only_the_moving_hardware() -> None:
    from hapto_sim.hydraulics import compile_model
    from hapto_sim.kinematics.arm_model import ARM_JOINTS

    task = load_task(TASKS / "d_disconnect_upper.toml")
    model = compile_model(task.scene)
    mass = model.body_mass.copy()
    Variation({"payload.mass": 1.5}).model(model, frozenset(ARM_JOINTS))
    changed = ~np.isclose(model.body_mass, mass)
    assert changed.any()
    np.testing.assert_allclose(model.body_mass[changed], 1.5 * mass[changed])
    for j in ARM_JOINTS:
        assert not changed[model.jnt_bodyid[model.joint(j).id]]


# ------------------------------------------------------------------------------ results
def test_result_store_resumes_from_whole_parts(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "out")
    store.add([{"run_id": "a", "completed": True, "x": 1.0}])
    store.add([{"run_id": "b", "completed": False, "x": None}])
    (store.parts / ".torn.parquet.tmp").write_bytes(b"PAR1 torn")
    assert ResultStore(tmp_path / "out").done() == {"a", "b"}
    path = store.consolidate(["b", "a"])
    import pyarrow.parquet as pq

    assert [r["run_id"] for r in pq.read_table(path).to_pylist()] == ["b", "a"]


def test_unwritable_out_is_bad_input(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(InvalidInput, match="cannot write"):
        ResultStore(tmp_path / "file" / "out")


def test_report_has_the_table_and_plots(tmp_path: Path) -> None:
    rows = []
    rng = np.random.default_rng(0)
    for i in range(60):
        bulk = float(rng.uniform(0.8, 1.2))
        rows.append(
            {
                "run_id": f"r{i}",
                "task": "t1" if i % 2 else "t2",
                "operator": ["novice", "average", "expert"][i % 3],
                "fixtures": bool(i % 4 < 2),
                "completed": bulk > 0.9,
                "failure_reason": None if bulk > 0.9 else "time-out",
                "max_path_deviation": 0.01 / bulk,
                "link_delay": [0.0, 0.05, 0.1][i % 3],
                "param.hydraulics.bulk_modulus": bulk,
            }
        )
    sens = tornado(rows, lambda rs: sum(bool(r["completed"]) for r in rs) / len(rs))
    assert sens["hydraulics.bulk_modulus"] > 0.5
    page = write_report(rows, tmp_path, "test").read_text(encoding="utf-8")
    for png in ("success.png", "sensitivity.png", "fixtures.png", "delay.png"):
        assert (tmp_path / png).stat().st_size > 1000
        assert png in page
    assert "novice" in page and "time-out" in page


# ------------------------------------------------------------------------------ running
@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 tasks × 2 seeds, the novice operator, ±10 % on the bulk modulus (a Latin hypercube of
    one point), failed logs kept."""
    d = tmp_path_factory.mktemp("sweep")
    p = d / "small.toml"
    p.write_text(
        f"""[sweep]
tasks = ["{TASKS / "c_pull_upper_pin.toml"}", "{TASKS / "b_insert_upper_pin.toml"}"]
seeds = [0, 1]
operators = ["novice"]
sampling = "lhs"
samples = 1
keep_logs = "all"
[parameters.bulk]
target = "hydraulics.bulk_modulus"
low = 0.9
high = 1.1
""",
        encoding="utf-8",
    )
    return p


TIMING = ("wall_time", "cpu_time", "log")


def _strip(rows: list[dict]) -> dict[str, dict]:
    return {r["run_id"]: {k: v for k, v in r.items() if k not in TIMING} for r in rows}


@pytest.fixture(scope="module")
def serial_rows(small_sweep: Path, tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    from hapto_sim.sweep.execute import execute

    spec = load_sweep(small_sweep)
    out = tmp_path_factory.mktemp("serial")
    return [
        r
        for rows in execute(
            expand(spec), dict(spec.operator_models), jobs=1, log_dir=out, keep_logs="all"
        )
        for r in rows
    ]


def test_runs_are_task_checks_with_their_variation(serial_rows: list[dict]) -> None:
    assert len(serial_rows) == 4
    for r in serial_rows:
        assert r["error"] is None, r["failure_reason"]
        assert isinstance(r["completed"], bool)
        assert r["duration"] > 0 and r["cpu_time"] > 0
        assert 0.9 <= r["param.hydraulics.bulk_modulus"] <= 1.1
        assert r["score_total"] is not None and "score.completion" in r
        json.dumps(r, allow_nan=False)
    # The novice's seeds differ (tremor and drift), so their deviations do.
    devs = {r["max_path_deviation"] for r in serial_rows}
    assert len(devs) == 4


def test_a_varied_runs_log_replays_identically(serial_rows: list[dict]) -> None:
    from hapto_sim.session import replay_log

    log = serial_rows[0]["log"]
    assert log
    rep = replay_log(log.split(";")[0])
    assert rep.identical and rep.reproduced
    assert (
        rep.meta["variation"]["operator"]["tremor_amplitude"] == PRESETS["novice"].tremor_amplitude
    )


def test_rerun_reproduces_a_row(small_sweep: Path, serial_rows: list[dict], tmp_path: Path) -> None:
    from hapto_sim.sweep import rerun

    spec = load_sweep(small_sweep)
    target = serial_rows[-1]
    row, result = rerun(spec, target["run_id"], tmp_path)
    assert _strip([row]) == _strip([target])
    assert result.as_dict()["score"] == result.score.as_dict()
    assert Path(row["log"].split(";")[0]).is_file()
    with pytest.raises(InvalidInput, match="no run with run_id"):
        rerun(spec, "0" * 16, tmp_path)


def test_ray_rows_equal_in_process_rows(small_sweep: Path, serial_rows: list[dict]) -> None:
    pytest.importorskip("ray")
    from hapto_sim.sweep.execute import execute

    spec = load_sweep(small_sweep)
    ray_rows = [
        r for rows in execute(expand(spec), dict(spec.operator_models), jobs=2) for r in rows
    ]
    assert _strip(ray_rows) == _strip(serial_rows)


def test_a_resumed_sweep_skips_finished_runs(
    small_sweep: Path, serial_rows: list[dict], tmp_path: Path
) -> None:
    from hapto_sim.sweep import run_sweep

    spec = load_sweep(small_sweep)
    store = ResultStore(tmp_path)
    store.add(serial_rows[:3])  # as if interrupted after three runs
    summary = run_sweep(spec, tmp_path, progress=False)
    assert (summary.runs, summary.skipped, summary.ran) == (4, 3, 1)
    import pyarrow.parquet as pq

    rows = pq.read_table(summary.results).to_pylist()
    assert _strip(rows) == _strip(serial_rows)
    assert "Success table" in summary.report.read_text(encoding="utf-8")
    again = run_sweep(spec, tmp_path, progress=False)
    assert again.ran == 0 and again.skipped == 4


def test_check_jobs_gives_the_serial_results(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    from hapto_sim.cli import main

    files = [str(TASKS / "c_pull_upper_pin.toml"), str(TASKS / "b_insert_upper_pin.toml")]
    outs = []
    for jobs in ("1", "2"):
        assert main(["check", *files, "--json", "--jobs", jobs]) == 0
        tasks = json.loads(capsys.readouterr().out)["tasks"]
        for t in tasks:
            t.pop("wall_time")
            for s in t["steps"]:
                s.pop("wall_time")
        outs.append(tasks)
    assert [t["task"] for t in outs[1]] == ["c_pull_upper_pin", "b_insert_upper_pin"]
    assert outs[0] == outs[1]
    assert main(["check", *files, "--jobs", "0"]) == 2


def test_links_run_through_the_check_link_path(tmp_path: Path) -> None:
    """``links = [...]``: each run's slave commands cross its link model (seeded with the run's
    seed); the log holds the link and its statistics, and replays identically."""
    from hapto_sim.session import replay_log
    from hapto_sim.sweep.execute import execute

    task = tmp_path / "short.toml"
    task.write_text(
        (TASKS / "c_pull_upper_pin.toml").read_text().replace("timeout = 30.0", "timeout = 2")
    )
    spec = load_sweep(
        _write(
            tmp_path,
            f"""[sweep]
tasks = ["{task}"]
seeds = [3]
keep_logs = "all"
links = [{{delay = 0.0}}, {{delay = 0.1, jitter = 0.002, loss = 0.05, burst = 2}}]
""",
        )
    )
    runs = expand(spec)
    logs = tmp_path / "logs"
    rows = [r for b in execute(runs, {}, jobs=1, log_dir=logs, keep_logs="all") for r in b]
    assert [r["link_delay"] for r in rows] == [0.0, 0.1]
    assert all(r["error"] is None for r in rows)
    stats = []
    for r in rows:
        rep = replay_log(r["log"])
        assert rep.identical and rep.reproduced
        assert rep.meta["link"]["seed"] == 3
        assert rep.meta["link"]["delay"] == r["link_delay"]
        assert rep.recorded is not None
        stats.append(rep.recorded["link"]["master_to_slave"])
    assert stats[0]["lost"] == 0 and stats[0]["delay_max"] == 0.0
    assert stats[1]["lost"] > 0 and stats[1]["delay_mean"] > 0.09
    assert rows[0]["max_haptic_force"] == rows[1]["max_haptic_force"]  # master side untouched


def test_failed_logs_are_kept_and_passed_runs_leave_nothing(tmp_path: Path) -> None:
    """``keep_logs = "failed"`` (the default): a failed row keeps its log, a passed row leaves
    neither a log nor an empty directory."""
    from hapto_sim.sweep.execute import execute

    short = tmp_path / "short.toml"
    short.write_text(
        (TASKS / "c_pull_upper_pin.toml").read_text().replace("timeout = 30.0", "timeout = 2")
    )
    spec = load_sweep(
        _write(
            tmp_path,
            f"""[sweep]
tasks = ["{short}", "{TASKS / "c_pull_upper_pin.toml"}"]
seeds = [0]
""",
        )
    )
    assert spec.keep_logs == "failed"
    logs = tmp_path / "logs"
    rows = [
        r for b in execute(expand(spec), {}, jobs=1, log_dir=logs, keep_logs="failed") for r in b
    ]
    failed = [r for r in rows if not r["completed"]]
    passed = [r for r in rows if r["completed"]]
    assert len(failed) == 1 and len(passed) == 1
    assert failed[0]["log"] and Path(failed[0]["log"]).is_file()
    assert passed[0]["log"] is None
    assert not (logs / passed[0]["run_id"]).exists()
