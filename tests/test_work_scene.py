"""The generated live-line work scenes (arm + hot stick + tool head + live-line structures)."""

from __future__ import annotations

import mujoco
import pytest

from hapto_sim.assets.work_scene import READY_POSE, TOOLS, scene_xml
from hapto_sim.paths import MODELS_DIR
from hapto_sim.scenes import load_scene


@pytest.mark.parametrize("tool", TOOLS)
def test_committed_scene_matches_the_generator(tool: str) -> None:
    path = MODELS_DIR / "liveline" / f"scene_{tool}.xml"
    assert path.read_text() == scene_xml(tool), (
        f"{path} is stale: run `python -m hapto_sim.assets.work_scene`"
    )


@pytest.mark.parametrize("tool", TOOLS)
def test_work_scene_starts_clear_of_the_hardware(tool: str) -> None:
    scene = load_scene(MODELS_DIR / "liveline" / f"scene_{tool}.xml")
    try:
        m, d = scene.model, scene.data
        assert scene.hydraulics is not None and len(scene.hydraulics.names) == 6
        assert list(d.qpos[:6]) == pytest.approx(READY_POSE)
        assert d.ncon == 0
        site = scene.tool_tip_site
        assert m.site(site).name == f"{tool}_tool_tip"
        # In front of the string (x = 2.6 m), at work height.
        assert 2.1 < d.site_xpos[site][0] < 2.5
        assert 1.2 < d.site_xpos[site][2] < 1.8
        for name in ("upper_pin_axis", "lower_socket_target", "nut_center"):
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) >= 0
    finally:
        scene.close()
