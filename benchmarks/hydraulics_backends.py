"""Cost per ``mj_step`` of the hydraulic callback backends (Python reference vs compiled C).

A chain of 6 joints (slide, hinge, slide, hinge, slide, hinge), each driven by a hydraulic
actuator (a rig cylinder on the slides, a rotary vane on the hinges), is stepped on the Python
callbacks, on the C kernel, and — for the baseline — with plain motors on the same chain driven by
the forces the hydraulic actuators produced (so both chains pass through the same states and hit
the same joint limits: like for like), all in one run on one core, in thread CPU time. Prints::

    {"python_us_per_step": ..., "c_us_per_step": ..., "c_checked_us_per_step": ...,
     "motor_us_per_step": ..., "callback_c_us": ..., "ratio_c": ..., "ratio_python": ..., ...}

``c_checked`` steps through :meth:`HydraulicActuators.step` (``mj_step`` plus the divergence
check), as the project's step loops do. Each figure is the best of ``--repeats`` interleaved
timings of ``--steps`` steps.

Usage: ``python benchmarks/hydraulics_backends.py [--json] [--core N] [--actuators 6]
[--integrator implicitfast]``
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import mujoco
import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import (
    ActuatorParams,
    HydraulicActuators,
    compile_model,
    installed,
    kernel,
)
from hapto_sim.hydraulics.params import rig_cylinder

#: Rotary vane: displacement [m³/rad], ±1 rad of travel.
VANE = ActuatorParams(
    area_a=2.0e-5,
    area_b=2.0e-5,
    stroke=2.0,
    line_volume_a=3.0e-4,
    line_volume_b=3.0e-4,
    bulk_modulus=689e6,
    origin=-1.0,
    rotary=True,
)


def chain_xml(n: int, integrator: str, hydraulic: bool) -> str:
    """MJCF of a serial chain of ``n`` joints alternating slide/hinge [m, kg]."""
    actearly = "false" if integrator == "RK4" else "true"
    body = ""
    for i in reversed(range(n)):
        if i % 2 == 0:
            joint = f'<joint name="j{i}" type="slide" axis="1 0 0" damping="250" range="-0.1 0.1"/>'
        else:
            joint = f'<joint name="j{i}" type="hinge" axis="0 0 1" damping="50" range="-1 1"/>'
        body = (
            f'<body pos="0.15 0 0">{joint}'
            '<geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.02" mass="5"/>'
            f"{body}</body>"
        )
    if hydraulic:
        acts = "".join(
            f'<general name="a{i}" joint="j{i}" dyntype="user" actdim="6" gaintype="fixed" '
            f'gainprm="1" biastype="none" ctrllimited="true" ctrlrange="-10 10" '
            f'actearly="{actearly}"/>'
            for i in range(n)
        )
    else:
        acts = "".join(f'<motor name="a{i}" joint="j{i}"/>' for i in range(n))
    return (
        f'<mujoco><option timestep="0.001" integrator="{integrator}" gravity="0 0 0"/>'
        f"<worldbody>{body}</worldbody><actuator>{acts}</actuator></mujoco>"
    )


def chain_params(n: int) -> dict[str, ActuatorParams]:
    """Hydraulic parameters of :func:`chain_xml`'s actuators."""
    return {f"a{i}": (rig_cylinder() if i % 2 == 0 else VANE) for i in range(n)}


def _time(step: Callable[[int], None], steps: int) -> float:
    """Thread CPU time per call of ``step(k)``, k = 0..steps-1 [µs]."""
    t0 = time.thread_time()
    for k in range(steps):
        step(k)
    return (time.thread_time() - t0) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common_args(ap)
    ap.add_argument("--actuators", type=int, default=6)
    ap.add_argument("--integrator", default="implicitfast", choices=["implicitfast", "RK4"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    core = pin_core(args.core)
    n = args.actuators

    hyd = compile_model(chain_xml(n, args.integrator, hydraulic=True))
    ha = HydraulicActuators(hyd, chain_params(n))
    mot = compile_model(chain_xml(n, args.integrator, hydraulic=False))
    t = np.arange(args.steps) * 1e-3
    controls = np.stack([2.0 * np.sin(2 * math.pi * (1 + i) * t) for i in range(n)], axis=1)

    def fresh() -> mujoco.MjData:
        d = mujoco.MjData(hyd)
        ha.reset(d)
        return d

    # Like-for-like baseline: the motor chain is driven by the forces the hydraulic actuators
    # produced, step by step, so it moves through the same states (same joint-limit contacts).
    d_rec = fresh()
    forces = np.empty((args.steps, n))
    with installed():
        for k in range(args.steps):
            d_rec.ctrl[:] = controls[k]
            mujoco.mj_step(hyd, d_rec)
            forces[k] = d_rec.actuator_force
    best: dict[str, float] = {}
    for _ in range(args.repeats):
        d_py, d_c, d_chk, d_m = fresh(), fresh(), fresh(), mujoco.MjData(mot)

        def driven(m: mujoco.MjModel, d: mujoco.MjData, rows: np.ndarray) -> Callable[[int], None]:
            ctrl = d.ctrl

            def step(k: int) -> None:
                ctrl[:] = rows[k]
                mujoco.mj_step(m, d)

            return step

        def checked(k: int, d: mujoco.MjData = d_chk) -> None:
            d.ctrl[:] = controls[k]
            ha.step(d)

        with installed(backend="python"):
            r = {"python": _time(driven(hyd, d_py, controls), args.steps)}
        if kernel.available():
            with installed(backend="c"):
                r["c"] = _time(driven(hyd, d_c, controls), args.steps)
                r["c_checked"] = _time(checked, args.steps)
        r["motor"] = _time(driven(mot, d_m, forces), args.steps)
        for key, value in r.items():
            best[key] = min(best.get(key, math.inf), value)
        bad = [int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL)]
        for d in (d_py, d_c, d_chk, d_m):
            if any(d.warning[w].number for w in bad) or not np.all(np.isfinite(d.qpos)):
                raise SystemExit("benchmark model diverged")
        drift = float(np.max(np.abs(d_m.qpos - d_c.qpos))) if kernel.available() else math.nan
    motor = best["motor"]
    c = best.get("c", math.nan)
    out = {
        "python_us_per_step": round(best["python"], 2),
        "c_us_per_step": round(c, 2),
        "c_checked_us_per_step": round(best.get("c_checked", math.nan), 2),
        "motor_us_per_step": round(motor, 2),
        "callback_c_us": round(c - motor, 2),
        "ratio_c": round(c / motor, 2),
        "ratio_python": round(best["python"] / motor, 2),
        "motor_replay_qpos_drift": drift,
        "actuators": n,
        "integrator": args.integrator,
        "kernel": kernel.available(),
        "realtime_factor_c": round(hyd.opt.timestep * 1e6 / c, 1),
        "core": core,
        "clock": "thread_time",
    }
    emit(out, args.json)


if __name__ == "__main__":
    main()
