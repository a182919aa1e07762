"""Figures of rig runs in the style of Figs. 5.2/5.3: positions, position error, forces, force
error and the control signal against time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hapto_sim.rig.experiment import RigResult  # noqa: E402

TITLES = {
    "force": "Force mode, (5.1)/(5.2)",
    "free": "Displacement mode, free motion, (5.42)/(5.43)",
    "combined": "Displacement mode, free and constrained motion, (5.100)/(5.101)",
}


def plot_rig(result: RigResult, path: str | Path) -> Path:
    """Write the figure to ``path`` (format from its suffix, e.g. .png, .pdf); returns it."""
    a = result.arrays
    t = a["t"]
    k_ps = result.position_scale
    fe = result.force_error
    panels = 5 if fe is not None else 4
    fig, axes = plt.subplots(panels, 1, figsize=(8.0, 2.0 * panels + 0.8), sharex=True)
    ax = iter(axes)

    p = next(ax)
    p.plot(t, 1e3 * k_ps * a["xm"], label=r"$K_{ps}x_m$" if k_ps != 1 else r"$x_m$")
    p.plot(t, 1e3 * a["xs"], "--", label=r"$x_s$")
    eq = result.equilibrium
    p.axhline(1e3 * eq["xs"], color="0.6", lw=0.8, ls=":", label="equilibrium $x_s$")
    if result.config.contact_at is not None:
        p.axhline(1e3 * result.config.contact_at, color="r", lw=0.8, ls=":", label="contact")
    p.set_ylabel("position [mm]")
    p.legend(loc="best", fontsize=8)

    e = next(ax)
    e.plot(t, 1e3 * result.position_error, color="C3")
    e.set_ylabel(r"$K_{ps}x_m - x_s$ [mm]")

    f = next(ax)
    f.plot(t, a["Fm"], label=r"$F_m$")
    f.plot(t, a["Fh"], label=r"$F_h$")
    k_fs = getattr(result.controller.gains, "K_fs", None)
    if k_fs is not None:
        f.plot(t, k_fs * a["Fl"], "--", label=r"$K_{fs}F_l$")
    f.set_ylabel("force [N]")
    f.legend(loc="best", fontsize=8)

    if fe is not None:
        g = next(ax)
        g.plot(t, fe, color="C3")
        g.set_ylabel(r"$|F_m| - K_{fs}F_l$ [N]")

    u = next(ax)
    u.plot(t, a["u"], color="C2")
    u.set_ylabel("u [V]")
    u.set_xlabel("time [s]")
    for axis in axes:
        axis.grid(True, alpha=0.3)
    inp = result.operator_input
    fig.suptitle(
        f"{TITLES[result.controller.name]}\n{inp.kind} input, $F_h$ = {inp.fh} N"
        + (f", {inp.freq} Hz" if inp.kind == "sine" else "")
        + f", $k_s$ = {result.config.params.env_stiffness / 1e3:g} kN/m",
        fontsize=10,
    )
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
