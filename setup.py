"""Build of the optional compiled fast paths: the hydraulic callback
(hapto_sim/hydraulics/_kernel.c), the teleoperation loop's whole step
(hapto_sim/teleop/_fast_step.c), the bilateral rig's closed loop (hapto_sim/rig/_rig_loop.c),
a mesh region's nearest-point query (hapto_sim/virtual_fixtures/_mesh_query.c), the per-block
arithmetic of the task predicates (hapto_sim/tasks/_judge.c) and the session log's observation
records (hapto_sim/logs/_splice.c).

Everything else about the package is declared in pyproject.toml. The extensions are plain C,
loaded with ctypes (through hapto_sim.native, each by its module), and need only the
MuJoCo C headers, which the ``mujoco`` wheel ships in ``mujoco/include`` (``mj_step`` is reached
through a pointer from the loaded ``mujoco`` package, so nothing links against libmujoco). They are
optional: if they cannot be built the install still succeeds and hapto_sim runs its Python code.
"""

from __future__ import annotations

import importlib.util
import os
import sys

from setuptools import Extension, setup


def _mujoco_include() -> list[str]:
    """The MuJoCo header directory of the installed ``mujoco`` package (not imported)."""
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        print("hapto_sim: mujoco not found at build time; _kernel will not build", file=sys.stderr)
        return []
    include = os.path.join(list(spec.submodule_search_locations)[0], "include")
    return [include] if os.path.isdir(os.path.join(include, "mujoco")) else []


_unix = os.name != "nt"


def _extension(name: str, source: str) -> Extension:
    return Extension(
        name,
        sources=[source],
        depends=["hapto_sim/hydraulics/_kernel_params.h"],
        include_dirs=_mujoco_include(),
        # Bitwise agreement with the Python reference: no FMA contraction, no fast-math.
        extra_compile_args=["-std=c99", "-O2", "-ffp-contract=off", "-fvisibility=hidden"]
        if _unix
        else ["/O2", "/fp:precise"],
        libraries=["m"] if _unix else [],
        optional=True,
    )


setup(
    ext_modules=[
        _extension("hapto_sim.hydraulics._kernel", "hapto_sim/hydraulics/_kernel.c"),
        _extension("hapto_sim.teleop._fast_step", "hapto_sim/teleop/_fast_step.c"),
        _extension("hapto_sim.rig._rig_loop", "hapto_sim/rig/_rig_loop.c"),
        _extension(
            "hapto_sim.virtual_fixtures._mesh_query", "hapto_sim/virtual_fixtures/_mesh_query.c"
        ),
        _extension("hapto_sim.tasks._judge", "hapto_sim/tasks/_judge.c"),
        _extension("hapto_sim.logs._splice", "hapto_sim/logs/_splice.c"),
    ]
)
