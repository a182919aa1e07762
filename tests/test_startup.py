"""Start-up cost: the CLI's parser and the rig command load neither trimesh nor scipy.spatial
(lazy imports), and ``--help`` does not load MuJoCo."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("trimesh", "scipy.spatial", "mujoco")


def _loaded(code: str) -> dict[str, bool]:
    report = f"print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))"
    probe = f"{code}\nimport json, sys\n{report}"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_parser_loads_no_heavy_module() -> None:
    loaded = _loaded("from hapto_sim.cli import build_parser\nbuild_parser()")
    assert loaded == {"trimesh": False, "scipy.spatial": False, "mujoco": False}


def test_rig_run_loads_neither_trimesh_nor_scipy_spatial() -> None:
    code = (
        "import contextlib, io\n"
        "from hapto_sim.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert main(['rig', '--controller', 'free', '--duration', '0.05', '--json']) == 0"
    )
    loaded = _loaded(code)
    assert loaded["mujoco"]  # it did simulate
    assert not loaded["trimesh"] and not loaded["scipy.spatial"]


def test_primitive_fixtures_do_not_load_trimesh() -> None:
    loaded = _loaded(
        "from hapto_sim.virtual_fixtures import SphereRegion, ForbiddenRegionFixture\n"
        "ForbiddenRegionFixture(SphereRegion((0, 0, 0), 0.1))"
    )
    assert not loaded["trimesh"]
    assert _loaded("from hapto_sim.virtual_fixtures import MeshRegion")["trimesh"]
