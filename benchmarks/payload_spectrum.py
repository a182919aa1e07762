"""Oscillation with loads: the tool's vertical error spectrum at the scheduled and fixed gains.

    python benchmarks/payload_spectrum.py [--json] [--gains scheduled,halved,first] [TASK ...]

Each task (default: the four ball-and-socket tasks, which carry the 47 kg string or the 33 kg
yoke) runs headless with its scripted operator; the tool tip's vertical error (tip − desired,
every control period) of the whole run goes through :func:`hapto_sim.teleop.oscillation.
error_spectrum` (Welch, 2 s Hann segments). Gains:

- ``scheduled``: the first gains with the payload / moment-arm schedule (the default loop);
- ``halved``: last round's fixed gains (pitch joints × 0.5, wrist yaw × 0.4);
- ``first``: the first gains, fixed (they oscillated at 3.3 Hz with the string, 4 Hz with the
  yoke).

Per task and gains: ``completed``, ``peak_mm`` / ``peak_hz`` (the largest amplitude at 2–6 Hz),
``is_peak`` (a local maximum of the spectrum, not the band's edge on a falling slope),
``max_abs_error_mm``, and for ``scheduled`` the schedule's ``max_payload_kg`` and ``min_scale``.
Acceptance (#13): ``peak_mm`` ≤ 1 at the scheduled gains.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import add_common_args, emit, pin_core

from hapto_sim.hydraulics import installed
from hapto_sim.kinematics.arm_model import ARM_ACTUATORS
from hapto_sim.session import ScriptedInputs, TaskRun
from hapto_sim.tasks import load_tasks
from hapto_sim.teleop.oscillation import band_peak, error_spectrum

TASKS = Path(__file__).resolve().parents[1] / "tasks"
LOADED = ("d_disconnect_upper", "d_reconnect_upper", "d_disconnect_lower", "d_reconnect_lower")
#: Fixed gain factors on the first gains, per actuator (others 1).
FIXED = {
    "halved": {"shoulder": 0.5, "elbow": 0.5, "wrist_pitch": 0.5, "wrist_yaw": 0.4},
    "first": {},
}


def run(task, gains: str) -> dict[str, object]:  # type: ignore[no-untyped-def]
    """One run of ``task`` at ``gains``; its spectrum figures."""
    run = TaskRun(task)
    loop = run.loop
    if gains != "scheduled":
        loop.schedule = None
        for name, ctrl in zip(ARM_ACTUATORS, loop.controllers, strict=True):
            ctrl.set_scale(FIXED[gains].get(name, 1.0))
    errors = []
    try:
        source = ScriptedInputs(run)
        with installed():
            while (inputs := source(run)) is not None and run.failure is None:
                run.advance_to(inputs.phase)
                run.step(inputs.hand, inputs.button, inputs.clutch_pressed)
                errors.append(run.last.tip_error[2])  # type: ignore[union-attr]
        result = run.result(final=True)
    finally:
        run.close()
    z = np.array(errors)
    peak = band_peak(*error_spectrum(z, loop.config.control_period))
    out: dict[str, object] = {
        "completed": result.completed,
        "peak_mm": 1e3 * peak.amplitude,
        "peak_hz": peak.frequency,
        "is_peak": peak.is_peak,
        "max_abs_error_mm": 1e3 * float(np.max(np.abs(z))),
    }
    if result.gain_schedule is not None:
        out.update(result.gain_schedule)
    return out


def main() -> int:
    parser = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n")[0]))
    parser.add_argument("tasks", nargs="*", help=f"task names (default: {', '.join(LOADED)})")
    parser.add_argument("--gains", default="scheduled,halved,first",
                        help="comma-separated: scheduled, halved, first")  # fmt: skip
    args = parser.parse_args()
    pin_core(args.core)
    configs = [g.strip() for g in args.gains.split(",") if g.strip()]
    bad = [g for g in configs if g != "scheduled" and g not in FIXED]
    if bad:
        print(f"unknown --gains {bad}; expected scheduled, halved, first", file=sys.stderr)
        return 2
    names = args.tasks or list(LOADED)
    tasks = {t.name: t for t in load_tasks(TASKS) if not t.is_composite}
    unknown = [n for n in names if n not in tasks]
    if unknown:
        print(f"unknown task(s) {unknown}", file=sys.stderr)
        return 2
    out: dict[str, dict[str, object]] = {g: {} for g in configs}
    for name in names:
        for g in configs:
            out[g][name] = r = run(tasks[name], g)
            if not args.json:
                print(
                    f"{name:22s} {g:9s} peak {r['peak_mm']:6.2f} mm at {r['peak_hz']:.1f} Hz"
                    f" ({'peak' if r['is_peak'] else 'edge'})  max |e_z| "
                    f"{r['max_abs_error_mm']:6.1f} mm  completed {r['completed']}",
                    file=sys.stderr,
                )
    emit({"gains": out}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
