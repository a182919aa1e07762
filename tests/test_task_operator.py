"""Scripted operator: waypoints, button/clutch/phase events, seeded tremor and drift."""

from __future__ import annotations

import numpy as np
import pytest

from hapto_sim.master import WorkspaceMapping
from hapto_sim.tasks import (
    Interpolation,
    OperatorSpec,
    PointRef,
    ScriptedOperator,
    WaypointSpec,
)

MAPPING = WorkspaceMapping(scale=4.0, rotation=(0.7071068, 0.0, 0.0, 0.7071068), offset=(2, 0, 1))
SITES = {"pin_eye": np.array([2.4, 0.2, 1.6])}


def resolve(name: str) -> np.ndarray:
    return SITES[name]


def script(**kw: object) -> OperatorSpec:
    waypoints = (
        WaypointSpec(t=0.0, master=(0.0, 0.0, 0.0), phase="approach"),
        WaypointSpec(t=2.0, point=PointRef(site="pin_eye", offset=(0.0, -0.04, 0.0)), button=True),
        WaypointSpec(t=3.0, point=PointRef(site="pin_eye"), phase="task", button=True),
        WaypointSpec(t=6.0, point=PointRef(position=(2.4, 0.3, 1.61))),
        WaypointSpec(t=8.0, master=(0.0, 0.0, 0.0), phase="return"),
    )
    return OperatorSpec(waypoints=waypoints, **kw)  # type: ignore[arg-type]


def test_waypoints_hit_at_their_times_without_noise() -> None:
    op = ScriptedOperator(script(), MAPPING, resolve, seed=1)
    for w in op.spec.waypoints:
        target = (
            np.array(w.master)
            if w.master is not None
            else MAPPING.to_master(w.point.resolve(resolve))  # type: ignore[union-attr]
        )
        assert np.allclose(op.hand(w.t), target, atol=1e-12)
    # held before the first and after the last waypoint
    assert np.allclose(op.hand(-1.0), op.hand(0.0))
    assert np.allclose(op.hand(100.0), op.hand(8.0))


def test_minimum_jerk_profile_and_linear_option() -> None:
    op = ScriptedOperator(script(), MAPPING, resolve)
    a, b = op.hand(3.0), op.hand(6.0)
    mid = op.hand(4.5)
    assert np.allclose(mid, 0.5 * (a + b), atol=1e-12)  # symmetric profile
    quarter = op.hand(3.75)
    s = 0.25**3 * (10 - 15 * 0.25 + 6 * 0.25**2)
    assert np.allclose(quarter, a + s * (b - a), atol=1e-12)
    # zero velocity at the waypoints
    eps = 1e-4
    assert np.linalg.norm(op.hand(3.0 + eps) - a) < 1e-6 * np.linalg.norm(b - a)
    lin = ScriptedOperator(script(interpolation=Interpolation.LINEAR), MAPPING, resolve)
    assert np.allclose(lin.hand(3.75), a + 0.25 * (b - a), atol=1e-12)


def test_button_and_phase_events() -> None:
    op = ScriptedOperator(script(button_hold=0.05), MAPPING, resolve)
    assert op.presses == (2.0, 3.0)
    assert not op.button(1.99) and op.button(2.0) and op.button(2.04) and not op.button(2.06)
    assert op.phase(0.0) == "approach" and op.phase(2.99) == "approach"
    assert op.phase(3.0) == "task" and op.phase(8.0) == "return"
    assert op.phase_starts == (("approach", 0.0), ("task", 3.0), ("return", 8.0))
    first = op.events_until(2.5)
    assert [(e.t, e.kind, e.value) for e in first] == [
        (0.0, "phase", "approach"),
        (2.0, "button", True),
    ]
    second = op.events_until(3.0)
    # the phase tag comes before the press at the same waypoint: the capture belongs to 'task'
    assert [(e.kind, e.value) for e in second] == [("phase", "task"), ("button", True)]
    assert op.events_until(3.0) == []
    assert op.events_between(2.0, 8.0)[-1].value == "return"
    state = op.state(2.01)
    assert state.button and not state.clutch_pressed and state.phase == "approach"


def test_clutch_reindexes_later_slave_waypoints() -> None:
    spec = OperatorSpec(
        waypoints=(
            WaypointSpec(t=0.0, master=(0.0, 0.0, 0.0)),
            WaypointSpec(t=1.0, master=(0.05, 0.0, 0.0), clutch_pressed=True),
            WaypointSpec(t=2.0, master=(-0.05, 0.0, 0.0), clutch_pressed=False),
            WaypointSpec(t=3.0, point=PointRef(position=(2.0, 0.2, 1.0))),
        )
    )
    op = ScriptedOperator(spec, MAPPING, resolve)
    assert not op.clutch_pressed(0.5) and op.clutch_pressed(1.5) and not op.clutch_pressed(2.0)
    # the slave target is held at the image of (0.05, 0, 0) while the hand returns to -0.05
    held = MAPPING.to_slave(np.array([0.05, 0.0, 0.0]))
    assert np.allclose(op.final_mapping.to_slave(np.array([-0.05, 0.0, 0.0])), held)
    assert np.allclose(op.final_mapping.to_slave(op.hand(3.0)), [2.0, 0.2, 1.0])


def test_deterministic_per_seed_and_seeds_differ() -> None:
    spec = script(tremor_amplitude=3e-4, drift_amplitude=1e-3, drift_time_constant=1.0)
    ts = np.linspace(0.0, 8.0, 801)
    first, again, other = (ScriptedOperator(spec, MAPPING, resolve, seed=s) for s in (7, 7, 8))
    a = np.array([first.hand(t) for t in ts])
    assert np.array_equal(a, [again.hand(t) for t in ts])
    assert np.array_equal(a[::-1], [first.hand(t) for t in ts[::-1]])  # stateless in t
    c = np.array([other.hand(t) for t in ts])
    assert np.max(np.abs(a - c)) > 1e-4


def test_tremor_amplitude_and_band() -> None:
    amp = 5e-4
    spec = OperatorSpec(
        waypoints=(WaypointSpec(t=0.0, master=(0.0, 0.0, 0.0)),),
        tremor_amplitude=amp,
        tremor_frequency=(8.0, 12.0),
    )
    op = ScriptedOperator(spec, MAPPING, resolve, seed=3, duration=20.0)
    fs = 1000.0
    ts = np.arange(0.0, 20.0, 1.0 / fs)
    x = np.array([op.hand(t) for t in ts])
    rms = np.sqrt(np.mean(x**2, axis=0))
    assert np.allclose(rms, amp, rtol=0.15)
    spectrum = np.abs(np.fft.rfft(x, axis=0)) ** 2
    freqs = np.fft.rfftfreq(len(ts), 1.0 / fs)
    band = (freqs >= 7.9) & (freqs <= 12.1)
    assert np.all(spectrum[band].sum(axis=0) > 0.99 * spectrum.sum(axis=0))
    assert np.all((op.tremor_frequencies >= 8.0) & (op.tremor_frequencies <= 12.0))
    # the fast tabulated path agrees with the exact sum of sinusoids
    assert np.allclose(op.hand(1.2345), op.tremor(1.2345), atol=5e-3 * amp)


def test_drift_is_slow_and_of_the_given_size() -> None:
    amp, tau = 2e-3, 0.5
    spec = OperatorSpec(
        waypoints=(WaypointSpec(t=0.0, master=(0.0, 0.0, 0.0)),),
        drift_amplitude=amp,
        drift_time_constant=tau,
    )
    rms = []
    for seed in range(4):
        op = ScriptedOperator(spec, MAPPING, resolve, seed=seed, duration=200.0)
        ts = np.arange(5.0, 200.0, 0.05)
        x = np.array([op.hand(t) for t in ts])
        rms.append(np.sqrt(np.mean(x**2)))
        assert np.allclose(op.hand(0.0), 0.0)  # starts on the waypoint
        # lag-tau autocorrelation close to exp(-1) (OU), i.e. slow compared with tremor
        lag = int(tau / 0.05)
        r = np.mean(x[:-lag] * x[lag:]) / np.mean(x**2)
        assert 0.15 < r < 0.6
    assert np.mean(rms) == pytest.approx(amp, rel=0.2)
