"""``check``/``serve`` ``--link``: the arm's tasks over the link model; statistics in the JSON
and the log; replays identical; bad values are bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hapto_sim.cli import main
from hapto_sim.paths import TASKS_DIR
from hapto_sim.session import replay_log, run_task
from hapto_sim.tasks import load_task
from hapto_sim.teleop.link import THESIS_LINK, Link, LinkParams, merged_stats, parse_link


@pytest.mark.parametrize(
    ("spec", "key"),
    [
        ("delay=abc", "delay"),
        ("loss=2", "loss"),
        ("jitter=-1ms", "jitter"),
        ("burst=0.5", "burst"),
        ("seed=-3", "seed"),
        ("dist=cauchy", "distribution"),
        ("colour=red", "colour"),
    ],
)
def test_bad_link_values_are_bad_input_naming_the_key(
    spec: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv in (
        ["check", str(TASKS_DIR / "c_pull_upper_pin.toml"), "--link", spec],
        ["serve", "--port", "0", "--no-record", "--link", spec],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--link" in err and key in err, err


def test_link_seed_and_header_round_trip() -> None:
    link = parse_link("delay=20ms,jitter=2ms,loss=0.05,burst=3,dist=uniform,fifo=1,seed=9")
    assert LinkParams.from_dict(link.as_dict()) == link
    with pytest.raises(ValueError, match="seed"):
        LinkParams.from_dict({**link.as_dict(), "seed": 1.5})
    with pytest.raises(ValueError, match="unknown link parameter"):
        LinkParams.from_dict({**link.as_dict(), "extra": 1})


def test_composite_statistics_pool_the_steps() -> None:
    params = LinkParams(delay=0.002, jitter=0.001, loss=0.1, burst=2.0, seed=3)
    links = [Link(params), Link(LinkParams(**{**params.as_dict(), "seed": 4}))]
    for k, link in enumerate(links):
        for i in range(1000 * (k + 1)):
            link.forward.send(i * 1e-3, i)
            link.forward.receive(i * 1e-3)
    pooled = merged_stats(links)
    assert pooled is not None
    fwd = pooled["master_to_slave"]
    parts = [link.forward.stats for link in links]
    assert fwd["sent"] == 3000 and fwd["lost"] == sum(s.lost for s in parts)
    assert fwd["received"] == sum(s.received for s in parts)
    mean = sum(s.delay_mean * s.received for s in parts) / fwd["received"]
    assert fwd["delay_mean"] == pytest.approx(mean)
    assert fwd["delay_max"] == max(s.delay_max for s in parts)
    assert merged_stats([]) is None


@pytest.fixture(scope="module")
def short_task(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """c_pull_upper_pin cut to 4 s (a time-out; the approach is enough for the link)."""
    text = (
        (TASKS_DIR / "c_pull_upper_pin.toml").read_text().replace("timeout = 30.0", "timeout = 4")
    )
    path = tmp_path_factory.mktemp("task") / "c_pull_upper_pin.toml"
    path.write_text(text)
    return path


def test_check_link_statistics_in_json_and_log_and_replay_identical(
    short_task: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = "delay=20ms,jitter=3ms,loss=0.05,burst=3,seed=5"
    out = tmp_path / "logs"
    assert main(["check", str(short_task), "--link", spec, "--json", "--out", str(out)]) == 1
    (entry,) = json.loads(capsys.readouterr().out)["tasks"]
    link = entry["link"]
    assert link["params"] == parse_link(spec).as_dict()
    steps = round(entry["duration"] / 1e-3)
    for direction in ("master_to_slave", "slave_to_master"):
        s = link[direction]
        assert s["sent"] == steps
        # sent = received + lost + still in flight (a few 20 ms at the end)
        assert 0 <= s["sent"] - s["received"] - s["lost"] <= 40
        assert 0.03 < s["lost"] / s["sent"] < 0.08
        assert s["out_of_order"] > 0  # 3 ms jitter at a 1 ms period reorders
        assert s["delay_mean"] == pytest.approx(0.02, abs=5e-4)
        assert 0.02 < s["delay_p95"] <= s["delay_max"] < 0.04
    # the log: the link in its header, the statistics in its footer; the replay re-creates it
    again = replay_log(entry["log"])
    assert again.meta["link"] == link["params"]
    assert again.recorded is not None and again.recorded["link"] == link
    assert again.identical and again.reproduced is True and again.max_state_difference == 0.0
    assert again.result.link == link


def test_no_link_has_no_statistics_and_a_delay_lags_the_slave(short_task: Path) -> None:
    task = load_task(short_task)
    plain = run_task(task)
    late = run_task(task, link=LinkParams(delay=0.25))
    assert plain.link is None
    assert late.link is not None and late.link["master_to_slave"]["lost"] == 0
    # the fixtures stay on the master side: the stylus feels the same forces to the bit
    assert late.max_haptic_force == plain.max_haptic_force
    assert late.mean_haptic_force == plain.mean_haptic_force


@pytest.mark.parametrize("name", ["c_pull_upper_pin", "c_pull_lower_pin"])
def test_thesis_link_leaves_results_and_scores_within_noise(name: str) -> None:
    """The thesis' LAN (0.5 ms ± 0.03 ms, 5 % loss in bursts of 2): the same verdict and
    score to a fraction of a point, the path deviation within a millimetre (measured on all 11
    tasks, benchmarks/task_delay.py --thesis: scores within 0.05 points, deviations 0.3 mm)."""
    task = load_task(TASKS_DIR / f"{name}.toml")
    plain, lan = run_task(task), run_task(task, link=THESIS_LINK)
    assert plain.completed and lan.completed
    assert plain.score is not None and lan.score is not None
    assert lan.score.passed == plain.score.passed
    assert abs(lan.score.total - plain.score.total) < 0.5
    assert lan.duration == plain.duration
    assert plain.max_path_deviation is not None and lan.max_path_deviation is not None
    assert abs(lan.max_path_deviation - plain.max_path_deviation) < 1e-3
    assert lan.max_haptic_force == plain.max_haptic_force  # the master side is untouched
    assert lan.link is not None and lan.link["master_to_slave"]["lost"] > 0


def test_move_and_wait_operator_waits_to_see_the_slave(short_task: Path) -> None:
    """The closed-loop scripted operator: without delay it only takes its reaction time at the
    move that starts at t = 3 s; with 300 ms each way it waits for the late view of the tool."""
    from hapto_sim.session import Session, drive
    from hapto_sim.session.inputs import MoveAndWaitInputs

    task = load_task(short_task)
    waited = {}
    for delay in (0.0, 0.3):
        session = Session(task, link=LinkParams(delay=delay))
        sources: list[MoveAndWaitInputs] = []

        def source(s: Session, sources: list = sources) -> MoveAndWaitInputs:
            sources.append(MoveAndWaitInputs(s.run, reaction_time=0.2))
            return sources[-1]

        try:
            drive(session, source)
        finally:
            session.close()
        waited[delay] = sources[0].waited
    assert waited[0.0] == pytest.approx(0.2, abs=2e-3)
    assert waited[0.3] >= waited[0.0] + 0.2  # a good part of the 0.6 s round trip


def test_task_file_link_table_and_its_override(short_task: Path, tmp_path: Path) -> None:
    """``[link]`` in a task file is the task's link; ``--link`` overrides it; bad keys name
    themselves."""
    from hapto_sim.tasks import TaskFileError

    text = short_task.read_text().replace("timeout = 4", "timeout = 0.5")
    path = tmp_path / "linked.toml"
    path.write_text(text + "\n[link]\ndelay = 0.05\nloss = 0.1\nburst = 2\nseed = 7\n")
    task = load_task(path)
    assert task.link == LinkParams(delay=0.05, loss=0.1, burst=2.0, seed=7)
    own = run_task(task)
    assert own.link is not None and own.link["params"] == task.link.as_dict()
    assert own.link["master_to_slave"]["delay_mean"] == pytest.approx(0.05)
    override = run_task(task, link=THESIS_LINK)
    assert override.link is not None and override.link["params"] == THESIS_LINK.as_dict()
    for bad, where in (
        ("[link]\ndelay = -1\n", "link.delay"),
        ("[link]\nlos = 0.1\n", "link"),
        ("[link]\nloss = 0.9\nburst = 1\n", "link.loss"),
        ('[link]\ndist = "cauchy"\n', "link.dist"),
    ):
        path.write_text(text + "\n" + bad)
        with pytest.raises(TaskFileError) as err:
            load_task(path)
        assert where in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_move_and_wait_stops_only_where_the_hand_rests() -> None:
    """Minimum-jerk scripts rest at every waypoint; a linear crank circle passes through its
    waypoints, so the operator waits only at the ends of its holds."""
    from hapto_sim.session import ScriptedInputs, TaskRun

    for name, interpolation in (("a_loosen_nut", "linear"), ("c_pull_upper_pin", "minjerk")):
        run = TaskRun(load_task(TASKS_DIR / f"{name}.toml"))
        try:
            op = ScriptedInputs(run).operator
        finally:
            run.close()
        assert op.spec.interpolation == interpolation
        p = op._p_list
        moves = [op.times[i] for i in range(1, len(p) - 1) if p[i + 1] != p[i]]
        if interpolation == "minjerk":
            assert op.move_starts == tuple(moves)
        else:
            ends_of_holds = [op.times[i] for i in range(1, len(p) - 1) if p[i - 1] == p[i]]
            assert set(op.move_starts) <= set(ends_of_holds) and len(op.move_starts) < 5
            assert len(moves) > 40
