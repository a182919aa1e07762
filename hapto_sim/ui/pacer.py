"""A physics thread paced to the wall clock at a fixed control rate.

:class:`Pacer` calls ``step()`` once per control period (1 kHz by default) in its own thread,
independent of the UI; a ``step()`` that runs several periods at once (``serve``'s block of
the session engine) returns how many, and the pacer counts them. Each time it wakes up it
runs every step that is due by the wall clock (at most ``max_batch`` at a time), then sleeps
until the next one is due; so the simulated time follows the wall clock on average even though
the OS wakes a sleeping thread only every ~0.1–1 ms. If the machine cannot keep up, the pacer
drops the backlog (it never tries to catch up more than ``max_batch`` steps) and runs as fast
as it can; :attr:`Pacer.realtime_factor` then falls below 1 and the UI shows it.

**Idle.** ``step()`` may return ``False`` for "nothing to simulate" (no session running, or it
is paused): the pacer then sleeps ``idle_period`` (0.1 s) instead of waking every millisecond,
or until :meth:`Pacer.wake` (the owner calls it when work appears, e.g. on Start, so a long
idle period delays nothing), and starts its clock afresh when work resumes (no catch-up
burst). An idle server thus costs almost no CPU: ten calls of ``step()`` per second.

**Batching** (optional, ``wake_period`` > 0): waking a thread costs CPU (here ~60–100 µs per
wake-up of a thread that slept 10–20 ms, and the work after it runs on cold caches, about
twice its warm cost at first); the pacer can sleep until ``wake_period`` of steps are due and
run them back to back (``serve`` wakes every two 10 ms blocks of the session engine). It is off
by default: back-to-back steps hold the session lock longer, and the UI thread then sends fewer
pose updates (tests/test_serve.py asks for 30 per second).

**Wake while running.** :meth:`Pacer.wake` while steps are running (``serve``: a new input
from the browser) ends the wait for the next batch: the pacer runs the steps due now, as soon
as one period is due, so an input never waits for a batch (the simulation may then lead the
wall clock by up to one step's periods). With ``coalesce`` > 0 it runs them ``coalesce`` [s]
after the first wake not yet served instead of at once (or at the regular batch, if that
comes first), so wakes that arrive within that window share one wake-up: a browser's drag
sends a new target every ~17 ms, and ``serve`` (``coalesce`` = one UI frame, 20 ms) wakes
~30 times a second for them instead of ~60. An input then waits at most ``coalesce``: the
first of two waits it whole, the second ~3 ms.

:attr:`Pacer.cpu_fraction` is the thread's own CPU time (``time.thread_time``) per wall-clock
second over the last ``window``: the share of a core the physics takes.

Measured here (2-core machine, the teleop loop's ~110 µs step): 1.00× real time with the viser
server and a browser attached.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from contextlib import AbstractContextManager

from hapto_sim.exceptions import InvalidParameter


class Pacer:
    """Run ``step()`` at ``rate`` [Hz] of wall-clock time in a daemon thread.

    Args:
        step: One control period of work, or several (it returns how many); called from the
            pacer's thread only. False: nothing to simulate. An exception stops the pacer and
            is kept in :attr:`error`.
        rate: Control rate [Hz] (1000 for the 1 kHz teleop loop).
        max_batch: Most steps run back to back before the pacer re-reads the clock and drops
            the backlog (the "cannot keep up" case).
        thread_context: Optional factory of a context manager entered in the pacer's thread
            around all steps (e.g. the hydraulic callbacks).
        window: Length of the sliding window [s] over which the real-time factor is measured.
        name: Thread name.
        pass_due: Call ``step(due)`` with the periods due now (≥ 1) instead of ``step()``: a
            step that runs blocks can run all that have begun in one call (``serve``).
        coalesce: Longest wait [s] of a :meth:`wake` while running (0: none, the steps due
            run at once); the wakes within it are served by one wake-up.

    Raises:
        InvalidParameter: a non-positive rate or batch size.
    """

    def __init__(
        self,
        step: Callable[..., int | bool | None],
        *,
        rate: float = 1000.0,
        max_batch: int = 50,
        thread_context: Callable[[], AbstractContextManager[object]] | None = None,
        window: float = 1.0,
        name: str = "hapto-physics",
        wake_period: float = 0.0,
        idle_period: float = 0.1,
        pass_due: bool = False,
        coalesce: float = 0.0,
    ) -> None:
        if not rate > 0.0:
            raise InvalidParameter(f"Pacer rate must be > 0 Hz, got {rate!r}")
        if max_batch < 1:
            raise InvalidParameter(f"Pacer max_batch must be >= 1, got {max_batch!r}")
        self._step = step
        self._pass_due = bool(pass_due)
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.max_batch = int(max_batch)
        self._context = thread_context
        self._window = float(window)
        self._name = name
        if not (0.0 <= wake_period < 1.0) or not (0.0 < idle_period < 1.0):
            raise InvalidParameter("Pacer wake_period must be in [0, 1) s, idle_period in (0, 1) s")
        if not 0.0 <= coalesce < 1.0:
            raise InvalidParameter(f"Pacer coalesce must be in [0, 1) s, got {coalesce!r}")
        self.coalesce = float(coalesce)
        """Longest wait [s] of a :meth:`wake` while running; it may be changed while the
        pacer runs."""
        self.wake_period = float(wake_period)
        """Wall-clock time [s] of steps run per regular wake-up (0: every step); it may be
        changed while the pacer runs."""
        self.idle_period = float(idle_period)
        self._stop = threading.Event()
        self._wake = _Bell()
        self._until = -math.inf  # when the thread's sleep between steps ends (−inf: none)
        self._thread: threading.Thread | None = None
        self._samples: deque[tuple[float, int, float]] = deque()
        self.steps = 0
        """Steps run so far."""
        self.dropped = 0
        """Steps skipped because the machine could not keep up."""
        self.error: BaseException | None = None
        """The exception that stopped the thread, if any."""

    # ---------------------------------------------------------------------------- control
    def start(self) -> None:
        """Start the thread (a second call does nothing while it runs)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread and wait for it (at most ``timeout`` [s])."""
        self._stop.set()
        self._wake.ring()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def wake(self) -> None:
        """End a wait now (call it when ``step()`` has work again, e.g. a session was started,
        or a new input arrived): idle, the next step runs at once instead of after the rest of
        ``idle_period``; running, the steps due run now (or within ``coalesce``) instead of
        at the next batch."""
        if self.coalesce > 0.0 and 0.0 <= self._until - time.perf_counter() <= self.coalesce:
            return  # asleep, and its wake-up comes soon enough
        self._wake.ring()

    @property
    def running(self) -> bool:
        """Whether the thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    # ---------------------------------------------------------------------------- measures
    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second over the last ``window`` (1.0 = real time;
        0 before the first window has data)."""
        samples = list(self._samples)
        if len(samples) < 2:
            return 0.0
        (t0, n0, _), (t1, n1, _) = samples[0], samples[-1]
        if t1 <= t0:
            return 0.0
        return (n1 - n0) * self.period / (t1 - t0)

    @property
    def cpu_fraction(self) -> float:
        """The physics thread's CPU time per wall-clock second over the last ``window`` (a
        share of one core; 0 before the first window has data)."""
        samples = list(self._samples)
        if len(samples) < 2:
            return 0.0
        (t0, _, c0), (t1, _, c1) = samples[0], samples[-1]
        return (c1 - c0) / (t1 - t0) if t1 > t0 else 0.0

    @property
    def last_sample(self) -> tuple[float, int, float]:
        """(wall clock [s], steps, the thread's CPU time [s]) after its latest batch: two of
        them give the CPU per step over any span (``(0, 0, 0)`` before the first batch)."""
        return self._samples[-1] if self._samples else (0.0, 0, 0.0)

    @property
    def step_rate(self) -> float:
        """Steps per wall-clock second over the last ``window`` [Hz]."""
        return self.realtime_factor * self.rate

    # ---------------------------------------------------------------------------- thread
    def _run(self) -> None:
        ctx = self._context() if self._context is not None else contextlib.nullcontext()
        try:
            with ctx:
                self._loop()
        except BaseException as exc:  # kept for the UI and tests; the thread ends
            self.error = exc

    def _loop(self) -> None:
        period = self.period
        clock = time.perf_counter
        start = clock()
        done = 0  # steps run since ``start``
        urgent: float | None = None  # woken (new input): when the steps due must run
        while not self._stop.is_set():
            now = clock()
            if urgent is None and self._wake.take():
                urgent = now + self.coalesce
            due = int((now - start) / period) - done
            # (read each turn: the owner may change ``wake_period`` while it runs)
            batch = max(1, int(round(self.wake_period / period)))
            need = 1 if urgent is not None and now >= urgent else batch
            if due < need:
                # Sleep until a batch is due (the OS rounds this up by ~0.1 ms), the wait of a
                # wake() runs out, or a wake().
                at = start + (done + need) * period
                if urgent is not None:
                    at = min(at, max(urgent, start + (done + 1) * period))
                self._until = at
                rung = self._wake.wait(at - now)
                self._until = -math.inf
                if rung and urgent is None:
                    urgent = clock() + self.coalesce
                continue
            urgent = None
            if due > self.max_batch:  # cannot keep up: drop the backlog, run flat out
                self.dropped += due - self.max_batch
                done += due - self.max_batch
                due = self.max_batch
            ran, idle = 0, False
            while ran < due:
                got = self._step(due - ran) if self._pass_due else self._step()
                if got is False:  # idle: nothing to simulate
                    idle = True
                    break
                ran += 1 if got is True or got is None else max(1, int(got))
            self.steps += ran
            if idle:
                self._record(clock())
                self._wake.wait(self.idle_period)  # (a wake() rings it: work at once)
                start, done = clock(), 0  # resume on a fresh clock: no catch-up burst
                urgent = start  # and at once, not a batch later
                continue
            done += ran
            self._record(clock())

    def _record(self, now: float) -> None:
        self._samples.append((now, self.steps, time.thread_time()))
        while len(self._samples) > 2 and now - self._samples[0][0] > self._window:
            self._samples.popleft()


class _Bell:
    """A wake-up call a thread waits for with a time-out: a plain lock the waiter holds and
    :meth:`ring` releases (from any thread). Its wait costs about 70 µs of CPU here against
    ~115 µs for :meth:`threading.Event.wait`, whose condition variable builds a lock per call
    (a bare ``time.sleep`` of the same length: ~60 µs)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._lock.acquire()

    def ring(self) -> None:
        """Wake the waiter (now, or at its next wait); rings before it waits count once."""
        with contextlib.suppress(RuntimeError):  # already rung
            self._lock.release()

    def take(self) -> bool:
        """Whether it was rung since the last wait (and reset it)."""
        return self._lock.acquire(False)

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a ring; whether it rang (and reset it)."""
        if timeout <= 0.0:
            return self._lock.acquire(False)
        return self._lock.acquire(True, timeout)
