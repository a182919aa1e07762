"""``hapto-sim rig``: the thesis' 1-DOF bilateral rig under one of its three controllers."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

# Only light modules at the top: every subcommand's parser is built for any `hapto-sim` call
# (``--help`` included); the simulation's imports happen in run().
from hapto_sim.cli.options import (
    PLOT_SUFFIXES,
    PROGRESS_AFTER,
    add_duration,
    checked_duration,
    number,
    progress_printer,
)
from hapto_sim.control.bilateral_gains import GAINS_BY_MODE
from hapto_sim.exceptions import InvalidInput, InvalidParameter, UnstableGains
from hapto_sim.rig.inputs import INPUT_KINDS
from hapto_sim.validation import check_number, output_file, write_error

if TYPE_CHECKING:
    from hapto_sim.rig.experiment import RigResult
    from hapto_sim.teleop.link import LinkParams
    from hapto_sim.teleop.passivity import PassivityParams

#: ``--passivity`` choices (hapto_sim.teleop.passivity.PASSIVITY_METHODS, which imports the
#: arm; tests/test_bilateral_link.py checks they agree) and the default wave impedance.
PASSIVITY_CHOICES: tuple[str, ...] = ("none", "tdpa", "wave")
DEFAULT_WAVE_IMPEDANCE = 5.0
DEFAULT_TDPA_DAMPING = 4.0
DEFAULT_WAVE_DRIFT_STIFFNESS = 20.0

DESCRIPTION = """\
Simulate the thesis' 1-DOF bilateral test rig (Fig. 3.5): a servovalve-controlled cylinder
pushing a spring, a haptic master and the operator's arm, under one of the three Lyapunov
controllers of Chapter 5, at a 1 kHz control rate in MuJoCo with the hydraulic actuator model.

Before running, the stability conditions of the controller are evaluated with the gains and
plant given, and the closed loop is linearised at its equilibrium on both sides of x_sp = 0.
A failing condition is a warning; an equilibrium that is not asymptotically stable is refused
(exit 2) unless --allow-unstable is given. The verdict's tolerance is stated and relative: a real
part within ±1e-9·max|λ| of zero is zero, so the equilibrium is "marginal", not stable.

Every step is watched for divergence (MuJoCo's instability warnings; the piston inside its
stroke, its speed and the chamber pressures in bounds): a run that diverges fails with one
line naming the actuator or joint and the time (exit 1), with or without --allow-unstable.

exit codes: 0 ran, 1 the simulation diverged, 2 bad input or refused gains.
"""

EPILOG = """\
defaults per controller:
  force     k_s = 125e3 N/m in contact, gains k_p, K_ps, alpha, K_fs;
            x0 from (5.40) for the step input (Fig. 5.1), else 0 (Figs. 5.2, 5.3)
  free      k_s = 0 (free motion), x0 = 0, gains K_p1..K_p4
  combined  k_s = 125e3 N/m in contact, x0 = 0, gains K_p1..K_p4

examples:
  hapto-sim rig --controller force --input sine --plot force_sine.png
  hapto-sim rig --controller combined --ks 0 --json
  hapto-sim rig --controller combined --contact-at 0.02 --ks 180e3 --ps 6.9e6 --plot c.png
  hapto-sim rig --controller free --gain K_p3=80 --allow-unstable
  hapto-sim rig --controller combined --delay 0.25 --loss 0.05 --burst 3 --passivity tdpa --json

master and slave over a link (docs/teleoperation-link.md): any of --delay, --jitter, --loss or
--passivity runs the controller's master and slave halves on either side of a seeded link model
(one-way delay, jitter, Gilbert-Elliott bursty loss, reordering, sample-and-hold); the JSON then
has the link statistics, the channel's energy balance and whether the run stayed stable.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "rig",
        help="run the 1-DOF bilateral rig under a Chapter 5 controller",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--controller", required=True, choices=list(GAINS_BY_MODE), help="control law")
    p.add_argument(
        "--input", default="step", choices=INPUT_KINDS,
        help="operator force F_h(t): step holds fh; ramp rises to fh over 2 s; "
        "sine is fh(1-cos 2 pi f t)/2 (default: step)",
    )  # fmt: skip
    p.add_argument("--fh", type=number(-MAX_FH, MAX_FH, "N"), default=0.4,
                   help=f"operator force amplitude [N] (0.4; |fh| <= {MAX_FH:g})")  # fmt: skip
    p.add_argument("--freq", type=number(0.0, MAX_FREQ, "Hz", lo_open=True), default=0.13,
                   help=f"sine frequency [Hz] (0.13; at most {MAX_FREQ:g})")  # fmt: skip
    p.add_argument("--ks", type=number(0.0, MAX_KS, "N/m"), default=None,
                   help=f"environment stiffness k_s [N/m] (0..{MAX_KS:g})")  # fmt: skip
    p.add_argument(
        "--contact-at", type=number(-STROKE_HALF, STROKE_HALF, "m", lo_open=True, hi_open=True),
        default=None, metavar="M",
        help="free motion until x_s = M [m] (inside the ±0.1 m stroke), then the spring; "
        "default: in contact throughout",
    )  # fmt: skip
    p.add_argument("--ps", type=number(MIN_PS, MAX_PS, "Pa"), default=17.2e6,
                   help=f"supply pressure P_s [Pa] (17.2e6; {MIN_PS:g}..{MAX_PS:g})")  # fmt: skip
    p.add_argument(
        "--gain", action="append", default=[], metavar="NAME=VALUE",
        help="override a gain, e.g. --gain k_p=27.6e-11 (repeatable)",
    )  # fmt: skip
    p.add_argument(
        "--x0", default=None, metavar="xs,xs_dot,PL,xsp,xm,xm_dot",
        help="initial plant state (3.12) in SI units, each within its range (see below)",
    )  # fmt: skip
    add_duration(p, 10.0, "simulated time")
    p.add_argument("--friction", action="store_true", help="Tustin friction F_S=1000, F_C=500 N")
    p.add_argument("--estimate-fh", action="store_true", help="F_h estimated from x_m, (5.13)")
    p.add_argument("--regress-velocity", action="store_true", help="20-point regression on x_s")
    p.add_argument("--estimate-ks", action="store_true", help="k_s estimated online as F_l/x_s")
    p.add_argument("--out", default=None, metavar="run.npz", help="write the recorded arrays")
    p.add_argument("--plot", default=None, metavar="fig.png",
                   help="write a Fig. 5.2-style plot (.png, .pdf or .svg)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    p.add_argument(
        "--allow-unstable", action="store_true",
        help="run even if the linearised equilibrium is not asymptotically stable (a run "
        "that then diverges still fails, exit 1)",
    )  # fmt: skip
    link = p.add_argument_group("link between master and slave")
    link.add_argument("--delay", type=float, default=None, metavar="S", help="one-way delay [s]")
    link.add_argument("--jitter", type=float, default=0.0, metavar="S", help="jitter σ [s] (0)")
    link.add_argument("--loss", type=float, default=0.0, help="mean packet loss fraction (0)")
    link.add_argument(
        "--burst", type=float, default=1.0, metavar="N",
        help="mean loss-burst length [packets], Gilbert-Elliott (1: isolated losses)",
    )  # fmt: skip
    link.add_argument(
        "--passivity", default=None, choices=PASSIVITY_CHOICES,
        help="passivity method on the channel: tdpa (time-domain passivity, energy reference) "
        "or wave (wave variables); none observes only (default none)",
    )  # fmt: skip
    link.add_argument(
        "--wave-impedance", type=float, default=DEFAULT_WAVE_IMPEDANCE, metavar="B",
        help=f"wave impedance b [N s/m] ({DEFAULT_WAVE_IMPEDANCE:g})",
    )  # fmt: skip
    link.add_argument(
        "--tdpa-damping", type=float, default=DEFAULT_TDPA_DAMPING, metavar="B",
        help="damping the tdpa master adds at its port [N s/m]; its energy funds the slave's "
        f"command (default {DEFAULT_TDPA_DAMPING:g}; 0: plain TDPA)",
    )  # fmt: skip
    link.add_argument(
        "--wave-drift-stiffness", type=float, default=DEFAULT_WAVE_DRIFT_STIFFNESS, metavar="K",
        help="stiffness of the wave slave's drift spring [N/m] "
        f"(default {DEFAULT_WAVE_DRIFT_STIFFNESS:g}; 0: pure wave variables)",
    )  # fmt: skip
    link.add_argument("--link-seed", type=int, default=0, help="seed of the link model (0)")
    p.set_defaults(func=run)


def link_from_args(args: argparse.Namespace) -> tuple[LinkParams | None, PassivityParams]:
    """The link and passivity method the ``--delay … --passivity`` options ask for; no link
    when none of them is given."""
    from hapto_sim.teleop.link import LinkParams
    from hapto_sim.teleop.passivity import PassivityParams

    try:
        passivity = PassivityParams(
            method=args.passivity or "none",
            wave_impedance=args.wave_impedance,
            tdpa_damping=args.tdpa_damping,
            wave_drift_stiffness=args.wave_drift_stiffness,
        )
        if args.delay is None and not args.jitter and not args.loss and args.passivity is None:
            return None, passivity
        return LinkParams(
            delay=args.delay or 0.0,
            jitter=args.jitter,
            loss=args.loss,
            burst=args.burst,
            seed=args.link_seed,
        ), passivity
    except InvalidParameter as exc:
        raise InvalidInput(str(exc)) from None


#: Ranges of the rig's options and of the six components of ``--x0`` (3.12), from the rig's
#: geometry (Fig. 3.5, models/rig/rig.xml) and the valve (Table 3.1).
MAX_FH = 100.0  # [N], |F_h|: a hand on a haptic stylus
MAX_FREQ = 50.0  # [Hz]: a hand moves well below this; 1 kHz control resolves it
MAX_KS = 1e10  # [N/m]: stiffer than steel on steel at the rig's scale
MIN_PS, MAX_PS = 1e5, 1e8  # [Pa]: 1 to 1000 bar
STROKE_HALF = 0.1  # [m]: the slave cylinder's stroke is ±0.1 m (slave_joint range)
MASTER_HALF = 0.5  # [m]: the master's travel (master_joint range)
MAX_SPEED = 10.0  # [m/s]: piston and stylus
SPOOL_TRAVEL = 2.79e-4  # [m]: k_sp·10 V, the spool's travel (Table 3.1)


def _state_ranges(ps: float) -> tuple[tuple[float, float, str], ...]:
    head = 1.2 * ps  # |P_L| <= p_max - p_min with p_max = 1.2 P_s, p_min = P_r = 0
    return (
        (-STROKE_HALF, STROKE_HALF, "m"),
        (-MAX_SPEED, MAX_SPEED, "m/s"),
        (-head, head, "Pa"),
        (-SPOOL_TRAVEL, SPOOL_TRAVEL, "m"),
        (-MASTER_HALF, MASTER_HALF, "m"),
        (-MAX_SPEED, MAX_SPEED, "m/s"),
    )


def parse_state(text: str, ps: float = 17.2e6) -> tuple[float, ...]:
    """Parse ``--x0``: six comma-separated numbers, each in its physical range: x_s inside the
    ±0.1 m stroke, speeds ≤ 10 m/s, |P_L| ≤ 1.2·P_s, |x_sp| ≤ the spool travel, x_m inside the
    master's ±0.5 m."""
    from hapto_sim.rig.sim import STATE_NAMES

    parts = [s.strip() for s in text.split(",")]
    if len(parts) != 6:
        raise InvalidInput(
            f"--x0 needs 6 comma-separated values {','.join(STATE_NAMES)}, got {len(parts)}"
        )
    values = []
    for name, part, (lo, hi, unit) in zip(STATE_NAMES, parts, _state_ranges(ps), strict=True):
        values.append(check_number(f"--x0 {name}", part, lo, hi, unit))
    return tuple(values)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from hapto_sim.control import gains_from_overrides, make_controller
    from hapto_sim.hydraulics import FrictionParams
    from hapto_sim.rig.experiment import (
        RECORDED,
        MeasurementOptions,
        contact_stability,
        default_initial_state,
        default_stiffness,
        run_rig,
    )
    from hapto_sim.rig.inputs import OperatorInput
    from hapto_sim.rig.params import RigParams
    from hapto_sim.rig.sim import RIG_FRICTION, RigConfig
    from hapto_sim.teleop.link import Link

    name = args.controller
    duration = checked_duration(args)
    out = output_file(args.out, (".npz",), "--out arrays") if args.out else None
    plot = output_file(args.plot, PLOT_SUFFIXES, "--plot figure") if args.plot else None
    ks = args.ks if args.ks is not None else default_stiffness(name)
    params = RigParams(supply_pressure=args.ps, env_stiffness=ks)
    gains = gains_from_overrides(name, args.gain)
    controller = make_controller(name, gains, params)
    config = RigConfig(
        params=params,
        contact_at=args.contact_at,
        friction=RIG_FRICTION if args.friction else FrictionParams(),
    )
    operator_input = OperatorInput(args.input, args.fh, args.freq)
    if args.x0 is not None:
        x0 = parse_state(args.x0, args.ps)
    else:
        x0 = default_initial_state(controller, args.input)

    link_params, passivity = link_from_args(args)
    stability = contact_stability(controller, operator_input.fh, config)
    if not stability.stable:
        msg = f"the gains give a {stability.describe()}"
        if not args.allow_unstable:
            raise UnstableGains(msg + "; pass --allow-unstable to run anyway")
        print(f"warning: {msg}", file=sys.stderr)

    progress = progress_printer("  rig", not args.json and duration > PROGRESS_AFTER)
    result = run_rig(
        controller,
        config,
        operator_input,
        duration=duration,
        x0=x0,
        measurement=MeasurementOptions(args.estimate_fh, args.regress_velocity, args.estimate_ks),
        progress=progress,
        link=None if link_params is None else Link(link_params),
        passivity=passivity,
    )
    if progress is not None:
        progress(1.0)
    for c in result.conditions:
        if not c.holds:
            print(f"warning: stability condition {c.name} fails: {c.detail}", file=sys.stderr)
    if out is not None:
        try:
            with open(out, "wb") as f:
                np.savez(f, **{k: result.arrays[k] for k in RECORDED})
        except OSError as exc:
            raise write_error(out, "--out arrays", exc) from None
    if plot is not None:
        from hapto_sim.rig.plot import plot_rig

        try:
            plot_rig(result, plot)
        except OSError as exc:
            raise write_error(plot, "--plot figure", exc) from None
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        _print_report(result, summary, args)
    return 0


def _print_report(result: RigResult, s: dict, args: argparse.Namespace) -> None:
    from hapto_sim.rig.sim import STATE_NAMES

    fs, eq = s["final_state"], s["equilibrium"]
    print(f"controller  {s['controller']}   gains {s['gains']}")
    print(f"{'state':8} {'final':>14} {'equilibrium':>14}")
    for k in STATE_NAMES:
        print(f"{k:8} {fs[k]:14.6g} {eq[k]:14.6g}")
    print(f"max |K_ps x_m - x_s| after 1 s   {1e3 * s['max_abs_position_error']:.4g} mm")
    if s["max_abs_force_error"] is not None:
        print(f"max | |F_m| - K_fs F_l | after 1 s {s['max_abs_force_error']:.4g} N")
    print(f"Lyapunov function: largest increase {s['lyapunov_max_increase']:.4g}")
    for note in s["lyapunov_notes"]:
        print(f"  note: {note}")
    for c in s["conditions"]:
        print(f"  {'ok  ' if c['holds'] else 'FAIL'} {c['name']:<12} {c['detail']}")
    ls = s["linear_stability"]
    print(
        f"linearised equilibrium: {ls['verdict'] if ls['stable'] else ls['verdict'].upper()} "
        f"(max Re λ = {ls['max_real_eigenvalue']:.4g} 1/s, tolerance ±{ls['tolerance']:.2g} 1/s)"
    )
    if s["link"] is not None:
        _print_link(s)
    print(f"real-time factor {s['realtime_factor']:.1f}x")
    for flag, what in ((args.out, "arrays"), (args.plot, "plot")):
        if flag:
            print(f"wrote {what} to {flag}")


def _print_link(s: dict) -> None:
    for direction in ("master_to_slave", "slave_to_master"):
        d = s["link"][direction]
        print(
            f"link {direction.replace('_', ' '):16} sent {d['sent']}  received {d['received']}  "
            f"lost {d['lost']}  out of order {d['out_of_order']}  delay mean "
            f"{1e3 * d['delay_mean']:.3f} / p95 {1e3 * d['delay_p95']:.3f} / max "
            f"{1e3 * d['delay_max']:.3f} ms"
        )
    p = s["passivity"]
    print(
        f"passivity {p['method']}: energy in {p['energy_in']:.4g} J, out {p['energy_out']:.4g} J, "
        f"largest generated {p['max_energy_generated']:.3g} J, dissipated {p['dissipated']:.4g} J"
    )
    drift = s["position_drift"]
    print(
        f"{'stable' if s['stable'] else 'NOT STABLE'}"
        + (f" (left the rig's bounds at t = {s['diverged_at']:.3f} s)" if s["diverged_at"] else "")
        + ("" if drift is None else f"; position drift {1e3 * drift:.3f} mm")
    )
