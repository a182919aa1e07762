"""Stiction that holds: creep below breakaway and the breakaway force of the stick–slip model.

    python benchmarks/stiction_hold.py [--json]

On the rig's piston (12.3 kg) with the rig's friction (F_S = 1000 N, F_C = 500 N), valve closed
and the oil made soft so that the probe's force stays on the friction
(:mod:`hapto_sim.hydraulics.stiction_probe`):

- ``creep_um_per_s``: mean piston speed [µm/s] over 2 s after 0.5 s of settling, under a
  hydraulic force of 0.25, 0.5 and 0.9·F_S (target ≤ 1 µm/s; MuJoCo's soft friction loss, which
  the project used before, crept at 20, 41 and 73 µm/s);
- ``breakaway_ratio``: the force of a 200 N/s ramp at which the piston first exceeds 1 mm/s,
  over F_S (target within 2 % of 1).
"""

from __future__ import annotations

import argparse

from _common import emit

from hapto_sim.hydraulics.stiction_probe import PROBE_FRICTION, breakaway_force, creep_velocity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="one JSON line")
    args = parser.parse_args()
    creep = {str(r): abs(creep_velocity(r)) * 1e6 for r in (0.25, 0.5, 0.9)}
    result: dict[str, object] = {
        "creep_um_per_s": creep,
        "breakaway_ratio": breakaway_force() / PROBE_FRICTION.static,
        "static_force_n": PROBE_FRICTION.static,
    }
    emit(result, args.json)


if __name__ == "__main__":
    main()
