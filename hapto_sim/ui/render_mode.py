"""Rendering that adapts to the browser: full quality on a GPU, a light mode for software WebGL.

Many office laptops, and CI, draw WebGL in software (SwiftShader, llvmpipe). There, at
1920×1080, the pixels are most of the cost: SwiftShader's time grows with the lit pixels drawn
(viser's canvas would be 4× multisampled; on software WebGL the page's start-up script,
:mod:`hapto_sim.ui.client_page`, creates it without, which halves that time), and the display
compositor stretches the canvas to the 3D view (7–8 ms a frame with the panel docked beside
it, whatever the scene); then draw calls of lit meshes, triangles (about 2 µs each) and the
page's own main thread (panel and plot updates, pose messages).
``benchmarks/browser_floor.py`` measures what an empty page, a cleared canvas with a panel and
the trainer cost, per Chromium process.

:data:`LIGHT` and :data:`FULL` say how each mode draws:

* **full:** viser's default lights with shadows and its environment map; round geoms with
  3 icosphere subdivisions and 32 segments; full resolution; panel at 10 Hz, poses at 60 Hz.
* **light:** no environment map and no shadows; a hemisphere light and an ambient light beside
  viser's two directional lights, so faces turned away from the key light stay shaded, never
  black; round geoms with 1 subdivision and 12 segments, every mesh decimated to at most 150
  triangles, a body's opaque geoms merged into one mesh with the colours on its vertices (one
  draw call per body), the floor drawn unlit in the shade the lights give it (a flat floor is
  one shade anyway); the hand gizmo without plane handles; a 3D resolution that adapts to hold
  36 frames/s, 30 with a fifth to spare (:func:`render_scale_js`, between a fifth and full
  size: a fifth draws 4–7 frames/s more than a quarter here); panel and plots at 2.5 Hz, poses
  at 30 Hz.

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

#: A JavaScript function, ``(getContext) => name``: the unmasked WebGL renderer string of a
#: scratch canvas, made with ``getContext`` (``HTMLCanvasElement.prototype.getContext``).
RENDERER_NAME_JS = """(getContext) => {
  let name = "";
  try {
    const gl = getContext.call(document.createElement("canvas"), "webgl");
    if (!gl) {
      name = "no webgl";
    } else {
      const ext = gl.getExtension("WEBGL_debug_renderer_info");
      name = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL)
                        : gl.getParameter(gl.RENDERER));
      const lose = gl.getExtension("WEBGL_lose_context");
      if (lose) lose.loseContext();
    }
  } catch (err) {
    name = "error: " + err;
  }
  return name;
}"""

#: Runs in the page: the unmasked WebGL renderer string into localStorage.
WEBGL_PROBE_JS = f"""
(() => {{
  const name = ({RENDERER_NAME_JS})(HTMLCanvasElement.prototype.getContext);
  localStorage.setItem("viser-user:" + {json.dumps(RENDERER_KEY)}, name);
}})();
"""

#: WebGL renderer names (``UNMASKED_RENDERER_WEBGL``) of software rasterisers, case-insensitive
#: (also used by the page's start-up script, :mod:`hapto_sim.ui.client_page`).
SOFTWARE_RENDERER_PATTERN = r"swiftshader|llvmpipe|softpipe|software|basic render|no webgl"
_SOFTWARE = re.compile(SOFTWARE_RENDERER_PATTERN, re.I)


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
    min_render_scale: float = 1.0
    """Lowest 3D resolution, as a fraction of the canvas' pixel size (1: always full)."""
    start_render_scale: float = 1.0
    """3D resolution the page starts at (the controller then adapts it)."""
    target_fps: float = 36.0
    """Frames per second the render scale is adapted to hold [1/s]: 30 with a fifth to spare,
    so that a busy moment still draws 30 (it is raised above 1.4 × this, 50)."""
    merge_geoms: bool = False
    """One mesh per body and colour (fewer draw calls), see
    :class:`~hapto_sim.ui.mujoco_scene.MujocoSceneView`."""
    vertex_colours: bool = False
    """With :attr:`merge_geoms`, one mesh per body for its opaque geoms of every colour, the
    colours on its vertices (one draw call per body)."""
    unlit_planes: bool = False
    """Opaque planes (the floor) drawn unlit in their lit shade (see
    :class:`~hapto_sim.ui.mujoco_scene.MujocoSceneView`)."""
    gizmo_planes: bool = True
    """The hand gizmo's plane handles (drag in two axes at once); without them it is three
    arrows (6 draw calls fewer)."""
    material: str = "standard"
    """viser's mesh material: "standard" (physically based), "toon3" or "toon5"."""
    max_mesh_faces: int | None = None
    """Triangles per mesh at most (decimated above; None: as built)."""
    scene_rate: float = 60.0
    """Pose updates sent to the page per second at most [Hz] (each costs the page's main
    thread a message to decode)."""
    panel_rate: float = 10.0
    """Panel text and plot updates per second at most [Hz] (a 10 Hz panel with its three
    plots costs software-WebGL pages about half a core)."""


FULL = RenderMode("full", True, True, False, 3, 32)
LIGHT = RenderMode(
    "light",
    shadows=False,
    environment_map=False,
    fill_lights=True,
    sphere_subdivisions=1,
    cylinder_sections=12,
    min_render_scale=0.2,
    start_render_scale=0.5,
    merge_geoms=True,
    vertex_colours=True,
    unlit_planes=True,
    gizmo_planes=False,
    max_mesh_faces=150,
    scene_rate=30.0,
    panel_rate=2.5,
)


#: Name of the page's render-scale controller object (``window.<name>``), see
#: :func:`render_scale_js`.
RENDER_SCALE_OBJECT = "__haptoRenderScale"


def render_scale_js(mode: RenderMode) -> str:
    """JavaScript that makes the page hold ``mode.target_fps`` by scaling its 3D resolution.

    Dynamic resolution, as game engines do it: the canvas keeps its size on the page, but the
    scene is drawn into a drawing buffer of ``scale`` × its pixel size and stretched onto it.
    The page times its own renders (three.js calls ``info.reset()`` at the start of each one).
    From the intervals between consecutive renders (a gap over 0.9 s is an idle scene, not a
    slow one: viser renders on demand), over at least 4 frames or 1.5 s of them, it lowers the
    scale by up to 25 % when it draws fewer than ``target_fps``, and raises it by 10 % after
    2 s above 1.4 × ``target_fps``, within [``min_render_scale``, 1]. The scale is set through
    viser's ``fixedDpr`` setting, which also switches viser's own 0.75–1 adaptive pixel ratio
    off.
    Picking is unaffected: pointer events are mapped from CSS pixels.

    The controller is ``window.__haptoRenderScale`` (``scale``, ``fps``, ``renders``,
    ``changes``); running the script again replaces it. With ``min_render_scale`` = 1 the page
    draws at full resolution and viser's own adaptation is restored.
    """
    config = json.dumps(
        {
            "min": mode.min_render_scale,
            "target": mode.target_fps,
            "start": mode.start_render_scale,
        }
    )
    return f"""
(() => {{
  const cfg = {config};
  const old = window.{RENDER_SCALE_OBJECT};
  if (old && old.stop) old.stop();
  const st = {{scale: 1, fps: null, renders: 0, changes: 0, min: cfg.min, target: cfg.target,
              available: false, stop: () => {{ st.stopped = true; }}}};
  window.{RENDER_SCALE_OBJECT} = st;
  let tries = 0;
  const start = () => {{
  const tp = window.__viserTestpoints;
  if (st.stopped) return;
  if (!(tp && tp.devSettings && tp.rendererInfo)) {{  // the canvas is not mounted yet
    if (++tries < 120) setTimeout(start, 250);
    return;
  }}
  st.available = true;
  const info = tp.rendererInfo;
  const dpr = () => window.devicePixelRatio || 1;
  const apply = (s) => {{
    st.scale = Math.round(s * 1000) / 1000;
    tp.devSettings.set({{fixedDpr: st.scale >= 1 ? null : st.scale * dpr()}});
  }};
  if (cfg.min >= 1) {{ apply(1); return; }}
  // Time every render: three.js calls info.reset() when a frame starts. A gap over 0.9 s
  // is an idle scene (viser renders on demand), not a slow one.
  const reset = info.reset;
  let gaps = [], last = null;
  info.reset = function () {{
    const now = performance.now();
    st.renders++;
    if (last !== null && now - last < 900) gaps.push(now - last);
    last = now;
    return reset.apply(this, arguments);
  }};
  apply(cfg.start);
  let fastSince = null, lastChange = performance.now();
  const timer = setInterval(() => {{
    const now = performance.now();
    const busy = gaps.reduce((a, b) => a + b, 0);
    if (gaps.length < 4 && busy < 1500) return;  // not enough frames to judge yet
    const n = gaps.length;
    gaps = [];
    if (n < 2) {{ fastSince = null; return; }}
    const fps = 1000 * n / busy;
    st.fps = Math.round(fps * 10) / 10;
    if (fps < cfg.target && st.scale > cfg.min && now - lastChange > 900) {{
      apply(Math.max(cfg.min, st.scale * Math.max(0.75, Math.sqrt(fps / cfg.target))));
      st.changes++; lastChange = now; fastSince = null;
    }} else if (fps > 1.4 * cfg.target && st.scale < 1) {{
      if (fastSince === null) fastSince = now;
      if (now - fastSince > 2000 && now - lastChange > 2000) {{
        apply(Math.min(1, st.scale * 1.1)); st.changes++; lastChange = now; fastSince = null;
      }}
    }} else {{
      fastSince = null;
    }}
  }}, 250);
  st.stop = () => {{ clearInterval(timer); info.reset = reset; }};
  }};
  start();
}})();
"""


def apply_render_scale(client: viser.ClientHandle, mode: RenderMode) -> None:
    """Start (or replace) the page's render-scale controller for ``mode``."""
    client._websock_connection.queue_message(
        _messages.RunJavascriptMessage(source=render_scale_js(mode))
    )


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
