"""How much the thesis' own link changes the Chapter 5 rig results (issue #12's < 1 % target).

    python benchmarks/thesis_link_rig.py [--json] [--duration 10]

For each controller (force (5.1)/(5.2), free (5.42)/(5.43), combined (5.100)/(5.101); their
default plants, as ``hapto-sim rig``) and each input (a 0.4 N step, and the 0.13 Hz sine), the
run without a link against the run over the thesis' link (Section 3.1: 0.5 ms ± 0.03 ms one
way, 5 % loss in bursts of 2, ``THESIS_LINK``), and for the force mode also over a bare 0.5 ms
delay (no jitter, no loss) and over 5 % loss with no delay. Per signal (x_s, P_L, x_m, F_m,
F_l):

- ``max``: the largest |difference| over the run, relative to the largest |signal|;
- ``rms``: the RMS difference relative to the RMS signal;
- ``steady``: the largest |difference| from ``--settle`` seconds on (the equilibrium the thesis
  reports), relative to the largest |signal|;
- ``final``: the difference of the final values relative to the largest |signal|.

Also, for the force mode's F_m without a link, the error of predicting it one period ahead from
its past (hold, linear and quadratic extrapolation, relative to its largest value): what a master
that extrapolates the late slave terms of (5.2) could at best recover; and the force mode over
the link with such a master in the loop (``extrapolated``: the slave's feedback force F_s
extrapolated to the master's sample time from the last two or three packets' time stamps,
linear and quadratic; a what-if of this script, not an option of the simulator).
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.control import make_controller
from hapto_sim.rig.experiment import default_initial_state, default_stiffness, run_rig
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RigConfig
from hapto_sim.teleop import bilateral_link
from hapto_sim.teleop.link import THESIS_LINK, Link, LinkParams

SIGNALS = ("xs", "PL", "xm", "Fm", "Fl")


class _Extrapolating(bilateral_link.LinkedBilateral):
    """The master extrapolates the received F_s to its own sample time (order 1 or 2)."""

    order = 1

    def received(self, back, fresh, t):  # type: ignore[no-untyped-def]
        hist = self.__dict__.setdefault("_hist", [])
        if back is not None and fresh:
            hist.append((back.t, back.feedback))
            del hist[:-3]
        if back is None or len(hist) <= self.order:
            return back
        (t0, f0), (t1, f1), (t2, f2) = hist[-3:] if len(hist) == 3 else [(0.0, 0.0), *hist]
        if self.order == 1:
            f = f2 + (t - t2) * (f2 - f1) / (t2 - t1)
        else:  # the parabola through the last three (Lagrange)
            f = (
                f0 * (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
                + f1 * (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
                + f2 * (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
            )
        return back._replace(feedback=f)


def _extrapolated(kind: str, duration: float, link: LinkParams, order: int) -> dict:
    cls = type(f"Extrapolating{order}", (_Extrapolating,), {"order": order})
    plain = bilateral_link.LinkedBilateral
    bilateral_link.LinkedBilateral = cls  # run_rig builds its halves from the module
    try:
        return _arrays("force", kind, duration, link)
    finally:
        bilateral_link.LinkedBilateral = plain


def _arrays(name: str, kind: str, duration: float, link: LinkParams | None) -> dict:
    params = RigParams(env_stiffness=default_stiffness(name))
    controller = make_controller(name, None, params)
    r = run_rig(
        controller,
        RigConfig(params=params),
        OperatorInput(kind, 0.4, 0.13),
        duration=duration,
        x0=default_initial_state(controller, kind),
        link=None if link is None else Link(link),
    )
    return r.arrays


def _compare(a: dict, b: dict, settle: float) -> dict:
    out = {}
    late = a["t"] >= settle
    for k in SIGNALS:
        x, y = a[k], b[k]
        scale = float(np.max(np.abs(x))) or 1.0
        rms = float(np.sqrt(np.mean(x**2))) or 1.0
        d = np.abs(y - x)
        out[k] = {
            "max": float(d.max()) / scale,
            "rms": float(np.sqrt(np.mean(d**2))) / rms,
            "steady": float(d[late].max()) / scale,
            "final": float(d[-1]) / scale,
        }
    worst = int(np.argmax(np.abs(b["Fm"] - a["Fm"])))
    big = np.nonzero(np.abs(b["Fm"] - a["Fm"]) > 0.01 * np.max(np.abs(a["Fm"])))[0]
    out["Fm_worst_at"] = float(a["t"][worst])
    out["Fm_over_1pct_until"] = float(a["t"][big[-1]]) if big.size else None
    return out


def _prediction(fm: np.ndarray) -> dict:
    scale = float(np.max(np.abs(fm)))
    f, f1, f2, f3 = fm[3:], fm[2:-1], fm[1:-2], fm[:-3]
    return {
        "hold": float(np.max(np.abs(f - f1))) / scale,
        "linear": float(np.max(np.abs(f - (2 * f1 - f2)))) / scale,
        "quadratic": float(np.max(np.abs(f - (3 * f1 - 3 * f2 + f3)))) / scale,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--settle", type=float, default=5.0, help="steady state from [s]")
    args = parser.parse_args()
    pin_core(args.core)
    out: dict[str, object] = {"link": THESIS_LINK.as_dict()}
    for name in ("force", "free", "combined"):
        for kind in ("step", "sine"):
            base = _arrays(name, kind, args.duration, None)
            entry = {
                "thesis_link": _compare(
                    base, _arrays(name, kind, args.duration, THESIS_LINK), args.settle
                )
            }
            if name == "force":
                delay = LinkParams(delay=THESIS_LINK.delay)
                loss = LinkParams(loss=THESIS_LINK.loss, burst=THESIS_LINK.burst)
                entry["delay_only"] = _compare(
                    base, _arrays(name, kind, args.duration, delay), args.settle
                )
                entry["loss_only"] = _compare(
                    base, _arrays(name, kind, args.duration, loss), args.settle
                )
                entry["Fm_one_step_prediction_error"] = _prediction(base["Fm"])
                for order, label in ((1, "linear"), (2, "quadratic")):
                    for lk, lp in (("thesis_link", THESIS_LINK), ("delay_only", delay)):
                        arr = _extrapolated(kind, args.duration, lp, order)
                        entry[f"extrapolated_{label}_{lk}"] = _compare(base, arr, args.settle)
            out[f"{name}_{kind}"] = entry
    emit(out, args.json)


if __name__ == "__main__":
    main()
