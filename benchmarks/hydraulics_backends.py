"""Cost per ``mj_step`` of the hydraulic callback backends (Python reference vs compiled C).

A chain of 6 joints (slide, hinge, slide, hinge, slide, hinge), each driven by a hydraulic
actuator (a rig cylinder on the slides, a rotary vane on the hinges), is stepped on the Python
callbacks, on the C kernel, and — for the baseline — with plain motors on the same chain, all in
one run on one core. Prints one JSON line::

    {"python_us_per_step": ..., "c_us_per_step": ..., "c_checked_us_per_step": ...,
     "motor_us_per_step": ..., "ratio_c": ..., "ratio_python": ..., ...}

``c_checked`` steps through :meth:`HydraulicActuators.step` (``mj_step`` plus the divergence
check), as the project's step loops do. Each figure is the best of ``--repeats`` interleaved
timings of ``--steps`` steps.

Usage: ``python benchmarks/hydraulics_backends.py [--actuators 6] [--integrator implicitfast]``
"""

from __future__ import annotations

import argparse
import json
import math
import time

import mujoco
import numpy as np
from _common import pin_to_one_core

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
            f'<general name="a{i}" joint="j{i}" dyntype="user" actdim="4" gaintype="fixed" '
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


def _time(
    model: mujoco.MjModel, data: mujoco.MjData, steps: int, controls: np.ndarray, stepper=None
) -> float:
    ctrl = data.ctrl
    rows = len(controls)
    step = stepper or (lambda: mujoco.mj_step(model, data))
    t0 = time.perf_counter()
    for k in range(steps):
        ctrl[:] = controls[k % rows]
        step()
    return (time.perf_counter() - t0) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actuators", type=int, default=6)
    ap.add_argument("--integrator", default="implicitfast", choices=["implicitfast", "RK4"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    core = pin_to_one_core()
    n = args.actuators

    hyd = compile_model(chain_xml(n, args.integrator, hydraulic=True))
    ha = HydraulicActuators(hyd, chain_params(n))
    mot = compile_model(chain_xml(n, args.integrator, hydraulic=False))
    t = np.arange(1000) * 1e-3
    controls = np.stack([2.0 * np.sin(2 * math.pi * (1 + i) * t) for i in range(n)], axis=1)

    def fresh() -> mujoco.MjData:
        d = mujoco.MjData(hyd)
        ha.reset(d)
        return d

    best: dict[str, float] = {}
    d_py, d_c, d_chk, d_m = fresh(), fresh(), fresh(), mujoco.MjData(mot)
    for _ in range(args.repeats):
        with installed(backend="python"):
            r = {"python": _time(hyd, d_py, args.steps, controls)}
        if kernel.available():
            with installed(backend="c"):
                r["c"] = _time(hyd, d_c, args.steps, controls)
                r["c_checked"] = _time(hyd, d_chk, args.steps, controls, lambda: ha.step(d_chk))
        r["motor"] = _time(mot, d_m, args.steps, controls)
        for key, value in r.items():
            best[key] = min(best.get(key, math.inf), value)

    bad = [int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL)]
    for d in (d_py, d_c, d_chk, d_m):
        if any(d.warning[w].number for w in bad) or not np.all(np.isfinite(d.act)):
            raise SystemExit("benchmark model diverged")
    motor = best["motor"]
    c = best.get("c", math.nan)
    out = {
        "python_us_per_step": round(best["python"], 2),
        "c_us_per_step": round(c, 2),
        "c_checked_us_per_step": round(best.get("c_checked", math.nan), 2),
        "motor_us_per_step": round(motor, 2),
        "ratio_c": round(c / motor, 2),
        "ratio_python": round(best["python"] / motor, 2),
        "actuators": n,
        "integrator": args.integrator,
        "kernel": kernel.available(),
        "realtime_factor_c": round(hyd.opt.timestep * 1e6 / c, 1),
        "core": core,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
