"""``report.html`` of a sweep: the success table and PNG plots.

- Success rate per task and operator (a heat map, and the table in the page).
- Sensitivity of success and of the path deviation to each swept parameter: a tornado chart of
  the change from the parameter's lowest third of runs to its highest third (a one-at-a-time
  reading of a sampled design; with Sobol or LHS sampling every other parameter is averaged
  over).
- Fixtures against no fixtures: success rate and deviation per task.
- Success against link delay, per task.

A plot that has nothing to show (e.g. no parameters swept) is left out, and the page says so.
"""

from __future__ import annotations

import html
import math
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

Row = Mapping[str, Any]


def _rate(rows: Sequence[Row]) -> float:
    return sum(bool(r.get("completed")) for r in rows) / len(rows) if rows else float("nan")


def _mean(values: Sequence[float | None]) -> float:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(vals) / len(vals) if vals else float("nan")


def _group(rows: Sequence[Row], *keys: str) -> dict[tuple[Any, ...], list[Row]]:
    out: dict[tuple[Any, ...], list[Row]] = defaultdict(list)
    for r in rows:
        out[tuple(r.get(k) for k in keys)].append(r)
    return dict(out)


def success_table(rows: Sequence[Row]) -> tuple[list[str], list[str], dict[tuple[str, str], str]]:
    """(tasks, operators, {(task, operator): "k/n (p %)"})."""
    groups = _group(rows, "task", "operator")
    tasks = sorted({str(k[0]) for k in groups})
    ops = sorted({str(k[1]) for k in groups}, key=_operator_order)
    cells = {}
    for (task, op), rs in groups.items():
        k = sum(bool(r.get("completed")) for r in rs)
        cells[(str(task), str(op))] = f"{k}/{len(rs)} ({100.0 * k / len(rs):.0f} %)"
    return tasks, ops, cells


def _operator_order(name: str) -> tuple[int, str]:
    order = {"novice": 0, "average": 1, "expert": 2, "script": 3}
    return (order.get(name, 4), name)


def tornado(rows: Sequence[Row], metric: Callable[[Sequence[Row]], float]) -> dict[str, float]:
    """Per swept parameter: metric(highest third of runs) − metric(lowest third)."""
    params = sorted({k for r in rows for k in r if k.startswith("param.")})
    out: dict[str, float] = {}
    for p in params:
        have = [r for r in rows if r.get(p) is not None]
        values = sorted({float(r[p]) for r in have})
        if len(values) < 2:
            continue
        lo_cut = values[max(0, len(values) // 3 - 1)] if len(values) > 2 else values[0]
        hi_cut = values[len(values) - max(1, len(values) // 3)] if len(values) > 2 else values[-1]
        low = [r for r in have if float(r[p]) <= lo_cut]
        high = [r for r in have if float(r[p]) >= hi_cut]
        out[p.removeprefix("param.")] = metric(high) - metric(low)
    return out


def _plots(rows: Sequence[Row], out: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made: dict[str, str] = {}

    tasks, ops, _ = success_table(rows)
    groups = _group(rows, "task", "operator")
    fig, ax = plt.subplots(figsize=(1.6 + 1.2 * len(ops), 0.8 + 0.35 * len(tasks)))
    grid = [[100.0 * _rate(groups.get((t, o), [])) for o in ops] for t in tasks]
    im = ax.imshow(grid, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
    ax.set_xticks(range(len(ops)), ops)
    ax.set_yticks(range(len(tasks)), tasks)
    for i, row in enumerate(grid):
        for j, v in enumerate(row):
            if math.isfinite(v):
                ax.text(j, i, f"{v:.0f}", ha="center", va="center", fontsize=8)
    fig.colorbar(im, ax=ax, label="success [%]")
    ax.set_title("Success rate per task and operator")
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=110)
    plt.close(fig)
    made["success"] = "success.png"

    succ = tornado(rows, lambda rs: 100.0 * _rate(rs))
    dev = tornado(rows, lambda rs: 1e3 * _mean([r.get("max_path_deviation") for r in rs]))
    if succ:
        names = sorted(succ, key=lambda k: abs(succ[k]))
        fig, axes = plt.subplots(1, 2, figsize=(10, 1.0 + 0.4 * len(names)), sharey=True)
        axes[0].barh(names, [succ[n] for n in names], color="tab:green")
        axes[0].set_xlabel("Δ success, high third − low third [%-points]")
        axes[1].barh(names, [dev.get(n, float("nan")) for n in names], color="tab:orange")
        axes[1].set_xlabel("Δ mean max path deviation [mm]")
        for ax in axes:
            ax.axvline(0.0, color="k", lw=0.8)
        fig.suptitle("Sensitivity to each swept parameter")
        fig.tight_layout()
        fig.savefig(out / "sensitivity.png", dpi=110)
        plt.close(fig)
        made["sensitivity"] = "sensitivity.png"

    fx = _group(rows, "task", "fixtures")
    if {k[1] for k in fx} >= {True, False}:
        fig, axes = plt.subplots(1, 2, figsize=(11, 0.8 + 0.35 * len(tasks)), sharey=True)
        y = range(len(tasks))
        for off, flag, color in ((-0.2, True, "tab:blue"), (0.2, False, "tab:gray")):
            label = "with fixtures" if flag else "without"
            axes[0].barh(
                [i + off for i in y],
                [100.0 * _rate(fx.get((t, flag), [])) for t in tasks],
                height=0.4,
                color=color,
                label=label,
            )
            axes[1].barh(
                [i + off for i in y],
                [
                    1e3 * _mean([r.get("max_path_deviation") for r in fx.get((t, flag), [])])
                    for t in tasks
                ],
                height=0.4,
                color=color,
                label=label,
            )
        axes[0].set_yticks(list(y), tasks)
        axes[0].set_xlabel("success [%]")
        axes[1].set_xlabel("mean max path deviation [mm]")
        axes[0].legend(loc="lower right", fontsize=8)
        fig.suptitle("Fixtures against no fixtures")
        fig.tight_layout()
        fig.savefig(out / "fixtures.png", dpi=110)
        plt.close(fig)
        made["fixtures"] = "fixtures.png"

    delays = sorted({float(r["link_delay"]) for r in rows if r.get("link_delay") is not None})
    if len(delays) >= 2:
        fig, ax = plt.subplots(figsize=(7, 4))
        by = _group(rows, "task", "link_delay")
        for t in tasks:
            ax.plot(
                [2e3 * d for d in delays],
                [100.0 * _rate(by.get((t, d), [])) for d in delays],
                marker="o",
                label=t,
            )
        ax.set_xlabel("round-trip delay [ms]")
        ax.set_ylabel("success [%]")
        ax.set_ylim(-5, 105)
        ax.legend(fontsize=7)
        ax.set_title("Success against link delay")
        fig.tight_layout()
        fig.savefig(out / "delay.png", dpi=110)
        plt.close(fig)
        made["delay"] = "delay.png"
    return made


def write_report(rows: Sequence[Row], out_dir: str | Path, title: str) -> Path:
    """Write ``report.html`` and its PNGs into ``out_dir``; return the page's path."""
    out = Path(out_dir)
    made = _plots(rows, out) if rows else {}
    tasks, ops, cells = success_table(rows)
    e = html.escape
    head = "".join(f"<th>{e(o)}</th>" for o in ops)
    body = "".join(
        f"<tr><th>{e(t)}</th>"
        + "".join(f"<td>{e(cells.get((t, o), '–'))}</td>" for o in ops)
        + "</tr>"
        for t in tasks
    )
    failed = [r for r in rows if not r.get("completed")]
    reasons = _group(failed, "task", "failure_reason")
    fail_rows = "".join(
        f"<tr><td>{e(str(t))}</td><td>{e(str(reason))}</td><td>{len(rs)}</td>"
        f"<td><code>{e(str(rs[0]['run_id']))}</code></td></tr>"
        for (t, reason), rs in sorted(reasons.items(), key=lambda kv: -len(kv[1]))
    )
    sections = {
        "success": "Success rate per task and operator",
        "sensitivity": "Sensitivity to the swept parameters",
        "fixtures": "Fixtures against no fixtures",
        "delay": "Success against link delay",
    }
    figs = "".join(
        f"<h2>{e(h)}</h2><img src='{e(made[k])}' alt='{e(h)}'>"
        if k in made
        else f"<h2>{e(h)}</h2><p>Nothing to show: this sweep does not vary it.</p>"
        for k, h in sections.items()
    )
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{e(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left}}
img{{max-width:100%}}</style></head><body>
<h1>{e(title)}</h1>
<p>{len(rows)} runs, {len(rows) - len(failed)} completed, {len(failed)} failed.
Re-run any row bit-exactly with <code>hapto-sim sweep SWEEP.toml --rerun RUN_ID --out DIR</code>.
</p>
<h2>Success table</h2><table><tr><th>task</th>{head}</tr>{body}</table>
<h2>Failures</h2>
<table><tr><th>task</th><th>reason</th><th>runs</th><th>first run_id</th></tr>{fail_rows}</table>
{figs}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
