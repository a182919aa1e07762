"""A session log as a learning data set: HDF5 in robomimic's layout, written by replaying the log.

The log holds the inputs of every step and the full state once a second; a data set wants the
state at every step. :func:`export_hdf5` replays the log through the session engine
(:func:`~hapto_sim.session.headless.replay_log`, which also checks every key frame) and writes
one sample per control step with :class:`~hapto_sim.logs.export.DemoWriter`:

* ``actions[i]``: the operator's inputs of step ``i``: hand target x, y, z [m, master
  coordinates], stylus button, clutch pressed (:data:`~hapto_sim.logs.export.ACTION_COLUMNS`);
* ``states[i]``: MuJoCo's full integration state (``mjSTATE_INTEGRATION``, ``mj_getState``
  order) *before* step ``i``, as robomimic's ``env.reset_to`` takes it; the demo's attribute
  ``final_state`` is the state after the last step;
* ``obs/<topic>_<field>[i]``: the observation topics of step ``i`` at every step (``master``,
  ``slave``, ``hardware`` fields, e.g. ``obs/slave_tip``) and ``obs/phase``;
* ``attrs``: ``task`` (the task file's TOML), ``model_file`` (the flattened MJCF the log
  carries), ``hydraulics`` (the actuator parameters), ``meta`` (the log's metadata, JSON),
  ``env_args`` on ``data`` (task, scene, seed, control rate, fixtures, variation).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hapto_sim.exceptions import InvalidInput
from hapto_sim.logs.export import ACTION_COLUMNS, DemoWriter, demo_obs, demo_obs_widths
from hapto_sim.logs.keyframe import flat_state
from hapto_sim.logs.reader import LogStream
from hapto_sim.session.headless import ReplayResult, replay_log
from hapto_sim.session.run import TaskRun


@dataclass
class DatasetExport:
    """What :func:`export_hdf5` wrote."""

    samples: int
    replay: ReplayResult
    """The replay that produced it (``identical``: the states are the recorded run's)."""


class _DemoSink:
    def __init__(self, out: Path, attrs: dict[str, Any], env_args: dict[str, Any]) -> None:
        self.out, self.attrs, self.env_args = out, attrs, env_args
        self.writer: DemoWriter | None = None
        self.before: np.ndarray | None = None

    def begin(self, run: TaskRun) -> None:
        self.before = flat_state(run.model, run.data)
        self.writer = DemoWriter(
            self.out,
            state_size=self.before.size,
            obs=demo_obs_widths(run.object_joints),
            attrs=self.attrs,
            env_args=self.env_args,
        )

    def step(self, run: TaskRun, k: int, t: float, record: dict[str, Any]) -> None:
        assert self.writer is not None and self.before is not None
        hand = np.asarray(record["hand"], dtype=float)
        action = [*hand.tolist(), float(record["button"]), float(record["clutch_pressed"])]
        self.writer.append(action, self.before, demo_obs(record["observe"](), record["phase"]))
        self.before = flat_state(run.model, run.data)

    def close(self) -> None:
        if self.writer is not None:
            if self.before is not None:
                self.writer.set_attr("final_state", self.before.tolist())
            self.writer.close()


def export_hdf5(
    log: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    progress: Callable[[float], None] | None = None,
) -> DatasetExport:
    """Write a task session log as a robomimic-style HDF5 demo (module docstring).

    Raises:
        InvalidInput: the log cannot be replayed (see :func:`replay_log`), or the file cannot be
            written.
    """
    src, target = Path(log), Path(out)
    from hapto_sim.logs.export import is_hslog

    files: dict[str, bytes] = {}
    meta: dict[str, Any] = {}
    if not is_hslog(src):
        with LogStream(src) as stream:
            files, meta = dict(stream.attachments), dict(stream.meta)
    attrs: dict[str, Any] = {"log": str(src), "meta": meta}
    for key, name in (("task", "task.toml"), ("model_file", "model.xml"),
                      ("hydraulics", "hydraulics.toml")):  # fmt: skip
        if name in files:
            attrs[key] = files[name].decode("utf-8", errors="replace")
    env_args = {
        "env_name": meta.get("task"),
        "type": "hapto_sim",
        "env_kwargs": {
            k: meta.get(k)
            for k in (
                "task",
                "task_file",
                "scene",
                "tool",
                "seed",
                "control_rate",
                "fixtures",
                "variation",
                "initial_objects",
            )  # fmt: skip
        },
        "action_columns": list(ACTION_COLUMNS),
    }
    sink = _DemoSink(target, attrs, json.loads(json.dumps(env_args, default=str)))
    try:
        result = replay_log(src, progress=progress, on_step=sink)
    finally:
        sink.close()
    if sink.writer is None:
        raise InvalidInput(f"{src}: nothing was replayed, no data set written")
    return DatasetExport(sink.writer.n, result)
