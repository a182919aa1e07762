"""A session as markdown: the status line and the end report (what the page shows).

Both read only the session's state, its score (:func:`~hapto_sim.session.score.score_result`)
and its result, so the page, the report, ``check --json`` and ``replay --json`` agree.
"""

from __future__ import annotations

from hapto_sim.session.engine import Session, SessionState
from hapto_sim.session.result import TaskResult

#: What the page shows for a run that has not started.
NO_SCORE_TEXT = "**Score –** (the score appears when the session starts)"


def status_markdown(session: Session) -> str:
    """Status, step, phase and timer."""
    head = f"**Status:** {session.state}"
    if session.reason and session.state is not SessionState.RUNNING:
        head += f" ({session.reason})"
    lines = [head]
    if session.task.is_composite:
        n = len(session.specs)
        lines.append(f"**Step {session.step_index + 1}/{n}:** {session.step_task.title}")
    phases = session.step_task.phases
    if phases:
        n = len(phases)
        i = min(session.run.phase_index + 1, n)
        lines.append(f"**Phase {i}/{n}:** {session.run.phase or 'done'}")
    lines.append(f"**Time:** {session.elapsed:.1f} s / {session.timeout:.0f} s")
    return "  \n".join(lines)


def score_markdown(session: Session) -> str:
    """The score table ("–" before the start)."""
    score = session.score()
    return NO_SCORE_TEXT if score is None else score.markdown()


def _mm(v: float | None) -> str:
    return "–" if v is None else f"{1e3 * v:.1f} mm"


def measures_markdown(r: TaskResult) -> str:
    """The measures and the predicates of a result as markdown tables."""
    lines = [
        "| measure | value |",
        "|---|---|",
        f"| max tool-tip deviation from the path | {_mm(r.max_path_deviation)} |",
        f"| max stylus deviation (master) | {_mm(r.max_master_deviation)} |",
        f"| mean / max haptic force | {r.mean_haptic_force:.2f} / {r.max_haptic_force:.2f} N |",
        f"| collision steps | {r.collisions} |",
        f"| min clearance | {_mm(r.min_clearance)} |",
        f"| valve saturation | {100 * r.valve_saturation_fraction:.1f} % of steps |",
    ]
    for name, t in r.phase_times.items():
        lines.append(f"| phase {name} | {t:.1f} s |")
    if r.link is not None:
        for key, label in (
            ("master_to_slave", "master → slave"),
            ("slave_to_master", "slave → master"),
        ):
            d = r.link[key]
            assert isinstance(d, dict)
            lines.append(
                f"| link {label} | {d['sent']} sent, {d['lost']} lost, {d['out_of_order']} out "
                f"of order; delay mean {1e3 * d['delay_mean']:.2f} ms, p95 "
                f"{1e3 * d['delay_p95']:.2f} ms, max {1e3 * d['delay_max']:.2f} ms |"
            )
    if r.predicates:
        lines += ["", "| predicate | role | holds | detail |", "|---|---|---|---|"]
        for p in r.predicates:
            lines.append(f"| {p['name']} | {p['role']} | {p['holds']} | {p['detail']} |")
    return "\n".join(lines)


def report_markdown(session: Session) -> str:
    """The report of an ended session."""
    r = session.result
    lines = [
        f"### Report: {session.title}",
        f"**Result:** {session.state} — {session.reason}",
        f"**Session time:** {session.elapsed:.1f} s",
        "",
        score_markdown(session),
    ]
    if r is not None:
        lines += ["", measures_markdown(r)]
    logs = session.log_paths
    if logs:
        lines += ["", "Log: " + ", ".join(f"`{p}`" for p in logs)]
    return "\n".join(lines)
