"""The session engine: one run of a task (or a composite task), headless.

:class:`Session` owns the phase state machine (idle, running, paused, passed, failed), the
fixtures of each phase, the predicates, the score, the events and the session log; ``hapto-sim
check``, ``replay``, ``serve`` and the Python API drive it with :class:`Inputs` from an input
source (:class:`ScriptedInputs`, :class:`LogInputs`, a browser). :func:`run_task` and
:func:`replay_log` are the headless drivers; :func:`score_result` is the one scoring
implementation.
"""

from hapto_sim.session.engine import ENDED, Session, SessionState, combine_results
from hapto_sim.session.headless import ReplayResult, drive, replay_log, run_task
from hapto_sim.session.inputs import SETTLE_TIME, Command, Inputs, LogInputs, ScriptedInputs
from hapto_sim.session.result import TaskResult, dumps, finite_or_none
from hapto_sim.session.run import DEVIATION_SETTLE, SESSION_FORMAT, TaskRun
from hapto_sim.session.score import PartScore, Score, score_result

__all__ = [
    "DEVIATION_SETTLE",
    "ENDED",
    "SESSION_FORMAT",
    "SETTLE_TIME",
    "Command",
    "Inputs",
    "LogInputs",
    "PartScore",
    "ReplayResult",
    "Score",
    "ScriptedInputs",
    "Session",
    "SessionState",
    "TaskResult",
    "TaskRun",
    "combine_results",
    "drive",
    "dumps",
    "finite_or_none",
    "replay_log",
    "run_task",
    "score_result",
]
