"""Delay sweep of the bilateral rig across a link: the stability limit of each controller with
each passivity method, and what delay costs in force tracking and position drift.

For each of the three Chapter 5 controllers (force, free, combined; their default plants and a
0.4 N step input, as ``hapto-sim rig``) and each passivity option (none, tdpa, wave):

- ``largest_stable_round_trip`` [s]: the largest round trip (2 × the one-way delay, up to 2 s)
  at which the run stays :attr:`~hapto_sim.rig.experiment.RigResult.stable`, with 5 % bursty
  loss (Gilbert–Elliott, bursts of 3 packets) each way: the largest stable point of the grid
  :data:`GRID` below the first unstable one, refined by bisection; ``first_unstable_round_trip``
  is where it failed (null: stable up to 2 s);
- at 10, 100 and 500 ms round trip (same loss): ``force_tracking_rms`` [N], the RMS after the
  first second of the master force's difference from the run without a link (how much of the
  force feedback the link spoils), ``position_drift`` [m] and ``stable``.

And for each plain controller (``none``, no loss): the round trip at which it loses stability,
measured (bisection on the simulation) and estimated from the linearised loop with (6, 6) Padé
delays (:func:`hapto_sim.teleop.delay_stability.critical_round_trip`).

Runs last :data:`DURATION` simulated seconds. ``--quick`` uses a coarse grid and no bisection.
``--plot PNG`` draws the results (``--from JSON`` re-plots a saved ``--json`` line instead of
running).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from _common import add_common_args, pin_core

from hapto_sim.control import make_controller
from hapto_sim.rig.experiment import (
    RigResult,
    default_initial_state,
    default_stiffness,
    run_rig,
)
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RigConfig
from hapto_sim.teleop.delay_stability import critical_round_trip
from hapto_sim.teleop.link import Link, LinkParams
from hapto_sim.teleop.passivity import PASSIVITY_METHODS, PassivityParams

CONTROLLER_NAMES = ("force", "free", "combined")
GRID = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
QUICK_GRID = (0.01, 0.1, 0.5, 2.0)
TRACKING_POINTS = (0.01, 0.1, 0.5)
LOSS, BURST = 0.05, 3.0
DURATION = 15.0
FH = 0.4


def _run(
    name: str, round_trip: float | None, method: str = "none", loss: float = LOSS
) -> RigResult:
    params = RigParams(env_stiffness=default_stiffness(name))
    controller = make_controller(name, None, params)
    link = (
        None
        if round_trip is None
        else Link(LinkParams(delay=round_trip / 2, loss=loss, burst=BURST if loss else 1.0))
    )
    return run_rig(
        controller,
        RigConfig(params=params),
        OperatorInput("step", FH),
        duration=DURATION,
        x0=default_initial_state(controller, "step"),
        link=link,
        passivity=PassivityParams(method),
    )


def _stable(name: str, rt: float, method: str, loss: float = LOSS) -> bool:
    return _run(name, rt, method, loss).stable


def _bisect(
    name: str, method: str, lo: float, hi: float, steps: int, loss: float
) -> tuple[float, float]:
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if _stable(name, mid, method, loss):
            lo = mid
        else:
            hi = mid
    return lo, hi


def stability_limit(name: str, method: str, grid: tuple[float, ...], steps: int) -> dict:
    last = 0.0
    for rt in grid:
        if not _stable(name, rt, method):
            lo, hi = _bisect(name, method, last, rt, steps, LOSS)
            return {"largest_stable_round_trip": lo, "first_unstable_round_trip": hi}
        last = rt
    return {"largest_stable_round_trip": last, "first_unstable_round_trip": None}


def tracking(name: str, method: str, baseline: RigResult) -> dict:
    out = {}
    for rt in TRACKING_POINTS:
        r = _run(name, rt, method)
        n = min(len(r.arrays["Fm"]), len(baseline.arrays["Fm"]))
        after = baseline.arrays["t"][:n] >= 1.0
        d = r.arrays["Fm"][:n][after] - baseline.arrays["Fm"][:n][after]
        out[f"{round(rt * 1e3)}ms"] = {
            "stable": r.stable,
            "force_tracking_rms": float(np.sqrt(np.mean(d**2))) if d.size else None,
            "position_drift": r.position_drift,
            "max_energy_generated": r.linked.report()["max_energy_generated"],
        }
    return out


def measured_limit(name: str, steps: int) -> float | None:
    """Round trip [s] at which the plain split loses stability (no loss), by bisection."""
    last = 0.0
    for rt in GRID:
        if not _stable(name, rt, "none", loss=0.0):
            return _bisect(name, "none", last, rt, steps, 0.0)[1]
        last = rt
    return None


def plot(result: dict, path: str) -> None:
    """Largest stable round trip per controller and method, and force-tracking RMS and drift
    against the round trip."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["controllers"])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    width = 0.25
    for j, method in enumerate(PASSIVITY_METHODS):
        vals = [result["controllers"][n][method]["largest_stable_round_trip"] for n in names]
        axes[0].bar(np.arange(len(names)) + (j - 1) * width, vals, width, label=method)
    axes[0].set_xticks(range(len(names)), names)
    axes[0].set_ylabel("largest stable round trip [s]")
    axes[0].set_title(f"stability, {100 * LOSS:.0f} % loss in bursts of {BURST:g}")
    axes[0].legend()
    points = [round(rt * 1e3) for rt in TRACKING_POINTS]
    for n in names:
        for method, style in zip(PASSIVITY_METHODS, ("-", "--", ":"), strict=True):
            tr = result["controllers"][n][method]["tracking"]
            rms = [
                tr[f"{p}ms"]["force_tracking_rms"] if tr[f"{p}ms"]["stable"] else np.nan
                for p in points
            ]
            drift = [tr[f"{p}ms"]["position_drift"] for p in points]
            drift = [np.nan if d is None else 1e3 * d for d in drift]
            axes[1].plot(points, rms, style, marker="o", label=f"{n} {method}")
            axes[2].plot(points, drift, style, marker="o", label=f"{n} {method}")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("force-tracking RMS vs no link [N]")
    axes[2].set_ylabel("position drift [mm]")
    for ax in axes[1:]:
        ax.set_xscale("log")
        ax.set_xlabel("round trip [ms]")
    axes[2].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    parser = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    parser.add_argument("--quick", action="store_true", help="coarse grid, no bisection")
    parser.add_argument("--controller", choices=CONTROLLER_NAMES, action="append")
    parser.add_argument("--plot", default=None, metavar="PNG", help="draw the results")
    parser.add_argument("--from", dest="source", default=None, metavar="JSON", help="re-plot")
    args = parser.parse_args()
    if args.source is not None:
        with open(args.source) as f:
            plot(json.load(f), args.plot or "delay_sweep.png")
        return 0
    core = pin_core(args.core)
    grid, steps = (QUICK_GRID, 0) if args.quick else (GRID, 4)
    names = args.controller or list(CONTROLLER_NAMES)
    c0, w0 = time.thread_time(), time.perf_counter()
    result: dict = {"loss": LOSS, "burst": BURST, "duration": DURATION, "fh": FH, "core": core}
    controllers = {}
    for name in names:
        baseline = _run(name, None)
        entry: dict = {}
        for method in PASSIVITY_METHODS:
            print(f"{name} / {method} ...", file=sys.stderr, flush=True)
            entry[method] = stability_limit(name, method, grid, steps)
            entry[method]["tracking"] = tracking(name, method, baseline)
        ks = default_stiffness(name)
        controller = make_controller(name, None, RigParams(env_stiffness=ks))
        entry["loss_of_stability_without_passivity"] = {
            "measured_round_trip": measured_limit(name, steps),
            "pade_round_trip": critical_round_trip(controller, FH, ks),
            "pade_order": 6,
            "note": "no loss; measured by bisection on the simulation, estimated from the "
            "linearised loop (continuous time, no sampling)",
        }
        controllers[name] = entry
    result["controllers"] = controllers
    result["cpu_s"] = time.thread_time() - c0
    result["wall_s"] = time.perf_counter() - w0
    if args.plot:
        plot(result, args.plot)
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(json.dumps(result, indent=2, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
