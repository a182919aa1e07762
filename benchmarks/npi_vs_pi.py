"""NPI versus fixed-gain PI on one hydraulic joint with stiction and valve dead-band (Section 4.1).

Plant: ``models/test_joint`` — the arm's shoulder (θ2, 43 kg·m² about the axis, gravity-loaded,
driven by an 80/45 mm cylinder pinned pin-to-pin through a 20 L/min valve), with stiction
(F_S = 1500 N > F_C = 750 N) and a spool overlap of 10 % of the travel (no flow below
|u| = 1 V). Both controllers run at 1 kHz on the measured joint angle; the simulation starts from
the holding pressures at the ``home`` pose (θ0 = 1.2217 rad).

Move profile (set point θ_d − θ0 [rad], durations [s]; :func:`move_profile`), then passed
through a rate limiter of 0.5 rad/s (:data:`SETPOINT_RATE`, half the joint's full-valve speed of
about 0.95 rad/s). In teleoperation the set points come from the operator's hand through inverse
kinematics, so they never jump; the limit leaves the small steps step-like (20 and 100 ms for
0.01 and 0.05 rad, against a 30 ms valve lag) and turns the large step into a fast 1.1 s move.
Without it the large steps' error is almost all the unavoidable slew at full valve opening
(99.9 % of their ∫e² accrues before |e| < 50 mrad), so the whole-profile RMS of any two reasonable
controllers come out within about 1 % of each other, decided by a few ms of deceleration timing;
the ``*_raw_steps`` keys report that case too, with the same gains.

=========  =================================================================  ========
move       set point                                                          duration
=========  =================================================================  ========
hold       0                                                                  0.5
small+     step to +0.01                                                      1.5
small−     step back to 0 (a small reversal)                                  1.5
medium     step to +0.05                                                      1.5
large+     step to +0.55                                                      2.5
large−     step back to 0 (a large reversal)                                  2.5
reversals  triangle 0 → ±0.1 rad, 2 periods of 2 s (0.2 rad/s), then hold    5.5
ramp       slow ramp at +0.01 rad/s to +0.05, then hold                       6.5
=========  =================================================================  ========

Metrics [rad]: ``*_rms`` is the RMS of e = θ_d − θ over the whole profile; ``*_ss`` (steady-state
error) is the largest, over the seven holds that end a move, of the mean |e| in the hold's last
0.5 s. Also per-move RMS, the largest overshoot of the large steps, and the fraction of the time
the valve saturated; ``npi_ablations`` gives RMS, steady-state error and overshoot of the NPI
with one feature removed at a time (:data:`ABLATIONS`).

Loaded case (``loaded`` key): the same profile with a payload of 0, 33 and 47 kg (the yoke
with the conductor, the insulator string) as a point mass at the U-tool's tip, 2.67 m from the
shoulder axis (:data:`PAYLOAD_POSITION`); per payload the tracking RMS and steady-state error of
the NPI at its fixed gains, of the NPI with the payload gain schedule's factor
(:func:`hapto_sim.control.gain_schedule.payload_scale` on the joint's inertia with and without
the payload; the arm's loop estimates the payload from the chamber pressures, here it is given)
and of the chosen PI, fixed.

PI tuning (honest baseline): every (K_p, K_i) of the grid :data:`PI_GRID` (30 points, K_p up to
1200 V/rad, where the loop starts to limit-cycle) is run on the full profile; the PI reported is
the one with the lowest RMS among those whose large-move overshoot is at most the NPI's plus
1 mrad (the ``pi_candidates`` key lists them all, so the unconstrained best is visible too). The
NPI's gains are :data:`NPI_GAINS`; the PI uses the same anti-windup (conditional integration and
back-calculation, T_t = 50 ms) and the same valve dead-band compensation (U_db = 1 V faded in
over the same error band), so that the two differ in their gain schedules only. Runtime
4–15 s (with or without the compiled hydraulics), three times that with the loaded case.

Usage::

    .venv/bin/python benchmarks/npi_vs_pi.py          # table
    .venv/bin/python benchmarks/npi_vs_pi.py --json   # one JSON line
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import mujoco
import numpy as np
from _common import add_common_args, pin_core

from hapto_sim.control.gain_schedule import payload_scale
from hapto_sim.control.npi import NPIController, NPIGains
from hapto_sim.control.pi import JointController, PIController, PIGains
from hapto_sim.hydraulics import HydraulicActuators, compile_model, installed
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.paths import MODELS_DIR

TEST_JOINT_DIR = MODELS_DIR / "test_joint"
DT = 1e-3
"""Control period = simulation step [s]."""

NPI_GAINS = NPIGains(
    kp_small=900.0,
    kp_large=550.0,
    kp_width=0.002,
    ki_small=3500.0,
    ki_large=700.0,
    ki_width=0.002,
    deadband_voltage=1.0,
    deadband_threshold=1.4e-3,
    reversal_time=0.003,
)
"""Tuned on this profile by a random search (score: RMS + overshoot/2 + 2·steady-state error,
and no limit cycle after the raw steps), then rounded; ±10 % random changes to every gain keep
the RMS within 2.2–2.4 mrad and the steady-state error below 0.21 mrad. Dead-band compensation =
overlap / spool gain = 1 V. K_pS is capped at 900 V/rad: a gain of 1000–1200 V/rad limit-cycles
at the raised pose (θ0 + 0.55 rad, shorter cylinder moment arm) once a raw step excites it.
τ_r = 3 ms empties an integrator that opposes the error within about 10 ms (a soft reset)."""

PI_GRID = tuple(
    (kp, ki)
    for kp in (200.0, 400.0, 600.0, 800.0, 1000.0, 1200.0)
    for ki in (0.0, 300.0, 1000.0, 3000.0, 6000.0)
)
"""(K_p [V/rad], K_i [V/(rad·s)]) candidates for the PI baseline."""

OVERSHOOT_TOLERANCE = 1e-3
"""The PI may overshoot the large steps by this much [rad] more than the NPI."""

ABLATIONS: dict[str, dict[str, float | None]] = {
    "no reversal bleed": {"reversal_time": None},
    "no dead-band compensation": {"deadband_voltage": 0.0},
    "fixed K_i = K_iS": {"ki_large": NPI_GAINS.ki_small},
    "fixed K_i = K_iL": {"ki_small": NPI_GAINS.ki_large},
    "fixed K_p = K_pS": {"kp_large": NPI_GAINS.kp_small},
    "fixed K_p = K_pL": {"kp_small": NPI_GAINS.kp_large},
}
"""The NPI with one feature removed at a time (``npi_ablations`` key)."""

PAYLOADS = (0.0, 33.0, 47.0)
"""Loaded case: payloads [kg] (none, the yoke with the conductor, the insulator string)."""

PAYLOAD_POSITION = (1.218, 0.0, -2.378)
"""Where the payload hangs [m], ``upper_arm_link`` frame: the U-tool's tip with the arm at the
test joint's pose (elbow −110°, wrist pitch 40°), 2.67 m from the shoulder axis."""

SETPOINT_RATE = 0.5
"""Set-point rate limit [rad/s] (module docstring): half the joint's full-valve speed."""

SETTLE_WINDOW = 0.5
"""Steady-state error window at the end of each hold [s]."""


@dataclass(frozen=True)
class Move:
    """One segment of the profile."""

    name: str
    start: float
    """[s]"""
    end: float
    """[s]"""


def rate_limit(values: np.ndarray, rate: float, dt: float = DT) -> np.ndarray:
    """``values`` passed through a rate limiter of ``rate`` [rad/s] (unchanged where slower)."""
    out = np.empty_like(values)
    step = rate * dt
    y = float(values[0])
    for k, v in enumerate(values):
        y += min(step, max(-step, float(v) - y))
        out[k] = y
    return out


def move_profile(
    dt: float = DT, rate: float | None = SETPOINT_RATE
) -> tuple[np.ndarray, tuple[Move, ...]]:
    """The set point θ_d − θ0 [rad] at every control period, and the moves (module docstring).

    Args:
        dt: Control period [s].
        rate: Set-point rate limit [rad/s]; None gives raw steps.
    """
    pieces: list[np.ndarray] = []
    moves: list[Move] = []
    t = 0.0

    def add(name: str, values: np.ndarray) -> None:
        nonlocal t
        pieces.append(values)
        moves.append(Move(name, t, t + len(values) * dt))
        t += len(values) * dt

    def n(seconds: float) -> int:
        return int(round(seconds / dt))

    add("hold", np.zeros(n(0.5)))
    add("small+", np.full(n(1.5), 0.01))
    add("small-", np.zeros(n(1.5)))
    add("medium", np.full(n(1.5), 0.05))
    add("large+", np.full(n(2.5), 0.55))
    add("large-", np.zeros(n(2.5)))
    tt = np.arange(n(4.0)) * dt  # triangle wave, amplitude 0.1 rad, period 2 s: 0.2 rad/s
    tri = (0.2 / np.pi) * np.arcsin(np.sin(np.pi * tt))
    add("reversals", np.concatenate([tri, np.zeros(n(1.5))]))
    ramp = 0.01 * np.arange(n(5.0)) * dt
    add("ramp", np.concatenate([ramp, np.full(n(1.5), 0.05)]))
    setpoint = np.concatenate(pieces)
    if rate is not None:
        setpoint = rate_limit(setpoint, rate, dt)
    return setpoint, tuple(moves)


class TestJoint:
    """The test joint, compiled once; :meth:`run` simulates one controller on a profile.

    Args:
        payload: A point mass [kg] at :data:`PAYLOAD_POSITION` (0: none).
    """

    def __init__(self, payload: float = 0.0) -> None:
        def add_payload(spec: mujoco.MjSpec) -> None:
            body = spec.body("upper_arm_link").add_body(name="payload", pos=PAYLOAD_POSITION)
            body.mass = payload
            body.inertia = [1e-4, 1e-4, 1e-4]
            body.explicitinertial = True

        edit = add_payload if payload > 0.0 else None
        self.model = compile_model(TEST_JOINT_DIR / "scene.xml", edit=edit)
        params = load_actuator_params(TEST_JOINT_DIR / "hydraulics.toml")
        self.actuators = HydraulicActuators(self.model, params)
        self.home = float(self.model.key_qpos[0, 0])

    def inertia(self) -> float:
        """Joint-space inertia about the shoulder axis at the home pose [kg·m²]."""
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, 0)
        mujoco.mj_forward(self.model, d)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, d, full)
        return float(full[0, 0])

    def run(self, controller: JointController, setpoint: np.ndarray) -> dict[str, np.ndarray]:
        """Simulate from rest at the home pose; θ_d = home + ``setpoint``.

        Returns:
            ``error`` θ_d − θ [rad], ``voltage`` [V] and ``saturated`` per control period.
        """
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        self.actuators.hold_pose(d)
        target = self.home + setpoint
        n = len(target)
        theta = np.empty(n)
        voltage = np.empty(n)
        saturated = np.zeros(n, dtype=bool)
        qpos, ctrl = d.qpos, d.ctrl
        update = controller.update
        with installed():
            for k in range(n):
                cmd = update(float(target[k]), float(qpos[0]))
                ctrl[0] = cmd.voltage
                voltage[k] = cmd.voltage
                saturated[k] = cmd.saturated
                mujoco.mj_step(m, d)
                theta[k] = qpos[0]
        return {"error": target - theta, "voltage": voltage, "saturated": saturated}


def metrics(
    error: np.ndarray, saturated: np.ndarray, moves: tuple[Move, ...]
) -> dict[str, float | dict[str, float]]:
    """RMS, steady-state error, per-move RMS, large-step overshoot [rad], saturation fraction."""
    per_move: dict[str, float] = {}
    ss = 0.0
    window = int(round(SETTLE_WINDOW / DT))
    for mv in moves:
        i0, i1 = int(round(mv.start / DT)), int(round(mv.end / DT))
        per_move[mv.name] = float(np.sqrt(np.mean(error[i0:i1] ** 2)))
        if mv.name != "hold":
            ss = max(ss, float(np.mean(np.abs(error[i1 - window : i1]))))
    overshoot = 0.0
    for name, direction in (("large+", 1.0), ("large-", -1.0)):
        mv = next(m for m in moves if m.name == name)
        i0, i1 = int(round(mv.start / DT)), int(round(mv.end / DT))
        overshoot = max(overshoot, float(np.max(-direction * error[i0:i1])))
    return {
        "rms": float(np.sqrt(np.mean(error**2))),
        "ss": ss,
        "overshoot": max(overshoot, 0.0),
        "saturated": float(np.mean(saturated)),
        "per_move": per_move,
    }


def evaluate(
    joint: TestJoint,
    make: Callable[[], JointController],
    setpoint: np.ndarray,
    moves: tuple[Move, ...],
) -> dict:
    """Run one controller on the profile and return its :func:`metrics`."""
    out = joint.run(make(), setpoint)
    return metrics(out["error"], out["saturated"], moves)


def _pi_gains(kp: float, ki: float) -> PIGains:
    """PI gains with the NPI's dead-band compensation (a fair baseline)."""
    return PIGains(
        kp=kp,
        ki=ki,
        deadband_voltage=NPI_GAINS.deadband_voltage,
        deadband_threshold=NPI_GAINS.deadband_threshold,
    )


class _Scaled:
    """An NPI controller with its gains scaled by a fixed factor (a schedule's value)."""

    def __init__(self, scale: float) -> None:
        self.scale = scale

    def __call__(self) -> NPIController:
        ctrl = NPIController(NPI_GAINS, DT)
        ctrl.set_scale(self.scale)
        return ctrl


def loaded(
    unloaded: TestJoint, pi_gains: PIGains, setpoint: np.ndarray, moves: tuple[Move, ...]
) -> dict[str, dict[str, float]]:
    """The loaded case (module docstring): per payload [kg], RMS and steady-state error [rad]
    of the fixed NPI, the scheduled NPI and the PI, and the schedule's factor."""
    out: dict[str, dict[str, float]] = {}
    j_ref = unloaded.inertia()
    for mass in PAYLOADS:
        joint = unloaded if mass == 0.0 else TestJoint(mass)
        scale = float(payload_scale(j_ref, joint.inertia()))
        npi = evaluate(joint, lambda: NPIController(NPI_GAINS, DT), setpoint, moves)
        sched = evaluate(joint, _Scaled(scale), setpoint, moves)
        pi = evaluate(joint, lambda: PIController(pi_gains, DT), setpoint, moves)
        out[f"{mass:g}"] = {
            "schedule_scale": scale,
            "npi_rms": npi["rms"],
            "npi_scheduled_rms": sched["rms"],
            "pi_rms": pi["rms"],
            "npi_ss": npi["ss"],
            "npi_scheduled_ss": sched["ss"],
            "pi_ss": pi["ss"],
        }
    return out


def benchmark() -> dict:
    """The comparison: NPI, the PI grid, the chosen PI. Keys as in the module docstring."""
    t0, c0 = time.perf_counter(), time.thread_time()
    joint = TestJoint()
    setpoint, moves = move_profile()
    npi = evaluate(joint, lambda: NPIController(NPI_GAINS, DT), setpoint, moves)
    candidates = []
    for kp, ki in PI_GRID:
        gains = _pi_gains(kp, ki)
        res = evaluate(joint, lambda g=gains: PIController(g, DT), setpoint, moves)
        candidates.append({"kp": kp, "ki": ki, **res})
    fair = [c for c in candidates if c["overshoot"] <= npi["overshoot"] + OVERSHOOT_TOLERANCE]
    pool = fair or candidates
    pi = min(pool, key=lambda c: c["rms"])
    ablations = {}
    for name, change in ABLATIONS.items():
        g = replace(NPI_GAINS, **change)
        res = evaluate(joint, lambda g=g: NPIController(g, DT), setpoint, moves)
        ablations[name] = {k: res[k] for k in ("rms", "ss", "overshoot")}
    raw, raw_moves = move_profile(rate=None)
    pi_gains = _pi_gains(pi["kp"], pi["ki"])
    npi_raw = evaluate(joint, lambda: NPIController(NPI_GAINS, DT), raw, raw_moves)
    pi_raw = evaluate(joint, lambda: PIController(pi_gains, DT), raw, raw_moves)
    return {
        "npi_rms": npi["rms"],
        "pi_rms": pi["rms"],
        "npi_ss": npi["ss"],
        "pi_ss": pi["ss"],
        "npi_overshoot": npi["overshoot"],
        "pi_overshoot": pi["overshoot"],
        "npi_saturated": npi["saturated"],
        "pi_saturated": pi["saturated"],
        "pi_kp": pi["kp"],
        "pi_ki": pi["ki"],
        "pi_fair_candidates": len(fair),
        "npi_per_move": npi["per_move"],
        "pi_per_move": pi["per_move"],
        "npi_gains": asdict(NPI_GAINS),
        "pi_candidates": [
            {k: c[k] for k in ("kp", "ki", "rms", "ss", "overshoot")} for c in candidates
        ],
        "npi_rms_raw_steps": npi_raw["rms"],
        "pi_rms_raw_steps": pi_raw["rms"],
        "npi_ss_raw_steps": npi_raw["ss"],
        "pi_ss_raw_steps": pi_raw["ss"],
        "npi_ablations": ablations,
        "pi_deadband_voltage": NPI_GAINS.deadband_voltage,
        "loaded": loaded(joint, pi_gains, setpoint, moves),
        "setpoint_rate": SETPOINT_RATE,
        "profile_seconds": len(setpoint) * DT,
        "wall_seconds": time.perf_counter() - t0,
        "cpu_seconds": time.thread_time() - c0,
    }


def _table(res: dict) -> str:
    mrad = 1e3
    lines = [
        f"NPI vs PI on models/test_joint (stiction + valve dead-band), "
        f"{res['profile_seconds']:.1f} s profile, set points limited to "
        f"{res['setpoint_rate']:g} rad/s, 1 kHz",
        f"PI: K_p = {res['pi_kp']:g} V/rad, K_i = {res['pi_ki']:g} V/(rad s)  "
        f"(best RMS of {len(res['pi_candidates'])} grid points, {res['pi_fair_candidates']} "
        "within the overshoot bound)",
        "",
        f"{'':12s}{'NPI':>10s}{'PI':>10s}   [mrad]",
        f"{'RMS':12s}{res['npi_rms'] * mrad:10.3f}{res['pi_rms'] * mrad:10.3f}",
        f"{'steady':12s}{res['npi_ss'] * mrad:10.3f}{res['pi_ss'] * mrad:10.3f}",
        f"{'overshoot':12s}{res['npi_overshoot'] * mrad:10.3f}{res['pi_overshoot'] * mrad:10.3f}",
    ]
    for name, value in res["npi_per_move"].items():
        lines.append(
            f"{'  ' + name:12s}{value * mrad:10.3f}{res['pi_per_move'][name] * mrad:10.3f}"
        )
    lines += [
        f"{'raw steps':12s}{res['npi_rms_raw_steps'] * mrad:10.3f}"
        f"{res['pi_rms_raw_steps'] * mrad:10.3f}   (RMS without the set-point rate limit)",
        f"{'saturated':12s}{res['npi_saturated']:10.1%}{res['pi_saturated']:10.1%}",
        "",
        f"NPI ablations {'RMS':>12s}{'steady':>10s}{'overshoot':>11s}   [mrad]",
    ]
    for name, a in res["npi_ablations"].items():
        rms, ss, over = a["rms"] * mrad, a["ss"] * mrad, a["overshoot"] * mrad
        lines.append(f"  {name:26s}{rms:10.3f}{ss:10.3f}{over:11.3f}")
    lines += [
        "",
        f"loaded {'scale':>9s}{'NPI':>9s}{'NPI sched':>11s}{'PI':>9s}   RMS [mrad]",
    ]
    for mass, r in res["loaded"].items():
        lines.append(
            f"  {mass + ' kg':8s}{r['schedule_scale']:7.2f}{r['npi_rms'] * mrad:9.3f}"
            f"{r['npi_scheduled_rms'] * mrad:11.3f}{r['pi_rms'] * mrad:9.3f}"
        )
    lines += [
        "",
        f"wall time {res['wall_seconds']:.1f} s",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (1 if the NPI does not beat the PI)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(parser)
    args = parser.parse_args(argv)
    pin_core(args.core)
    res = benchmark()
    print(json.dumps(res, allow_nan=False) if args.json else _table(res))
    ok = res["npi_rms"] < res["pi_rms"] and res["npi_ss"] <= res["pi_ss"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
