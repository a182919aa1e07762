"""Every models/**/scene*.xml: opens as MuJoCo's viewer would, and steps 5 s under random valves
with the hydraulic actuators installed, with no MuJoCo warning and no NaN."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

from hapto_sim.cli.run import simulate
from hapto_sim.exceptions import InvalidInput
from hapto_sim.hydraulics import callbacks
from hapto_sim.paths import MODELS_DIR
from hapto_sim.scenes import find_actuator_params, hydraulic_actuator_names, load_scene

SCENES = sorted(MODELS_DIR.glob("**/scene*.xml"))


def test_there_are_scenes() -> None:
    names = {p.relative_to(MODELS_DIR).as_posix() for p in SCENES}
    assert {"arm/scene.xml", "rig/scene.xml", "rig/scene_free.xml"} <= names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.relative_to(MODELS_DIR).as_posix())
def test_scene_loads_like_the_mujoco_viewer(path: Path, tmp_path: Path) -> None:
    """``python -m mujoco.viewer --mjcf=PATH`` loads with ``MjModel.from_xml_path`` and no
    hapto_sim callbacks; includes and assets must resolve from any working directory."""
    assert not callbacks.is_installed()
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        model = mujoco.MjModel.from_xml_path(str(path.resolve()))
    finally:
        os.chdir(cwd)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data)


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.relative_to(MODELS_DIR).as_posix())
def test_scene_steps_5_s_under_random_valves(path: Path) -> None:
    scene = load_scene(path)
    try:
        summary = simulate(scene, 5.0, "random", seed=3)
    finally:
        scene.close()
    assert summary["warnings"] == 0
    assert summary["nan"] is False


def test_arm_holds_its_pose_with_closed_valves() -> None:
    scene = load_scene(MODELS_DIR / "arm" / "scene.xml")
    try:
        summary = simulate(scene, 10.0, "hold")
    finally:
        scene.close()
    assert summary["tool_tip_drift"] < 1e-3


def test_missing_hydraulic_parameters_are_named(tmp_path: Path) -> None:
    xml = tmp_path / "scene.xml"
    xml.write_text(
        "<mujoco><worldbody><body><joint name='j' type='hinge'/><geom size='.1'/></body>"
        "</worldbody><actuator><general name='mystery' joint='j' dyntype='user' actdim='6' "
        "gaintype='fixed' gainprm='1' biastype='none' actearly='true'/></actuator></mujoco>"
    )
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert hydraulic_actuator_names(model) == ["mystery"]
    with pytest.raises(InvalidInput, match="mystery"):
        find_actuator_params(xml, ["mystery"])


def test_run_cli_json_contract() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "run", str(MODELS_DIR / "arm" / "scene.xml"),
         "--duration", "1", "--valves", "random", "--seed", "4", "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"warnings", "nan", "tool_tip_drift", "realtime_factor"} <= set(out)
    assert out["warnings"] == 0 and out["nan"] is False
    assert out["tool_tip_drift"] > 0.01  # random valves do move the arm


def test_run_cli_bad_scene_exits_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "run", str(tmp_path / "nope.xml")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "not found" in proc.stderr and "Traceback" not in proc.stderr
