"""Bilateral mode of the arm: the operator feels the estimated environment force (Section 6.2).

The thesis' Chapter 5 laws are 1-DOF. On the arm they are carried over per Cartesian axis of the
master (docs/bilateral-control.md): the slave follows the master's mapped position on every axis
(displacement mode, (5.42)/(5.100), through the IK and the NPI joint loops), and the master feels
the environment force scaled by K_fs, the force-reflection term of the force mode (5.2) and of
the combined mode (5.101) (F_m ∝ F_l). F_l is not measured: it is the tool-tip force
:class:`~hapto_sim.control.tool_force.ToolForceEstimator` estimates from the chamber pressures.

    F_m = F_fixture + F_felt,   F_felt = K_fs·Rᵀ·F_env

with F_env the force of the environment on the tool (felt in the same direction: a hook lifting
the string pulls the hand down) and R the master axes in slave axes.

Stability: the reflected force closes a loop through the estimator and the arm, sampled and
estimated, so each master axis gets its own energy-bounding passivity observer/controller
(Hannaford & Ryu 2002): the energy the feedback port has delivered to the operator on axis i,
Σ F_felt,i·ẋ_m,i·Δt, may not exceed the energy it absorbed there plus a bound E_max; when a
period would exceed it, the axis' felt force is scaled down (F' = k·F, 0 ≤ k ≤ 1) to spend
exactly the budget left: a damper along ẋ_m,i whose coefficient is at most F/ẋ, so the force is
never reversed or amplified (an unbounded damper, excess/(ẋ·Δt), would slam the device to its
force limit at small velocities). The per-axis
Lyapunov argument is in docs/bilateral-control.md. The port energies are monitored every step;
their minima and the dissipated energy are reported (:meth:`ForceFeedback.summary`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hapto_sim.exceptions import InvalidParameter

if TYPE_CHECKING:  # the task schema imports BilateralArmParams without loading Pinocchio
    from hapto_sim.control.tool_force import ToolForceEstimator

FloatArray = np.ndarray


@dataclass(frozen=True)
class BilateralArmParams:
    """Settings of the arm's bilateral mode."""

    force_scale: float = 0.005
    """K_fs, master newtons per newton on the tool [-] (the 47 kg string's 550 N → 2.75 N, the
    device's peak force)."""
    passivity: bool = True
    """Energy-bounding passivity controller at the master port (on by default)."""
    energy_bound: float = 0.01
    """E_max, energy the feedback port may deliver beyond what it absorbed, per axis [J]."""
    cutoff: float = 10.0
    """Cut-off [Hz] of the first-order low-pass on the reflected force (what a haptic master
    renders; it keeps the estimate's contact spikes out of the loop); 0: no filter."""

    def __post_init__(self) -> None:
        for name in ("force_scale", "energy_bound", "cutoff"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InvalidParameter(f"BilateralArmParams.{name} must be a number")
            if not math.isfinite(value) or value < 0.0:
                raise InvalidParameter(f"BilateralArmParams.{name} must be >= 0, got {value!r}")
        if not isinstance(self.passivity, bool):
            raise InvalidParameter("BilateralArmParams.passivity must be true or false")


class ForceFeedback:
    """The felt force for the master, from the estimated tool force, made passive.

    Args:
        params: Scale and passivity settings.
        estimator: The tool-force estimator of the arm.
        rotation: R, master axes in slave axes (3×3), the workspace mapping's rotation.
    """

    def __init__(
        self, params: BilateralArmParams, estimator: ToolForceEstimator, rotation: FloatArray
    ) -> None:
        self.params = params
        self.estimator = estimator
        self._rot_t = np.asarray(rotation, dtype=np.float64).T.copy()
        self.environment_force = np.zeros(3)
        """Last estimated force of the environment on the tool [N], slave (world) frame."""
        self.reflected = np.zeros(3)
        """K_fs·Rᵀ·F_env before the passivity controller [N], master frame."""
        self.felt = np.zeros(3)
        """The force sent to the master this period [N], master frame (after passivity)."""
        self.port_energy = np.zeros(3)
        """Per master axis: energy absorbed minus delivered by the feedback port so far [J];
        ≥ −E_max with the passivity controller."""
        self.min_port_energy = np.zeros(3)
        """Per axis, the smallest :attr:`port_energy` seen [J]."""
        self.dissipated = 0.0
        """Energy the passivity controller took out [J]."""

    def observe(self, data: object, dt: float = 1e-3) -> None:
        """After the physics step: estimate the environment force (``data`` the MjData; ``dt``
        the control period [s])."""
        f_env = self.estimator.update(data)  # type: ignore[arg-type]
        self.environment_force = f_env
        target = self.params.force_scale * (self._rot_t @ f_env)
        cutoff = self.params.cutoff
        if cutoff > 0.0:
            target = self.reflected + (1.0 - math.exp(-2.0 * math.pi * cutoff * dt)) * (
                target - self.reflected
            )
        self.reflected = target

    def force(self, master_velocity: FloatArray, dt: float) -> FloatArray:
        """The felt force for this period at stylus velocity ẋ_m [m/s] after the per-axis
        passivity observer/controller; updates the port energies."""
        p = self.params
        f = self.reflected.tolist()
        v = np.asarray(master_velocity, dtype=np.float64).tolist()
        energy = self.port_energy
        for i in range(3):
            out = f[i] * v[i] * dt  # energy delivered to the operator this period
            e = energy[i] - out
            if p.passivity and e < -p.energy_bound and out > 0.0:
                # Scale the force down to spend exactly the budget left: F' = k·F, k in [0, 1],
                # a damper F − F' = α·ẋ with 0 ≤ α ≤ F/ẋ (never reversed, never amplified).
                budget = max(energy[i] + p.energy_bound, 0.0)
                k = budget / out
                self.dissipated += (1.0 - k) * out
                f[i] *= k
                e = energy[i] - budget
            energy[i] = e
            if e < self.min_port_energy[i]:
                self.min_port_energy[i] = e
        self.felt = np.array(f)
        return self.felt

    def summary(self) -> dict[str, object]:
        """Port-energy report per axis: final and minimum; dissipated [J] (strict-JSON)."""
        return {
            "port_energy_j": [float(x) for x in self.port_energy],
            "min_port_energy_j": [float(x) for x in self.min_port_energy],
            "dissipated_j": float(self.dissipated),
            "energy_bound_j": float(self.params.energy_bound),
        }
