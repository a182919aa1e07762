"""Closed-loop runs of the bilateral rig: controller at 1 kHz, MuJoCo plant, full recording.

This is what ``hapto-sim rig`` runs. One row is recorded per control step, with the arrays
t, xs, xs_dot, PL, xsp, xm, xm_dot, u, Fm, Fh, Fl, V (V is the thesis' Lyapunov function of the
controller, (5.17), (5.56) or (5.119), evaluated after the run).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hapto_sim.control import (
    BilateralController,
    Condition,
    LinearStability,
    RigMeasurement,
    conditions,
    largest_increase,
    linear_stability,
    lyapunov_along,
    lyapunov_definiteness,
)
from hapto_sim.control.bilateral import STATE_KEYS
from hapto_sim.control.estimators import (
    OperatorForceEstimator,
    RegressionDifferentiator,
    StiffnessEstimator,
)
from hapto_sim.exceptions import InvalidParameter, SimulationDiverged
from hapto_sim.hydraulics import installed
from hapto_sim.rig import fast_loop
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.sim import RigConfig, RigSim

if TYPE_CHECKING:  # imported when a link is used: hapto_sim.teleop pulls in the arm
    from hapto_sim.teleop.bilateral_link import LinkedBilateral
    from hapto_sim.teleop.link import Link
    from hapto_sim.teleop.passivity import PassivityParams

RECORDED: tuple[str, ...] = (
    "t", "xs", "xs_dot", "PL", "xsp", "xm", "xm_dot", "u", "Fm", "Fh", "Fl", "V",
)  # fmt: skip

#: Control period of the rig [s] (1 kHz, as the thesis' real-time controller).
CONTROL_PERIOD = 1e-3

#: Runs report errors after this settling time [s].
SETTLING_TIME = 1.0

#: A run with a constant input is :attr:`RigResult.stable` if its position error moved by less
#: than this over the last second [m].
SETTLED_BAND = 1e-3

#: Bounds a run over a link is stopped at (it is then unstable): |x_s| and |x_m| [m].
POSITION_BOUND = 0.2


def default_stiffness(controller_name: str) -> float:
    """k_s [N/m] of the thesis' runs of a controller: 0 for ``free`` (free motion, Section 5.3),
    else the rig's spring, 125 kN/m (Table 3.1)."""
    return 0.0 if controller_name == "free" else 125e3


def default_initial_state(controller: BilateralController, input_kind: str) -> tuple[float, ...]:
    """x0 (3.12) of the thesis' runs: (5.40) for the force mode's step (Fig. 5.1), else zero."""
    if controller.name == "force" and input_kind == "step":
        from hapto_sim.control.bilateral import FORCE_MODE_INITIAL_STATE_5_40, force_state_to_plant

        return tuple(
            force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, controller.gains.K_ps)  # type: ignore[attr-defined]
        )
    return (0.0,) * 6


def within_bounds(xs: float, xm: float) -> bool:
    """The piston and the stylus are within :data:`POSITION_BOUND` of their origins."""
    return abs(xs) <= POSITION_BOUND and abs(xm) <= POSITION_BOUND


@dataclass(frozen=True)
class MeasurementOptions:
    """Which signals the controller sees measured as in the experiments (Section 5.2.3.2);
    exact simulation signals by default."""

    estimate_fh: bool = False
    """F_h estimated from x_m as in (5.13), instead of the true operator force."""
    regress_velocity: bool = False
    """ẋ_s and ẍ_s from a 20-point regression on x_s, instead of the simulation's."""
    estimate_ks: bool = False
    """k_s estimated online as F_l/x_s, instead of the nominal value."""


@dataclass
class RigResult:
    """Everything one run produced."""

    controller: BilateralController
    config: RigConfig
    operator_input: OperatorInput
    measurement: MeasurementOptions
    arrays: dict[str, np.ndarray]
    equilibrium: dict[str, float]
    conditions: list[Condition]
    stability: LinearStability
    realtime_factor: float
    lyapunov_notes: list[str] = field(default_factory=list)
    linked: LinkedBilateral | None = None
    """The master and slave halves across the link, if the run had one."""
    diverged_at: float | None = None
    """Time [s] at which a run over a link left the rig's bounds and was stopped."""

    @property
    def final_state(self) -> dict[str, float]:
        return {k: float(self.arrays[k][-1]) for k in STATE_KEYS}

    def _after_settling(self) -> np.ndarray:
        return self.arrays["t"] >= SETTLING_TIME

    @property
    def position_scale(self) -> float:
        """K_ps of the force mode; 1 for the displacement modes."""
        return float(getattr(self.controller.gains, "K_ps", 1.0))

    @property
    def position_error(self) -> np.ndarray:
        """K_ps·x_m − x_s [m]."""
        return self.position_scale * self.arrays["xm"] - self.arrays["xs"]

    @property
    def force_error(self) -> np.ndarray | None:
        """|F_m| − K_fs·F_l [N] (force mode only): the master force's magnitude against the
        scaled interaction force (F_m opposes the hand, so its sign is negative)."""
        k_fs = getattr(self.controller.gains, "K_fs", None)
        if k_fs is None:
            return None
        return np.abs(self.arrays["Fm"]) - k_fs * self.arrays["Fl"]

    def summary(self) -> dict[str, object]:
        """The ``--json`` object of ``hapto-sim rig``."""
        after = self._after_settling()
        fe = self.force_error
        inc = largest_increase(self.arrays["V"].tolist())
        return {
            "controller": self.controller.name,
            "gains": _gain_dict(self.controller.gains),
            "input": {
                "kind": self.operator_input.kind,
                "fh": self.operator_input.fh,
                "freq": self.operator_input.freq,
            },
            "plant": {
                "ks": self.config.params.env_stiffness,
                "contact_at": self.config.contact_at,
                "ps": self.config.params.supply_pressure,
            },
            "final_state": self.final_state,
            "equilibrium": self.equilibrium,
            "max_abs_position_error": float(np.max(np.abs(self.position_error[after]), initial=0)),
            "max_abs_force_error": None
            if fe is None
            else float(np.max(np.abs(fe[after]), initial=0.0)),
            "lyapunov_max_increase": inc.max_increase,
            "lyapunov_max_relative_increase": inc.relative,
            "lyapunov_notes": self.lyapunov_notes,
            "conditions": [
                {
                    "name": c.name,
                    "holds": c.holds,
                    "value": c.value,
                    "bound": c.bound,
                    "detail": c.detail,
                }
                for c in self.conditions
            ],
            "linear_stability": {
                "stable": self.stability.stable,
                "verdict": self.stability.verdict,
                "max_real_eigenvalue": self.stability.max_real_eigenvalue,
                "relative_tolerance": self.stability.tol,
                "tolerance": self.stability.threshold,
            },
            "realtime_factor": self.realtime_factor,
            "link": None if self.linked is None else self.linked.link.stats(),
            "passivity": None if self.linked is None else self.linked.report(),
            "stable": self.stable,
            "diverged_at": self.diverged_at,
            "position_drift": self.position_drift,
        }

    @property
    def stable(self) -> bool:
        """The rig's energy and states stayed bounded and did not grow: the run finished inside
        the rig's bounds (:func:`within_bounds`) and

        - for a constant input (step, ramp): over its last second the position error
          K_ps·x_m − x_s moved by less than :data:`SETTLED_BAND` (it came to rest);
        - for the sine: the error's peak-to-peak over the last input period is at most 10 %
          above that of the period before, or under :data:`SETTLED_BAND` (no growing
          oscillation; with fewer than two periods after the settling time, the two halves of
          what follows it).
        """
        if self.diverged_at is not None:
            return False
        t, e = self.arrays["t"], self.position_error
        end = float(t[-1])
        if self.operator_input.constant:
            last = e[t >= end - 1.0]
            return bool(last.size) and float(np.ptp(last)) < SETTLED_BAND
        span = min(1.0 / self.operator_input.freq, 0.5 * (end - SETTLING_TIME))
        if span <= 0.0:
            return True
        last = e[t >= end - span]
        prev = e[(t >= end - 2.0 * span) & (t < end - span)]
        if not (last.size and prev.size):
            return True
        band = float(np.ptp(last))
        return band < SETTLED_BAND or band <= 1.1 * float(np.ptp(prev))

    @property
    def position_drift(self) -> float | None:
        """|K_ps·x_m − x_s| over the last second, less the equilibrium's own offset (Remark 1)
        [m], for a constant input (else None): the master–slave position drift a link and its
        passivity controller leave."""
        if not self.operator_input.constant or self.diverged_at is not None:
            return None
        last = self.arrays["t"] >= self.arrays["t"][-1] - 1.0
        eq = self.equilibrium
        offset = self.position_scale * eq["xm"] - eq["xs"]
        return float(abs(np.mean(self.position_error[last]) - offset))


def _gain_dict(gains: object) -> dict[str, float]:
    return {k: float(v) for k, v in vars(gains).items()}


def static_equilibrium(
    controller: BilateralController, f_h: float, config: RigConfig
) -> dict[str, float]:
    """Equilibrium of the closed loop for a constant F_h [N].

    With the spring in contact throughout this is the thesis' closed form ((5.13), (5.52),
    (5.112)–(5.115)). With a contact point the spring force is k_s·(x_s − c)⁺, which the
    closed forms do not cover; the rest conditions u = 0, A·P_L = F_l(x_s),
    k_h·x_m = F_h + F_m are then solved numerically (ẋ = 0, x_sp = 0).
    """
    k_s = config.params.env_stiffness
    if config.contact_at is None:
        return controller.equilibrium(f_h, k_s)
    from scipy.optimize import root

    p = controller.params
    guess = controller.equilibrium(f_h, 0.0 if controller.name != "force" else k_s)
    scale = np.array([1e-2, 1e-2, 1e6])

    def residual(z: np.ndarray) -> list[float]:
        xs, xm, pl = (z * scale).tolist()
        fl = config.load_force(xs)
        meas = RigMeasurement(0.0, xs, 0.0, 0.0, pl, 0.0, xm, 0.0, f_h, fl, k_s)
        u, f_m = controller.law(meas)
        return [u, (p.piston_area * pl - fl) / 1e3, p.arm_stiffness * xm - f_h - f_m]

    z0 = np.array([guess["xs"], guess["xm"], guess["PL"]]) / scale
    sol = root(residual, z0, method="hybr", tol=1e-14)
    xs, xm, pl = (sol.x * scale).tolist()
    return {"xs": xs, "xs_dot": 0.0, "PL": pl, "xsp": 0.0, "xm": xm, "xm_dot": 0.0}


def contact_stability(
    controller: BilateralController, f_h: float, config: RigConfig
) -> LinearStability:
    """:func:`~hapto_sim.control.linear_stability` at the real rest point of ``config``: with a
    contact point the equilibrium of :func:`static_equilibrium`, linearised with the spring's
    stiffness if it lies in contact and without it if it lies before."""
    k_s = config.params.env_stiffness
    if config.contact_at is None:
        return linear_stability(controller, f_h, k_s)
    eq = static_equilibrium(controller, f_h, config)
    k = k_s if eq["xs"] > config.contact_at else 0.0
    return linear_stability(controller, f_h, k, equilibrium=eq)


def run_rig(
    controller: BilateralController,
    config: RigConfig,
    operator_input: OperatorInput,
    *,
    duration: float = 10.0,
    x0: tuple[float, ...] | None = None,
    measurement: MeasurementOptions = MeasurementOptions(),
    progress: Callable[[float], None] | None = None,
    link: Link | None = None,
    passivity: PassivityParams | None = None,
    compiled: bool = True,
) -> RigResult:
    """Run the closed loop for ``duration`` [s] from the plant state ``x0`` (3.12).

    Args:
        controller: The bilateral controller (its params must be the plant's).
        config: The rig.
        operator_input: F_h(t).
        duration: Simulated time [s].
        x0: Initial plant state (3.12); default all zero.
        measurement: Which signals are measured as in the experiments.
        progress: Called with the fraction done, about every simulated second.
        link: Master and slave across this link (:mod:`hapto_sim.teleop.bilateral_link`);
            ``None``: one controller on the common state, as the thesis.
        passivity: The link's passivity method (only with ``link``; default ``none``).
        compiled: Run the compiled loop where it applies (:mod:`hapto_sim.rig.fast_loop`,
            bitwise the same run); False: always the Python loop, the reference.

    Raises:
        SimulationDiverged: the plant produced a non-finite state (without a link; over a link
            the run stops there, or where it leaves :func:`within_bounds`, and reports
            ``diverged_at``).
    """
    if not (math.isfinite(duration) and 0.0 < duration <= 3600.0):
        raise InvalidParameter(f"duration must be in (0, 3600] s, got {duration}")
    sim = RigSim(config)
    try:
        sim.set_state(x0 if x0 is not None else (0.0,) * 6)
        steps_per_control = max(1, round(CONTROL_PERIOD / sim.timestep))
        dt = steps_per_control * sim.timestep
        n = int(round(duration / dt)) + 1
        fh_of_t = operator_input.function()
        k_nominal = config.params.env_stiffness
        fh_est = _operator_force_estimator(controller) if measurement.estimate_fh else None
        diff = RegressionDifferentiator(20, dt) if measurement.regress_velocity else None
        ks_est = (
            StiffnessEstimator(k_nominal, contact_position=config.contact_at or 0.0)
            if measurement.estimate_ks
            else None
        )
        law = controller.control
        exact_acceleration = controller.name == "force" and diff is None
        x_start = x0 if x0 is not None else (0.0,) * 6
        linked = None
        if link is not None:
            from hapto_sim.teleop.bilateral_link import LinkedBilateral
            from hapto_sim.teleop.passivity import PassivityParams

            method = passivity if passivity is not None else PassivityParams()
            linked = LinkedBilateral(controller, link, method, dt, xm0=float(x_start[4]))
        accel = sim.slave_acceleration_with if exact_acceleration else None
        diverged_at = None
        rows: list[tuple[float, ...]] = []
        append = rows.append
        every = max(1, int(round(1.0 / dt)))
        data: np.ndarray | None = None
        python_periods = n
        wall0 = time.perf_counter()
        with installed():
            plain = diff is None and fh_est is None and ks_est is None
            if compiled and fast_loop.why_not(controller, plain, linked is not None) is None:
                # The compiled loop (rig/fast_loop.py): the same run, bitwise, in blocks of a
                # simulated second between the progress calls.
                loop = fast_loop.CompiledRigLoop(
                    controller, sim, config, steps_per_control, dt, exact_acceleration
                )
                fh_values = np.array([fh_of_t(k * dt) for k in range(n)])
                data = np.zeros((n, fast_loop.ROW_WIDTH))
                k = 0
                while k < n:
                    start, k = k, loop.run(k, min(n, k + every), fh_values, data)
                    if progress is not None:
                        progress(start / (n - 1))  # as the Python loop, once per second
                python_periods = 0
            for k in range(python_periods):  # the reference
                t = k * dt
                xs, xs_dot, pl, xsp, xm, xm_dot = sim.state()
                f_l = sim.load_force()
                f_h = fh_of_t(t)
                xs_ddot = sim.slave_acceleration()
                if diff is not None:
                    xs_dot_m, xs_ddot = diff.update(xs)
                else:
                    xs_dot_m = xs_dot
                f_h_m = fh_est(xm) if fh_est is not None else f_h
                k_s = ks_est.update(f_l, xs) if ks_est is not None else k_nominal
                meas = RigMeasurement(
                    t, xs, xs_dot_m, xs_ddot, pl, xsp, xm, xm_dot, f_h_m, f_l, k_s
                )
                if linked is not None:
                    if not (within_bounds(xs, xm) and math.isfinite(pl)):
                        diverged_at = t
                        break
                    u, f_m = linked.step(meas, accel)
                else:
                    u, f_m = law(meas)
                    if exact_acceleration:
                        # The law's u does not use ẍ_s; F_m does, and must see this step's ẍ_s.
                        # (Built anew: dataclasses.replace costs ~10 µs, a sixth of the step.)
                        xs_ddot = sim.slave_acceleration_with(u)
                        meas = RigMeasurement(
                            t, xs, xs_dot_m, xs_ddot, pl, xsp, xm, xm_dot, f_h_m, f_l, k_s
                        )
                        u, f_m = law(meas)
                append((t, xs, xs_dot, pl, xsp, xm, xm_dot, u, f_m, f_h, f_l))
                if not (math.isfinite(xs) and math.isfinite(pl) and math.isfinite(u + f_m)):
                    raise SimulationDiverged(
                        f"rig state became non-finite at t = {t:.4f} s "
                        f"(xs={xs}, PL={pl}, u={u}, Fm={f_m})"
                    )
                if k < n - 1:
                    try:
                        for _ in range(steps_per_control):
                            sim.step(u, f_m, f_h)
                    except SimulationDiverged:
                        if linked is None:
                            raise
                        diverged_at = t
                        break
                if progress is not None and k % every == 0:
                    progress(k / (n - 1))
        wall = time.perf_counter() - wall0
    finally:
        sim.close()
    if data is None:
        data = np.array(rows)
    arrays = {name: data[:, i].copy() for i, name in enumerate(RECORDED[:-1])}
    arrays["V"], notes = _lyapunov_along(controller, config, arrays, operator_input.constant)
    f_final = fh_of_t(float(arrays["t"][-1]))
    return RigResult(
        controller=controller,
        config=config,
        operator_input=operator_input,
        measurement=measurement,
        arrays=arrays,
        equilibrium=static_equilibrium(controller, f_final, config),
        conditions=conditions(controller, k_nominal),
        stability=contact_stability(controller, f_final, config),
        realtime_factor=(len(data) - 1) * dt / wall if wall > 0 else math.inf,
        lyapunov_notes=notes,
        linked=linked,
        diverged_at=diverged_at,
    )


def _operator_force_estimator(controller: BilateralController) -> OperatorForceEstimator:
    """F_h from x_m at steady state: (5.13) α·k_h·K_ps·x_m in force mode; in the displacement
    modes k_h·x_m, from the free-motion equilibrium (5.52) x_m = F_h/k_h."""
    if controller.name == "force":
        return OperatorForceEstimator.for_force_mode(controller.gains, controller.params)
    return OperatorForceEstimator(controller.params.arm_stiffness)


def _lyapunov_along(
    controller: BilateralController,
    config: RigConfig,
    arrays: dict[str, np.ndarray],
    constant_input: bool,
) -> tuple[np.ndarray, list[str]]:
    """The thesis' V along the run, about the equilibrium of the current F_h, and plain notes
    on where it is not a valid Lyapunov function of this run."""
    k_s = config.params.env_stiffness
    states = np.column_stack([arrays[k] for k in STATE_KEYS])
    values = lyapunov_along(controller, states, arrays["Fh"], k_s)
    notes: list[str] = []
    label = {"force": "(5.17)", "free": "(5.56)", "combined": "(5.119)"}[controller.name]
    definite = lyapunov_definiteness(controller, k_s)
    if not definite.positive_definite:
        notes.append(
            f"{label} is not positive definite for these gains (smallest eigenvalue of its "
            f"scaled quadratic form {definite.min_eigenvalue:.3g})"
        )
    if config.contact_at is not None:
        notes.append(
            f"{label} assumes F_l = k_s·x_s; with contact at {config.contact_at} m the plant "
            "differs, so V is only indicative"
        )
    if controller.name == "free" and k_s != 0.0:
        notes.append("(5.56) is derived for free motion (k_s = 0); this plant has k_s > 0")
    if not constant_input:
        notes.append("F_h varies: V is taken about the equilibrium of the current F_h")
    inc = largest_increase(values.tolist())
    if inc.max_increase > 0.0:
        notes.append(
            f"{label} increased along this run by up to {inc.max_increase:.3g} "
            f"({inc.relative:.3g} of its largest value)"
        )
    return values, notes
