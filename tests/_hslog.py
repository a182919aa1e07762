"""Old ``.hslog`` session logs (format 1.1) of real task runs, for the compatibility tests: the
engine writes MCAP now, so these rows are what it wrote before (one row per control step)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapto_sim.hydraulics import installed
from hapto_sim.session import SESSION_FORMAT, TaskRun
from hapto_sim.session_log import SessionLogWriter
from hapto_sim.tasks.spec import TaskSpec

#: The channels of a format-1.1 task-session log besides the time, name → width.
CHANNELS: dict[str, int] = {
    "hand": 3, "button": 1, "clutch_pressed": 1, "phase": 1, "master": 3, "master_velocity": 3,
    "fixture_force": 3, "slave_target": 3, "desired_tip": 3, "tip": 3, "q_desired": 6, "q": 6,
    "valve": 6, "valve_saturated": 6, "pressures": 12,
}  # fmt: skip


def write_hslog(
    path: Path, task: TaskSpec, steps: int, hand: np.ndarray | None = None, **writer: object
) -> Path:
    """Run ``task`` for ``steps`` control steps with a fixed hand target and write the
    ``.hslog`` the engine wrote before MCAP (``writer``: e.g. ``chunk_rows``)."""
    run = TaskRun(task)
    m = run.model
    channels = {**CHANNELS, "objects": max(1, len(run.object_joints)), "state": m.nq + m.nv + m.na}
    meta = {
        "session_format": SESSION_FORMAT, "task": task.name, "task_file": str(task.path),
        "seed": run.seed, "scene": task.scene_name, "tool": str(task.tool),
        "timestep": float(m.opt.timestep), "fixtures": True,
        "phases": [p.name for p in task.phases], "object_joints": run.object_joints,
        "initial_objects": run.initial_objects,
        "state_layout": {"qpos": m.nq, "qvel": m.nv, "act": m.na},
    }  # fmt: skip
    hand = np.zeros(3) if hand is None else hand
    pressure_idx = np.array([a + k for a in run.loop.hydraulics.act_adrs for k in (1, 2)])
    qadr = [int(m.jnt_qposadr[m.joint(n).id]) for n in run.object_joints]
    try:
        with SessionLogWriter(path, channels, meta, **writer) as log, installed():  # type: ignore[arg-type]
            for _ in range(steps):
                t = run.time
                run.step(hand)
                rec, d = run.last, run.data
                assert rec is not None
                log.append(
                    t, hand=hand, button=0.0, clutch_pressed=0.0, phase=float(run.phase_index),
                    master=rec.master, master_velocity=run.loop.device.velocity,
                    fixture_force=rec.force, slave_target=rec.slave_target,
                    desired_tip=rec.desired_tip, tip=rec.tip, q_desired=rec.q_desired, q=rec.q,
                    valve=rec.valve, valve_saturated=rec.valve_saturated.astype(float),
                    pressures=d.act[pressure_idx], objects=d.qpos[qadr] if qadr else np.zeros(1),
                    state=np.concatenate([d.qpos, d.qvel, d.act]),
                )  # fmt: skip
            log.close({"aborted": "closed"}, aborted="closed")
    finally:
        run.close()
    return path
