"""Master and slave across a link (teleop/bilateral_link.py) and the channel's passivity
(teleop/passivity.py): the thesis' laws when the link is ideal, TDPA and wave variables under
delay and loss, the observer's energy bookkeeping on known cases."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hapto_sim.cli import main
from hapto_sim.cli.rig import (
    DEFAULT_TDPA_DAMPING,
    DEFAULT_WAVE_DRIFT_STIFFNESS,
    DEFAULT_WAVE_IMPEDANCE,
    PASSIVITY_CHOICES,
)
from hapto_sim.control import make_controller
from hapto_sim.rig.experiment import default_initial_state, default_stiffness, run_rig
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RigConfig
from hapto_sim.teleop.link import THESIS_LINK, Link, LinkParams
from hapto_sim.teleop.passivity import (
    PASSIVITY_METHODS,
    PassivityParams,
    PortObserver,
    TimeDomainPassivity,
    WaveTransform,
)


def _run(name: str, duration: float, link: Link | None = None, method: str = "none", **kw):
    params = RigParams(env_stiffness=default_stiffness(name))
    controller = make_controller(name, None, params)
    kind = kw.pop("kind", "step")
    return run_rig(
        controller,
        RigConfig(params=params),
        OperatorInput(kind, 0.4),
        duration=duration,
        x0=default_initial_state(controller, kind),
        link=link,
        passivity=PassivityParams(method, **kw),
    )


@pytest.mark.parametrize("name", ["force", "free", "combined"])
def test_ideal_link_reproduces_the_thesis_laws(name: str) -> None:
    """Identity link, no passivity method: the two halves add up to (5.1)/(5.2), (5.42)/(5.43),
    (5.100)/(5.101) on the common state."""
    a = _run(name, 1.0)
    b = _run(name, 1.0, Link(LinkParams()))
    for k in ("xs", "PL", "xm", "u", "Fm"):
        np.testing.assert_allclose(b.arrays[k], a.arrays[k], rtol=1e-9, atol=1e-12 * 1e6)
    p = b.linked.report()
    assert abs(p["max_energy_generated"]) < 1e-12  # an ideal channel is lossless
    assert p["energy_in"] == pytest.approx(p["energy_out"], rel=1e-9)
    stats = b.summary()["link"]["master_to_slave"]
    assert stats["sent"] == stats["received"] == 1001 and stats["lost"] == 0


@pytest.mark.parametrize("name", ["force", "free", "combined"])
def test_thesis_link_changes_chapter_5_results_below_1_percent(name: str) -> None:
    """0.5 ms ± 0.02 ms each way and 5 % loss (Section 3.1): the state trajectories of
    Figs. 5.1–5.3 and the final states move by less than 1 %."""
    a = _run(name, 5.0)
    b = _run(name, 5.0, Link(THESIS_LINK))
    for k in ("xs", "xm") + (("PL",) if name != "free" else ()):
        rms = np.sqrt(np.mean(a.arrays[k] ** 2))
        assert np.sqrt(np.mean((a.arrays[k] - b.arrays[k]) ** 2)) < 0.01 * rms, k
        assert b.final_state[k] == pytest.approx(a.final_state[k], rel=0.01), k
    assert b.stable and a.stable
    assert b.summary()["link"]["slave_to_master"]["lost"] > 100


def _rig_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["rig", "--controller", "combined", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_tdpa_keeps_combined_mode_stable_at_500_ms_round_trip_with_bursty_loss(
    capsys: pytest.CaptureFixture[str],
) -> None:
    link = ("--delay", "0.25", "--loss", "0.05", "--burst", "3")
    s = _rig_json(capsys, *link, "--passivity", "tdpa")
    assert s["stable"] is True and s["diverged_at"] is None
    assert s["passivity"]["method"] == "tdpa"
    assert s["passivity"]["max_energy_generated"] <= 1e-9
    assert s["passivity"]["dissipated"] >= -1e-9
    fwd = s["link"]["master_to_slave"]
    assert fwd["lost"] / fwd["sent"] == pytest.approx(0.05, abs=0.02)
    assert fwd["delay_mean"] == pytest.approx(0.25)
    # the same link without a passivity method: the channel generates energy and the rig
    # leaves its bounds; the JSON says so
    plain = _rig_json(capsys, *link)
    assert plain["stable"] is False and plain["diverged_at"] is not None
    assert plain["passivity"]["method"] == "none"
    assert plain["passivity"]["max_energy_generated"] > 1e-3
    assert plain["position_drift"] is None


def test_tdpa_drift_stays_under_5_mm_over_60_s_at_500_ms_round_trip() -> None:
    """The issue's target: combined mode, 500 ms round trip, 5 % loss in bursts of 3."""
    link = LinkParams(delay=0.25, loss=0.05, burst=3.0)
    r = _run("combined", 60.0, Link(link), "tdpa")
    assert r.stable and r.linked.report()["max_energy_generated"] <= 1e-9
    assert r.position_drift < 5e-3
    # without the master's damping injection the energy does not suffice and the command
    # stays behind (measured 11.8 mm)
    plain = _run("combined", 10.0, Link(link), "tdpa", tdpa_damping=0.0)
    assert plain.stable and plain.position_drift > 5e-3


@pytest.mark.parametrize("delay", [0.0, 0.005, 0.25])
def test_wave_variables_keep_the_channel_passive_under_delay(delay: float) -> None:
    r = _run("combined", 10.0, Link(LinkParams(delay=delay)), "wave", wave_impedance=5.0)
    assert r.stable
    assert r.linked.report()["max_energy_generated"] <= 1e-9
    assert r.position_drift < 5e-3


def test_unfiltered_sampled_wave_channel_rings_at_short_delay() -> None:
    """Without the wave filter the sampled channel's reflections (a pole at z = −1) grow."""
    r = _run("combined", 5.0, Link(LinkParams(delay=0.0)), "wave", wave_cutoff=None)
    assert not r.stable and r.diverged_at is not None


def test_wave_variables_stay_passive_with_loss() -> None:
    """A lost wave is replaced by the null wave, not held: the channel still creates nothing;
    the drift spring pulls the command back (without it: 7.5 mm at 500 ms round trip)."""
    link = LinkParams(delay=0.25, loss=0.05, burst=3.0)
    r = _run("combined", 15.0, Link(link), "wave")
    assert r.stable and r.linked.report()["max_energy_generated"] <= 1e-9
    assert r.position_drift < 5e-3
    pure = _run("combined", 15.0, Link(link), "wave", wave_drift_stiffness=0.0)
    assert pure.stable and pure.position_drift > r.position_drift + 2e-3


def test_seeded_linked_runs_are_identical() -> None:
    params = LinkParams(delay=0.02, jitter=0.003, loss=0.05, burst=3.0, seed=5)
    a = _run("combined", 2.0, Link(params), "tdpa")
    b = _run("combined", 2.0, Link(params), "tdpa")
    for k in ("xs", "xm", "u", "Fm"):
        assert np.array_equal(a.arrays[k], b.arrays[k])
    assert a.summary()["link"] == b.summary()["link"]
    assert a.summary()["link"]["master_to_slave"]["out_of_order"] > 0


def test_port_observer_integrates_power_by_sign() -> None:
    """A force of 2 N against 0.5 m/s for 1000 samples of 1 ms: 1 J in; then 0.25 J out."""
    obs = PortObserver()
    for _ in range(1000):
        obs.observe(2.0 * 0.5, 1e-3)
    for _ in range(500):
        obs.observe(-0.5, 1e-3)
    assert obs.energy_in == pytest.approx(1.0, rel=1e-12)
    assert obs.energy_out == pytest.approx(0.25, rel=1e-12)


def test_tdpa_master_controller_spends_exactly_the_received_energy() -> None:
    """Reference 1 J from the slave; the master is asked for 0.3 J a sample (3 N · 0.1 m/s ·
    1 s): it passes 0.3, 0.3, 0.3, then scales the force to spend the last 0.1 J, then 0."""
    pc = TimeDomainPassivity(dt=1.0)
    pc.receive_at_master(1.0)
    forces = []
    for _ in range(5):
        forces.append(pc.master_force(3.0, 0.1))
        pc.end_sample()
    assert forces == pytest.approx([3.0, 3.0, 3.0, 1.0, 0.0])
    assert pc.master.energy_out == pytest.approx(1.0)
    # energy flowing into the channel is never limited, and raises the slave's budget only
    # once the slave receives it
    assert pc.master_force(-2.0, 0.1) == -2.0
    assert pc.master.energy_in == pytest.approx(0.2)
    assert pc.slave_velocity(-1.0, 0.5) == 0.0  # no reference received yet
    pc.receive_at_slave(pc.master.energy_in)
    pc.receive_at_slave(0.1)  # an older packet arriving late does not lower it
    assert pc.slave_velocity(-1.0, 0.5) == pytest.approx(0.2)
    pc.end_sample()
    # the observer counts the ports' energies, not the references: this 1 J never came in
    assert pc.max_generated == pytest.approx(1.0)


def test_tdpa_observer_reports_generated_energy_when_disabled() -> None:
    pc = TimeDomainPassivity(dt=1e-3, enabled=False)
    for _ in range(100):
        pc.master_force(1.0, 1.0)  # 1 W out at the master, nothing in anywhere
        pc.end_sample()
    assert pc.report("none")["max_energy_generated"] == pytest.approx(0.1)
    assert pc.report("none")["dissipated"] == pytest.approx(-0.1)


def test_wave_transform_power_and_static_force_reflection() -> None:
    wave = WaveTransform(4.0)
    f_c, u = wave.master(w=0.7, v_m=0.2)
    assert 0.5 * u**2 - 0.5 * 0.7**2 == pytest.approx(-f_c * 0.2)
    v_c, w = wave.slave(u=0.3, f_s=-0.9)
    assert 0.5 * w**2 - 0.5 * 0.3**2 == pytest.approx(-0.9 * v_c)
    # at rest the master feels the slave's force: the fixed point of the zero-delay loop
    f_s = 1.5
    w = f_s / math.sqrt(2 * 4.0)
    f_c, u = wave.master(w, v_m=0.0)
    v_c, w_back = wave.slave(u, f_s)
    assert f_c == pytest.approx(f_s) and v_c == pytest.approx(0.0) and w_back == pytest.approx(w)


def test_cli_choices_are_the_passivity_methods() -> None:
    assert PASSIVITY_CHOICES == PASSIVITY_METHODS
    assert PassivityParams().wave_impedance == DEFAULT_WAVE_IMPEDANCE
    assert PassivityParams().tdpa_damping == DEFAULT_TDPA_DAMPING
    assert PassivityParams().wave_drift_stiffness == DEFAULT_WAVE_DRIFT_STIFFNESS


@pytest.mark.parametrize(
    ("name", "kind"), [("free", "sine"), ("combined", "sine"), ("force", "sine")]
)
def test_thesis_runs_without_a_link_are_stable(name: str, kind: str) -> None:
    """`stable` on the inputs of Fig. 5.5 (1 Hz back-and-forth): a steady oscillation that
    follows the input is not an instability."""
    ks = default_stiffness(name)
    params = RigParams(env_stiffness=ks)
    r = run_rig(
        make_controller(name, None, params),
        RigConfig(params=params),
        OperatorInput(kind, 0.8, 1.0),
        duration=6.0,
    )
    assert r.stable and r.position_drift is None
    assert r.summary()["link"] is None and r.summary()["passivity"] is None
