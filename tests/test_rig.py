"""The 1-DOF bilateral rig in MuJoCo under the three Chapter 5 controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hapto_sim.control import (
    FORCE_MODE_INITIAL_STATE_5_40,
    force_state_to_plant,
    make_controller,
)
from hapto_sim.exceptions import InvalidParameter
from hapto_sim.rig.experiment import RECORDED, RigResult, run_rig, static_equilibrium
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.reference import simulate_reference
from hapto_sim.rig.sim import STATE_NAMES, RigConfig

#: Scale of each plant state for the "within 0.5 %" comparisons of states whose equilibrium is 0.
SCALES = {"xs": 0.02, "xs_dot": 0.01, "PL": 4e6, "xsp": 1e-5, "xm": 0.02, "xm_dot": 0.01}

X0_5_40 = tuple(force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, 1.0))
ZERO = (0.0,) * 6


def _run(
    name: str, ks: float, x0: tuple[float, ...], *, kind: str = "step", contact_at=None
) -> RigResult:
    params = RigParams(env_stiffness=ks)
    return run_rig(
        make_controller(name, None, params),
        RigConfig(params=params, contact_at=contact_at),
        OperatorInput(kind, 0.4, 0.13),
        duration=10.0,
        x0=x0,
    )


def _assert_at_equilibrium(result: RigResult, rel: float = 0.005) -> None:
    for key in STATE_NAMES:
        final, eq = result.final_state[key], result.equilibrium[key]
        tol = rel * max(abs(eq), SCALES[key])
        assert abs(final - eq) <= tol, f"{key}: final {final} vs equilibrium {eq} (tol {tol})"


def test_force_mode_reaches_5_41_from_5_40() -> None:
    result = _run("force", 125e3, X0_5_40)
    _assert_at_equilibrium(result)
    # (5.41): x_s = 20 mm, P_L = 39.5e5 Pa.
    assert result.equilibrium["xs"] == pytest.approx(0.020)
    assert result.equilibrium["PL"] == pytest.approx(39.5e5, rel=1e-3)


def test_free_mode_reaches_5_99_from_rest() -> None:
    result = _run("free", 0.0, ZERO)
    _assert_at_equilibrium(result)
    assert result.equilibrium["xs"] == pytest.approx(0.040)
    assert result.equilibrium["xm"] == pytest.approx(0.040)


def test_combined_mode_free_motion_reaches_5_141() -> None:
    result = _run("combined", 0.0, ZERO)
    _assert_at_equilibrium(result)
    assert result.equilibrium["xs"] == pytest.approx(0.040)


def test_combined_mode_in_contact_reaches_5_113_to_5_115() -> None:
    result = _run("combined", 125e3, ZERO)
    _assert_at_equilibrium(result)
    eq = result.equilibrium
    # Remark 1: the steady offset x_m − x_s = (K_p2/K_p1)(k_s/A)·x_s.
    g = result.controller.gains
    offset = (g.K_p2 / g.K_p1) * (125e3 / 6.33e-4) * eq["xs"]
    assert eq["xm"] - eq["xs"] == pytest.approx(offset, rel=1e-6)
    assert eq["xm"] - eq["xs"] < 3e-3  # (5.142): steady error < 3 mm


def test_combined_mode_making_contact_at_20_mm() -> None:
    result = _run("combined", 125e3, ZERO, contact_at=0.02)
    _assert_at_equilibrium(result)
    assert result.final_state["xs"] > 0.02
    fl = result.arrays["Fl"]
    assert np.all(fl[result.arrays["xs"] <= 0.02] == 0.0)


def test_numeric_equilibrium_matches_the_closed_forms() -> None:
    params = RigParams()
    for name in ("force", "combined"):
        c = make_controller(name, None, params)
        closed = c.equilibrium(0.4, 125e3)
        # Contact at 0 is the in-contact spring for x_s > 0: the numeric solver must agree.
        numeric = static_equilibrium(c, 0.4, RigConfig(params=params, contact_at=0.0))
        for key in ("xs", "xm", "PL"):
            assert numeric[key] == pytest.approx(closed[key], rel=1e-9, abs=1e-12)


def test_force_mode_tracks_the_0_13_hz_sine() -> None:
    """Fig. 5.3: position error within ±0.05 mm and force error within ±0.025 N."""
    s = _run("force", 125e3, ZERO, kind="sine").summary()
    assert s["max_abs_position_error"] < 0.05e-3
    assert s["max_abs_force_error"] < 0.025


@pytest.mark.parametrize(
    ("name", "ks", "x0"),
    [("force", 125e3, X0_5_40), ("free", 0.0, ZERO), ("combined", 125e3, ZERO)],
)
def test_trajectory_agrees_with_an_independent_radau_integration(
    name: str, ks: float, x0: tuple[float, ...]
) -> None:
    params = RigParams(env_stiffness=ks)
    controller = make_controller(name, None, params)
    config = RigConfig(params=params)
    result = _run(name, ks, x0)

    from hapto_sim.control import RigMeasurement

    def law(t: float, s: tuple[float, ...], xs_ddot: float, fl: float) -> tuple[float, float]:
        xs, xs_dot, pl, xsp, xm, xm_dot = s
        return controller.control(
            RigMeasurement(t, xs, xs_dot, xs_ddot, pl, xsp, xm, xm_dot, 0.4, fl, ks)
        )

    t, ref = simulate_reference(config, law, lambda t: 0.4, x0, 10.0)
    xs = result.arrays["xs"]
    assert t.shape == xs.shape
    rel_rms = math.sqrt(np.mean((xs - ref[:, 0]) ** 2)) / math.sqrt(np.mean(ref[:, 0] ** 2))
    assert rel_rms < 0.005


def test_recorded_arrays_have_one_row_per_control_step() -> None:
    result = run_rig(
        make_controller("free"), RigConfig(params=RigParams(env_stiffness=0.0)),
        OperatorInput("ramp"), duration=0.5,
    )  # fmt: skip
    assert set(result.arrays) == set(RECORDED)
    for a in result.arrays.values():
        assert a.shape == (501,)
    assert np.allclose(np.diff(result.arrays["t"]), 1e-3)
    assert result.arrays["Fh"][-1] == pytest.approx(0.4 * 0.5 / 2.0)


def test_bad_rig_inputs_are_refused() -> None:
    with pytest.raises(InvalidParameter, match="piston_mass"):
        RigParams(piston_mass=-12.3)
    with pytest.raises(InvalidParameter, match="master_mass"):
        RigParams(master_mass=float("nan"))
    with pytest.raises(InvalidParameter, match="stroke"):
        RigConfig(contact_at=0.5)
    with pytest.raises(InvalidParameter, match="duration"):
        run_rig(make_controller("free"), RigConfig(), OperatorInput(), duration=-1.0)


@pytest.mark.parametrize(
    ("name", "ks", "x0"),
    [("force", 125e3, X0_5_40), ("combined", 125e3, ZERO), ("combined", 0.0, ZERO)],
)
def test_thesis_lyapunov_function_is_non_increasing_at_constant_input(
    name: str, ks: float, x0: tuple[float, ...]
) -> None:
    """(5.17) and (5.119) along 10 s constant-input runs of the 1 kHz MuJoCo loop.

    Allowed: increases below 1e-9 of V's largest value (round-off near V = 0). For scale: with
    the force law fed the previous step's ẍ_s instead of this step's, (5.17) rises by 1e-2
    of its largest value in the first milliseconds; the exact signal keeps it monotone.
    """
    result = _run(name, ks, x0)
    v = result.arrays["V"]
    assert v[0] > 0.0
    assert np.max(np.diff(v)) <= 1e-9 * np.max(np.abs(v))
    assert v[-1] < 1e-3 * v[0]
