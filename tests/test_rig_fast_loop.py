"""The compiled rig loop (hapto_sim.rig.fast_loop) against run_rig's Python loop.

The C loop repeats the Python loop's operations in the same order, so a run must give bitwise the
same recorded arrays either way; where it does not apply it must say why and leave the Python
loop to run.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapto_sim.control import make_controller
from hapto_sim.control.bilateral_gains import FreeMotionGains
from hapto_sim.exceptions import SimulationDiverged
from hapto_sim.hydraulics import installed
from hapto_sim.rig import fast_loop
from hapto_sim.rig.experiment import default_initial_state, run_rig
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.params import RigParams
from hapto_sim.rig.sim import RigConfig

pytestmark = pytest.mark.skipif(
    not fast_loop.available(), reason=f"compiled rig loop not built: {fast_loop._load_error}"
)


@pytest.mark.parametrize(
    ("name", "ks", "kind", "contact_at", "integrator"),
    [
        ("force", 125e3, "step", None, "semi-implicit"),  # this step's exact acceleration
        ("force", 125e3, "sine", None, "rk4"),
        ("free", 0.0, "sine", None, "semi-implicit"),
        ("combined", 125e3, "ramp", 0.005, "semi-implicit"),  # free, then contact
    ],
)
def test_compiled_rig_loop_is_bitwise_the_python_loop(
    name: str, ks: float, kind: str, contact_at: float | None, integrator: str
) -> None:
    params = RigParams(env_stiffness=ks)
    config = RigConfig(params=params, contact_at=contact_at, integrator=integrator)  # type: ignore[arg-type]
    controller = make_controller(name, None, params)
    x0 = default_initial_state(controller, kind)
    seen: list[list[float]] = [[], []]
    runs = [
        run_rig(
            controller,
            config,
            OperatorInput(kind, 0.4, 0.5),
            duration=2.5,
            x0=x0,
            compiled=compiled,
            progress=seen[i].append,
        )
        for i, compiled in enumerate((True, False))
    ]
    fast, ref = runs
    assert fast.arrays.keys() == ref.arrays.keys()
    for key, value in fast.arrays.items():
        assert np.array_equal(value, ref.arrays[key]), key
    assert np.ptp(fast.arrays["xs"]) > 1e-4  # the rig did move
    assert fast.summary()["stable"] == ref.summary()["stable"]
    assert seen[0] == seen[1] == [0.0, 1000 / 2500, 2000 / 2500]  # progress each second


def test_falls_back_with_a_reason() -> None:
    force = make_controller("force")
    with installed():
        assert fast_loop.why_not(force, True, False) is None
        assert fast_loop.why_not(force, False, False) == "estimated or regressed measurements"
        assert fast_loop.why_not(force, True, True) == "a link is configured"
    assert fast_loop.why_not(force, True, False) == (
        "the compiled hydraulic callback is not installed"
    )


def test_divergence_raises_as_the_python_loop() -> None:
    gains = FreeMotionGains(K_p3=5e7)  # a master spring that blows the master force up
    errors = []
    for compiled in (True, False):
        with pytest.raises(SimulationDiverged) as info:
            run_rig(
                make_controller("free", gains),
                RigConfig(),
                OperatorInput("step", 40.0),
                duration=1.0,
                compiled=compiled,
            )
        errors.append(str(info.value))
    assert errors[0] == errors[1]
    assert "master_force" in errors[0]
