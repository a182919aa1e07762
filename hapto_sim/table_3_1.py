"""Table 3.1 of the thesis: the parameters of the 1-DOF bilateral test rig (Fig. 3.5), in one place.

Every default that comes from Table 3.1 (``RigParams``, the hydraulic ``SupplyParams``,
``ValveParams`` and ``rig_cylinder``, the haptic device's mass, the ``hapto-sim rig`` CLI, the
stiction probe) reads it from here; ``models/rig/rig.xml`` writes the same numbers into MJCF,
and ``tests/test_table_3_1.py`` checks the compiled model against this module. SI units; this
module imports nothing, so every package may use it.
"""

from __future__ import annotations

SUPPLY_PRESSURE = 17.2e6
"""P_s, supply pressure [Pa] (2500 psi)."""
PISTON_MASS = 12.3
"""m_s, piston and rod [kg]."""
VISCOUS_DAMPING = 250.0
"""d, viscous damping of the piston [N·s/m]."""
PISTON_AREA = 6.33e-4
"""A, piston area [m²]."""
COMPLIANCE = 2e-13
"""C ≈ V_t/(4β), hydraulic compliance of (3.10) [m⁵/N]."""
DISCHARGE_COEFFICIENT = 0.6
"""c_d, orifice discharge coefficient [-]."""
FLUID_DENSITY = 847.15
"""ρ, oil density [kg/m³]."""
AREA_GRADIENT = 0.02075
"""w, orifice area gradient [m²/m]."""
SPOOL_GAIN = 2.79e-5
"""k_sp, spool position per volt [m/V]."""
VALVE_TIME_CONSTANT = 0.03
"""τ, spool time constant of (3.11) [s]."""
ENV_STIFFNESS = 125e3
"""k_s, environment (spring) stiffness [N/m]."""
MASTER_MASS = 0.545
"""m_m, haptic device plus operator's arm [kg]."""
MASTER_DAMPING = 2.0
"""k_d, master damping [N·s/m]."""
ARM_STIFFNESS = 10.0
"""k_h, operator-arm stiffness [N/m]."""
