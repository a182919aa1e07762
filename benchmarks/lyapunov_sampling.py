"""How much (5.17) rises when the force law (5.2) is fed the previous step's ẍ_s, per period.

    python benchmarks/lyapunov_sampling.py [--json]

Force mode from the (5.40) start, F_h = 0.4 N step, 0.5 s, the law run once per physics step at
dt = 1, 0.5, 0.25 and 0.1 ms, with ẍ_s taken from the step before (what
``RigSim.slave_acceleration_with`` avoids). Prints the largest one-step increase of V, absolute
and relative to V's largest value: a sampled-data effect that vanishes as dt shrinks
(docs/bilateral-control.md).
"""

from __future__ import annotations

import argparse
from unittest import mock

import numpy as np
from _common import emit

import hapto_sim.rig.experiment as experiment
from hapto_sim.control import ForceModeController
from hapto_sim.control.bilateral import FORCE_MODE_INITIAL_STATE_5_40, force_state_to_plant
from hapto_sim.rig.inputs import OperatorInput
from hapto_sim.rig.sim import RigConfig, RigSim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line")
    args = parser.parse_args()
    controller = ForceModeController()
    x0 = tuple(force_state_to_plant(FORCE_MODE_INITIAL_STATE_5_40, controller.gains.K_ps))
    result: dict[str, object] = {}
    previous = lambda self, u: self.slave_acceleration()  # noqa: E731
    for dt in (1e-3, 5e-4, 2.5e-4, 1e-4):
        with (
            mock.patch.object(experiment, "CONTROL_PERIOD", dt),
            mock.patch.object(RigSim, "slave_acceleration_with", previous),
        ):
            run = experiment.run_rig(
                controller, RigConfig(timestep=dt), OperatorInput("step", 0.4, 0.13),
                duration=0.5, x0=x0,
            )  # fmt: skip
        v = run.arrays["V"]
        rise = float(np.max(np.diff(v)))
        result[f"dt_{dt * 1e3:g}ms_max_increase"] = rise
        result[f"dt_{dt * 1e3:g}ms_relative"] = rise / float(np.max(v))
    emit(result, args.json)


if __name__ == "__main__":
    main()
