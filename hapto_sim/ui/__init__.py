"""Browser user interface: a MuJoCo model mirrored into a viser scene, and test helpers.

:class:`MujocoSceneView` adds a model's visual geoms to a :class:`viser.ViserServer` and keeps
the moving bodies' poses in step with an :class:`mujoco.MjData`. ``hapto_sim.ui.browser`` (not
imported here, since it needs Playwright) drives headless Chromium for the browser tests.
"""

from hapto_sim.ui.mujoco_scene import GeomNode, MujocoSceneView, geom_rgba, geom_trimesh

__all__ = ["GeomNode", "MujocoSceneView", "geom_rgba", "geom_trimesh"]
