"""Frames per second of the browser trainer in headless Chromium with software WebGL.

    python benchmarks/browser_fps.py [--json] [--seconds 5] [--size 1920x1080] [--task FILE]

Starts ``hapto-sim serve``'s app on a free port with a task (default ``tasks/a_loosen_nut.toml``),
opens it in Debian's Chromium (headless, SwiftShader), presses Start and, while the hand moves
(30 updates/s, so that the scene keeps changing), counts ``requestAnimationFrame`` callbacks
over ``--seconds`` in the mode the page picks by itself (light, on software WebGL), then in the
full mode, then a page drawing one full-screen quad (what the machine's software WebGL gives at
all). The issue's target is >= 30 frames/s at 1920x1080 in the mode the page picks. Not pinned
(Chromium runs its own processes); compare figures measured in one run.

Prints {fps_auto, mode_auto, fps_full, fps_reference, triangles_auto, triangles_full, load1}.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import numpy as np
from _common import emit

from hapto_sim.paths import TASKS_DIR
from hapto_sim.ui.app import ServeApp
from hapto_sim.ui.browser import HeadlessBrowser
from hapto_sim.ui.render_mode import LIGHT

TRIANGLES_JS = "() => window.__viserTestpoints.rendererInfo.render.triangles"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--seconds", type=float, default=5.0, help="counting window [s]")
    parser.add_argument("--size", default="1920x1080", help="viewport WxH [CSS px]")
    parser.add_argument("--task", default=str(TASKS_DIR / "a_loosen_nut.toml"))
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as logs:
        app = ServeApp(args.task, port=0, log_dir=logs, record=False).start()
        try:
            with HeadlessBrowser(viewport=(width, height), timeout_s=120.0) as browser:
                vp = browser.open_viser(app.url)
                deadline = time.monotonic() + 120.0
                while app.controller_id is None or app.render_mode is not LIGHT:
                    if time.monotonic() > deadline or app.renderers.get(app.controller_id or -1):
                        break  # a GPU page stays in the full mode
                    time.sleep(0.2)
                mode = app.render_mode.name
                vp.page.get_by_role("button", name="Start", exact=True).click()
                cid = app.controller_id
                rest = app.hand_world_position()

                def move(k: int) -> None:
                    s = k / 30.0
                    offset = 0.02 * np.array([math.sin(s), math.cos(s) - 1.0, 0.0])
                    app.on_hand_moved(cid, rest + offset)  # type: ignore[arg-type]

                vp.wait_frames(3)
                fps_auto = vp.frame_rate_while(move, args.seconds)
                tri_auto = vp.page.evaluate(TRIANGLES_JS)
                app.set_render_mode(None, mode != "light")  # the other mode
                vp.wait_frames(3)
                time.sleep(2.0)
                fps_other = vp.frame_rate_while(move, args.seconds)
                tri_other = vp.page.evaluate(TRIANGLES_JS)
                fps_reference = browser.reference_frame_rate(3.0)
        finally:
            app.stop()
    light_first = mode == "light"
    emit(
        {
            "size": args.size,
            "mode_auto": mode,
            "fps_auto": fps_auto,
            "fps_full": fps_other if light_first else fps_auto,
            "fps_light": fps_auto if light_first else fps_other,
            "fps_reference": fps_reference,
            "triangles_auto": tri_auto,
            "triangles_other": tri_other,
            "load1": os.getloadavg()[0],
        },
        args.json,
    )


if __name__ == "__main__":
    main()
