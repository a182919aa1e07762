"""Figures of a task session in the style of the thesis' Figs. 4.5 and 4.6, with the phases
(approach, task, return) marked: desired tool position, its error and the haptic forces;
desired joint angles, joint errors and valve signals."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hapto_sim.kinematics.arm_model import ARM_JOINTS  # noqa: E402
from hapto_sim.logs.reader import SessionLog  # noqa: E402

_PHASE_COLOURS = ("#dbe9f6", "#fde9d0", "#e3f1dc", "#efe1f3", "#f6f1d5")
_AXES = ("x", "y", "z")


def _shade_phases(ax: plt.Axes, t: np.ndarray, phase: np.ndarray, names: list[str]) -> None:
    if t.size == 0:
        return
    idx = phase.astype(int)
    starts = [0] + [k for k in range(1, len(idx)) if idx[k] != idx[k - 1]]
    for j, k0 in enumerate(starts):
        k1 = starts[j + 1] if j + 1 < len(starts) else len(idx) - 1
        p = idx[k0]
        ax.axvspan(t[k0], t[k1], color=_PHASE_COLOURS[p % len(_PHASE_COLOURS)], lw=0, zorder=0)


def _label_phases(ax: plt.Axes, t: np.ndarray, phase: np.ndarray, names: list[str]) -> None:
    idx = phase.astype(int)
    for p in sorted(set(idx.tolist())):
        sel = t[idx == p]
        name = names[p] if p < len(names) else "done"
        ax.text(
            0.5 * (sel[0] + sel[-1]), 1.02, f"({'i' * (p + 1) if p < 3 else p + 1}) {name}",
            transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8,
        )  # fmt: skip


def plot_session(log: SessionLog, path: str | Path) -> Path:
    """Write the Fig. 4.5/4.6-style figure of ``log`` (read with
    :func:`~hapto_sim.logs.read_log`: its ``/slave`` and ``/master`` topics, the phases from
    ``/inputs``) to ``path``; returns it."""
    slave, master = log["slave"], log["master"]
    t = slave.t
    names = [str(n) for n in log.meta.get("phases", [])]
    inputs = log["inputs"]
    # The phase of each observation: the inputs of the step it was taken at.
    at = np.clip(np.searchsorted(inputs.t, t, side="right") - 1, 0, max(len(inputs) - 1, 0))
    phase = inputs["phase"][at, 0] if len(inputs) else np.zeros_like(t)
    desired, tip = slave["desired_tip"], slave["tip"]
    fig, axes = plt.subplots(6, 1, figsize=(9.0, 14.0), sharex=True)
    panels = [
        ("desired tool position − start [mm]", 1e3 * (desired - desired[:1]), _AXES),
        ("tool position error [mm]", 1e3 * (tip - desired), _AXES),
        ("haptic force [N]", master["force"], tuple(f"F{a}" for a in _AXES)),
        ("desired joint angles [rad]", slave["q_desired"], tuple(f"θ{i + 1}" for i in range(6))),
        ("joint errors [mrad]", 1e3 * (slave["q_desired"] - slave["q"]), ARM_JOINTS),
        ("valve signals [V]", slave["valve"], tuple(f"u{i + 1}" for i in range(6))),
    ]
    for ax, (label, values, legend) in zip(axes, panels, strict=True):
        _shade_phases(ax, t, phase, names)
        for k in range(values.shape[1]):
            ax.plot(t, values[:, k], lw=1.0, label=legend[k].replace("_joint", ""))
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=min(6, values.shape[1]))
    axes[-1].axhline(10.0, color="r", lw=0.6, ls=":")
    axes[-1].axhline(-10.0, color="r", lw=0.6, ls=":")
    _label_phases(axes[0], t, phase, names)
    axes[-1].set_xlabel("time [s]")
    title = f"{log.meta.get('task', '?')} — seed {log.meta.get('seed', '?')}"
    if log.meta.get("fixtures") is False:
        title += ", without fixtures"
    fig.suptitle(
        f"{title}\nFig. 4.5 style (top three) and Fig. 4.6 style (bottom three)", fontsize=10
    )
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
