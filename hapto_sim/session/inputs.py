"""Input sources: what drives a session every control period.

An input source yields :class:`Inputs` for each control period: the hand target (master
coordinates), the stylus button, the clutch (``clutch_pressed``: one meaning, pressed), a phase
tag or a phase count, and UI commands (start, pause, next phase, finish). The scripted operator
(:class:`ScriptedInputs`), a session log being replayed (:class:`LogInputs`) and a browser
(``hapto-sim serve``, which builds :class:`Inputs` from the gizmo and the buttons) are input
sources; the session does not know which one it is fed by.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.layout import StepInputs, replay_items
from hapto_sim.logs.reader import KeyFrame, LogStream
from hapto_sim.master import HapticDevice
from hapto_sim.tasks.operator import ScriptedOperator

if TYPE_CHECKING:
    from hapto_sim.session.run import TaskRun

FloatArray = NDArray[np.float64]

#: Seconds the scripted operator is given after its last waypoint to finish the last phase.
SETTLE_TIME = 1.0

#: Time constant τ_h [s] in which the scripted operator's position hold (bilateral mode)
#: cancels a steady felt force, a weight: a voluntary correction, well above the 0.055 s below
#: which it would destabilise the device (class docstring).
HOLD_TIME_CONSTANT = 0.5

#: Proportional gain K of the scripted operator's position hold [-] (hand offset per metre the
#: stylus is off): with k_h = 10 N/m the arm then holds like a k_h·(1 + K) = 110 N/m spring, at
#: the soft end of a human arm's endpoint stiffness (a few hundred N/m, Mussa-Ivaldi et al.
#: 1985).
HOLD_GAIN = 10.0

#: Damping b_h [N·s/m] of the scripted operator's position hold (bilateral mode): the hand
#: also resists the *velocity* the felt force gives the stylus, as a human arm's viscosity does
#: (5–20 N·s/m at the hand, Tsuji et al. 1995), through the hand target (b_h/k_h)·ė. Without it
#: the stylus on the 110 N/m hold is a 2.3 Hz resonator damped only by the device's k_d
#: (ζ = 0.13), and the string bouncing on the U-tool's fork rang it up: the tool swung ±50 mm
#: and the socket of change_insulator's reconnect missed its ball; with it ζ = 0.65.
HOLD_DAMPING = 8.0

#: The scripted operator's button press in the bilateral mode waits for a settled stylus (class
#: docstring of :class:`ScriptedInputs`): the stylus' speed [m/s, master] must stay below
#: :data:`PRESS_SETTLE_SPEED` (25 mm/s at the tool at the live-line tasks' scale 5) ...
PRESS_SETTLE_SPEED = 0.005
#: ... and the hold error |e| [m, master], the stylus' distance from where the operator means it
#: to be, below :data:`PRESS_SETTLE_ERROR` (1 mm at the tool) ...
PRESS_SETTLE_ERROR = 0.0002
#: ... for :data:`PRESS_SETTLE_TIME` [s] (a glance at a still stylus) ...
PRESS_SETTLE_TIME = 0.25
#: ... or the operator presses anyway after :data:`PRESS_MAX_WAIT` [s] of waiting.
PRESS_MAX_WAIT = 3.0

#: Largest |hand target| component a replayed log may hold [m] (a stylus' workspace is tens of
#: centimetres).
MAX_HAND = 10.0


class Command(StrEnum):
    """A UI command."""

    START = "start"
    PAUSE = "pause"
    NEXT_PHASE = "next_phase"
    FINISH = "finish"


@dataclass(frozen=True)
class Inputs:
    """Everything an input source gives the session for one control period."""

    hand: FloatArray
    """Hand target [m], master coordinates."""
    button: bool = False
    """Stylus button held down."""
    clutch_pressed: bool = False
    """Clutch pressed: the stylus moves freely and the slave target is held."""
    phase: str | None = None
    """Phase tag in force (a scripted operator's): the session moves forward to it."""
    phase_index: int | None = None
    """Phases ended so far (a replayed log's): the session moves forward to it."""
    commands: tuple[Command, ...] = field(default_factory=tuple)
    """UI commands, applied before the period."""


@dataclass(frozen=True)
class InputBlock:
    """The inputs of up to a block of control periods (the session engine's block step,
    :meth:`~hapto_sim.session.engine.Session.step_block`), one row per period; the engine
    takes a leading part of it (:meth:`BlockSource.consume`)."""

    hands: FloatArray
    """Hand targets [m], master coordinates, (n, 3), C-contiguous."""
    buttons: FloatArray
    """Stylus button held down (1.0) or not (0.0), (n,)."""
    clutch: FloatArray
    """Clutch pressed (1.0) or not (0.0), (n,)."""
    phase: NDArray[np.int_]
    """The phase index each period asks the run to move forward to (a phase tag's index, a
    replayed log's phase count; −1: none), (n,)."""
    commands: tuple[Command, ...] = field(default_factory=tuple)
    """UI commands, applied before the block."""

    def __len__(self) -> int:
        return int(self.hands.shape[0])

    def inputs(self, j: int = 0) -> Inputs:
        """Period ``j``'s :class:`Inputs` (the commands with period 0's)."""
        p = int(self.phase[j])
        return Inputs(
            self.hands[j],
            bool(self.buttons[j]),
            bool(self.clutch[j]),
            phase_index=None if p < 0 else p,
            commands=self.commands if j == 0 else (),
        )


def held_inputs(hand: FloatArray, button: bool, clutch_pressed: bool, n: int) -> InputBlock:
    """A block of ``n`` periods at one set of inputs (``serve``: the browser's, which change
    at the UI rate)."""
    return InputBlock(
        np.ascontiguousarray(np.broadcast_to(np.asarray(hand, dtype=np.float64), (n, 3))),
        np.full(n, float(button)),
        np.full(n, float(clutch_pressed)),
        np.full(n, -1, dtype=np.int64),
    )


class InputSource(Protocol):
    """Yields the inputs of a run, one per control period, until it has no more."""

    def __call__(self, run: TaskRun) -> Inputs | None: ...


class BlockSource(InputSource, Protocol):
    """An input source that can also give the inputs of several periods at once."""

    def block(self, run: TaskRun, n: int) -> InputBlock | None:
        """The inputs of the next (up to) ``n`` periods, not consumed yet; None: no more."""

    def consume(self, n: int) -> None:
        """The engine used the first ``n`` periods of the last :meth:`block`."""


#: Periods of scripted inputs computed at once (:meth:`ScriptedInputs.block`).
SCRIPT_WINDOW = 1000


class ScriptedInputs:
    """The ``[operator]`` script of a run's task (:class:`ScriptedOperator`); after its last
    waypoint plus :data:`SETTLE_TIME` it sends ``finish`` and then nothing.

    In the bilateral mode the scripted hand also *holds the stylus where it would be without
    the felt force*, as a human arm does: the device model (3.1) couples the stylus to the hand
    through the passive arm stiffness k_h = 10 N/m (Table 3.1), so a felt force F_felt alone
    would push the stylus F_felt/k_h away (the string's ~2.3 N: 0.23 m of master travel, 1.2 m
    at the tool). An operator who feels the stylus pushed off what he intends corrects it. The
    intention is the stylus of the unilateral run: a shadow device (the same model (3.1)) driven
    by the script's hand s(t) and the force the fixtures exert on *it*
    (:meth:`~hapto_sim.teleop.TeleopLoop.fixture_force` at the shadow: the operator yields to
    the guidance as without feedback), at x_u. (The force rendered at the real stylus would not
    do: where the felt force has pushed the stylus to a guidance path's other branch, e.g.
    below the corner where the lift of d_reconnect_lower turns into the carry, the guidance
    holds it there, and a shadow given that force was held too, so the hold never carried the
    stylus on.) The hand target sent is s + K·e + T_d·ė + c with

        e = x_u − x_m,   τ_h·ċ = (1 + K)·e,   T_d = b_h/k_h,

    K = :data:`HOLD_GAIN`, b_h = :data:`HOLD_DAMPING`, τ_h = :data:`HOLD_TIME_CONSTANT`, x_m the
    real stylus: proportional, derivative and integral action on the displacement the felt
    force caused (the arm holds like a k_h·(1 + K) spring with a b_h damper at once, and
    cancels a steady felt force, a weight, with time constant τ_h: the integral's rate carries
    the 1 + K, since the proportional action alone leaves e = (c·k_h + F)/(k_h·(1 + K))). A
    *position* hold: pressing on a stiff contact the operator presses as far as he intends, not
    ever harder against what he feels; and when the passivity controller cuts the felt force,
    the hold follows the stylus, not the force. With the stylus
    m_m·ẍ + k_d·ẋ + k_h·(x − s − c − K·e − T_d·ė) = F the loop's characteristic polynomial is
    m_m·λ³ + (k_d + b_h)·λ² + k_h·(1 + K)·λ + k_h·(1 + K)/τ_h, stable (Routh) for
    τ_h > m_m/(k_d + b_h) = 0.055 s; fixtures and reflected contacts add stiffness and only
    widen the margin. The corrected hand is what the session records (replays are exact).

    A person presses the stylus button (a capture) on a still stylus. In the bilateral mode a
    contact transient can jolt the stylus just before a scripted press (a_loosen_nut: the socket
    seating on the nut), so there the script's time τ stops at each press until the stylus has
    settled: its speed below :data:`PRESS_SETTLE_SPEED` and the hold error |e| below
    :data:`PRESS_SETTLE_ERROR` for :data:`PRESS_SETTLE_TIME`, or :data:`PRESS_MAX_WAIT` has
    passed (:attr:`waited` adds up the waits). While τ stops the hand holds still where the
    script has it at τ: the drift, a slow wander along the task, is taken at τ too (so the
    press captures the point it would have without the jolt), the tremor goes on with the
    clock; the phase tag stays, and the script's end comes as late as the waits. Without
    feedback the stylus follows the script's hand as it was written for, and τ is the clock.
    """

    def __init__(self, run: TaskRun) -> None:
        task = run.task
        if task.operator is None:
            raise InvalidInput(f"{task.path}: [operator] is needed to run the task headless")
        mapping = run.loop.clutched_mapping.mapping
        self.operator = ScriptedOperator(task.operator, mapping, run.resolve_site, run.seed)
        self._script_end = self.operator.end_time + SETTLE_TIME
        self.end_time = self._script_end
        """When the inputs end [s]: the script's end plus the waits so far."""
        self._dt = run.loop.config.control_period
        self._k = 0
        self._hold = np.zeros(3)
        self._hold_rate = self._dt * (1.0 + HOLD_GAIN) / HOLD_TIME_CONSTANT
        self._shadow: HapticDevice | None = None
        self._error = np.zeros(3)
        self._error_rate = np.zeros(3)
        self._last_script = np.zeros(3)
        self._presses = self.operator.presses
        self._next_press = 0
        self._wait_steps = 0
        self._press_wait = 0.0
        self._settled_since: float | None = None
        self.waited = 0.0
        """Time spent waiting for a settled stylus before presses so far [s]."""
        self._phase_of_tag = np.array(
            [[p.name for p in task.phases].index(name) if name in
             [p.name for p in task.phases] else -1 for name, _ in self.operator.phase_starts]
            + [-1], dtype=np.int64,
        )  # fmt: skip
        """Phase index of each tag of :attr:`~ScriptedOperator.phase_starts` (−1: not a phase
        of the task; last entry: before the first tag)."""
        self._window: tuple[int, int, FloatArray, FloatArray, FloatArray, np.ndarray] | None = None
        self._block: InputBlock | None = None
        """The arrays :meth:`block` fills (the same ones each call of a length: the compiled
        step binds a batch's input arrays by their addresses, :meth:`FastStep.run_span
        <hapto_sim.teleop.fast_step.FastStep.run_span>`)."""

    def __call__(self, run: TaskRun) -> Inputs | None:
        dt = self._dt
        tau = (self._k - self._wait_steps) * dt  # the script's time
        if tau >= self._script_end - 1e-9:
            return None
        t = self._k * dt
        self._k += 1
        presses, i = self._presses, self._next_press
        if i < len(presses) and tau >= presses[i] - 1e-9:
            if run.loop.feedback is not None and not self._settled(t):
                self._wait_steps += 1  # hold τ where it was, just before the press
                self._press_wait += dt
                self.waited += dt
                self.end_time += dt
                tau = (self._k - 1 - self._wait_steps) * dt
            else:
                self._next_press, self._press_wait = i + 1, 0.0
        op = self.operator
        s = op.state(tau)
        hand = s.hand
        if self._wait_steps:  # the drift (a slow wander along the task) stops with τ
            hand = op.waypoint_target(tau) + op.drift(tau) + op.tremor(t)
        return Inputs(self._held(run, hand), s.button, s.clutch_pressed, phase=s.phase)

    def _settled(self, t: float) -> bool:
        """The stylus has been still and on its intended point for long enough to press, or
        the wait has run out (class docstring)."""
        since = self._settled_since
        return (
            since is not None and t - since >= PRESS_SETTLE_TIME - 1e-9
        ) or self._press_wait >= PRESS_MAX_WAIT - 1e-9

    def block(self, run: TaskRun, n: int) -> InputBlock | None:
        """The script's next (up to) ``n`` periods at once (the same values as ``n`` calls;
        unilateral runs only: the bilateral mode's position hold needs each period's
        stylus). The block's arrays are this source's own, filled again by the next call:
        take what is needed from them before it (the session's block step and its log
        do)."""
        if run.loop.feedback is not None:
            raise RuntimeError("ScriptedInputs.block: the bilateral hold runs period by period")
        k0 = self._k
        win = self._window
        if win is None or not (win[0] <= k0 and k0 + n <= win[1]):
            ks = np.arange(k0, k0 + max(n, SCRIPT_WINDOW))
            t = ks * self._dt  # as k * dt in __call__ (without feedback τ is the clock)
            ks = ks[t < self._script_end - 1e-9]
            t = t[: ks.shape[0]]
            if not ks.shape[0]:
                return None
            op = self.operator
            win = self._window = (
                k0,
                k0 + ks.shape[0],
                np.ascontiguousarray(op.hands(t)),
                op.buttons(t).astype(np.float64),
                op.clutches(t).astype(np.float64),
                self._phase_of_tag[op.phase_indices(t)],
            )
        a = k0 - win[0]
        b = min(a + n, win[1] - win[0])
        if b <= a:
            return None
        out = self._block
        if out is None or out.hands.shape[0] != b - a:
            m = b - a
            out = self._block = InputBlock(
                np.empty((m, 3)), np.empty(m), np.empty(m), np.empty(m, dtype=np.int64)
            )
        out.hands[:] = win[2][a:b]
        out.buttons[:] = win[3][a:b]
        out.clutch[:] = win[4][a:b]
        out.phase[:] = win[5][a:b]
        return out

    def consume(self, n: int) -> None:
        self._k += n
        last = (self._k - 1) * self._dt
        presses = self._presses
        while self._next_press < len(presses) and last >= presses[self._next_press] - 1e-9:
            self._next_press += 1  # as __call__ passes them without feedback

    def _held(self, run: TaskRun, hand: FloatArray) -> FloatArray:
        """``hand`` plus the position hold's correction (bilateral mode; class docstring)."""
        loop = run.loop
        if loop.feedback is None:
            return hand
        if self._shadow is None:  # the unilateral stylus, from where the real one is now
            self._shadow = HapticDevice(loop.config.device, position=loop.device.position)
        elif run.last is not None:  # the last period: its script hand, the fixtures' force on it
            shadow = self._shadow
            t0 = run.time - self._dt
            shadow.step(
                self._last_script, loop.fixture_force(shadow.position, shadow.velocity, t0)[0]
            )
            self._error = self._shadow.position - loop.device.position
            self._error_rate = self._shadow.velocity - loop.device.velocity
            self._hold += self._hold_rate * self._error
            still = (
                float(np.linalg.norm(loop.device.velocity)) < PRESS_SETTLE_SPEED
                and float(np.linalg.norm(self._error)) < PRESS_SETTLE_ERROR
            )
            if not still:
                self._settled_since = None
            elif self._settled_since is None:
                self._settled_since = run.time
        self._last_script = hand
        damping = HOLD_DAMPING / loop.config.device.stiffness
        return hand + self._hold + HOLD_GAIN * self._error + damping * self._error_rate


class MoveAndWaitInputs(ScriptedInputs):
    """The ``[operator]`` script played by an operator who closes the loop through what he sees
    of the slave: Ferrell's *move and wait* under delay (Ferrell 1965; Sheridan 1993).

    The script's time τ runs with the clock, except where the hand, at rest, starts a move
    (:attr:`~hapto_sim.tasks.operator.ScriptedOperator.move_starts`): there the operator
    waits until the tool tip **as the master sees it** (across the link's backward channel,
    :attr:`~hapto_sim.teleop.TeleopLoop.slave_tip_at_master`; without a link the tip itself)
    is within ``tolerance`` [m] of the command he has sent
    (:attr:`~hapto_sim.teleop.TeleopLoop.command`), or has stayed within ``tolerance`` of one
    place for ``settle`` [s] (it has stopped short, e.g. against a region's border), or
    ``max_wait`` [s] has passed; then he takes ``reaction_time`` [s] before moving on. While he
    waits the hand holds the waypoint (tremor and drift go on with the clock), and the button,
    clutch and phase tags stay those of the waypoint. A wait costs up to the round trip plus
    the reaction time, so a task's time grows with the delay and its time-out can be missed.
    After the last waypoint plus :data:`SETTLE_TIME` of script time it sends ``finish``.
    """

    def __init__(
        self,
        run: TaskRun,
        *,
        tolerance: float = 0.005,
        settle: float = 0.3,
        reaction_time: float = 0.2,
        max_wait: float = 5.0,
    ) -> None:
        super().__init__(run)
        self.tolerance, self.settle = tolerance, settle
        self.reaction_time, self.max_wait = reaction_time, max_wait
        self._moves = self.operator.move_starts
        self._next_move = 0
        self._tau = 0.0
        self._wait_start: float | None = None
        self._resume_at: float | None = None
        self._still_ref: np.ndarray | None = None
        self._still_since = 0.0
        self.waited = 0.0
        """Time spent waiting so far [s]."""
        self.end_time = math.inf  # known only at the end: the script's time runs slower

    def _arrived(self, run: TaskRun, t: float) -> bool:
        loop = run.loop
        seen = loop.slave_tip_at_master if loop.link is not None else None
        if seen is None:
            seen = run.last.tip if run.last is not None else None
        if seen is None:
            return False
        if float(np.linalg.norm(seen - loop.command)) <= self.tolerance:
            return True
        ref = self._still_ref
        if ref is None or float(np.linalg.norm(seen - ref)) > self.tolerance:
            self._still_ref, self._still_since = np.array(seen), t
            return False
        return t - self._still_since >= self.settle

    def __call__(self, run: TaskRun) -> Inputs | None:
        dt, op = self._dt, self.operator
        if self._tau >= op.end_time + SETTLE_TIME - 1e-9:
            return None
        t = self._k * dt
        self._k += 1
        moves = self._moves
        if (
            self._wait_start is None
            and self._next_move < len(moves)
            and self._tau >= moves[self._next_move] - 1e-9
        ):
            self._wait_start, self._resume_at, self._still_ref = t, None, None
            self._next_move += 1
        if self._wait_start is not None:
            if self._resume_at is None and (
                t - self._wait_start >= self.max_wait or self._arrived(run, t)
            ):
                self._resume_at = t + self.reaction_time
            if self._resume_at is not None and t >= self._resume_at - 1e-9:
                self._wait_start = None
            else:
                self.waited += dt
        tau = self._tau
        if self._wait_start is None:
            self._tau += dt
        s = op.state(tau)
        hand = op.hand(t) - op.waypoint_target(t) + op.waypoint_target(tau)  # noise with the clock
        return Inputs(self._held(run, hand), s.button, s.clutch_pressed, phase=s.phase)


class LogInputs:
    """The recorded inputs of a task-session log (MCAP), streamed chunk by chunk
    (:func:`~hapto_sim.logs.layout.replay_items`).

    Every step's inputs are checked before they are used: the phase index is one of the task's
    (``n_phases``), the hand target is within ±:data:`MAX_HAND`; a bad message raises
    :class:`InvalidInput` naming the file and the step. The recorded key frames read on the way
    wait in :attr:`keyframes` (one step is read ahead, so the key frame taken after a step is
    there while that step is replayed).

    Args:
        stream: The open log.
        n_phases: Phases of the task (None: not checked).
        skip: Leave out the first ``skip`` steps and the key frames before them (a replay that
            resumes from the key frame after step ``skip - 1``).
    """

    def __init__(self, stream: LogStream, n_phases: int | None = None, *, skip: int = 0) -> None:
        self.stream = stream
        self.n_phases = n_phases
        self._items = replay_items(stream)
        self.keyframes: deque[KeyFrame] = deque()
        """Recorded key frames read so far and not yet taken (:meth:`take_keyframe`)."""
        self.step = 0
        """Index of the next step's inputs."""
        self.dropped = 0
        """Recorded key frames passed without being taken (the replay went another way)."""
        self._ahead: StepInputs | None = None
        self._skip = int(skip)
        self._queued: deque[StepInputs] = deque()
        """Steps read by :meth:`block` and not consumed yet (their inputs were checked)."""
        self._pull()

    def _pull(self) -> None:
        """Read up to the next step's inputs (key frames on the way go to the queue)."""
        self._ahead = None
        for item in self._items:
            if isinstance(item, KeyFrame):
                if item.step >= self._skip:
                    self.keyframes.append(item)
                continue
            if self.step < self._skip:
                self.step += 1
                continue
            self._ahead = item
            return

    def take_keyframe(self, step: int) -> KeyFrame | None:
        """The key frame recorded between step ``step`` and the next, or None (earlier ones
        are dropped)."""
        q = self.keyframes
        while q and not q[0].final and q[0].step < step:
            q.popleft()
            self.dropped += 1
        if q and not q[0].final and q[0].step == step:
            return q.popleft()
        return None

    def take_final(self) -> KeyFrame | None:
        """The key frame recorded as the run ended, if it has been read."""
        q = self.keyframes
        while q:
            if (kf := q.popleft()).final:
                return kf
        return None

    def _check(self, item: StepInputs) -> None:
        self._check_at(item, self.step)

    def _check_at(self, item: StepInputs, k: int) -> None:
        path = self.stream.path
        if self.n_phases is not None and not 0 <= item.phase <= self.n_phases:
            raise InvalidInput(
                f"{path}: step {k}: phase {item.phase!r} is not a phase index in "
                f"[0, {self.n_phases}]"
            )
        if not np.all(np.abs(item.hand) <= MAX_HAND):
            raise InvalidInput(
                f"{path}: step {k}: hand target {item.hand.tolist()} is outside ±{MAX_HAND} m"
            )

    def __call__(self, run: TaskRun) -> Inputs | None:
        if self._queued:
            raise RuntimeError("LogInputs: a block is pending (consume it first)")
        item = self._ahead
        if item is None:
            return None
        self._check(item)
        self.step += 1
        self._pull()  # the key frames of this step are queued before it is replayed
        return Inputs(item.hand, item.button, item.clutch_pressed, phase_index=item.phase)

    def block(self, run: TaskRun, n: int) -> InputBlock | None:
        """The next (up to) ``n`` steps' recorded inputs, checked, not consumed yet (one step
        beyond them is read, so the key frames taken after them are queued)."""
        q = self._queued
        while len(q) < n + 1 and self._ahead is not None:
            item = self._ahead
            self._check_at(item, self.step + len(q))
            q.append(item)
            self._pull()
        if not q:
            return None
        items = list(q)[:n]
        return InputBlock(
            np.array([it.hand for it in items], dtype=np.float64),
            np.array([it.button for it in items], dtype=np.float64),
            np.array([it.clutch_pressed for it in items], dtype=np.float64),
            np.array([it.phase for it in items], dtype=np.int64),
        )

    def consume(self, n: int) -> None:
        q = self._queued
        for _ in range(n):
            q.popleft()
        self.step += n
