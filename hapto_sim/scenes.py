"""Loading any scene of the project with its hydraulic actuators attached.

A scene's hydraulic actuators (declared with the ``hydraulic`` default class, see
:mod:`hapto_sim.hydraulics.adapter`) get their parameters from a ``hydraulics.toml``
(:mod:`hapto_sim.hydraulics.config`): the one beside the scene file if there is one, else the
first ``models/*/hydraulics.toml`` that names every hydraulic actuator of the scene (the arm's
file serves every scene that includes the arm). The rig's single ``valve`` actuator takes the
Table 3.1 cylinder of :class:`hapto_sim.rig.sim.RigConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco

from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import ActuatorParams, HydraulicActuators, compile_model
from hapto_sim.hydraulics.adapter import ACT_DIM
from hapto_sim.hydraulics.config import load_actuator_params
from hapto_sim.paths import MODELS_DIR
from hapto_sim.validation import regular_file

#: Sites that mark a tool tip, most specific first.
TOOL_TIP_SITES: tuple[str, ...] = ("tool_tip", "tool_mount")


@dataclass
class Scene:
    """A compiled scene, its data, and its hydraulic actuators (None if it has none)."""

    path: Path
    model: mujoco.MjModel
    data: mujoco.MjData
    hydraulics: HydraulicActuators | None

    @property
    def tool_tip_site(self) -> int | None:
        """Id of the tool-tip site (a tool head's ``tool_tip``, else the stick's ``tool_mount``),
        or None for scenes without an arm. Prefixed names from attached tools count too."""
        names = [self.model.site(i).name for i in range(self.model.nsite)]
        for wanted in TOOL_TIP_SITES:
            for i, name in enumerate(names):
                if name == wanted or name.endswith("/" + wanted) or name.endswith("_" + wanted):
                    return i
        return None

    def reset(self, *, hold: bool = True) -> None:
        """Reset to the ``home`` keyframe if there is one; with ``hold``, set the hydraulic
        pressures that hold that pose (closed valves), else zero actuator force."""
        mujoco.mj_resetData(self.model, self.data)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        if self.hydraulics is not None:
            if hold:
                self.hydraulics.hold_pose(self.data)
            else:
                self.hydraulics.reset(self.data)
        mujoco.mj_forward(self.model, self.data)

    def close(self) -> None:
        if self.hydraulics is not None:
            self.hydraulics.close()


def hydraulic_actuator_names(model: mujoco.MjModel) -> list[str]:
    """Names of the actuators declared as hydraulic (user dynamics with 4 activations)."""
    return [
        model.actuator(i).name
        for i in range(model.nu)
        if model.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_USER
        and model.actuator_actnum[i] == ACT_DIM
    ]


def find_actuator_params(scene_path: Path, names: list[str]) -> dict[str, ActuatorParams]:
    """Parameters for the hydraulic actuators ``names`` of the scene at ``scene_path``.

    Raises:
        InvalidInput: no parameter file names them all (the message lists what is missing).
    """
    if not names:
        return {}
    candidates = [scene_path.parent / "hydraulics.toml"]
    candidates += sorted(p for p in MODELS_DIR.glob("*/hydraulics.toml") if p not in candidates)
    for path in candidates:
        if not path.is_file():
            continue
        params = load_actuator_params(path)
        if all(n in params for n in names):
            return {n: params[n] for n in names}
    if names == ["valve"]:
        from hapto_sim.rig.sim import RigConfig

        return {"valve": RigConfig().cylinder()}
    raise InvalidInput(
        f"{scene_path}: no hydraulics.toml gives parameters for the hydraulic actuators "
        f"{', '.join(names)} (looked beside the scene and in {MODELS_DIR}/*/)"
    )


def load_scene(path: str | Path) -> Scene:
    """Compile the scene at ``path`` and attach its hydraulic actuators.

    Raises:
        InvalidInput: the file is missing, does not compile, or lacks hydraulic parameters.
    """
    path = regular_file(path, "scene file")
    model = compile_model(path)
    names = hydraulic_actuator_names(model)
    params = find_actuator_params(path, names)
    hydraulics = HydraulicActuators(model, params) if params else None
    scene = Scene(path=path, model=model, data=mujoco.MjData(model), hydraulics=hydraulics)
    scene.reset()
    return scene
