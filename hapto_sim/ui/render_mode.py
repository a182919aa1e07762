"""Rendering that adapts to the browser: full quality on a GPU, a light mode for software WebGL.

Many office laptops, and CI, draw WebGL in software (SwiftShader, llvmpipe). The full mode there
(physically based materials, image-based lighting from an environment map, cascaded shadows)
runs at 5–10 frames/s at 1920×1080; the light mode at 40–50.

:data:`LIGHT` and :data:`FULL` say how each mode draws:

* **full:** viser's default lights with shadows and its environment map; round geoms with
  3 icosphere subdivisions and 32 segments.
* **light:** no environment map and no shadows; a hemisphere light and an ambient light beside
  viser's two directional lights, so faces turned away from the key light stay shaded, never
  black; round geoms with 1 subdivision and 12 segments (about half the triangles).

The page tells which renderer it has: :data:`WEBGL_PROBE_JS` runs in the page (viser's
``RunJavascriptMessage``), reads ``WEBGL_debug_renderer_info`` from a scratch canvas and stores
the renderer's name in the page's ``localStorage``, which the server then reads
(:func:`browser_renderer`). :func:`is_software_renderer` decides from that name.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import viser
from viser import _messages

#: localStorage key (viser prefixes it) under which the page stores its WebGL renderer.
RENDERER_KEY = "hapto_webgl_renderer"

#: Runs in the page: the unmasked WebGL renderer string into localStorage.
WEBGL_PROBE_JS = f"""
(() => {{
  let name = "";
  try {{
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) {{
      name = "no webgl";
    }} else {{
      const ext = gl.getExtension("WEBGL_debug_renderer_info");
      name = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL)
                        : gl.getParameter(gl.RENDERER));
      const lose = gl.getExtension("WEBGL_lose_context");
      if (lose) lose.loseContext();
    }}
  }} catch (err) {{
    name = "error: " + err;
  }}
  localStorage.setItem("viser-user:" + {json.dumps(RENDERER_KEY)}, name);
}})();
"""

_SOFTWARE = re.compile(r"swiftshader|llvmpipe|softpipe|software|basic render|no webgl", re.I)


def is_software_renderer(name: str | None) -> bool:
    """Whether a WebGL renderer name (``UNMASKED_RENDERER_WEBGL``) is a software rasteriser."""
    return bool(name) and _SOFTWARE.search(str(name)) is not None


def browser_renderer(client: viser.ClientHandle, timeout: float = 10.0) -> str | None:
    """The WebGL renderer of a client's page (blocks up to ``timeout`` [s]; None if unknown)."""
    # The probe and the read go down the same websocket in order: the probe runs first.
    client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=WEBGL_PROBE_JS))
    try:
        return client.local_storage.get_item(RENDERER_KEY, timeout=timeout)
    except (RuntimeError, TimeoutError):
        return None


@dataclass(frozen=True)
class RenderMode:
    """How the scene is drawn."""

    name: str
    """"full" or "light"."""
    shadows: bool
    """Cascaded shadows from the key light."""
    environment_map: bool
    """Image-based lighting (viser's default HDRI)."""
    fill_lights: bool
    """A hemisphere and an ambient light (so that no face is black without the HDRI)."""
    sphere_subdivisions: int
    """Icosphere subdivisions of spheres, ellipsoids and capsule caps."""
    cylinder_sections: int
    """Segments around cylinders, capsules and fixture tubes."""


FULL = RenderMode("full", True, True, False, 3, 32)
LIGHT = RenderMode("light", False, False, True, 1, 12)


class SceneLighting:
    """The scene's lights for a :class:`RenderMode` (scene-wide: every client sees them)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self._fill: list[viser.SceneNodeHandle] = []

    def apply(self, mode: RenderMode) -> None:
        """Switch the lights, shadows and environment map to ``mode``."""
        scene = self.server.scene
        scene.configure_default_lights(enabled=True, cast_shadow=mode.shadows)
        if mode.environment_map:
            scene.configure_environment_map("warehouse")
        else:
            scene.configure_environment_map(None)
        for h in self._fill:
            h.remove()
        self._fill = []
        if mode.fill_lights:
            self._fill = [
                scene.add_light_hemisphere(
                    "/lights/hemisphere",
                    sky_color=(255, 255, 255),
                    ground_color=(150, 140, 130),
                    intensity=1.6,
                ),
                scene.add_light_ambient("/lights/ambient", intensity=0.5),
            ]
