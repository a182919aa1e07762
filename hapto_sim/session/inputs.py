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
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from hapto_sim.exceptions import InvalidInput
from hapto_sim.tasks.operator import ScriptedOperator

if TYPE_CHECKING:
    from hapto_sim.session.run import TaskRun
    from hapto_sim.session_log import LogStream

FloatArray = NDArray[np.float64]

#: Seconds the scripted operator is given after its last waypoint to finish the last phase.
SETTLE_TIME = 1.0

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


class InputSource(Protocol):
    """Yields the inputs of a run, one per control period, until it has no more."""

    def __call__(self, run: TaskRun) -> Inputs | None: ...


class ScriptedInputs:
    """The ``[operator]`` script of a run's task (:class:`ScriptedOperator`); after its last
    waypoint plus :data:`SETTLE_TIME` it sends ``finish`` and then nothing.

    Raises:
        InvalidInput: the task has no ``[operator]``.
    """

    def __init__(self, run: TaskRun) -> None:
        task = run.task
        if task.operator is None:
            raise InvalidInput(f"{task.path}: [operator] is needed to run the task headless")
        mapping = run.loop.clutched_mapping.mapping
        self.operator = ScriptedOperator(task.operator, mapping, run.resolve_site, run.seed)
        self.end_time = self.operator.end_time + SETTLE_TIME
        self._dt = run.loop.config.control_period
        self._k = 0

    def __call__(self, run: TaskRun) -> Inputs | None:
        t = self._k * self._dt
        if t >= self.end_time - 1e-9:
            return None
        self._k += 1
        s = self.operator.state(t)
        return Inputs(s.hand, s.button, s.clutch_pressed, phase=s.phase)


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
        return Inputs(hand, s.button, s.clutch_pressed, phase=s.phase)


class LogInputs:
    """The recorded inputs of a session log, streamed chunk by chunk (logs of session format 1,
    whose ``clutch`` channel meant *engaged*, are read as ``clutch_pressed = not clutch``).

    Every row is checked before it is used: the button and clutch are 0 or 1, the phase index is
    one of the task's (``n_phases``), the hand target is within ±:data:`MAX_HAND`, the state has
    ``state_width`` values; a bad row raises :class:`InvalidInput` naming the file and row.
    """

    def __init__(
        self, stream: LogStream, n_phases: int | None = None, state_width: int | None = None
    ) -> None:
        self.stream = stream
        self.n_phases = n_phases
        names = stream.channel_specs
        if "clutch_pressed" in names:
            self._clutch, self._invert = "clutch_pressed", False
        elif "clutch" in names:
            self._clutch, self._invert = "clutch", True
        else:
            raise InvalidInput(f"{stream.path}: no clutch channel")
        widths = {"hand": 3, "button": 1, "phase": 1, self._clutch: 1, "state": state_width}
        for ch, width in widths.items():
            if ch not in names:
                raise InvalidInput(f"{stream.path}: not a task session log (no {ch!r} channel)")
            if width is not None and names[ch].width != width:
                raise InvalidInput(
                    f"{stream.path}: channel {ch!r} has width {names[ch].width}, the task's "
                    f"model needs {width}"
                )
        self._rows = self._iter()
        self.state: FloatArray | None = None
        """The recorded ``state`` row of the last inputs given."""

    def _check(self, row0: int, ch: dict[str, np.ndarray]) -> None:
        path = self.stream.path
        for name in ("button", self._clutch):
            v = ch[name][:, 0]
            bad = ~((v == 0.0) | (v == 1.0))
            if bad.any():
                k = int(np.argmax(bad))
                raise InvalidInput(f"{path}: row {row0 + k}: {name} must be 0 or 1, got {v[k]!r}")
        phase = ch["phase"][:, 0]
        top = self.n_phases if self.n_phases is not None else np.inf
        bad = ~((phase == np.round(phase)) & (phase >= 0) & (phase <= top))
        if bad.any():
            k = int(np.argmax(bad))
            raise InvalidInput(
                f"{path}: row {row0 + k}: phase {phase[k]!r} is not a phase index in "
                f"[0, {self.n_phases}]"
            )
        bad = ~np.all(np.abs(ch["hand"]) <= MAX_HAND, axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise InvalidInput(
                f"{path}: row {row0 + k}: hand target {ch['hand'][k].tolist()} is outside "
                f"±{MAX_HAND} m"
            )

    def _iter(self) -> Iterator[tuple[Inputs, FloatArray]]:
        row0 = 0
        for _, ch in self.stream.chunks():
            self._check(row0, ch)
            hand, button, phase, state = ch["hand"], ch["button"], ch["phase"], ch["state"]
            row0 += hand.shape[0]
            clutch = ch[self._clutch][:, 0] > 0.5
            if self._invert:
                clutch = ~clutch
            for k in range(hand.shape[0]):
                yield (
                    Inputs(
                        hand[k].copy(),
                        bool(button[k, 0] > 0.5),
                        bool(clutch[k]),
                        phase_index=int(phase[k, 0]),
                    ),
                    state[k],
                )

    def __call__(self, run: TaskRun) -> Inputs | None:
        nxt = next(self._rows, None)
        if nxt is None:
            self.state = None
            return None
        inputs, self.state = nxt
        return inputs
