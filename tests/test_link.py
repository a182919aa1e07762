"""The link model (teleop/link.py): statistics against their parameters, determinism, hold."""

from __future__ import annotations

import math

import pytest

from hapto_sim.exceptions import InvalidInput, InvalidParameter
from hapto_sim.teleop.link import THESIS_LINK, Channel, Link, LinkParams, parse_link

DT = 1e-3


def _run(params: LinkParams, n: int, stream: int = 0) -> tuple[Channel, list[int | None]]:
    """Send packet k at k·DT, receive at every step; returns the channel and what was held."""
    ch = Channel(params, stream)
    got: list[int | None] = []
    for k in range(n):
        ch.send(k * DT, k)
        got.append(ch.receive(k * DT))
    return ch, got


def _lost_runs(params: LinkParams, n: int) -> list[int]:
    """Lengths of the runs of consecutive lost packets (loss only, no delay)."""
    ch = Channel(params)
    runs, cur = [], 0
    for k in range(n):
        before = ch.stats.lost
        ch.send(k * DT, k)
        if ch.stats.lost > before:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    return runs


@pytest.mark.parametrize(("loss", "burst"), [(0.05, 1.0), (0.05, 3.0), (0.2, 8.0)])
def test_gilbert_elliott_loss_and_burst_length(loss: float, burst: float) -> None:
    n = 200_000
    params = LinkParams(loss=loss, burst=burst, seed=3)
    runs = _lost_runs(params, n)
    assert sum(runs) / n == pytest.approx(loss, rel=0.06)
    assert sum(runs) / len(runs) == pytest.approx(burst, rel=0.06)


def test_delay_statistics_match_constant_delay_and_jitter() -> None:
    params = LinkParams(delay=0.1, jitter=0.002, seed=1)
    ch, _ = _run(params, 50_000)
    s = ch.stats.as_dict()
    assert s["lost"] == 0
    assert s["received"] + ch.in_flight == s["sent"] == 50_000
    assert s["delay_mean"] == pytest.approx(0.1, abs=5e-5)
    assert s["delay_p95"] == pytest.approx(0.1 + 1.645 * 0.002, rel=0.01)
    assert 0.1 + 3.5 * 0.002 < s["delay_max"] < 0.1 + 6 * 0.002
    # jitter (σ = 2 ms) larger than the 1 ms interval reorders packets; UDP has no queue
    assert s["out_of_order"] > 1000


def test_uniform_and_exponential_jitter() -> None:
    uni, _ = _run(LinkParams(delay=0.01, jitter=0.001, jitter_distribution="uniform"), 20_000)
    assert uni.stats.delay_max <= 0.01 + 0.001 * math.sqrt(3) + 1e-12
    assert uni.stats.delay_mean == pytest.approx(0.01, abs=3e-5)
    exp, _ = _run(LinkParams(delay=0.01, jitter=0.001, jitter_distribution="exponential"), 20_000)
    assert exp.stats.delay_mean == pytest.approx(0.011, abs=5e-5)


def test_fifo_keeps_order() -> None:
    ch, got = _run(LinkParams(delay=0.05, jitter=0.003, fifo=True), 10_000)
    assert ch.stats.out_of_order == 0
    held = [g for g in got if g is not None]
    assert held == sorted(held)


def test_sample_and_hold_and_delay_in_steps() -> None:
    """A 5 ms delay at 1 kHz: packet k is held from step k+5 on; losses hold the last one."""
    ch, got = _run(LinkParams(delay=0.005), 100)
    assert got[:5] == [None] * 5 and got[5:] == list(range(95))
    ch, got = _run(LinkParams(delay=0.005, loss=0.3, burst=4.0, seed=2), 2000)
    assert ch.stats.lost > 0
    first = next(k for k, g in enumerate(got) if g is not None)
    assert got[:first] == [None] * first
    for k in range(first + 1, 2000):
        assert got[k] is not None and got[k] <= k - 5
        assert got[k] >= got[k - 1]  # never goes back


def test_seeded_runs_are_identical_and_seeds_differ() -> None:
    params = LinkParams(delay=0.02, jitter=0.004, loss=0.05, burst=3.0, seed=7)
    a, b = _run(params, 20_000)[1], _run(params, 20_000)[1]
    assert a == b
    c = _run(LinkParams(delay=0.02, jitter=0.004, loss=0.05, burst=3.0, seed=8), 20_000)[1]
    assert a != c
    link = Link(params)  # the two directions are independent streams
    assert _run(params, 5000, stream=0)[1] != _run(params, 5000, stream=1)[1]
    assert link.forward is not link.backward


def test_identity_passes_through_and_counts() -> None:
    ch = Channel(LinkParams())
    obj = object()
    ch.send(0.0, obj)
    assert ch.receive(0.0) is obj and ch.fresh
    assert ch.receive(0.001) is obj and not ch.fresh
    s = ch.stats.as_dict()
    assert (s["sent"], s["received"], s["lost"], s["delay_max"]) == (1, 1, 0, 0.0)


def test_in_flight_is_bounded_by_the_delay() -> None:
    ch = Channel(LinkParams(delay=0.25, jitter=0.01))
    peak = 0
    for k in range(5000):
        ch.send(k * DT, k)
        ch.receive(k * DT)
        peak = max(peak, ch.in_flight)
    assert peak < 0.25 / DT + 60


def test_parameters_are_validated() -> None:
    with pytest.raises(InvalidParameter, match="loss"):
        LinkParams(loss=1.0)
    with pytest.raises(InvalidParameter, match="burst"):
        LinkParams(loss=0.05, burst=0.5)
    with pytest.raises(InvalidParameter, match="impossible"):
        LinkParams(loss=0.7, burst=1.0)
    with pytest.raises(InvalidParameter, match="delay"):
        LinkParams(delay=-1e-3)


def test_parse_link() -> None:
    p = parse_link("delay=250ms,jitter=0.005,loss=0.05,burst=3,seed=4")
    assert (p.delay, p.jitter, p.loss, p.burst, p.seed) == (0.25, 0.005, 0.05, 3.0, 4)
    assert parse_link("thesis") == THESIS_LINK
    assert parse_link("dist=uniform,fifo=1").fifo
    with pytest.raises(InvalidInput, match="latency"):
        parse_link("latency=3")
    with pytest.raises(InvalidInput, match="loss"):
        parse_link("loss=2")
