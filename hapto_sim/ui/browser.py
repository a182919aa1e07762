"""Headless Chromium for browser tests: open a viser page, screenshot it, tell whether it is blank.

Uses Debian's Chromium (``/usr/bin/chromium``, package ``chromium``) driven by Playwright's Python
package; Playwright's own browser download is not used. Example::

    require_browser()  # in a pytest test: skip, with the reason, if Chromium/Playwright is missing
    with HeadlessBrowser(viewport=(640, 480)) as browser:
        page = browser.open_viser(f"http://127.0.0.1:{server.get_port()}")
        page.hide_overlays()  # GUI panel, notifications, axes gizmo: an empty scene is blank
        shot = page.wait_until_not_blank()  # the first frame with meshes takes ~7 s here
        assert not is_blank(shot)

Chromium is launched with :data:`CHROMIUM_ARGS` and a fresh ``--user-data-dir`` that is deleted
on exit. Software WebGL (SwiftShader) draws 2–18 frames per second; keep one tab rendering at
a time.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from playwright.sync_api import Browser, BrowserContext, Page

#: Debian's Chromium.
CHROMIUM_PATH = Path("/usr/bin/chromium")

#: Flags for a closed network and no GPU: software WebGL, no background connections.
CHROMIUM_ARGS: tuple[str, ...] = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
)

_HIDE_OVERLAYS_CSS = (
    "body * { visibility: hidden !important; } canvas { visibility: visible !important; }"
)

#: A page drawing one full-screen quad per animation frame, not multisampled (see
#: :meth:`HeadlessBrowser.reference_frame_rate`).
_REFERENCE_PAGE = """<!doctype html><html><body style="margin:0;overflow:hidden">
<canvas id="c" style="width:100vw;height:100vh;display:block"></canvas><script>
const c = document.getElementById("c");
c.width = innerWidth; c.height = innerHeight;
const gl = c.getContext("webgl", {antialias: false});
const sh = (type, src) => { const s = gl.createShader(type); gl.shaderSource(s, src);
  gl.compileShader(s); return s; };
const p = gl.createProgram();
gl.attachShader(p, sh(gl.VERTEX_SHADER,
  "attribute vec2 a; void main() { gl_Position = vec4(a, 0.0, 1.0); }"));
gl.attachShader(p, sh(gl.FRAGMENT_SHADER, "precision mediump float; uniform float t;" +
  "void main() { gl_FragColor = vec4(fract(gl_FragCoord.xy / 97.0 + t), 0.5, 1.0); }"));
gl.linkProgram(p); gl.useProgram(p);
gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1,-1, 1,-1, -1,1, 1,1]), gl.STATIC_DRAW);
gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
const t = gl.getUniformLocation(p, "t");
const draw = (ms) => { gl.uniform1f(t, ms / 1000); gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
  requestAnimationFrame(draw); };
requestAnimationFrame(draw);
</script></body></html>"""

#: A page that costs what any 3D page does here before it draws a scene: a viewport-sized
#: canvas whose WebGL drawing buffer (``scale`` × its CSS size, with viser's context attributes
#: when ``viser_ctx``: antialiasing, ``preserveDrawingBuffer``) is cleared every animation frame,
#: optionally a 400 px panel of buttons, text and three small plots over it, updated at 2.5 Hz
#: (see :func:`floor_page` and :meth:`HeadlessBrowser.floor_frame_rate`).
_FLOOR_PAGE = """<!doctype html><html><body style="margin:0;overflow:hidden;font-family:sans-serif">
<canvas id="c" style="position:absolute;left:0;top:0;width:100vw;height:100vh;display:block">
</canvas><div id="panel"></div><script>
const cfg = %CONFIG%;
let gl = null;
if (cfg.scale !== null) {
  const c = document.getElementById("c");
  c.width = Math.round(innerWidth * cfg.scale); c.height = Math.round(innerHeight * cfg.scale);
  gl = c.getContext("webgl2", {antialias: cfg.viser_ctx, preserveDrawingBuffer: cfg.viser_ctx});
}
if (cfg.panel) {
  const p = document.getElementById("panel");
  p.style.cssText = "position:absolute;right:0;top:0;width:400px;height:100vh;" +
    "background:rgba(255,255,255,0.95);overflow:auto;padding:8px;box-sizing:border-box";
  let html = "";
  for (let i = 0; i < 12; i++) html += "<button style='margin:2px'>Button " + i + "</button>";
  html += "<p id='status'>Status</p>";
  for (let i = 0; i < 3; i++) html += "<canvas class='plot' width=380 height=120 " +
    "style='width:380px;height:120px;display:block'></canvas>";
  for (let i = 0; i < 20; i++) html += "<div>Line " + i + ": some readout text</div>";
  p.innerHTML = html;
  let k = 0;
  setInterval(() => {
    k++;
    document.getElementById("status").textContent = "t = " + (k / 2.5).toFixed(1) + " s";
    for (const c of document.querySelectorAll(".plot")) {
      const x = c.getContext("2d"); x.clearRect(0, 0, 380, 120); x.beginPath();
      for (let i = 0; i < 380; i++) x.lineTo(i, 60 + 50 * Math.sin((i + k * 7) / 30));
      x.stroke();
    }
  }, 400);
}
const frame = (ms) => {
  if (gl) { gl.clearColor(0.5 + 0.5 * Math.sin(ms / 300), 0.4, 0.6, 1);
            gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT); }
  requestAnimationFrame(frame);
};
requestAnimationFrame(frame);
</script></body></html>"""


def floor_page(scale: float | None, *, viser_ctx: bool = True, panel: bool = True) -> str:
    """HTML of a page with the fixed costs of a 3D page and no scene: a ``requestAnimationFrame``
    loop; with ``scale``, a viewport-sized WebGL canvas drawn at ``scale`` × its CSS pixel size
    and cleared every frame (with viser's context attributes when ``viser_ctx``); with
    ``panel``, a DOM panel of the trainer's size over it."""
    config = {"scale": scale, "viser_ctx": viser_ctx, "panel": panel}
    return _FLOOR_PAGE.replace("%CONFIG%", json.dumps(config))


#: Default pixel standard deviation (0–255 grey levels) below which an image counts as blank.
BLANK_STD_THRESHOLD = 2.0


def browser_unavailable_reason(executable: Path = CHROMIUM_PATH) -> str | None:
    """Why a headless browser cannot be started here, or ``None`` if it can."""
    if not executable.exists():
        return f"{executable} not found (apt-get install -y chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed (pip install playwright)"
    return None


def require_browser(executable: Path = CHROMIUM_PATH) -> None:
    """Skip the calling pytest test when Chromium or Playwright is missing."""
    reason = browser_unavailable_reason(executable)
    if reason is not None:
        import pytest

        pytest.skip(reason)


def image_from_png(png: bytes) -> np.ndarray:
    """Decode PNG bytes to an ``(H, W, 3)`` uint8 array."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as img:
        return np.asarray(img.convert("RGB"))


def image_std(image: np.ndarray | bytes) -> float:
    """Pixel standard deviation of an image (grey levels 0–255), PNG bytes or an array."""
    arr = image_from_png(image) if isinstance(image, bytes) else np.asarray(image)
    if arr.size == 0:
        return 0.0
    grey = arr[..., :3].astype(np.float64).mean(axis=-1) if arr.ndim == 3 else arr
    return float(grey.std())


def is_blank(image: np.ndarray | bytes, threshold: float = BLANK_STD_THRESHOLD) -> bool:
    """Whether an image is (nearly) one flat colour: its pixel std is below ``threshold``."""
    return image_std(image) < threshold


def image_difference(a: np.ndarray | bytes, b: np.ndarray | bytes) -> float:
    """Fraction of pixels (0–1) that differ by more than 16 grey levels between two images."""
    arr_a = image_from_png(a) if isinstance(a, bytes) else np.asarray(a)
    arr_b = image_from_png(b) if isinstance(b, bytes) else np.asarray(b)
    if arr_a.shape != arr_b.shape:
        return 1.0
    diff = np.abs(arr_a.astype(np.int16) - arr_b.astype(np.int16)).max(axis=-1)
    return float((diff > 16).mean())


@dataclass(frozen=True)
class FrameStats:
    """Frames a page drew over a counting window."""

    fps: float
    """``requestAnimationFrame`` callbacks per second [1/s]."""
    renders: int | None
    """Frames three.js rendered meanwhile (None if the page does not say)."""
    seconds: float
    """The window [s]."""

    @property
    def render_rate(self) -> float | None:
        """Rendered frames per second [1/s] (None if unknown)."""
        return None if self.renders is None else self.renders / self.seconds


@dataclass
class ViserPage:
    """A loaded viser page in headless Chromium."""

    page: Page

    def canvas_box(self) -> dict[str, float]:
        """The bounding box (x, y, width, height in CSS pixels) of the largest canvas."""
        box = self.page.evaluate(
            """() => {
                let best = null;
                for (const c of document.querySelectorAll('canvas')) {
                    const r = c.getBoundingClientRect();
                    if (!best || r.width * r.height > best.width * best.height) best = r;
                }
                return best && {x: best.x, y: best.y, width: best.width, height: best.height};
            }"""
        )
        if not box or box["width"] <= 0 or box["height"] <= 0:
            raise RuntimeError("the page has no visible canvas")
        return box

    def screenshot(self, path: str | Path | None = None) -> bytes:
        """A PNG of the whole viewport."""
        return self.page.screenshot(path=None if path is None else str(path))

    def screenshot_canvas(self, path: str | Path | None = None) -> bytes:
        """A PNG of the 3D canvas region (GUI panels overlapping it are included)."""
        return self.page.screenshot(
            path=None if path is None else str(path), clip=self.canvas_box()
        )

    def close(self) -> None:
        """Close the tab (software WebGL in several tabs at once shares the CPU)."""
        self.page.close()

    def hide_overlays(self) -> None:
        """Hide everything on the page but the canvases (GUI panel, notifications, axes gizmo).

        A stylesheet, so it also hides overlays that appear later. Afterwards a screenshot of an
        empty scene is one flat colour, and :func:`is_blank` tells an empty scene from a drawn
        one.
        """
        self.page.add_style_tag(content=_HIDE_OVERLAYS_CSS)

    def wait_frames(self, frames: int = 3) -> None:
        """Wait until the browser has drawn ``frames`` more animation frames.

        Software WebGL draws 2–18 frames per second here (the first frame, which compiles the
        shaders, can take several seconds).
        """
        self.page.evaluate(
            """(n) => new Promise((resolve) => {
                let left = n;
                const tick = () => {
                    if (--left <= 0) resolve(true); else requestAnimationFrame(tick);
                };
                requestAnimationFrame(tick);
            })""",
            frames,
        )

    def frame_rate(self, seconds: float = 5.0) -> float:
        """Frames per second the page draws: ``requestAnimationFrame`` callbacks counted over
        ``seconds`` (viser renders on demand, so keep the scene moving meanwhile)."""
        return float(
            self.page.evaluate(
                """(ms) => new Promise((resolve) => {
                    let n = 0;
                    const t0 = performance.now();
                    const tick = () => {
                        n++;
                        const dt = performance.now() - t0;
                        if (dt < ms) requestAnimationFrame(tick);
                        else resolve((1000 * (n - 1)) / dt);
                    };
                    requestAnimationFrame(tick);
                })""",
                1000.0 * seconds,
            )
        )

    def frame_stats(self, seconds: float = 5.0) -> FrameStats:
        """:meth:`frame_rate`, and how many of those frames three.js really rendered."""
        before = self.renders()
        fps = self.frame_rate(seconds)
        after = self.renders()
        renders = None if before is None or after is None else after - before
        return FrameStats(fps, renders, seconds)

    def renders(self) -> int | None:
        """Frames three.js has rendered in the page's canvas so far (viser's test point), or
        ``None`` when the page does not expose it."""
        return self.page.evaluate(
            """() => { const tp = window.__viserTestpoints;
                return tp && tp.rendererInfo ? tp.rendererInfo.render.frame : null; }"""
        )

    def frame_rate_while(
        self, move: Callable[[int], None], seconds: float = 5.0, rate: float = 30.0
    ) -> float:
        """:meth:`frame_rate` while a thread calls ``move(k)`` at ``rate`` [Hz] (e.g. drags
        the hand, so that the scene keeps changing)."""
        return self.frame_stats_while(move, seconds, rate).fps

    def frame_stats_while(
        self, move: Callable[[int], None], seconds: float = 5.0, rate: float = 30.0
    ) -> FrameStats:
        """:meth:`frame_stats` while a thread calls ``move(k)`` at ``rate`` [Hz]."""
        stop = threading.Event()

        def run() -> None:
            k = 0
            while not stop.is_set():
                move(k)
                k += 1
                stop.wait(1.0 / rate)

        thread = threading.Thread(target=run, name="hapto-move", daemon=True)
        thread.start()
        try:
            return self.frame_stats(seconds)
        finally:
            stop.set()
            thread.join(2.0)

    def settle_while(
        self,
        move: Callable[[int], None],
        state: Callable[[], object],
        *,
        min_s: float = 4.0,
        max_s: float = 16.0,
        step_s: float = 2.0,
    ) -> float:
        """Keep the scene moving (``move`` as in :meth:`frame_stats_while`) until ``state()``
        (e.g. how often the page changed its render scale) is the same after ``step_s`` as
        before, at least ``min_s`` and at most ``max_s``; returns the seconds it took."""
        t0 = time.monotonic()
        before = state()
        while True:
            self.frame_stats_while(move, step_s)
            now = state()
            took = time.monotonic() - t0
            if (took >= min_s and now == before) or took >= max_s:
                return took
            before = now

    def wait_until(
        self,
        predicate: Callable[[], bool],
        timeout_s: float = 20.0,
        interval_s: float = 0.1,
    ) -> bool:
        """Poll ``predicate`` (Python side) until true or ``timeout_s``; return its last value."""
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate():
                return True
            if time.monotonic() > deadline:
                return False
            self.page.wait_for_timeout(interval_s * 1000.0)

    def wait_until_not_blank(
        self, timeout_s: float = 30.0, threshold: float = BLANK_STD_THRESHOLD
    ) -> bytes:
        """Screenshot the canvas until it is not blank; return the last PNG (maybe blank)."""
        deadline = time.monotonic() + timeout_s
        while True:
            shot = self.screenshot_canvas()
            if not is_blank(shot, threshold) or time.monotonic() > deadline:
                return shot
            self.page.wait_for_timeout(250)

    def wait_until_changed(
        self, reference: bytes, timeout_s: float = 30.0, min_fraction: float = 1e-4
    ) -> bytes:
        """Screenshot the canvas until it differs from ``reference`` by more than
        ``min_fraction`` of its pixels (see :func:`image_difference`); return the last PNG."""
        deadline = time.monotonic() + timeout_s
        while True:
            shot = self.screenshot_canvas()
            if image_difference(reference, shot) > min_fraction or time.monotonic() > deadline:
                return shot
            self.page.wait_for_timeout(250)


class HeadlessBrowser:
    """Debian's Chromium, headless, with a fresh user-data directory; a context manager.

    Args:
        executable: The Chromium binary.
        viewport: Page size in CSS pixels (width, height).
        timeout_s: Default timeout for page operations.
        extra_args: More Chromium flags, after :data:`CHROMIUM_ARGS`.
    """

    def __init__(
        self,
        executable: Path = CHROMIUM_PATH,
        *,
        viewport: tuple[int, int] = (960, 640),
        timeout_s: float = 30.0,
        extra_args: tuple[str, ...] = (),
    ) -> None:
        self.executable = Path(executable)
        self.viewport = viewport
        self.timeout_s = timeout_s
        self.extra_args = extra_args
        self.console: list[str] = []
        self._playwright: Any = None
        self._context: BrowserContext | None = None
        self._user_data_dir: str | None = None

    def __enter__(self) -> HeadlessBrowser:
        reason = browser_unavailable_reason(self.executable)
        if reason is not None:
            raise RuntimeError(reason)
        from playwright.sync_api import sync_playwright

        self._user_data_dir = tempfile.mkdtemp(prefix="hapto-chromium-")
        self._playwright = sync_playwright().start()
        try:
            # A persistent context is the only way to give Chromium its own --user-data-dir
            # through Playwright; the directory is new and removed on exit.
            self._context = self._playwright.chromium.launch_persistent_context(
                self._user_data_dir,
                executable_path=str(self.executable),
                headless=True,
                args=list(CHROMIUM_ARGS + self.extra_args),
                viewport={"width": self.viewport[0], "height": self.viewport[1]},
                timeout=self.timeout_s * 1000.0,
            )
            self._context.set_default_timeout(self.timeout_s * 1000.0)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def context(self) -> BrowserContext:
        """The Playwright browser context (raises if the browser is not running)."""
        if self._context is None:
            raise RuntimeError("the browser is not running; use HeadlessBrowser as a context")
        return self._context

    @property
    def browser(self) -> Browser | None:
        """The Playwright ``Browser`` behind the context, if Playwright exposes one."""
        return self.context.browser

    def new_page(self) -> Page:
        """A new tab whose console messages are collected in :attr:`console`."""
        page = self.context.new_page()
        page.on("console", lambda msg: self.console.append(f"{msg.type}: {msg.text}"))
        page.on("pageerror", lambda err: self.console.append(f"pageerror: {err}"))
        return page

    def open(self, url: str) -> Page:
        """Open ``url`` in a new tab and wait for its load event."""
        page = self.new_page()
        page.goto(url, wait_until="load")
        return page

    def open_viser(self, url: str) -> ViserPage:
        """Open a viser client at ``url`` and wait until its 3D canvas is on the page and sized."""
        page = self.open(url)
        page.wait_for_selector("canvas", state="visible")
        page.wait_for_function(
            """() => [...document.querySelectorAll('canvas')]
                .some((c) => c.width > 0 && c.height > 0)"""
        )
        return ViserPage(page)

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time [s] used so far by this browser's processes, summed by Chromium process
        type ("browser", "renderer", "gpu-process", "utility", ...); empty where ``/proc`` is
        not readable (not Linux)."""
        if self._user_data_dir is None:
            return {}
        return chromium_cpu_seconds(self._user_data_dir)

    def reference_frame_rate(self, seconds: float = 3.0) -> float:
        """What this machine's software WebGL delivers now: the frames per second of a page
        that fills a viewport-sized canvas with one full-screen quad per frame (a yardstick for
        frame-rate thresholds on a loaded machine). The tab is closed afterwards."""
        page = self.new_page()
        try:
            page.set_content(_REFERENCE_PAGE)
            ViserPage(page).frame_rate(0.5)  # the first frames compile and allocate
            rate = ViserPage(page).frame_rate(seconds)
        finally:
            page.close()
        return rate

    def floor_frame_rate(self, seconds: float = 3.0, scale: float = 0.25) -> float:
        """What this machine gives a 3D page before its scene: the frames per second of
        :func:`floor_page` (a canvas cleared at ``scale`` of the viewport's pixels with a panel
        over it; the lowest a light-mode page draws at). About 60 (the animation-frame rate)
        when the machine has the CPU to spare, less when it is loaded. The tab is closed
        afterwards."""
        page = self.new_page()
        try:
            page.set_content(floor_page(scale))
            ViserPage(page).frame_rate(1.0)  # the first frames compile and allocate
            rate = ViserPage(page).frame_rate(seconds)
        finally:
            page.close()
        return rate

    def close(self) -> None:
        """Close the browser, stop Playwright and delete the user-data directory."""
        if self._context is not None:
            try:
                self._context.close()
            finally:
                self._context = None
        if self._playwright is not None:
            try:
                self._playwright.stop()
            finally:
                self._playwright = None
        if self._user_data_dir is not None:
            shutil.rmtree(self._user_data_dir, ignore_errors=True)
            self._user_data_dir = None


def _proc_table() -> dict[int, tuple[int, float, list[str]]]:
    """pid → (parent pid, CPU seconds, command words) of every readable process."""
    tick = os.sysconf("SC_CLK_TCK")
    table: dict[int, tuple[int, float, list[str]]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        # Chromium rewrites its process title into one space-separated string.
        words = cmd.replace(b"\0", b" ").decode(errors="replace").split()
        table[int(entry)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick, words)
    return table


def _descendants(table: dict[int, tuple[int, float, list[str]]], roots: set[int]) -> set[int]:
    """``roots`` and every process below them."""
    tree, grew = set(roots), True
    while grew:
        children = {pid for pid, (ppid, _, _) in table.items() if ppid in tree} - tree
        tree |= children
        grew = bool(children)
    return tree


def chromium_cpu_seconds(user_data_dir: str) -> dict[str, float]:
    """CPU seconds of the Chromium started with ``--user-data-dir=user_data_dir`` and all its
    child processes, by process type (``--type=``; "browser" for the main process)."""
    if not Path("/proc/self/stat").exists():
        return {}
    table = _proc_table()
    flag = f"--user-data-dir={user_data_dir}"
    tree = _descendants(table, {pid for pid, (_, _, words) in table.items() if flag in words
                                and "--type" not in " ".join(words)})  # fmt: skip
    out: dict[str, float] = {}
    for pid in tree:
        _, cpu, words = table[pid]
        kind = next((w.split("=", 1)[1] for w in words if w.startswith("--type=")), "browser")
        out[kind] = out.get(kind, 0.0) + cpu
    return out


@dataclass(frozen=True)
class ForeignCpu:
    """CPU that processes other than this one and its browser used over a window."""

    share: float
    """Of the whole machine (all cores), 0–1."""
    seconds: float
    """The window [s]."""
    by_name: tuple[tuple[str, float], ...]
    """Those processes by command name, busiest first: (name, share of the machine)."""

    def describe(self) -> str:
        """One line: the share and the three busiest processes."""
        names = ", ".join(f"{name} {100 * share:.0f} %" for name, share in self.by_name[:3])
        return f"{100 * self.share:.0f} % of the machine ({names or 'none named'})"


def _comm(pid: int) -> str:
    """A process's command name (kernel threads have no command line)."""
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return f"pid {pid}"


def _machine_busy_seconds() -> float:
    """CPU seconds all cores have spent busy since boot (``/proc/stat``)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(v) for v in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


@contextmanager
def foreign_cpu() -> Iterator[list[ForeignCpu]]:
    """Measure the CPU that processes other than this one and its children (a browser it
    started, Playwright's driver) used meanwhile.

    Yields a list that holds one :class:`ForeignCpu` when the block ends (empty where
    ``/proc`` is not readable): the machine's busy time (``/proc/stat``) less this process
    tree's, as a share of all cores, and the busiest other processes by name.
    """
    out: list[ForeignCpu] = []
    if not Path("/proc/stat").exists():
        yield out
        return
    t0, busy0, table0 = time.monotonic(), _machine_busy_seconds(), _proc_table()
    yield out
    t1, busy1, table1 = time.monotonic(), _machine_busy_seconds(), _proc_table()
    capacity = max(t1 - t0, 1e-6) * (os.cpu_count() or 1)
    mine = _descendants(table1, {os.getpid()})
    used = {pid: cpu - (table0[pid][1] if pid in table0 else 0.0)
            for pid, (_, cpu, _) in table1.items()}  # fmt: skip
    share = max(0.0, (busy1 - busy0) - sum(used[pid] for pid in mine)) / capacity
    by_name: dict[str, float] = {}
    for pid, (_, _, words) in table1.items():
        if pid not in mine and used[pid] > 0:
            name = Path(words[0]).name if words else _comm(pid)
            by_name[name] = by_name.get(name, 0.0) + used[pid] / capacity
    busiest = sorted(by_name.items(), key=lambda kv: -kv[1])
    out.append(ForeignCpu(share, t1 - t0, tuple((n, round(v, 4)) for n, v in busiest)))


@contextmanager
def viser_page(url: str, **browser_options: Any) -> Iterator[ViserPage]:
    """Open a viser client at ``url`` in a fresh headless Chromium; close it afterwards."""
    with HeadlessBrowser(**browser_options) as browser:
        yield browser.open_viser(url)
