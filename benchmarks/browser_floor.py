"""What headless Chromium with software WebGL costs here before our page draws anything.

    python benchmarks/browser_floor.py [--json] [--seconds 5] [--size 1920x1080] [--only NAMES]
                                       [--no-trainer]

Opens, one at a time, in Debian's Chromium with the browser tests' flags
(:data:`hapto_sim.ui.browser.CHROMIUM_ARGS`, headless, SwiftShader) at ``--size``:

* ``empty``: a page that only runs a ``requestAnimationFrame`` loop;
* ``clear_s``: one viewport-sized CSS canvas whose WebGL drawing buffer (``s`` × its CSS pixel
  size) is cleared to a new colour every animation frame; ``clear_s_viser`` with the context
  attributes viser's own canvas uses (antialiasing on, ``preserveDrawingBuffer``; the
  trainer's page turns antialiasing off on software WebGL, see ``hapto_sim/ui/client_page.py``);
* ``clear_s_panel``: ``clear_s_viser`` with a DOM panel of the trainer's size (a 400 px wide
  column of text, buttons and three small plots) over it, its text updated at 2.5 Hz;
* ``viser_empty``: viser's own client (multisampled) with an empty scene and a panel like the
  trainer's (floating over the scene),
  at render scale 0.25 (viser's ``devSettings.fixedDpr``), kept rendering;
* ``trainer``: the trainer (``hapto-sim serve`` with ``tasks/a_loosen_nut.toml``) in the mode
  it picks by itself, with a task running and the hand moving (as ``browser_fps.py``); then
  (``continuous``) at the render scale it settled on, made to render every animation frame (on
  a loaded machine the server sends fewer poses than the page could draw).

For each it counts ``requestAnimationFrame`` callbacks over ``--seconds`` (``fps``), the frames
three.js rendered where there is one, and the CPU time of each Chromium process per animation
frame (``cpu_ms_per_frame``: renderer, gpu-process, browser, total) read from ``/proc``. CPU
time per frame survives load; the frame rates do not (``load1`` is printed per page).

On 2 cores, 30 frames/s needs a total under about 66 ms per frame with Chromium's processes
running in parallel, and each process under 33 ms (a process runs one frame at a time).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
from _common import emit, hand_circle

from hapto_sim.ui.browser import HeadlessBrowser, ViserPage, floor_page

#: Keeps a viser page rendering (its frameloop is on demand) and sets its render scale.
VISER_KEEP_RENDERING_JS = """(scale) => {
  const tp = window.__viserTestpoints;
  tp.devSettings.set({fixedDpr: scale * (window.devicePixelRatio || 1)});
  const tick = () => { const m = window.__viserMutable; if (m && m.requestRender)
    m.requestRender(); requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
}"""

RENDERS_JS = """() => { const tp = window.__viserTestpoints;
  return tp && tp.rendererInfo ? tp.rendererInfo.render.frame : null; }"""


def count(browser: HeadlessBrowser, vp: ViserPage, seconds: float, move=None) -> dict[str, object]:
    """rAF fps, renders and CPU ms per frame by process over ``seconds``."""
    cpu0 = browser.cpu_seconds()
    load0 = os.getloadavg()[0]
    if move is None:
        r0 = vp.page.evaluate(RENDERS_JS)
        fps = vp.frame_rate(seconds)
        r1 = vp.page.evaluate(RENDERS_JS)
        renders = None if r0 is None or r1 is None else r1 - r0
    else:
        stats = vp.frame_stats_while(move, seconds)
        fps, renders = stats.fps, stats.renders
    cpu1 = browser.cpu_seconds()
    frames = max(renders if renders is not None else fps * seconds, 1.0)
    cpu = {
        kind: round(1000.0 * (cpu1[kind] - cpu0.get(kind, 0.0)) / frames, 1)
        for kind in ("renderer", "gpu-process", "browser")
        if kind in cpu1
    }
    cpu["total"] = round(sum(cpu.values()), 1)
    out: dict[str, object] = {"fps": round(fps, 2), "cpu_ms_per_frame": cpu}
    if renders is not None:
        out["renders_per_s"] = round(renders / seconds, 2)
    out["load1"] = round((load0 + os.getloadavg()[0]) / 2, 2)
    return out


def viser_empty_server():
    """A viser server with an empty scene and a panel of the trainer's size."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    gui = server.gui
    with gui.add_folder("Session"):
        for name in ("Start", "Reset", "Next phase", "Stylus button"):
            gui.add_button(name)
        status = gui.add_markdown("Status")
    with gui.add_folder("Plots"):
        x = np.linspace(0, 10, 200)
        plots = [
            gui.add_uplot(
                data=(x, np.sin(x)),
                series=({"label": "t"}, {"label": "y", "stroke": "red"}),
                aspect=2.5,
            )
            for _ in range(3)
        ]
    for k in range(10):
        gui.add_markdown(f"Line {k}: some readout text")
    return server, status, plots


def main() -> None:  # noqa: PLR0915 (one page after another)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--seconds", type=float, default=5.0, help="counting window [s]")
    parser.add_argument("--size", default="1920x1080", help="viewport WxH [CSS px]")
    parser.add_argument("--only", default="", help="comma-separated page names to measure")
    parser.add_argument("--no-trainer", action="store_true", help="skip the trainer page")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    only = {n for n in args.only.split(",") if n}
    pages = {
        "empty": floor_page(None, panel=False),
        "clear_0.25": floor_page(0.25, viser_ctx=False, panel=False),
        "clear_1": floor_page(1.0, viser_ctx=False, panel=False),
        "clear_0.25_viser": floor_page(0.25, panel=False),
        "clear_1_viser": floor_page(1.0, panel=False),
        "clear_0.25_panel": floor_page(0.25),
        "clear_1_panel": floor_page(1.0),
    }
    out: dict[str, object] = {"size": args.size, "load1_before": round(os.getloadavg()[0], 2)}
    with HeadlessBrowser(viewport=(width, height), timeout_s=120.0) as browser:
        for name, html in pages.items():
            if only and name not in only:
                continue
            page = browser.new_page()
            page.set_content(html)
            vp = ViserPage(page)
            vp.frame_rate(1.5)  # warm up
            out[name] = count(browser, vp, args.seconds)
            page.close()
        if not only or "viser_empty" in only:
            server, status, plots = viser_empty_server()
            try:
                vp = browser.open_viser(f"http://127.0.0.1:{server.get_port()}")
                vp.page.wait_for_function("() => window.__viserTestpoints?.devSettings")
                vp.page.evaluate(VISER_KEEP_RENDERING_JS, 0.25)
                vp.frame_rate(2.0)

                def move(k: int) -> None:  # the panel at 2.5 Hz, as the trainer's
                    if k % 12 == 0:
                        status.content = f"t = {k / 30:.1f} s"
                        x = np.linspace(0, 10, 200)
                        for p in plots:
                            p.data = (x, np.sin(x + k / 30))

                out["viser_empty"] = count(browser, vp, args.seconds, move)
                vp.close()
            finally:
                server.stop()
    if not args.no_trainer and (not only or "trainer" in only):
        out["trainer"] = trainer_figures(width, height, args.seconds)
    out["load1"] = round(os.getloadavg()[0], 2)
    emit(out, args.json)


def trainer_figures(width: int, height: int, seconds: float) -> dict[str, object]:
    """The trainer in the mode it picks, a task running, the hand moving."""
    from hapto_sim.paths import TASKS_DIR
    from hapto_sim.ui.app import ServeApp
    from hapto_sim.ui.render_mode import RENDER_SCALE_OBJECT

    with tempfile.TemporaryDirectory() as logs:
        app = ServeApp(TASKS_DIR / "a_loosen_nut.toml", port=0, log_dir=logs, record=False)
        app.start()
        try:
            with HeadlessBrowser(viewport=(width, height), timeout_s=120.0) as browser:
                vp = browser.open_viser(app.url)
                deadline = time.monotonic() + 120.0
                while app.controller_id is None or app.renderers.get(app.controller_id) is None:
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.2)
                time.sleep(1.0)
                vp.page.get_by_role("button", name="Start", exact=True).click()
                move = hand_circle(app)
                vp.frame_stats_while(move, 8.0)  # the render scale settles
                res = count(browser, vp, seconds, move)
                # The same, every animation frame rendered (as on a quiet machine, where the
                # server sends a pose for each): what a rendered frame costs, at the scale the
                # page settled on.
                scale = vp.page.evaluate(f"() => window.{RENDER_SCALE_OBJECT}.scale")
                vp.page.evaluate(f"() => window.{RENDER_SCALE_OBJECT}.stop()")
                vp.page.evaluate(VISER_KEEP_RENDERING_JS, scale)
                vp.frame_stats_while(move, 1.5)
                res["continuous"] = count(browser, vp, seconds, move)
                info = vp.page.evaluate(
                    f"""() => {{ const i = window.__viserTestpoints.rendererInfo,
                        s = window.{RENDER_SCALE_OBJECT} || {{}};
                        return {{triangles: i.render.triangles, calls: i.render.calls,
                                 scale: s.scale ?? null}}; }}"""
                )
                res.update(mode=app.render_mode.name, **info)
                return res
        finally:
            app.stop()


if __name__ == "__main__":
    main()
