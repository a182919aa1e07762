"""Converting session logs: one topic to CSV, a session to HDF5 (robomimic layout), and old
``.hslog`` files (format 1) to MCAP.

HDF5 layout (robomimic's ``data/demo_<i>``, one demo per log), written by :class:`DemoWriter`::

    data                      attrs: total (samples), env_args (JSON: task, scene, seed, ...)
    data/demo_0               attrs: num_samples, task (TOML text), model_file (MJCF XML),
                                     hydraulics (TOML), log (source path), meta (JSON)
    data/demo_0/actions       (N, 5)  hand target x, y, z [m], button, clutch_pressed
    data/demo_0/states        (N, S)  full MuJoCo integration state after each step
    data/demo_0/obs/<name>    (N, w)  e.g. obs/slave_tip, obs/master_force, obs/phase
    data/demo_0/dones         (N,)    1 at the last sample

Datasets are chunked and gzip-compressed and grow in blocks, so an export streams.
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.layout import SLAVE, session_topics
from hapto_sim.logs.reader import LogStream, SessionLog, read_log
from hapto_sim.logs.writer import SessionLogWriter

#: Columns of ``actions`` in the HDF5 export.
ACTION_COLUMNS = ("hand_x", "hand_y", "hand_z", "button", "clutch_pressed")
_BLOCK = 4096


def export_csv(log: str | os.PathLike[str], topic: str, out: str | os.PathLike[str]) -> int:
    """Write one topic of a log as a CSV table: ``t`` then one column per value
    (``tip_0``, ``tip_1``, ...). Streams; returns the number of rows.

    Raises:
        InvalidInput: unknown topic, unreadable log or unwritable output.
    """
    with LogStream(log) as stream:
        spec = stream.topics.get(topic)
        if spec is None:
            raise InvalidInput(
                f"{stream.path}: no topic {topic!r} (topics: {', '.join(stream.topics)})"
            )
        header = ["t"]
        for name, f in spec.fields.items():
            header += [name] if f.width == 1 else [f"{name}_{i}" for i in range(f.width)]
        n = 0
        try:
            with open(out, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(header)
                for msg in stream.messages({topic}):
                    row: list[Any] = [repr(msg.t)]
                    for name in spec.fields:
                        v = msg.data.get(name)
                        vals = v if isinstance(v, list) else [v]
                        row += ["" if x is None else _cell(x) for x in vals]
                    w.writerow(row)
                    n += 1
        except OSError as exc:
            raise InvalidInput(f"{out}: cannot write ({exc.strerror})") from None
        if stream.damage:
            raise InvalidInput(f"{stream.damage}; wrote {n} rows to {out}")
    return n


def _cell(x: Any) -> str:
    if isinstance(x, bool):
        return "1" if x else "0"
    return repr(x)


class DemoWriter:
    """Writes one robomimic-style demo (module docstring) into an HDF5 file, sample by sample.

    Args:
        path: The ``.h5`` file (replaced).
        state_size: Width of ``states``.
        obs: Observation name → width.
        attrs: Attributes of the demo (task text, model XML, ...); strings or JSON values.
        env_args: JSON of the environment (task, scene, seed, control rate).

    Raises:
        InvalidInput: the file cannot be created.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        state_size: int,
        obs: Mapping[str, int],
        attrs: Mapping[str, Any],
        env_args: Mapping[str, Any],
    ) -> None:
        import h5py

        self.path = Path(path)
        try:
            self._file = h5py.File(self.path, "w")
        except OSError as exc:
            raise InvalidInput(f"{self.path}: cannot create the HDF5 file ({exc})") from None
        data = self._file.create_group("data")
        data.attrs["env_args"] = json.dumps(dict(env_args), allow_nan=False)
        self._demo = demo = data.create_group("demo_0")
        for key, value in attrs.items():
            demo.attrs[key] = value if isinstance(value, str) else json.dumps(value)

        def ds(group: Any, name: str, width: int | None, dtype: str = "f8") -> Any:
            shape = (0,) if width is None else (0, width)
            chunks = (_BLOCK,) if width is None else (_BLOCK, width)
            return group.create_dataset(
                name,
                shape=shape,
                maxshape=(None, *shape[1:]),
                dtype=dtype,
                chunks=chunks,
                compression="gzip",
                compression_opts=4,
                shuffle=True,
            )

        self._sets: dict[str, Any] = {
            "actions": ds(demo, "actions", len(ACTION_COLUMNS)),
            "states": ds(demo, "states", state_size),
            "dones": ds(demo, "dones", None, "u1"),
        }
        obs_group = demo.create_group("obs")
        for name, width in obs.items():
            self._sets[f"obs/{name}"] = ds(obs_group, name, width)
        self._buf = {k: [] for k in self._sets}
        self.n = 0

    def append(self, action: Any, state: Any, obs: Mapping[str, Any]) -> None:
        """One sample: the action that led to ``state``, and the observations with it."""
        self._buf["actions"].append(np.asarray(action, dtype=float))
        self._buf["states"].append(np.asarray(state, dtype=float))
        self._buf["dones"].append(0)
        for name, value in obs.items():
            self._buf[f"obs/{name}"].append(np.asarray(value, dtype=float).ravel())
        self.n += 1
        if len(self._buf["actions"]) >= _BLOCK:
            self._flush()

    def _flush(self) -> None:
        for key, rows in self._buf.items():
            if not rows:
                continue
            d = self._sets[key]
            start = d.shape[0]
            d.resize(start + len(rows), axis=0)
            d[start:] = np.asarray(rows)
            rows.clear()

    def set_attr(self, key: str, value: Any) -> None:
        """Set an attribute of the demo (a string or a JSON value)."""
        self._demo.attrs[key] = value if isinstance(value, str) else json.dumps(value)

    def close(self) -> None:
        """Write the rest, mark the last sample done, set the counts and close."""
        if not self._file.id.valid:
            return
        self._flush()
        if self.n:
            self._sets["dones"][self.n - 1] = 1
        self._demo.attrs["num_samples"] = self.n
        self._file["data"].attrs["total"] = self.n
        self._file.close()

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def is_hslog(path: str | os.PathLike[str]) -> bool:
    """The file starts with the signature of the old ``.hslog`` format (format 1)."""
    from hapto_sim.session_log import SIGNATURE

    try:
        with open(path, "rb") as f:
            return f.read(len(SIGNATURE)) == SIGNATURE
    except OSError:
        return False


def read_any_log(path: str | os.PathLike[str], *, salvage: bool = False) -> SessionLog:
    """A whole session log (:func:`~hapto_sim.logs.read_log`); an old ``.hslog`` is converted
    to MCAP first.

    Raises:
        InvalidInput: unreadable, not a session log, or damaged (an ``.hslog`` without
            ``salvage``).
    """
    if not is_hslog(path):
        return read_log(path)
    with tempfile.TemporaryDirectory(prefix="hapto-log-") as tmp:
        converted = Path(tmp) / "converted.mcap"
        convert_hslog(path, converted, salvage=salvage)
        return read_log(converted)


class Conversion(NamedTuple):
    """What :func:`convert_hslog` converted."""

    steps: int
    """Control steps written."""
    skipped_records: int
    """Damaged records skipped (``salvage=True``); the steps after the first are left out."""


def convert_hslog(
    src: str | os.PathLike[str], out: str | os.PathLike[str], *, salvage: bool = False
) -> Conversion:
    """Convert a format-1 ``.hslog`` task-session log into this layout's MCAP.

    The ``clutch`` channel of format 1.0 meant *engaged*; it becomes ``clutch_pressed``
    (format 1.1 logs have ``clutch_pressed`` already). Observation channels a log lacks are left
    out. Old logs hold
    qpos, qvel and act per row but not the rest of MuJoCo's integration state, so their key
    frames (one per :data:`~hapto_sim.logs.layout.KEYFRAME_INTERVAL` and the last row) carry
    those three components only: enough to compare a replay, not to resume from. Returns the
    number of control steps converted and of damaged records skipped.

    Args:
        src: The ``.hslog`` file.
        out: The ``.mcap`` to write (replaced).
        salvage: Skip damaged records and convert the rows before the first (otherwise a
            damaged record with valid ones after it is an error).

    Raises:
        InvalidInput: not a task-session ``.hslog`` (see :mod:`hapto_sim.session_log`), or
            damaged without ``salvage``.
    """
    from hapto_sim.logs.layout import KEYFRAME_INTERVAL, OBS_RATE
    from hapto_sim.session_log import read_log as read_hslog

    old = read_hslog(src, on_corrupt="skip" if salvage else "raise")
    ch = old.channels
    need = ("hand", "button", "phase", "state")
    missing = [c for c in need if c not in ch]
    if "clutch_pressed" not in ch and "clutch" not in ch:
        missing.append("clutch_pressed")
    if missing:
        raise InvalidInput(f"{src}: not a task session log (no {missing[0]!r} channel)")
    if "state_layout" not in old.meta:
        raise InvalidInput(f"{src}: not a task session log (no 'state_layout' in its header)")
    meta = {k: v for k, v in old.meta.items() if k not in _AUTO_OLD}
    layout = meta.pop("state_layout")
    try:
        nq, nv, na = int(layout["qpos"]), int(layout["qvel"]), int(layout["act"])
    except (KeyError, TypeError, ValueError):
        raise InvalidInput(f"{src}: malformed state_layout {layout!r}") from None
    if nq + nv + na != ch["state"].shape[1]:
        raise InvalidInput(f"{src}: state_layout does not match the state channel's width")
    dt = float(old.meta.get("timestep", 0.0) or 0.0)
    rate = 1.0 / dt if dt > 0 else 1000.0
    joints = list(meta.get("object_joints", []))
    meta.update(
        converted_from=str(src),
        source_format="hslog 1",
        source_start_time=old.meta.get("start_time"),
        layout="hapto_sim.task_session",
        control_rate=rate,
        obs_rate=OBS_RATE,
        keyframe_interval=KEYFRAME_INTERVAL,
        object_joints=joints,
    )
    task_file = Path(str(meta.get("task_file", "")))
    files = {}
    if task_file.is_file():
        files["task.toml"] = ("application/toml", task_file.read_bytes())
    obs_every = max(1, round(rate / OBS_RATE))
    kf_every = max(1, round(rate * KEYFRAME_INTERVAL))
    n = old.contiguous_rows if salvage else len(old.t)
    topics = session_topics(joints)
    width = topics["hardware"].fields["objects"].width
    obs = all(c in ch for c in _OLD_OBS)
    if not obs:
        topics = {"inputs": topics["inputs"]}
        meta["note"] = "the format-1 log had no observation channels"
    clutch = "clutch_pressed" if "clutch_pressed" in ch else "clutch"
    _check_rows(src, ch, ("button", clutch), n)
    pressed = ch[clutch][:, 0] > 0.5 if clutch == "clutch_pressed" else ch[clutch][:, 0] < 0.5
    with SessionLogWriter(out, topics, meta, attachments=files, overwrite=True) as w:
        events = iter(old.events)
        nxt = next(events, None)
        for k in range(n):
            t = float(old.t[k])
            while nxt is not None and nxt.t <= t:
                w.event(nxt.t, nxt.kind, nxt.data)
                nxt = next(events, None)
            w.append(
                t,
                "inputs",
                hand=ch["hand"][k],
                button=bool(ch["button"][k, 0]),
                clutch_pressed=bool(pressed[k]),
                phase=int(ch["phase"][k, 0]),
            )
            if obs and k % obs_every == 0:
                w.append(
                    t,
                    "master",
                    position=ch["master"][k],
                    velocity=ch["master_velocity"][k],
                    force=ch["fixture_force"][k],
                    felt_force=_NO_FELT,  # the old format did not hold it apart
                )
                w.append(
                    t,
                    "slave",
                    {
                        name: ch[_OLD_SLAVE.get(name, name)][k].astype(
                            bool if SLAVE.fields[name].kind == "boolean" else float
                        )
                        for name in SLAVE.fields
                    },
                )
                w.append(t, "hardware", objects=ch["objects"][k, :width])
            if (k + 1) % kf_every == 0 or k == n - 1:
                s = ch["state"][k]
                parts = {"qpos": s[:nq], "qvel": s[nq : nq + nv], "act": s[nq + nv :]}
                w.keyframe(t + (1.0 / rate), {n: v for n, v in parts.items() if v.size}, step=k)
        while nxt is not None:
            w.event(max(nxt.t, 0.0), nxt.kind, nxt.data)
            nxt = next(events, None)
        summary = old.summary if not old.truncated and n == len(old.t) else None
        w.close(summary, aborted=old.aborted)
    return Conversion(n, len(old.corrupt))


def _check_rows(src: Any, ch: Mapping[str, np.ndarray], flags: tuple[str, ...], n: int) -> None:
    """Refuse rows a replay could not use: flags other than 0 or 1, a phase that is not a
    non-negative integer, a non-finite hand target."""
    for name in flags:
        v = ch[name][:n, 0]
        bad = ~((v == 0.0) | (v == 1.0))
        if bad.any():
            k = int(np.argmax(bad))
            raise InvalidInput(f"{src}: row {k}: {name} must be 0 or 1, got {float(v[k])!r}")
    phase = ch["phase"][:n, 0]
    bad = ~(np.isfinite(phase) & (phase >= 0) & (phase == np.round(phase)))
    if bad.any():
        k = int(np.argmax(bad))
        raise InvalidInput(f"{src}: row {k}: phase {float(phase[k])!r} is not a phase index")
    bad = ~np.isfinite(ch["hand"][:n]).all(axis=1)
    if bad.any():
        raise InvalidInput(f"{src}: row {int(np.argmax(bad))}: the hand target is not finite")


_AUTO_OLD = (
    "start_time",
    "hapto_sim_version",
    "mujoco_version",
    "python_version",
    "numpy_version",
    "platform",
)
_OLD_SLAVE = {"target": "slave_target"}
_NO_FELT = np.zeros(3)
_OLD_OBS = ("master", "master_velocity", "fixture_force", "slave_target", "desired_tip", "tip",
            "q_desired", "q", "valve", "valve_saturated", "pressures", "objects")  # fmt: skip


#: Topics whose fields become ``obs/<topic>_<field>`` in the HDF5 export.
OBS_TOPICS = ("master", "slave", "hardware")


def demo_obs_widths(object_joints: list[str]) -> dict[str, int]:
    """Name → width of the HDF5 demo's observations for a scene with these hardware joints."""
    topics = session_topics(object_joints)
    widths = {
        f"{name}_{field}": f.width
        for name in OBS_TOPICS
        for field, f in topics[name].fields.items()
    }
    widths["phase"] = 1
    return widths


def demo_obs(observations: Mapping[str, Mapping[str, Any]], phase: int) -> dict[str, Any]:
    """The HDF5 demo's observations of one step from the layout's
    :func:`~hapto_sim.logs.layout.observations` and the phase index."""
    out: dict[str, Any] = {
        f"{name}_{field}": value
        for name in OBS_TOPICS
        for field, value in observations[name].items()
    }
    out["phase"] = phase
    return out
