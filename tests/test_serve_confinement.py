"""The server reads only what it serves: crafted websocket messages from a raw client cannot
make ``hapto-sim serve`` load, read or probe a file outside its allow-list (the task directory,
the ``--task`` file, ``--log-dir``), and start-up refuses a broken setup."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import pytest
import viser
from test_serve import TASK_TOML, free_port, wait_for
from websockets.sync.client import connect

from hapto_sim.allow_list import AllowList
from hapto_sim.exceptions import InvalidInput
from hapto_sim.ui.app import ServeApp

_READS: list[str] = []
_WATCH = threading.Event()


def _audit(event: str, args: tuple) -> None:
    """Records every file the process opens while :data:`_WATCH` is set."""
    if _WATCH.is_set() and event == "open" and args and isinstance(args[0], (str, bytes, Path)):
        _READS.append(os.fsdecode(args[0]))


sys.addaudithook(_audit)


def _send(ws, uuid: str, value: object) -> None:
    """A crafted GUI update, as the page would send it (msgpack over the websocket)."""
    ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid,
                                    "updates": {"value": value}}))  # fmt: skip


#: The first message a page sends: its camera.
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [3.0, 3.0, 3.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "image_height": 600,
    "image_width": 800,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}


def _drain(ws) -> None:
    """Read (and drop) what the server sends, as a page would."""
    try:
        while True:
            ws.recv()
    except Exception:
        return


def test_allow_list_looks_up_keys_and_compares_resolved_paths(tmp_path: Path) -> None:
    root, outside = tmp_path / "logs", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "a.hslog").write_bytes(b"x")
    (outside / "secret.hslog").write_bytes(b"x")
    (root / "link.hslog").symlink_to(outside / "secret.hslog")
    os.mkfifo(root / "fifo.hslog")
    allow = AllowList([root], "*.hslog", key="name", what="session log")
    assert allow.keys == ["a.hslog"]  # the symlink out and the FIFO are not offered
    assert allow.resolve("a.hslog") == (root / "a.hslog").resolve()
    for key in ("link.hslog", "fifo.hslog", "../outside/secret.hslog", str(outside), 3, None):
        with pytest.raises(InvalidInput, match="is offered"):
            allow.resolve(key)
    assert not allow.allows(outside / "secret.hslog")
    assert not allow.allows(root / ".." / "outside" / "secret.hslog")
    # A file swapped for a symlink out of the roots after listing is refused at lookup.
    (root / "a.hslog").unlink()
    (root / "a.hslog").symlink_to(outside / "secret.hslog")
    with pytest.raises(InvalidInput, match="no longer available"):
        allow.resolve("a.hslog")


def test_crafted_websocket_messages_read_nothing_outside_the_allow_list(tmp_path: Path) -> None:
    tasks, logs, outside = tmp_path / "tasks", tmp_path / "logs", tmp_path / "outside"
    for d in (tasks, logs, outside):
        d.mkdir()
    (tasks / "follow_line.toml").write_text(TASK_TOML)
    # Bait outside the allow-list: a valid task file and a log name, and a symlink to them.
    (outside / "bait.toml").write_text(TASK_TOML.replace("follow_line", "bait"))
    (outside / "bait.hslog").write_bytes(b"\x89HSL\r\n\x1a\n" + bytes(8))
    (tasks / "planted.toml").symlink_to(outside / "bait.toml")
    (logs / "planted.hslog").symlink_to(outside / "bait.hslog")
    # A task file in the task directory whose scene lies outside the allowed roots.
    (outside / "bait.xml").write_text("<mujoco/>")
    escape = TASK_TOML.replace("follow_line", "escape").replace(
        'scene = "liveline/scene_hook.xml"', f'scene = "{outside / "bait.xml"}"'
    )
    assert str(outside) in escape
    (tasks / "escape.toml").write_text(escape)
    app = ServeApp(port=free_port(), tasks_dir=tasks, log_dir=logs, record=False).start()
    try:
        assert app.task_labels() == ["Free practice", "escape", "follow_line"]
        assert app.log_labels() == []
        url = f"ws://127.0.0.1:{app.port}"
        with connect(url, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=10) as ws:
            threading.Thread(target=_drain, args=(ws,), daemon=True).start()
            ws.send(msgspec.msgpack.encode(CAMERA))  # viser counts a client from its camera
            assert wait_for(lambda: len(app.panels) == 1)
            panel = next(iter(app.panels.values()))
            assert panel.controller  # the raw client controls the session: the worst case
            task_uuid = panel.task._impl.uuid
            log_uuid = panel.replay_log._impl.uuid
            load_uuid = panel.replay_load._impl.uuid
            hostile = [
                str(outside / "bait.toml"),
                "../outside/bait",
                "planted",
                "escape",  # offered, but its scene is outside the roots: refused
                "/etc/passwd",
                "/nonexistent/probe.toml",
                "\x00",
                "a" * 10_000,
            ]
            _READS.clear()
            _WATCH.set()
            try:
                for value in hostile:
                    _send(ws, task_uuid, value)
                for value in (str(outside / "bait.hslog"), "../outside/bait.hslog",
                              "planted.hslog", "/etc/passwd", "/nonexistent/x.hslog"):  # fmt: skip
                    _send(ws, log_uuid, value)
                    _send(ws, load_uuid, True)
                    # Each refusal is shown before the next is sent: every one was handled
                    # (a loaded machine may take seconds), and a failure names the value.
                    shown = f"Cannot replay `{value[:80]}`"
                    assert wait_for(lambda s=shown: s in panel.replay_info.content, 60), (
                        f"no refusal shown for {value!r}: {panel.replay_info.content!r}"
                    )
            finally:
                _WATCH.clear()
            assert app.task_label == "Free practice"  # nothing was loaded
            assert app.replay is None
            # Nothing outside the allow-list was opened.
            outside_reads = [
                p for p in _READS if not Path(p).resolve().is_relative_to(tasks.resolve())
                and ("outside" in p or p.startswith(("/etc", "/nonexistent")))
            ]  # fmt: skip
            assert outside_reads == []
            # The refusal is the same whether the path exists or not: nothing to probe.
            shown = panel.replay_info.content
            assert "is offered" in shown and "nonexistent" in shown
            # A legitimate choice still works.
            _send(ws, task_uuid, "follow_line")
            assert wait_for(lambda: app.task_label == "follow_line", 20)
    finally:
        app.stop()


def _serve(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hapto_sim.cli", "serve", "--duration", "0.1", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--host", "10.99.99.99"], "cannot listen on 10.99.99.99"),
        (["--host", "no-such-host.invalid"], "cannot resolve"),
        (["--duration", "nan"], "--duration"),
        (["--port", "70000"], "--port"),
        (["--log-dir", "/proc/hapto_sim_logs"], "--log-dir"),
        (["--task", "/dev/zero"], "not a regular file"),
    ],
)
def test_serve_refuses_a_broken_setup_fast(argv: list[str], message: str) -> None:
    t0 = time.monotonic()
    proc = _serve(*argv)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert time.monotonic() - t0 < 30.0


def test_serve_refuses_a_fifo_task_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "task.toml"
    os.mkfifo(fifo)
    proc = _serve("--task", str(fifo))
    assert proc.returncode == 2 and "not a regular file" in proc.stderr
