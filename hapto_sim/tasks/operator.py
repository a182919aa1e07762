"""Scripted operator: plays the ``[operator]`` script of a task file (headless CI checks).

The script is a list of waypoints (time, position, phase tag, button press, clutch). The hand
target in MASTER coordinates is

    h(t) = w(t) + tremor(t) + drift(t),

* ``w(t)``: the waypoints, moved into master coordinates once at construction (slave positions
  through the inverse workspace mapping; site positions via ``resolve_site`` at construction,
  i.e. at the start of the run), interpolated by minimum jerk
  ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (Flash & Hogan 1985, the smooth point-to-point profile of human
  reaching) or linearly; held before the first and after the last waypoint;
* ``tremor(t)``: physiological tremor (8–12 Hz), per axis a sum of ``K`` sinusoids with
  frequencies stratified over the band and random phases, scaled so that the RMS per axis is
  ``tremor_amplitude``;
* ``drift(t)``: slow positional drift, per axis an Ornstein–Uhlenbeck process (stationary RMS
  ``drift_amplitude``, correlation time ``drift_time_constant``) starting at 0, sampled exactly
  on a grid at construction and interpolated linearly.

Clutch: a waypoint with ``clutch_pressed = true`` presses the clutch (the slave target is held);
the waypoints while it is pressed and the one releasing it are in master coordinates (the loader
enforces this). On release the offset is re-indexed as :class:`ClutchedMapping` does,
``o ← held − s·R·h``, and later slave waypoints are mapped with the new offset.

Everything random is drawn at construction from ``numpy.random.default_rng(seed)`` (separate
streams for tremor and drift), so the operator is deterministic for a seed. Tremor + drift are
also tabulated at :data:`NOISE_GRID_DT` (1 ms) over ``duration``; :meth:`ScriptedOperator.hand`
interpolates that table in plain Python floats, about 2 µs per call (``tremor()`` and
``drift()`` give the exact values).
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hapto_sim.master import WorkspaceMapping
from hapto_sim.tasks.spec import FloatArray, Interpolation, OperatorSpec, ResolveSite

#: Sinusoids per axis in the tremor model.
TREMOR_COMPONENTS = 4
#: Sampling interval of the tabulated tremor + drift used by :meth:`ScriptedOperator.hand` [s].
NOISE_GRID_DT = 1e-3


class OperatorState(NamedTuple):
    """What the scripted operator does at one instant."""

    hand: FloatArray
    """Hand target [m], master coordinates."""
    button: bool
    """Stylus button held down."""
    clutch_pressed: bool
    """Clutch pressed (the slave target is held)."""
    phase: str | None
    """Phase tag in force (``None`` before the first tag)."""


class OperatorEvent(NamedTuple):
    """A discrete event of the script."""

    t: float
    """Time [s]."""
    kind: str
    """``"phase"`` (value: the new phase name), ``"clutch_pressed"`` (value: pressed) or
    ``"button"`` (value: True, a press)."""
    value: str | bool


_EVENT_ORDER = {"phase": 0, "clutch_pressed": 1, "button": 2}


class ScriptedOperator:
    """Hand target, button, clutch and phase tags of an ``[operator]`` script."""

    def __init__(
        self,
        spec: OperatorSpec,
        mapping: WorkspaceMapping,
        resolve_site: ResolveSite | None = None,
        seed: int = 0,
        *,
        duration: float | None = None,
    ) -> None:
        """Precompute the script.

        Args:
            spec: The task's operator script.
            mapping: The master → slave mapping at the start of the run.
            resolve_site: World position [m] of a site by name (for ``site`` waypoints).
            seed: Seed of the tremor and drift.
            duration: Time span [s] over which drift is sampled (default: last waypoint + 10 s;
                the drift is held after it).
        """
        self.spec = spec
        wps = spec.waypoints
        self.times: tuple[float, ...] = tuple(w.t for w in wps)
        # -- waypoints in master coordinates, following the clutch ---------------------------
        current = mapping
        pressed = False
        held = mapping.to_slave(np.zeros(3))
        pts: list[FloatArray] = []
        for w in wps:
            if w.master is not None:
                pm = np.array(w.master, dtype=np.float64)
            else:
                assert w.point is not None
                pm = np.asarray(current.to_master(w.point.resolve(resolve_site)), dtype=float)
            if w.clutch_pressed is True and not pressed:
                held = current.to_slave(pm)
                pressed = True
            elif w.clutch_pressed is False and pressed:
                current = current.with_offset(held - current.vector_to_slave(pm))
                pressed = False
            pts.append(pm)
        self.final_mapping = current
        """The mapping after the script's last re-indexing."""
        self._p = np.array(pts).reshape(-1, 3)
        self._d = np.diff(self._p, axis=0) if len(pts) > 1 else np.zeros((0, 3))
        self._dt = np.diff(np.array(self.times)) if len(pts) > 1 else np.zeros(0)
        self._minjerk = spec.interpolation is Interpolation.MINJERK
        self._first = self._p[0].copy()
        self._last = self._p[-1].copy()

        # -- discrete events -------------------------------------------------------------------
        events: list[OperatorEvent] = []
        clutch_times: list[float] = []
        clutch_vals: list[bool] = []
        phase_times: list[float] = []
        phase_vals: list[str] = []
        phase: str | None = None
        for w in wps:
            if w.phase is not None and w.phase != phase:
                phase = w.phase
                phase_times.append(w.t)
                phase_vals.append(w.phase)
                events.append(OperatorEvent(w.t, "phase", w.phase))
            if w.clutch_pressed is not None:
                clutch_times.append(w.t)
                clutch_vals.append(w.clutch_pressed)
                events.append(OperatorEvent(w.t, "clutch_pressed", w.clutch_pressed))
            if w.button:
                events.append(OperatorEvent(w.t, "button", True))
        events.sort(key=lambda e: (e.t, _EVENT_ORDER[e.kind]))
        self.events: tuple[OperatorEvent, ...] = tuple(events)
        self._event_times = [e.t for e in events]
        self.presses: tuple[float, ...] = tuple(w.t for w in wps if w.button)
        """Times of the button presses [s]."""
        self.phase_starts: tuple[tuple[str, float], ...] = tuple(
            zip(phase_vals, phase_times, strict=True)
        )
        """(phase, start time [s]) in order."""
        self._clutch_t, self._clutch_v = clutch_times, clutch_vals
        self._phase_t, self._phase_v = phase_times, phase_vals
        self._hold = spec.button_hold
        self._cursor = 0

        # -- noise -----------------------------------------------------------------------------
        tremor_ss, drift_ss = np.random.SeedSequence(int(seed)).spawn(2)
        rng = np.random.default_rng(tremor_ss)
        lo, hi = spec.tremor_frequency
        k = 1 if hi <= lo else TREMOR_COMPONENTS
        strata = (np.arange(k) + rng.uniform(0.0, 1.0, (3, k))) / k
        self.tremor_frequencies: FloatArray = lo + (hi - lo) * strata
        """Tremor frequencies [Hz], (3, K)."""
        self._w = 2.0 * math.pi * self.tremor_frequencies
        self._phi = rng.uniform(0.0, 2.0 * math.pi, (3, k))
        self._tremor_a = spec.tremor_amplitude * math.sqrt(2.0 / k)
        self._tremor = spec.tremor_amplitude > 0.0

        end = self.times[-1] + 10.0 if duration is None else max(float(duration), 0.0)
        self._drift = spec.drift_amplitude > 0.0
        tau = spec.drift_time_constant
        self._drift_dt = min(tau / 20.0, 0.01)
        n = int(math.ceil(end / self._drift_dt)) + 2
        grid = np.zeros((n, 3))
        if self._drift:
            drng = np.random.default_rng(drift_ss)
            a = math.exp(-self._drift_dt / tau)
            b = spec.drift_amplitude * math.sqrt(1.0 - a * a)
            xi = drng.standard_normal((n - 1, 3))
            for i in range(1, n):
                grid[i] = a * grid[i - 1] + b * xi[i - 1]
        self._drift_grid = grid

        # Tremor + drift tabulated on a fine grid for the fast path of hand(); linear
        # interpolation of a 12 Hz sinusoid sampled at 1 kHz is within 0.07 % of its amplitude.
        self._noise = self._tremor or self._drift
        self._noise_dt = NOISE_GRID_DT
        self._noise_end = end
        if self._noise:
            tg = np.arange(int(math.ceil(end / NOISE_GRID_DT)) + 2) * NOISE_GRID_DT
            noise = (
                self._tremor_a
                * np.sin(self._w[None, :, :] * tg[:, None, None] + self._phi[None, :, :]).sum(
                    axis=2
                )
                if self._tremor
                else np.zeros((tg.size, 3))
            )
            if self._drift:
                noise += self._drift_at(tg)
            self._noise_table: list[list[float]] = noise.tolist()
            self._noise_array: FloatArray = noise
        else:
            self._noise_table = []
            self._noise_array = np.zeros((0, 3))
        self._t_list = list(self.times)
        self._p_list = self._p.tolist()
        self._d_list = self._d.tolist()
        self._dt_list = self._dt.tolist()

    def _drift_at(self, t: FloatArray) -> FloatArray:
        """Drift at an array of times [s] (linear interpolation of the OU grid)."""
        x = np.clip(t, 0.0, None) / self._drift_dt
        k = np.minimum(x.astype(int), len(self._drift_grid) - 2)
        f = np.minimum(x - k, 1.0)[:, None]
        g = self._drift_grid
        return g[k] + f * (g[k + 1] - g[k])

    # -- continuous part -----------------------------------------------------------------------
    def waypoint_target(self, t: float) -> FloatArray:
        """Interpolated waypoint position [m, master] at ``t`` [s], without tremor or drift."""
        i = bisect.bisect_right(self.times, t) - 1
        if i < 0:
            return self._first.copy()
        if i >= len(self._dt):
            return self._last.copy()
        tau = (t - self.times[i]) / self._dt[i]
        if self._minjerk:
            tau = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        return self._p[i] + tau * self._d[i]

    def tremor(self, t: float) -> FloatArray:
        """Tremor displacement [m, master] at ``t`` [s]."""
        if not self._tremor:
            return np.zeros(3)
        return self._tremor_a * np.sin(self._w * t + self._phi).sum(axis=1)

    def drift(self, t: float) -> FloatArray:
        """Drift displacement [m, master] at ``t`` [s] (held after the sampled span)."""
        if not self._drift:
            return np.zeros(3)
        return self._drift_at(np.array([t]))[0]

    def hand(self, t: float) -> FloatArray:
        """Hand target [m] in master coordinates at time ``t`` [s] (a few µs)."""
        times = self._t_list
        i = bisect.bisect_right(times, t) - 1
        if i < 0:
            x, y, z = self._p_list[0]
        elif i >= len(self._dt_list):
            x, y, z = self._p_list[-1]
        else:
            s = (t - times[i]) / self._dt_list[i]
            if self._minjerk:
                s = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            px, py, pz = self._p_list[i]
            dx, dy, dz = self._d_list[i]
            x, y, z = px + s * dx, py + s * dy, pz + s * dz
        if self._noise:
            if 0.0 <= t < self._noise_end:
                u = t / self._noise_dt
                k = int(u)
                f = u - k
                ax, ay, az = self._noise_table[k]
                bx, by, bz = self._noise_table[k + 1]
                x += ax + f * (bx - ax)
                y += ay + f * (by - ay)
                z += az + f * (bz - az)
            else:
                n = self.tremor(t) + self.drift(t)
                x, y, z = x + n[0], y + n[1], z + n[2]
        return np.array((x, y, z))

    def hands(self, t: FloatArray) -> FloatArray:
        """:meth:`hand` at each time of ``t`` [s] (n,), as (n, 3) [m]: the same operations in
        the same order on arrays, so bitwise the same values (tests/test_operator.py); a block
        of the session engine's periods costs about as much as one :meth:`hand` call."""
        t = np.asarray(t, dtype=np.float64)
        times = np.asarray(self.times)
        i = np.searchsorted(times, t, side="right") - 1
        nseg = len(self._dt_list)
        if nseg:
            ic = np.clip(i, 0, nseg - 1)
            s = (t - times[ic]) / self._dt[ic]
            if self._minjerk:
                s = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            out = self._p.take(ic, axis=0) + s[:, None] * self._d.take(ic, axis=0)
        else:
            out = np.empty((t.shape[0], 3))
        # (the masks and their copies only where some time needs them: a window of the
        # session engine's periods mostly lies within one span of the script)
        before, after = i < 0, i >= nseg
        if before.any():
            out[before] = self._p[0]
        if after.any():
            out[after] = self._p[-1]
        if self._noise:
            inside = (t >= 0.0) & (t < self._noise_end)
            every = bool(inside.all())
            u = (t if every else t[inside]) / self._noise_dt
            k = u.astype(np.int64)
            f = (u - k)[:, None]
            a, b = self._noise_array.take(k, axis=0), self._noise_array.take(k + 1, axis=0)
            if every:
                out += a + f * (b - a)
            else:
                out[inside] += a + f * (b - a)
                for j in np.flatnonzero(~inside).tolist():  # outside the table: the exact sums
                    out[j] = self.hand(float(t[j]))
        return out

    def buttons(self, t: FloatArray) -> NDArray[np.bool_]:
        """:meth:`button` at each time of ``t`` [s] (n,)."""
        t = np.asarray(t, dtype=np.float64)
        presses = np.asarray(self.presses, dtype=np.float64)
        i = np.searchsorted(presses, t, side="right") - 1
        held = np.zeros(t.shape[0], dtype=bool)
        ok = i >= 0
        held[ok] = t[ok] < presses[i[ok]] + self._hold
        return held

    def clutches(self, t: FloatArray) -> NDArray[np.bool_]:
        """:meth:`clutch_pressed` at each time of ``t`` [s] (n,)."""
        t = np.asarray(t, dtype=np.float64)
        i = np.searchsorted(np.asarray(self._clutch_t, dtype=np.float64), t, side="right") - 1
        values = np.asarray([False, *self._clutch_v], dtype=bool)
        return values[i + 1]

    def phase_indices(self, t: FloatArray) -> NDArray[np.int_]:
        """Index into :attr:`phase_starts` of the phase tag in force at each time of ``t`` [s]
        (−1 before the first tag)."""
        t = np.asarray(t, dtype=np.float64)
        return np.searchsorted(np.asarray(self._phase_t, dtype=np.float64), t, side="right") - 1

    # -- discrete part -------------------------------------------------------------------------
    def button(self, t: float) -> bool:
        """True while the stylus button is held (``button_hold`` [s] after each press)."""
        i = bisect.bisect_right(self.presses, t) - 1
        return i >= 0 and t < self.presses[i] + self._hold

    def clutch_pressed(self, t: float) -> bool:
        """Clutch pressed at ``t`` [s] (released before any clutch waypoint)."""
        i = bisect.bisect_right(self._clutch_t, t) - 1
        return False if i < 0 else self._clutch_v[i]

    def phase(self, t: float) -> str | None:
        """Phase tag in force at ``t`` [s]."""
        i = bisect.bisect_right(self._phase_t, t) - 1
        return None if i < 0 else self._phase_v[i]

    def state(self, t: float) -> OperatorState:
        """Hand target, button, clutch and phase at ``t`` [s]."""
        return OperatorState(self.hand(t), self.button(t), self.clutch_pressed(t), self.phase(t))

    @property
    def end_time(self) -> float:
        """Time of the last waypoint [s]."""
        return self.times[-1]

    @property
    def move_starts(self) -> tuple[float, ...]:
        """Times [s] of the waypoints after the first at which the hand, at rest, starts a move
        to another point: every such waypoint with minimum-jerk interpolation (the hand stops at
        each), only the ends of holds with linear interpolation (it passes through the others
        without stopping, e.g. around a crank's circle)."""
        p, d = self._p_list, self._dt_list
        return tuple(
            self.times[i]
            for i in range(1, len(p) - 1)
            if p[i + 1] != p[i] and d[i] > 0.0 and (self._minjerk or p[i - 1] == p[i])
        )

    def events_between(self, t0: float, t1: float) -> list[OperatorEvent]:
        """Events with ``t0 < t <= t1`` [s], in order (phase, clutch, button at equal times)."""
        i = bisect.bisect_right(self._event_times, t0)
        j = bisect.bisect_right(self._event_times, t1)
        return list(self.events[i:j])

    def events_until(self, t: float) -> list[OperatorEvent]:
        """Events with time <= ``t`` [s] not returned by an earlier call (a stateful cursor)."""
        j = bisect.bisect_right(self._event_times, t)
        out = list(self.events[self._cursor : j]) if j > self._cursor else []
        self._cursor = max(self._cursor, j)
        return out

    def reset(self) -> None:
        """Rewind the :meth:`events_until` cursor."""
        self._cursor = 0
