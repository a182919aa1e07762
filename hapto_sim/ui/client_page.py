"""The page the trainer's server sends: viser's client with a start-up script of ours before it.

viser's client creates its WebGL context when the page loads, before the server can say
anything, with 4× multisampling (react-three-fiber's default; viser has no option for it). On
software WebGL that doubles the rasteriser's time per frame: at 1920×1080 and a fifth of the
resolution SwiftShader's threads took 18–23 ms a frame multisampled and 10–12 ms not, and the
page drew 15–24 frames/s against 28–36, alternating in one run at load 4–7
(``benchmarks/browser_floor.py`` measures the cost per Chromium process).
:data:`PAGE_SCRIPT` runs before the client: it probes the page's WebGL renderer on a scratch
canvas and, when it is a software rasteriser (the same names as
:func:`~hapto_sim.ui.render_mode.is_software_renderer`), creates the page's WebGL contexts
without multisampling. Hardware WebGL keeps it.

:func:`viser_server` starts a :class:`viser.ViserServer` that serves viser's own build with
that script added (:func:`page_root`: one copy per viser version and script, in the per-user
cache directory); everything else, the websocket included, is viser's.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
from pathlib import Path

import viser
import viser.infra

from hapto_sim.ui.render_mode import RENDERER_NAME_JS, SOFTWARE_RENDERER_PATTERN

#: Where the page's start-up script leaves what it decided (``window.<name>``: ``renderer``,
#: ``software``, ``antialias``).
PAGE_OBJECT = "__haptoPage"

#: Runs in the page before viser's client (see the module docstring).
PAGE_SCRIPT = f"""
(() => {{
  const soft = new RegExp({json.dumps(SOFTWARE_RENDERER_PATTERN)}, "i");
  const getContext = HTMLCanvasElement.prototype.getContext;
  const st = {{renderer: null, software: null, antialias: null}};
  window.{PAGE_OBJECT} = st;
  const probe = () => {{
    st.renderer = ({RENDERER_NAME_JS})(getContext);
    st.software = soft.test(st.renderer);
  }};
  HTMLCanvasElement.prototype.getContext = function (type, attributes) {{
    if (type === "webgl2" || type === "webgl") {{
      if (st.software === null) probe();
      if (st.software) attributes = Object.assign({{}}, attributes || {{}}, {{antialias: false}});
      st.antialias = !st.software && (!attributes || attributes.antialias !== false);
    }}
    return getContext.call(this, type, attributes);
  }};
}})();
"""

_SERVER_LOCK = threading.Lock()


def _viser_build() -> Path:
    return Path(viser.__file__).resolve().parent / "client" / "build"


def page_html(index_html: str, script: str = PAGE_SCRIPT) -> str:
    """viser's ``index.html`` with ``script`` as the first thing its ``<head>`` runs."""
    head = index_html.find("<head>")
    if head < 0:
        raise ValueError("viser's index.html has no <head>")
    at = head + len("<head>")
    return f"{index_html[:at]}\n<script>{script}</script>{index_html[at:]}"


def page_root(script: str = PAGE_SCRIPT, cache_dir: Path | None = None) -> Path:
    """A directory to serve: viser's client build with ``script`` added to its ``index.html``.

    Made once per viser version and script under ``cache_dir`` (default: the per-user cache
    directory, ``$XDG_CACHE_HOME/hapto_sim`` on Linux, or the temporary directory when that
    cannot be written) and reused; written atomically, so servers starting together agree.
    Other files of viser's build are linked, not copied.
    """
    import platformdirs

    build = _viser_build()
    html = page_html((build / "index.html").read_text(encoding="utf-8"), script)
    name = f"viser-{viser.__version__}-{hashlib.sha256(html.encode()).hexdigest()[:12]}"
    if cache_dir is not None:
        return _write_root(Path(cache_dir) / name, build, html)
    try:
        base = Path(platformdirs.user_cache_dir("hapto_sim", appauthor=False))
        return _write_root(base / name, build, html)
    except OSError:  # a read-only home
        base = Path(tempfile.gettempdir()) / f"hapto_sim-{os.getuid()}"
        return _write_root(base / name, build, html)


def _write_root(root: Path, build: Path, html: str) -> Path:
    index = root / "index.html"
    if index.is_file():
        return root
    root.mkdir(parents=True, exist_ok=True)
    for entry in build.iterdir():
        if entry.name != "index.html":
            try:
                (root / entry.name).symlink_to(entry)
            except FileExistsError:
                pass
    fd, tmp = tempfile.mkstemp(dir=root, prefix=".index-", suffix=".html")
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(html)
    os.replace(tmp, index)
    return root


def viser_server(host: str, port: int, *, verbose: bool = False) -> viser.ViserServer:
    """A :class:`viser.ViserServer` whose page runs :data:`PAGE_SCRIPT` first.

    viser builds its HTTP server inside its constructor with its own build directory; here
    that one constructor call gets :func:`page_root` instead (viser offers no option for it).
    """
    root = page_root()
    original = viser.infra.WebsockServer

    class _PageServer(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args: object, **kwargs: object) -> None:
            kwargs["http_server_root"] = root
            super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    with _SERVER_LOCK:
        viser.infra.WebsockServer = _PageServer  # type: ignore[misc]
        try:
            return viser.ViserServer(host=host, port=port, verbose=verbose)
        finally:
            viser.infra.WebsockServer = original  # type: ignore[misc]
