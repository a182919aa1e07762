"""The physics pacer's idle mode, batching and CPU measure (hapto_sim.ui.pacer)."""

from __future__ import annotations

import time

import pytest

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.ui.pacer import Pacer


def test_idle_steps_sleep_instead_of_waking_every_millisecond() -> None:
    calls = [0]

    def idle() -> bool:
        calls[0] += 1
        return False

    pacer = Pacer(idle, rate=1000.0, idle_period=0.02)
    pacer.start()
    time.sleep(0.5)
    pacer.stop()
    assert pacer.error is None
    assert pacer.steps == 0
    # About one call per idle period (0.5 s / 20 ms = 25), not one per millisecond (500); a
    # loaded machine may run fewer, never more.
    assert 1 <= calls[0] <= 60
    assert pacer.cpu_fraction < 0.05


def test_work_resumes_on_a_fresh_clock_without_a_catch_up_burst() -> None:
    state = {"busy": False, "calls": 0}

    def step() -> bool:
        state["calls"] += 1
        return state["busy"]

    pacer = Pacer(step, rate=1000.0)
    pacer.start()
    time.sleep(0.3)  # idle
    state["busy"] = True
    pacer.wake()  # the owner's call when work appears: no wait for the idle period's end
    t0 = time.perf_counter()
    time.sleep(0.5)
    wall = time.perf_counter() - t0
    pacer.stop()
    # Only the busy half counts, at the wall clock's rate (no burst for the idle 0.3 s); steps
    # a loaded machine could not run in time are dropped, not caught up.
    assert pacer.steps + pacer.dropped == pytest.approx(1000.0 * wall, rel=0.15)


def test_batches_keep_real_time_and_measure_cpu() -> None:
    def work() -> None:
        t = time.thread_time()
        while time.thread_time() - t < 2e-4:  # 0.2 ms of CPU per 1 ms step
            pass

    pacer = Pacer(work, rate=1000.0, wake_period=0.004)
    pacer.start()
    t0 = time.perf_counter()
    time.sleep(1.2)
    wall = time.perf_counter() - t0
    pacer.stop()
    # Every due step ran or (on a loaded machine) was dropped: the clock is kept.
    assert pacer.steps + pacer.dropped == pytest.approx(1000.0 * wall, rel=0.1)
    # The thread's CPU share is the work's 20 % of what the machine delivered.
    assert pacer.cpu_fraction == pytest.approx(0.2 * pacer.realtime_factor, abs=0.1)


def test_wake_ends_an_idle_wait_at_once() -> None:
    """Idle, the pacer sleeps its whole idle period between calls unless woken."""
    state = {"busy": False, "first": None}

    def step() -> bool:
        if state["busy"] and state["first"] is None:
            state["first"] = time.perf_counter()
        return state["busy"]

    pacer = Pacer(step, rate=1000.0, idle_period=0.9)
    pacer.start()
    time.sleep(0.2)  # inside the first idle wait
    state["busy"] = True
    woken = time.perf_counter()
    pacer.wake()
    time.sleep(0.3)
    pacer.stop()
    assert state["first"] is not None and state["first"] - woken < 0.2  # not ~0.7 s later
    assert pacer.steps > 0


def test_a_step_that_runs_a_block_counts_its_periods() -> None:
    """A step() that runs ten periods (serve's block) returns 10: the pacer counts them and
    keeps the clock with a tenth of the calls."""
    calls = [0]

    def block() -> int:
        calls[0] += 1
        return 10

    pacer = Pacer(block, rate=1000.0, wake_period=0.01)
    pacer.start()
    t0 = time.perf_counter()
    time.sleep(1.0)
    wall = time.perf_counter() - t0
    pacer.stop()
    assert pacer.error is None
    assert pacer.steps + pacer.dropped == pytest.approx(1000.0 * wall, rel=0.15)
    assert pacer.steps == pytest.approx(10 * calls[0], abs=10)
    assert calls[0] <= 0.15 * (pacer.steps + pacer.dropped)


def test_wake_runs_the_due_periods_at_once_instead_of_at_the_next_batch() -> None:
    """Running (not idle), a wake (serve: a new input) runs the periods due now; without it
    the first call would come only when a whole 0.5 s batch is due."""
    calls: list[float] = []

    def block() -> int:
        calls.append(time.perf_counter())
        return 10

    pacer = Pacer(block, rate=1000.0, wake_period=0.5)
    pacer.start()
    time.sleep(0.1)
    woken = time.perf_counter()
    pacer.wake()
    time.sleep(0.15)
    pacer.stop()
    assert pacer.error is None
    assert calls and calls[0] - woken < 0.15  # not ~0.4 s later, at the batch's end
    # It ran what was due (about 0.1 s of periods), at most one block ahead of the clock.
    assert 50 <= pacer.steps <= 10 * len(calls) and len(calls) <= 30


def test_wakes_within_the_coalesce_window_share_one_wake_up() -> None:
    """``coalesce``: a wake runs the steps due at most that long after it, and the wakes that
    arrive meanwhile are run by the same wake-up (serve: a drag's inputs, ~17 ms apart)."""
    calls: list[float] = []

    def blocks(due: int) -> int:
        calls.append(time.perf_counter())
        return due

    pacer = Pacer(blocks, rate=1000.0, wake_period=0.9, pass_due=True, coalesce=0.08)
    pacer.start()
    try:
        time.sleep(0.05)  # the first regular wake is 0.9 s away
        n = len(calls)
        woken = time.perf_counter()
        for _ in range(3):  # three inputs within the window
            pacer.wake()
            time.sleep(0.02)
        time.sleep(0.3)
        served = calls[n:]
    finally:
        pacer.stop()
    assert pacer.error is None
    # One wake-up for the three (a loaded machine may run it late, never early, and never
    # more often); not at once, and not at the regular wake.
    assert len(served) == 1
    assert 0.08 - 2e-3 <= served[0] - woken < 0.35


def test_a_wake_while_the_step_runs_is_served_within_the_window() -> None:
    """A wake() that comes while the thread is awake (running a step) still ends the wait for
    the next regular batch."""
    calls: list[float] = []

    def blocks(due: int) -> int:
        calls.append(time.perf_counter())
        if len(calls) == 1:
            pacer.wake()  # an input while the physics runs
        return due

    pacer = Pacer(blocks, rate=1000.0, wake_period=0.9, pass_due=True, coalesce=0.03)
    pacer.start()
    try:
        time.sleep(0.05)
        pacer.wake()
        time.sleep(0.4)
    finally:
        pacer.stop()
    assert pacer.error is None
    assert len(calls) >= 2 and calls[1] - calls[0] < 0.3  # not ~0.9 s later


def test_a_step_can_be_told_how_many_periods_are_due() -> None:
    """``pass_due``: step(due) gets the periods due now and may run them all in one call."""
    dues: list[int] = []

    def blocks(due: int) -> int:
        dues.append(due)
        return 10 * -(-due // 10)  # the blocks begun

    pacer = Pacer(blocks, rate=1000.0, wake_period=0.02, pass_due=True)
    pacer.start()
    time.sleep(0.5)
    pacer.stop()
    assert pacer.error is None and dues
    assert min(dues) >= 1 and max(dues) >= 20  # a whole wake period's periods in one call
    assert pacer.steps == sum(10 * -(-d // 10) for d in dues)


def test_bad_periods_raise() -> None:
    with pytest.raises(InvalidParameter):
        Pacer(lambda: None, idle_period=0.0)
    with pytest.raises(InvalidParameter):
        Pacer(lambda: None, wake_period=-1.0)
    with pytest.raises(InvalidParameter):
        Pacer(lambda: None, coalesce=-0.01)
