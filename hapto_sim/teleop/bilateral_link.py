"""A Chapter 5 bilateral controller split into its master and slave halves across a :class:`Link`.

The thesis computes both laws on one state, as if master and slave were one PC; on its rig
they were two PCs on a LAN (Section 3.1). Here each side computes its half from its own fresh
sensors and what it last received (sample-and-hold), in the position-forward, force-back
architecture:

- **master → slave** (:class:`MasterPacket`): x_m, ẋ_m, F_h, the master's wave and its
  cumulative input energy. The slave drives its valve with the law's ``u`` ((5.1), (5.42),
  (5.100)) evaluated on its own x_s, P_L, x_sp, k_s and the received command: the position
  x_c [m] (x_m as received, or as passed by the passivity method) and F_h.
- **slave → master** (:class:`SlavePacket`): x_s, P_L, F_l, the feedback force F_s [N] — the
  slave-side part of F_m ((5.2), (5.43), (5.101)) evaluated with x_m := x_c — its wave and its
  cumulative input energy. The master applies ``F_m = F_c + F_local``, where F_c is the channel's
  force (F_s as received, or as passed by the passivity method) and F_local the law's terms in
  the master's own ẋ_m and F_h (in the force mode ``−(K_ps m_m/τ − k_d)·ẋ_m − F_h``; none in the
  displacement modes).

Both laws are affine in the fields this split separates, so with an identity link and
``--passivity none`` the halves add up to the thesis' laws on the common state, step for step
(tests/test_bilateral_link.py). The channel two-port between (F_c, v_m) and (F_s, v_c) is
watched by :class:`~hapto_sim.teleop.passivity.TimeDomainPassivity`'s observers in every mode,
and guarded by its controllers (``tdpa``) or replaced by wave variables (``wave``).

Order within one control period k (all sides sample at t_k): the master sends its packet; the
slave receives what has arrived by t_k, computes u and F_s and sends; the master receives what
has arrived by t_k and computes F_m. A zero delay therefore means the same period, a delay of
one period means the next. The master's wave and energy computed in period k travel in the
packet of period k + 1.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from hapto_sim.control import BilateralController, RigMeasurement
from hapto_sim.teleop.link import Link
from hapto_sim.teleop.passivity import PassivityParams, TimeDomainPassivity, WaveTransform

Meas = RigMeasurement


class MasterPacket(NamedTuple):
    """Master → slave, once per control period (SI units)."""

    t: float
    """Master time stamp [s]."""
    xm: float
    """Haptic position x_m [m]."""
    xm_dot: float
    """Haptic velocity ẋ_m [m/s]."""
    fh: float
    """Operator force F_h [N] (true or estimated, as the master has it)."""
    wave: float
    """Master wave u [√W] (``wave`` only; else 0)."""
    energy_in: float
    """Cumulative energy into the channel at the master port [J]."""


class SlavePacket(NamedTuple):
    """Slave → master, once per control period (SI units)."""

    t: float
    """Slave time stamp [s]."""
    xs: float
    """Piston position x_s [m]."""
    pl: float
    """Load pressure P_L [Pa]."""
    fl: float
    """Interaction force F_l from the rod-end sensor [N]."""
    feedback: float
    """Feedback force F_s [N]: the slave-side part of F_m."""
    wave: float
    """Slave wave w [√W] (``wave`` only; else 0)."""
    energy_in: float
    """Cumulative energy into the channel at the slave port [J]."""


class _Half:
    """What both halves hold.

    Args:
        controller: One of the three Chapter 5 controllers.
        passivity: Passivity method.
        dt: Control period [s].
        xm0: The master's start position [m].
        energy: The channel's energy bookkeeping (shared by both halves in one process);
            ``None`` makes its own.
    """

    def __init__(
        self,
        controller: BilateralController,
        passivity: PassivityParams,
        dt: float,
        xm0: float = 0.0,
        energy: TimeDomainPassivity | None = None,
    ) -> None:
        self.dt = dt
        self.energy = energy or TimeDomainPassivity(dt, enabled=passivity.method == "tdpa")
        self.wave = (
            WaveTransform(passivity.wave_impedance, dt, passivity.wave_cutoff)
            if passivity.method == "wave"
            else None
        )
        self._method = passivity.method
        self._law = controller.law
        self._k_s = controller.params.env_stiffness
        self._damping = passivity.tdpa_damping if passivity.method == "tdpa" else 0.0
        # the force mode's slave does not use x_c: no drift to pull back
        uses_command = controller.name != "force"
        self._drift_stiffness = (
            passivity.wave_drift_stiffness if passivity.method == "wave" and uses_command else 0.0
        )
        self._xm_prev = xm0  # master: x_m of the last period
        self._wave_u = 0.0  # master: the wave to send next
        self.command = xm0
        """Slave: x_c [m], the master position the slave is commanded to now."""


class MasterHalf(_Half):
    """The master side's half of ``controller``: what it sends, and F_m from what it receives
    (arguments as :class:`_Half`)."""

    def packet(self, t: float, xm: float, xm_dot: float, fh: float) -> MasterPacket:
        """The packet to send at time ``t`` [s] with the master's sensors (SI)."""
        return MasterPacket(t, xm, xm_dot, fh, self._wave_u, self.energy.master.energy_in)

    def force(
        self, back: SlavePacket | None, fresh: bool, xm: float, xm_dot: float, fh: float
    ) -> float:
        """F_m [N] for this period from the newest slave packet (``fresh``: not seen before)."""
        pc = self.energy
        if back is not None:
            f_remote, wave_w = back.feedback, back.wave if fresh else 0.0
            pc.receive_at_master(back.energy_in)
        else:
            f_remote, wave_w = 0.0, 0.0
        v_m = (xm - self._xm_prev) / self.dt
        self._xm_prev = xm
        if self.wave is None:
            f_c = pc.master_force(f_remote - self._damping * v_m, v_m)
        else:
            f_c, self._wave_u = self.wave.master(wave_w, v_m)
            pc.master_force(f_c, v_m)
        local = Meas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, xm_dot, fh, 0.0, self._k_s)
        return f_c + self._law(local)[1]


class SlaveHalf(_Half):
    """The slave side's half of ``controller``: u and the packet to send back from its own
    sensors and the newest master packet (arguments as :class:`_Half`)."""

    def step(
        self,
        t: float,
        got: MasterPacket | None,
        fresh: bool,
        m: RigMeasurement,
        acceleration_with: Callable[[float], float] | None = None,
    ) -> tuple[float, SlavePacket]:
        """``(u [V], packet to send)`` for this period.

        Args:
            t: Time [s].
            got: The newest master packet (held), or None before the first.
            fresh: ``got`` arrived since the last period.
            m: The slave's sensors (its master fields are not read).
            acceleration_with: ẍ_s [m/s²] at the current state for a valve voltage (the force
                mode's exact acceleration, see :func:`hapto_sim.rig.experiment.run_rig`).
        """
        dt, law, pc = self.dt, self._law, self.energy
        if got is not None:
            # a wave is used once: a period without a new one gets 0 (the null wave keeps the
            # channel passive; holding it would replay its energy)
            target, fh_remote, wave_u = got.xm, got.fh, got.wave if fresh else 0.0
            pc.receive_at_slave(got.energy_in)
        else:
            target, fh_remote, wave_u = self.command, 0.0, 0.0
        xs, xs_dot, xs_ddot, pl, xsp, fl, k_s = m.xs, m.xs_dot, m.xs_ddot, m.PL, m.xsp, m.Fl, m.k_s
        xc_prev, wave_w = self.command, 0.0
        if self._method == "none":
            xc = target
            u = law(Meas(t, xs, xs_dot, xs_ddot, pl, xsp, xc, 0.0, fh_remote, fl, k_s))[0]
            if acceleration_with is not None:
                xs_ddot = acceleration_with(u)
            f_s = law(Meas(t, xs, xs_dot, xs_ddot, pl, xsp, xc, 0.0, 0.0, fl, k_s))[1]
            pc.slave_velocity(f_s, (xc - xc_prev) / dt)
        else:
            if acceleration_with is not None:  # force mode: u does not depend on x_c
                u = law(Meas(t, xs, xs_dot, xs_ddot, pl, xsp, xc_prev, 0.0, fh_remote, fl, k_s))[0]
                xs_ddot = acceleration_with(u)
            f_s = law(Meas(t, xs, xs_dot, xs_ddot, pl, xsp, xc_prev, 0.0, 0.0, fl, k_s))[1]
            if self.wave is None:
                # straight to the master's position, as far as the energy reference allows
                v_c = pc.slave_velocity(f_s, (target - xc_prev) / dt)
            else:
                # drift spring: pulls the command toward the received master position; it is
                # part of the slave's feedback force, so the wave identity still holds
                f_s += self._drift_stiffness * (target - xc_prev)
                v_c, wave_w = self.wave.slave(wave_u, f_s)
                pc.slave_velocity(f_s, v_c)
            xc = xc_prev + v_c * dt
            if acceleration_with is None:
                u = law(Meas(t, xs, xs_dot, xs_ddot, pl, xsp, xc, 0.0, fh_remote, fl, k_s))[0]
        self.command = xc
        return u, SlavePacket(t, xs, pl, fl, f_s, wave_w, pc.slave.energy_in)


class LinkedBilateral:
    """Master and slave halves of ``controller`` across ``link`` in one process (see the module
    docstring), sharing one energy bookkeeping so that the channel's balance is exact.

    Args:
        controller: One of the three Chapter 5 controllers.
        link: The link (its channels' statistics fill the ``link`` JSON).
        passivity: Passivity method.
        dt: Control period [s].
        xm0: The master position both sides start from [m] (the slave's command until the
            first packet arrives).
    """

    def __init__(
        self,
        controller: BilateralController,
        link: Link,
        passivity: PassivityParams,
        dt: float,
        xm0: float = 0.0,
    ) -> None:
        self.controller = controller
        self.link = link
        self.passivity = passivity
        self.energy = TimeDomainPassivity(dt, enabled=passivity.method == "tdpa")
        self.master = MasterHalf(controller, passivity, dt, xm0, self.energy)
        self.slave = SlaveHalf(controller, passivity, dt, xm0, self.energy)

    def step(
        self,
        m: RigMeasurement,
        acceleration_with: Callable[[float], float] | None = None,
    ) -> tuple[float, float]:
        """One control period: ``(u [V] at the slave, F_m [N] at the master)``.

        Args:
            m: Both sides' fresh sensors at t_k (each side only reads its own fields).
            acceleration_with: See :meth:`SlaveHalf.step`.
        """
        t, fwd, bwd = m.t, self.link.forward, self.link.backward
        fwd.send(t, self.master.packet(t, m.xm, m.xm_dot, m.Fh))
        got = fwd.receive(t)
        u, back = self.slave.step(t, got, fwd.fresh, m, acceleration_with)
        bwd.send(t, back)
        back = self.received(bwd.receive(t), bwd.fresh, t)
        f_m = self.master.force(back, bwd.fresh, m.xm, m.xm_dot, m.Fh)
        self.energy.end_sample()
        return u, f_m

    def received(self, back: SlavePacket | None, fresh: bool, t: float) -> SlavePacket | None:
        """The slave packet the master uses at time ``t`` [s]: the newest received (held); a
        subclass may predict it to ``t`` (``benchmarks/thesis_link_rig.py`` does)."""
        return back

    def report(self) -> dict[str, object]:
        """The ``passivity`` JSON object."""
        return self.energy.report(self.passivity.method)
