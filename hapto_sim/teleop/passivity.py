"""Passivity of the master–slave channel: observer, TDPA controller, wave variables.

The channel is a two-port between the master port (force F_c [N] applied by the channel to the
master, master port velocity v_m [m/s]) and the slave port (the slave's feedback force F_s [N]
sent back, the command velocity v_c [m/s] the channel delivers to the slave). Power flowing into
the channel is ``−F_c·v_m`` at the master port and ``F_s·v_c`` at the slave port; with no delay
F_c = F_s and v_c = v_m, so an ideal channel is lossless (a rigid rod). Delay, jitter and loss
break that balance and can make the channel generate energy, which destabilises the loop.

- :class:`PortObserver` is the passivity observer of one port: the input and output energies
  (positive parts of the power) integrated over the samples, ``E = Σ P·Δt``.
- :class:`TimeDomainPassivity` is the time-domain passivity approach (TDPA; Hannaford & Ryu
  2002, Ryu, Kwon & Hannaford 2004) in its **energy-reference** form for a delayed, lossy link
  (Ryu & Preusche 2007; Artigas et al.): each side sends its cumulative input energy with every
  packet, and each side's passivity controller keeps the energy it lets out of the channel at or
  below the energy the other side has put in, as last received::

      E_out,m(n) ≤ E_in,s(n − T)      (master PC: an adaptive series damper on F_c)
      E_out,s(n) ≤ E_in,m(n − T)      (slave PC: it slows the command v_c)

  Cumulative energies are monotone, so a lost packet only delays the reference and a reordered
  one is ignored (the receiver keeps the maximum): passivity holds for any delay, jitter and
  loss. The slave PC makes the command lag the master (position drift); whenever the energy
  reference allows, the command moves straight back to the master's position, which is the
  energy-bounded drift compensation of Artigas et al. (2011) in its simplest form.
- :class:`WaveTransform` is wave variables / scattering (Niemeyer & Slotine 1991) with wave
  impedance b [N·s/m]: the sides exchange ``u = (b·v + F)/√(2b)`` and ``w = (b·v − F)/√(2b)``
  instead of power variables, and the delayed channel is passive for any constant delay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hapto_sim.exceptions import InvalidParameter

PASSIVITY_METHODS: tuple[str, ...] = ("none", "tdpa", "wave")


@dataclass(frozen=True)
class PassivityParams:
    """Which passivity method guards the channel, and its parameters."""

    method: str = "none"
    """``none`` (observer only), ``tdpa`` or ``wave``."""
    wave_impedance: float = 5.0
    """Wave impedance b [N·s/m] of ``wave``."""
    tdpa_damping: float = 4.0
    """Damping b_d [N·s/m] the ``tdpa`` master adds at its port (F_c − b_d·v_m, on top of the
    arm's k_d = 2 N·s/m): the energy the operator spends against it enters the channel and
    funds the slave's command, which otherwise cannot follow a master that moved before the
    feedback arrived (position drift). 0 gives plain energy-reference TDPA."""
    wave_drift_stiffness: float = 20.0
    """Stiffness k_c [N/m] of the ``wave`` slave's drift spring, k_c·(x_m received − x_c), added
    to its feedback force (displacement modes): it pulls the command back to the master's
    position when lost waves (replaced by the null wave) have let it drift. The master feels
    it with the rest of the feedback. 0: pure wave variables."""
    wave_cutoff: float | None = 5.0
    """Cut-off [Hz] of the first-order low-pass filters on the received waves (``None``: no
    filter). A sampled wave channel with a one-period loop delay reflects waves at the Nyquist
    frequency (a pole at z = −1); the filter, whose gain is at most 1, damps the reflections
    without making the channel active (Niemeyer & Slotine)."""

    def __post_init__(self) -> None:
        if self.method not in PASSIVITY_METHODS:
            raise InvalidParameter(
                f"unknown passivity method {self.method!r}; expected one of "
                f"{', '.join(PASSIVITY_METHODS)}"
            )
        if not (math.isfinite(self.tdpa_damping) and 0.0 <= self.tdpa_damping <= 1e3):
            raise InvalidParameter(
                f"TDPA damping must be in [0, 1000] N·s/m, got {self.tdpa_damping}"
            )
        if not (
            math.isfinite(self.wave_drift_stiffness) and 0.0 <= self.wave_drift_stiffness <= 1e6
        ):
            raise InvalidParameter(
                f"wave drift stiffness must be in [0, 1e6] N/m, got {self.wave_drift_stiffness}"
            )
        if not (math.isfinite(self.wave_impedance) and 0.0 < self.wave_impedance <= 1e6):
            raise InvalidParameter(
                f"wave impedance must be in (0, 1e6] N·s/m, got {self.wave_impedance}"
            )


class PortObserver:
    """Passivity observer of one port: input and output energy [J] from sampled power.

    Power P [W] is positive into the channel. ``energy_in`` sums P·Δt over the samples where
    P > 0, ``energy_out`` sums −P·Δt where P < 0.
    """

    __slots__ = ("energy_in", "energy_out")

    def __init__(self) -> None:
        self.energy_in = 0.0
        self.energy_out = 0.0

    def observe(self, power_in: float, dt: float) -> None:
        """Add one sample: ``power_in`` [W] into the channel for ``dt`` [s]."""
        if power_in > 0.0:
            self.energy_in += power_in * dt
        else:
            self.energy_out -= power_in * dt


class TimeDomainPassivity:
    """Energy-reference TDPA on both ports (see the module docstring).

    The master side calls :meth:`master_force`, the slave side :meth:`slave_velocity`, each once
    per sample, then :meth:`end_sample`; :meth:`receive_at_master` and :meth:`receive_at_slave`
    take the other side's cumulative input energy from the packets. With ``enabled=False`` the
    observers run and the controllers pass everything through (``--passivity none``).
    """

    def __init__(self, dt: float, *, enabled: bool = True) -> None:
        self.dt = dt
        self.enabled = enabled
        self.master = PortObserver()
        self.slave = PortObserver()
        self.reference_at_master = 0.0
        """E_in,s as last received by the master [J]."""
        self.reference_at_slave = 0.0
        """E_in,m as last received by the slave [J]."""
        self.max_generated = 0.0
        """Largest E_out − E_in of the whole channel so far [J] (> 0: it generated energy)."""

    def receive_at_master(self, slave_energy_in: float) -> None:
        if slave_energy_in > self.reference_at_master:
            self.reference_at_master = slave_energy_in

    def receive_at_slave(self, master_energy_in: float) -> None:
        if master_energy_in > self.reference_at_slave:
            self.reference_at_slave = master_energy_in

    def end_sample(self) -> None:
        """Close one sample (after both ports): update :attr:`max_generated`."""
        m, s = self.master, self.slave
        generated = (m.energy_out + s.energy_out) - (m.energy_in + s.energy_in)
        if generated > self.max_generated:
            self.max_generated = generated

    def master_force(self, f_c: float, v_m: float) -> float:
        """Master PC: the force [N] to apply instead of ``f_c`` at port velocity ``v_m``.

        Energy out of the channel this sample is F_c·v_m·Δt; if it would exceed the budget
        E_in,s(n − T) − E_out,m(n), the force is scaled down to spend exactly the budget
        (F_c' = F_c − α·v_m with α ≥ 0, a series damper), never reversed or amplified.
        """
        return f_c * self._pass(self.master, self.reference_at_master, f_c * v_m * self.dt)

    def slave_velocity(self, f_s: float, v_c: float) -> float:
        """Slave PC: the command velocity [m/s] to deliver instead of ``v_c`` against the
        slave's feedback force ``f_s``.

        Energy out of the channel this sample is −F_s·v_c·Δt; if it would exceed the budget
        E_in,m(n − T) − E_out,s(n), the velocity is scaled down to spend exactly the budget
        (v_c' = v_c − β·F_s, β ≥ 0, a parallel damper).
        """
        return v_c * self._pass(self.slave, self.reference_at_slave, -f_s * v_c * self.dt)

    def _pass(self, port: PortObserver, reference: float, out: float) -> float:
        """Book ``out`` [J] leaving the channel at ``port`` this sample, limited to the budget
        ``reference − port.energy_out``; returns the factor (in [0, 1]) the port's output
        variable is scaled by."""
        scale = 1.0
        if out > 0.0 and self.enabled:
            budget = reference - port.energy_out
            if out > budget:
                budget = max(budget, 0.0)
                scale = budget / out
                out = budget
        port.observe(-out / self.dt, self.dt)
        return scale

    def report(self, method: str) -> dict[str, object]:
        """The ``passivity`` JSON object: both ports' energies [J], the largest energy the
        channel had generated at any sample (E_out − E_in, ≤ 0 for a passive channel) and what
        it dissipated by the end (E_in − E_out: taken out by the passivity controllers or the
        wave channel, or still in flight; negative if it generated energy)."""
        m, s = self.master, self.slave
        e_in, e_out = m.energy_in + s.energy_in, m.energy_out + s.energy_out
        return {
            "method": method,
            "energy_in": e_in,
            "energy_out": e_out,
            "max_energy_generated": self.max_generated,
            "dissipated": e_in - e_out,
            "ports": {
                "master": {"energy_in": m.energy_in, "energy_out": m.energy_out},
                "slave": {"energy_in": s.energy_in, "energy_out": s.energy_out},
            },
        }


class WaveTransform:
    """Wave variables (Niemeyer & Slotine 1991) with impedance ``b`` [N·s/m].

    Master: with the received slave wave ``w``, the force on the master is
    ``F_c = √(2b)·w − b·v_m`` and it sends ``u = √(2b)·v_m − w``. Slave: with the received
    master wave ``u`` and its feedback force F_s, the command velocity is
    ``v_c = (√(2b)·u + F_s)/b`` and it sends ``w = (b·v_c + F_s)/√(2b)``. The power into the
    channel is then ``½u² − ½w² = −F_c·v_m`` at the master end and ``½w² − ½u² = F_s·v_c`` at
    the slave end, so a channel that only delays waves stores the energy in flight instead of
    creating it.
    """

    def __init__(self, impedance: float, dt: float = 1e-3, cutoff: float | None = None) -> None:
        if not (math.isfinite(impedance) and impedance > 0.0):
            raise InvalidParameter(f"wave impedance must be > 0 N·s/m, got {impedance}")
        self.b = impedance
        self._r = math.sqrt(2.0 * impedance)
        self._a = 1.0 if cutoff is None else 1.0 - math.exp(-2.0 * math.pi * cutoff * dt)
        self._w = 0.0
        self._u = 0.0

    def master(self, w: float, v_m: float) -> tuple[float, float]:
        """``(F_c [N], u)``: force on the master and the wave to send."""
        self._w += self._a * (w - self._w)
        w = self._w
        return self._r * w - self.b * v_m, self._r * v_m - w

    def slave(self, u: float, f_s: float) -> tuple[float, float]:
        """``(v_c [m/s], w)``: command velocity and the wave to send back."""
        self._u += self._a * (u - self._u)
        v_c = (self._r * self._u + f_s) / self.b
        return v_c, (self.b * v_c + f_s) / self._r
