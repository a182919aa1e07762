"""Linearised stability with Padé delays (teleop/delay_stability.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hapto_sim.control import linear_stability, make_controller
from hapto_sim.rig.params import RigParams
from hapto_sim.teleop.delay_stability import critical_round_trip, max_real_part, pade_delay


def test_pade_delay_matches_the_exponential_at_low_frequency() -> None:
    a, b, c, d = pade_delay(0.1, 4)
    for w in (0.1, 1.0, 10.0):
        h = (c @ np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b) + d)[0, 0]
        assert h == pytest.approx(np.exp(-1j * w * 0.1), abs=1e-6 if w < 10 else 1e-3)


@pytest.mark.parametrize("name", ["force", "free", "combined"])
def test_zero_delay_is_the_thesis_linearisation(name: str) -> None:
    ks = 0.0 if name == "free" else 125e3
    c = make_controller(name, None, RigParams(env_stiffness=ks))
    expected = linear_stability(c, 0.4, ks).max_real_eigenvalue
    assert max_real_part(c, 0.0, 0.4, ks) == pytest.approx(expected, rel=1e-6)
    assert max_real_part(c, 1e-6, 0.4, ks) == pytest.approx(expected, rel=1e-3)


def test_combined_mode_loses_stability_between_the_simulated_bounds() -> None:
    """The plain combined mode is stable at 100 ms round trip and not at 500 ms in the
    simulation (benchmarks/delay_sweep.py); the linearised estimate lies between."""
    c = make_controller("combined", None, RigParams(env_stiffness=125e3))
    rt = critical_round_trip(c, 0.4, 125e3)
    assert rt is not None and 0.1 < rt < 0.5
    assert max_real_part(c, 0.9 * rt, 0.4, 125e3) < 0.0 < max_real_part(c, 1.1 * rt, 0.4, 125e3)
