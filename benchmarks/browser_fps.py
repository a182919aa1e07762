"""Frames per second of the browser trainer in headless Chromium with software WebGL.

    python benchmarks/browser_fps.py [--json] [--seconds 5] [--size 1920x1080] [--task FILE]
                                     [--warmup 8] [--other]

Starts ``hapto-sim serve``'s app on a free port with a task (default ``tasks/a_loosen_nut.toml``),
opens it in Debian's Chromium (headless, SwiftShader), presses Start and, while the hand moves
(30 updates/s, so that the scene keeps changing), lets the page settle for ``--warmup`` seconds
(the light mode adapts its 3D resolution to hold 30 frames/s), then counts
``requestAnimationFrame`` callbacks over ``--seconds`` in the mode the page picks by itself
(light, on software WebGL). It also counts the frames three.js really rendered in that window
(``renders_per_s_auto``: a page that stopped drawing would still run ``requestAnimationFrame``),
and the CPU time of Chromium's processes per rendered frame. With ``--other`` it measures the
other mode too. Last, a page drawing one full-screen quad (what the machine's software WebGL
gives at all, ``fps_reference``), and the same at the light mode's lowest resolution
(``fps_yardstick``, the browser test's yardstick).

The issue's target is >= 30 frames/s at 1920x1080 in the mode the page picks. Wall-clock frame
rates depend on the load of the machine (``load1`` before and after is printed): take the
figure on a quiet machine. ``cpu_ms_per_frame`` (Chromium's CPU time per rendered frame, by
process) survives load better; on 2 cores a page needs less than about 60 ms of it for 30
frames/s. Not pinned (Chromium runs its own processes); compare figures measured in one run.

Prints {size, load1_before, load1, mode_auto, fps_auto, renders_per_s_auto, render_scale_auto,
render_fps_page, render_scale_changes, cpu_ms_per_frame, triangles_auto, draw_calls_auto,
foreign_cpu, fps_other, renders_per_s_other, mode_other, fps_reference}.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from _common import emit, hand_circle

from hapto_sim.paths import TASKS_DIR
from hapto_sim.ui.app import ServeApp
from hapto_sim.ui.browser import HeadlessBrowser, ViserPage, foreign_cpu
from hapto_sim.ui.render_mode import LIGHT, RENDER_SCALE_OBJECT

INFO_JS = f"""() => {{
    const i = window.__viserTestpoints.rendererInfo, s = window.{RENDER_SCALE_OBJECT} || {{}};
    return {{triangles: i.render.triangles, calls: i.render.calls, scale: s.scale ?? null,
             fps: s.fps ?? null, changes: s.changes ?? null}};
}}"""


def measure(
    vp: ViserPage, browser: HeadlessBrowser, move, warmup: float, seconds: float
) -> dict[str, object]:
    """Settle for ``warmup`` [s] while moving, then count frames for ``seconds``."""
    vp.frame_stats_while(move, warmup)  # the render scale settles meanwhile
    cpu0 = browser.cpu_seconds()
    with foreign_cpu() as foreign:
        stats = vp.frame_stats_while(move, seconds)
    cpu1 = browser.cpu_seconds()
    info = vp.page.evaluate(INFO_JS)
    frames = max(stats.renders or 0, 1)
    cpu = {
        kind: round(1000.0 * (cpu1[kind] - cpu0.get(kind, 0.0)) / frames, 1)
        for kind in ("renderer", "gpu-process", "browser")
        if kind in cpu1
    }
    cpu["total"] = round(sum(cpu.values()), 1)
    return {
        "fps": round(stats.fps, 2),
        "renders_per_s": None if stats.render_rate is None else round(stats.render_rate, 2),
        "render_scale": info["scale"],
        "render_fps_page": info["fps"],
        "render_scale_changes": info["changes"],
        "cpu_ms_per_frame": cpu,
        "triangles": info["triangles"],
        "draw_calls": info["calls"],
        "foreign_cpu": round(foreign[0].share, 3) if foreign else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--seconds", type=float, default=5.0, help="counting window [s]")
    parser.add_argument("--warmup", type=float, default=8.0, help="settling time first [s]")
    parser.add_argument("--size", default="1920x1080", help="viewport WxH [CSS px]")
    parser.add_argument("--task", default=str(TASKS_DIR / "a_loosen_nut.toml"))
    parser.add_argument("--other", action="store_true", help="also measure the other mode")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    load_before = os.getloadavg()[0]
    other: dict[str, object] = {}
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
                move = hand_circle(app)
                auto = measure(vp, browser, move, args.warmup, args.seconds)
                if args.other:
                    app.set_render_mode(None, mode != "light")
                    other = measure(vp, browser, move, args.warmup, args.seconds)
                    other["mode"] = app.render_mode.name
                fps_reference = browser.reference_frame_rate(3.0)
        finally:
            app.stop()
    out: dict[str, object] = {
        "size": args.size,
        "load1_before": round(load_before, 2),
        "load1": round(os.getloadavg()[0], 2),
        "mode_auto": mode,
        **{f"{k}_auto" if k != "cpu_ms_per_frame" else k: v for k, v in auto.items()},
        "fps_reference": round(fps_reference, 2),
    }
    if other:
        out.update({f"{k}_other": v for k, v in other.items()})
    emit(out, args.json)


if __name__ == "__main__":
    main()
