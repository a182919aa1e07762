"""Success/failure predicates on a small inline MJCF scene."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hapto_sim.tasks import (
    BodyDisplacementSpec,
    BodyDistanceSpec,
    ClearanceSpec,
    CollisionSpec,
    FixtureKind,
    FixtureType,
    ForbiddenEntrySpec,
    GroupSpec,
    JointDisplacementSpec,
    JointRotationSpec,
    MeshRegionSpec,
    Role,
    SiteNearSpec,
    TaskFileError,
    TimeoutSpec,
    ValveSaturationSpec,
    When,
    geom_trimesh,
    load_task,
    make_predicate,
    make_predicates,
    resolve_group,
    verdict,
)
from hapto_sim.tasks.predicates import ForbiddenEntry
from hapto_sim.virtual_fixtures import SphereRegion

XML = """
<mujoco>
  <option gravity="0 0 0"/>
  <worldbody>
    <site name="target" pos="0 0.5 1"/>
    <body name="conductor_span" pos="0 0 1">
      <geom name="conductor" type="capsule" fromto="-1 0 0 1 0 0" size="0.02"/>
      <geom name="conductor_visual" type="sphere" size="0.05" contype="0" conaffinity="0"/>
    </body>
    <body name="pin" pos="0 0.5 1">
      <joint name="pin_slide" type="slide" axis="0 1 0"/>
      <geom type="box" size="0.01 0.03 0.01"/>
    </body>
    <body name="nut" pos="0.5 0.5 1">
      <joint name="nut_turn" type="hinge" axis="1 0 0"/>
      <geom type="cylinder" size="0.02 0.01" euler="0 90 0"/>
    </body>
    <body name="stick_link" pos="0 -0.3 1">
      <joint name="stick_y" type="slide" axis="0 1 0"/>
      <geom name="stick_geom" type="sphere" size="0.03"/>
      <site name="tip"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="valve_a" joint="stick_y" ctrlrange="-10 10"/>
    <motor name="valve_b" joint="pin_slide" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
"""

ORIGIN = "task.toml: success[0]"


@pytest.fixture()
def sim() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def set_q(m: mujoco.MjModel, d: mujoco.MjData, joint: str, value: float) -> None:
    d.qpos[m.joint(joint).qposadr[0]] = value
    mujoco.mj_forward(m, d)


def common(kind: str, role: Role = Role.SUCCESS, **kw: object) -> dict[str, object]:
    return {"name": kind, "kind": kind, "role": role, "origin": ORIGIN, **kw}


STICK = GroupSpec("stick", ("stick*",))
ENERGISED = GroupSpec("energised", ("conductor",))


def test_joint_displacement_signed_abs_and_when(sim) -> None:
    m, d = sim
    spec = JointDisplacementSpec(**common("joint_displacement"), joint="pin_slide", min=0.03)
    neg = JointDisplacementSpec(**common("joint_displacement"), joint="pin_slide", min=-0.03)
    absolute = JointDisplacementSpec(
        **common("joint_displacement"), joint="pin_slide", min=0.03, abs=True
    )
    anytime = JointDisplacementSpec(
        **common("joint_displacement", when=When.ANY), joint="pin_slide", min=0.03
    )
    preds = [make_predicate(s, m) for s in (spec, neg, absolute, anytime)]
    for value in (0.0, 0.04, -0.05):
        set_q(m, d, "pin_slide", value)
        for p in preds:
            p.update(d, 0.0)
    end, negative, ab, any_ = (p.result() for p in preds)
    assert not end.holds and end.value == pytest.approx(-0.05)  # final value counts
    assert negative.holds  # moved at least 3 cm the negative way
    assert ab.holds and ab.value == pytest.approx(0.05)
    assert any_.holds and any_.value == pytest.approx(0.04)  # latched, best value
    assert "0.03" in end.detail and end.passed is False


def test_joint_rotation_in_degrees(sim) -> None:
    m, d = sim
    p = make_predicate(
        JointRotationSpec(**common("joint_rotation"), joint="nut_turn", min_deg=90.0), m
    )
    p.update(d, 0.0)
    set_q(m, d, "nut_turn", math.radians(100.0))
    p.update(d, 1.0)
    r = p.result()
    assert r.holds and r.value == pytest.approx(100.0) and r.bound == pytest.approx(90.0)
    set_q(m, d, "nut_turn", math.radians(45.0))
    p.update(d, 2.0)
    assert not p.result().holds
    with pytest.raises(TaskFileError, match="expected a hinge joint"):
        make_predicate(
            JointRotationSpec(**common("joint_rotation"), joint="pin_slide", min_deg=9.0), m
        )


def test_body_distance_displacement_and_site_near(sim) -> None:
    m, d = sim
    far = make_predicate(
        BodyDistanceSpec(**common("body_distance"), body_a="pin", body_b="nut", min=0.4), m
    )
    near_site = make_predicate(
        BodyDistanceSpec(**common("body_distance"), body_a="pin", site="target", max=0.01), m
    )
    moved = make_predicate(
        BodyDisplacementSpec(**common("body_displacement"), body="pin", axis=(0, 1, 0), min=0.02),
        m,
    )
    sites = make_predicate(
        SiteNearSpec(**common("site_near"), site_a="tip", site_b="target", max=0.05), m
    )
    for p in (far, near_site, moved, sites):
        p.update(d, 0.0)
    assert far.result().holds and far.result().value == pytest.approx(0.5)
    assert near_site.result().holds
    assert not moved.result().holds
    assert not sites.result().holds and sites.result().value == pytest.approx(0.8)
    set_q(m, d, "pin_slide", 0.03)
    set_q(m, d, "stick_y", 0.78)
    for p in (far, near_site, moved, sites):
        p.update(d, 1.0)
    assert moved.result().holds and moved.result().value == pytest.approx(0.03)
    assert not near_site.result().holds
    assert sites.result().holds and sites.result().value == pytest.approx(0.02)


def test_collision_between_groups_from_contacts(sim) -> None:
    m, d = sim
    spec = CollisionSpec(
        **common("collision", Role.FAILURE), group_a=STICK, group_b=ENERGISED, min_depth=0.001
    )
    p = make_predicate(spec, m)
    mujoco.mj_step(m, d)  # contacts of the initial pose (none)
    p.update(d, 0.0)
    assert not p.result().holds and p.result().passed
    set_q(m, d, "stick_y", 0.29)  # sphere (r 3 cm) 1 cm from the conductor axis: 4 cm deep
    p.update(d, 1.0)
    r = p.result()
    assert r.holds and not r.passed
    assert r.value == pytest.approx(0.04, abs=1e-6)
    assert "stick_geom vs conductor" in r.detail or "conductor vs stick_geom" in r.detail
    # a contact with another body (the pin) is not a collision between these groups
    q = make_predicate(spec, m)
    set_q(m, d, "stick_y", 0.0)
    d.qpos[m.joint("pin_slide").qposadr[0]] = -0.8 + 0.02
    mujoco.mj_forward(m, d)
    assert d.ncon > 0
    q.update(d, 2.0)
    assert not q.result().holds


def test_groups_skip_visual_geoms_and_report_unknown_names(sim) -> None:
    m, _ = sim
    ids = resolve_group(m, GroupSpec("energised", ("conductor_span",)))
    assert [m.geom(i).name for i in ids] == ["conductor"]
    bad = CollisionSpec(
        **common("collision", Role.FAILURE),
        group_a=GroupSpec("stick", ("stik_link",)),
        group_b=ENERGISED,
    )
    with pytest.raises(TaskFileError) as info:
        make_predicate(bad, m)
    msg = str(info.value)
    assert msg.startswith("task.toml: success[0].group_a: group 'stick': pattern 'stik_link'")
    assert "did you mean 'stick_link'?" in msg


def test_valve_saturation_fraction(sim) -> None:
    m, d = sim
    spec = ValveSaturationSpec(**common("valve_saturation", Role.FAILURE), max_fraction=0.2)
    p = make_predicate(spec, m)
    loose = make_predicate(
        ValveSaturationSpec(
            **common("valve_saturation", Role.FAILURE), max_fraction=0.5, actuators=("valve_b",)
        ),
        m,
    )
    for k in range(10):
        d.ctrl[:] = [10.0 if k < 3 else 5.0, 0.0]
        p.update(d, k * 1e-3)
        loose.update(d, k * 1e-3)
    r = p.result()
    assert r.holds and r.value == pytest.approx(0.3)
    assert not loose.result().holds and loose.result().value == 0.0  # valve_b never saturated
    # voltages passed by the caller take precedence over data.ctrl
    q = make_predicate(spec, m)
    q.update(d, 0.0, {"valve_voltages": np.array([0.0, -9.95])})
    assert q.result().value == 1.0


def test_clearance_matches_geometry(sim) -> None:
    m, d = sim
    spec = ClearanceSpec(
        **common("clearance", Role.FAILURE), group_a=STICK, group_b=ENERGISED, min=0.1, every=0.01
    )
    p = make_predicate(spec, m)
    set_q(m, d, "stick_y", 0.3 - 0.1)  # centre 0.1 m from the axis: 0.1 - 0.03 - 0.02 = 0.05
    p.update(d, 0.0)
    r = p.result()
    assert r.holds and r.value == pytest.approx(0.05, abs=1e-6)
    ok = make_predicate(ClearanceSpec(**{**spec.__dict__, "min": 0.04}), m)
    ok.update(d, 0.0)
    assert not ok.result().holds
    # sampled only every `every` seconds
    set_q(m, d, "stick_y", 0.3 - 0.06)
    p.update(d, 0.005)
    assert p.result().value == pytest.approx(0.05, abs=1e-6)
    p.update(d, 0.011)
    assert p.result().value == pytest.approx(0.01, abs=1e-6)


def test_forbidden_entry_timeout_and_phase_filter(sim) -> None:
    m, d = sim
    entry = make_predicate(
        ForbiddenEntrySpec(
            **common("forbidden_entry", Role.FAILURE), fixtures=("ball",), margin=0.005, site="tip"
        ),
        m,
    )
    regions = {"ball": SphereRegion((0.0, 0.0, 1.0), 0.1)}
    set_q(m, d, "stick_y", 0.3 - 0.098)  # 2 mm inside
    entry.update(d, 0.0, {"regions": regions})
    assert not entry.result().holds
    set_q(m, d, "stick_y", 0.3 - 0.09)  # 10 mm inside
    entry.update(d, 0.1, {"regions": regions})
    assert entry.result().holds and entry.result().value == pytest.approx(0.01)

    timeout = make_predicate(TimeoutSpec(**common("timeout", Role.FAILURE), timeout=5.0), m)
    timeout.update(d, 4.0)
    assert not timeout.result().holds
    timeout.update(d, 5.0)
    assert timeout.result().holds

    # an "end" success predicate of the task phase ignores later phases
    spec = JointDisplacementSpec(
        **common("joint_displacement", phase="task"), joint="pin_slide", min=0.03
    )
    p = make_predicate(spec, m)
    set_q(m, d, "pin_slide", 0.0)
    p.update(d, 0.0, {"phase": "approach"})
    p.update(d, 1.0, {"phase": "task"})
    set_q(m, d, "pin_slide", 0.04)
    p.update(d, 2.0, {"phase": "task"})
    set_q(m, d, "pin_slide", 0.0)
    p.update(d, 3.0, {"phase": "return"})
    assert p.result().holds


def test_predicates_from_task_file(tmp_path: Path) -> None:
    models = tmp_path / "models"
    models.mkdir()
    (models / "scene.xml").write_text(XML)
    task_file = tmp_path / "task.toml"
    task_file.write_text(
        """\
[task]
name = "pull"
scene = "scene.xml"
tool = "hook"
timeout = 10.0

[groups]
stick = ["stick*"]
energised = ["conductor"]

[[phases]]
name = "task"

[[success]]
kind = "joint_displacement"
joint = "pin_slid"
min = 0.03

[[failure]]
kind = "collision"
group_a = "stick"
group_b = "energised"
"""
    )
    task = load_task(task_file, models_dir=models)
    m = mujoco.MjModel.from_xml_path(str(task.scene))
    with pytest.raises(TaskFileError) as info:
        make_predicates(task, m)
    assert str(info.value) == (
        f"{task_file}: success[0].joint: no joint named 'pin_slid' in the model "
        "(did you mean 'pin_slide'?)"
    )
    task_file.write_text(task_file.read_text().replace('pin_slid"', 'pin_slide"'))
    task = load_task(task_file, models_dir=models)
    preds = make_predicates(task, m)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for p in preds:
        p.update(d, 0.0, {"phase": "task"})
    set_q(m, d, "pin_slide", 0.05)
    for p in preds:
        p.update(d, 1.0, {"phase": "task"})
    results = [p.result() for p in preds]
    assert [r.name for r in results] == ["joint_displacement_0", "collision_0"]
    assert verdict(results)


def test_mesh_region_from_a_model_geom() -> None:
    xml = """
    <mujoco>
      <asset><mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
      <worldbody>
        <body pos="1 2 3" euler="0 0 90">
          <geom name="hull" type="mesh" mesh="tet"/>
          <geom name="block" type="box" size="0.1 0.2 0.3" pos="0.5 0 0"/>
        </body>
      </worldbody>
    </mujoco>
    """
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    block = MeshRegionSpec(name="b", geom="block")
    assert block.type is FixtureType.FORBIDDEN and block.kind is FixtureKind.MESH
    region = block.build(model=m, data=d).region  # type: ignore[attr-defined]
    centre = d.geom_xpos[m.geom("block").id]
    assert region.signed_distance(centre) == pytest.approx(-0.1, abs=1e-9)
    assert region.signed_distance(centre + np.array([0.0, 0.0, 0.35])) == pytest.approx(0.05)
    hull = geom_trimesh(m, d, "hull")
    assert hull.is_watertight
    assert hull.volume == pytest.approx(0.1**3 / 6.0)
    assert np.allclose(centre, [1.0, 2.5, 3.0])  # world frame: body pose applied


def test_forbidden_entry_broad_phase_keeps_the_exact_closest_approach(sim) -> None:
    """Skipping regions whose bounding box is farther than the closest approach so far leaves
    the reported depth exactly the brute-force maximum of −signed distance."""
    from hapto_sim.virtual_fixtures import BoxRegion, CapsuleRegion

    m, _ = sim
    entry = make_predicate(
        ForbiddenEntrySpec(**common("forbidden_entry", Role.FAILURE), fixtures=("a", "b", "c")),
        m,
    )
    regions = {
        "a": SphereRegion((0.3, 0.0, 1.0), 0.05),
        "b": CapsuleRegion((-0.3, 0.2, 1.0), (-0.1, 0.3, 1.1), 0.03),
        "c": BoxRegion((0.0, -0.3, 0.9), (0.05, 0.02, 0.04)),
    }
    rng = np.random.default_rng(3)
    best = -math.inf
    for k, tip in enumerate(rng.uniform((-0.5, -0.5, 0.7), (0.5, 0.5, 1.3), size=(400, 3))):
        entry.update(None, 0.001 * k, {"regions": regions, "tool_tip": tip})  # type: ignore[arg-type]
        best = max(best, *(-r.signed_distance(tip) for r in regions.values()))
        assert entry.depth == best


def test_clearance_broad_phase_is_exact_on_a_real_task() -> None:
    """The bounding-sphere broad phase of ``clearance`` gives exactly the brute-force minimum
    over every pair (mj_geomDistance capped at distmax) at every sample of a scripted task;
    and the run's own clearance, which skips pairs by their lower bounds carried from sample
    to sample, is after every sample exactly the smallest brute-force minimum so far."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.paths import TASKS_DIR
    from hapto_sim.session import ScriptedInputs, Session
    from hapto_sim.tasks import load_task

    session = Session(load_task(TASKS_DIR / "b_insert_upper_pin.toml"))
    session.start()
    run = session.run
    clearance = next(p for p in run.predicates if type(p).__name__ == "Clearance")
    source = ScriptedInputs(run)
    m, d = run.model, run.data
    near, samples = 0, 0
    running, seen, skipped = math.inf, 0, 0
    calls = 0
    geom_distance = mujoco.mj_geomDistance

    def counted(*args: object) -> float:
        nonlocal calls
        calls += 1
        return geom_distance(*args)  # type: ignore[arg-type]

    mujoco.mj_geomDistance = counted  # the predicate's calls (it imports mujoco itself)
    try:
        with callbacks.installed():
            for k in range(9000):
                inputs = source(run)
                if inputs is None:
                    break
                before = calls
                session.step(inputs)
                if clearance.samples > seen:  # the run sampled: its minimum so far is exact
                    seen = clearance.samples
                    skipped += calls - before < 2
                    running = min(
                        running,
                        *(
                            geom_distance(m, d, i, j, clearance.distmax, None)
                            for i, j in clearance.pairs
                        ),
                    )
                    assert clearance.value == running
                if k % 25:
                    continue
                fresh = make_predicate(clearance.spec, m)
                fresh.update(d, 0.0)
                brute = min(
                    geom_distance(m, d, i, j, clearance.distmax, None) for i, j in clearance.pairs
                )
                assert fresh.value == brute
                samples += 1
                near += brute < clearance.distmax
    finally:
        mujoco.mj_geomDistance = geom_distance
        session.close()
    assert samples > 100 and near > 10  # the arm did come near the energised parts
    assert seen > 800 and skipped > seen // 2  # most samples measured at most one pair


TUMBLER = """
<mujoco>
  <option gravity="0 0 0"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" pos="0 0 -0.4"/>
    <body name="post" pos="0.1 0 0">
      <geom name="post_box" type="box" size="0.03 0.05 0.2"/>
      <geom name="post_cap" type="capsule" fromto="0 0 0.25 0 0.3 0.25" size="0.02"/>
    </body>
    <body name="tumbler" pos="-0.3 0 0">
      <freejoint/>
      <geom name="arm_box" type="box" size="0.02 0.02 0.15" pos="0 0.2 0" euler="30 0 10"/>
      <geom name="arm_cap" type="capsule" fromto="0 0 0 0.25 0 0.1" size="0.015"/>
      <geom name="arm_ell" type="ellipsoid" size="0.04 0.02 0.03" pos="0.05 -0.15 0.05"/>
      <geom name="arm_rod" type="capsule" fromto="-0.2 0 -0.05 0.2 0 -0.05" size="0.01"/>
      <body name="tumbler_tip" pos="0.2 0 -0.1">
        <joint name="tip_hinge" type="hinge" axis="0 1 0"/>
        <geom name="tip_cyl" type="cylinder" size="0.01 0.06" pos="0.06 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _tumbler() -> tuple[mujoco.MjModel, mujoco.MjData, ClearanceSpec]:
    """TUMBLER, its data and a clearance between the tumbler and the post and floor."""
    m = mujoco.MjModel.from_xml_string(TUMBLER)
    spec = ClearanceSpec(
        **common("clearance", Role.FAILURE),
        group_a=GroupSpec("tumbler", ("tumbler*",)),
        group_b=GroupSpec("fixed", ("post", "floor")),
        min=0.02,
        every=0.01,
    )
    return m, mujoco.MjData(m), spec


def _tumble(m: mujoco.MjModel, d: mujoco.MjData, seed: int, n: int, low: float) -> Iterator[int]:
    """Poses the tumbler for ``n`` steps (small random moves and turns, now and then a jump;
    its origin kept within a box whose floor is ``low`` [m]) and yields each step's index."""
    rng = np.random.default_rng(seed)
    pos, quat, hinge = np.array([-0.4, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0
    for k in range(n):
        big = k % 97 == 0  # now and then a jump
        pos = pos + rng.normal(0.0, 0.03 if big else 0.002, 3)
        pos = np.clip(pos, [-0.32, -0.1, low], [-0.15, 0.1, 0.2])
        omega = rng.normal(0.0, 0.5 if big else 0.02, 3)  # [rad] this step
        angle = float(np.linalg.norm(omega))
        dq = np.zeros(4)
        mujoco.mju_axisAngle2Quat(dq, omega / max(angle, 1e-12), angle)
        mujoco.mju_mulQuat(quat, dq, quat.copy())
        mujoco.mju_normalize4(quat)
        hinge += float(rng.normal(0.0, 0.05))
        d.qpos[:3], d.qpos[3:7], d.qpos[7] = pos, quat, hinge
        mujoco.mj_forward(m, d)
        yield k


def test_clearance_bounds_stay_exact_while_the_geoms_tumble() -> None:
    """Geoms off their body's origin on a free body that turns (and a hinge on it), a plane in
    the other group: after every sample the clearance is exactly the smallest brute-force
    minimum (mj_geomDistance over every pair, capped at distmax) so far, so the movement
    bound |Δc| + r·‖ΔR‖_F/√2 and the carried lower bounds never skip a nearer pair. Episodes
    of 150 samples, each with a fresh predicate, keep the minimum from settling early."""
    m, d, spec = _tumbler()
    calls, samples, near = 0, 0, 0
    geom_distance = mujoco.mj_geomDistance

    def counted(*args: object) -> float:
        nonlocal calls
        calls += 1
        return geom_distance(*args)  # type: ignore[arg-type]

    for k in _tumble(m, d, 21, 3000, -0.15):
        if k % 150 == 0:
            p, running = make_predicate(spec, m), math.inf
        mujoco.mj_geomDistance = counted
        try:
            p.update(d, float(k))  # 1 s apart: every update is a sample
        finally:
            mujoco.mj_geomDistance = geom_distance
        brute = min(geom_distance(m, d, i, j, p.distmax, None) for i, j in p.pairs)
        running = min(running, brute)
        assert p.value == running, k
        samples += 1
        near += 0.0 < brute < p.distmax
    assert near > samples // 4  # it came near, not into
    assert calls < 0.5 * samples * len(p.pairs)  # and the bounds did skip pairs


class _ReferenceEntry(ForbiddenEntry):
    """:class:`ForbiddenEntry` with its block step as it was in numpy (the reference of the
    plain-float one): the anchor test ``√3·max|tips − anchor|`` and the tips' bounding box
    from numpy's reductions."""

    def _observe_block(self, tips, times, regions, t) -> None:  # type: ignore[no-untyped-def]
        lo = None
        hi: list[float] = []
        for name in self.names:
            region = regions.get(name)
            if region is None:
                continue
            anchor = self._anchors.get(name)
            if anchor is not None and anchor[0] is region:
                r = math.sqrt(3.0) * float(np.max(np.abs(tips - anchor[1])))
                if r - anchor[2] + 1e-12 <= self.depth:
                    continue
                if r - anchor[2] + 1e-12 <= self.margin:
                    self._pending.append((name, region, tips[-1].copy()))
                    continue
            if lo is None:
                lo, hi = tips.min(axis=0).tolist(), tips.max(axis=0).tolist()
            _, x0, y0, z0, x1, y1, z1 = self._box(name, region)
            dx = x0 - hi[0] if hi[0] < x0 else (lo[0] - x1 if lo[0] > x1 else 0.0)
            dy = y0 - hi[1] if hi[1] < y0 else (lo[1] - y1 if lo[1] > y1 else 0.0)
            dz = z0 - hi[2] if hi[2] < z0 else (lo[2] - z1 if lo[2] > z1 else 0.0)
            outside2 = dx * dx + dy * dy + dz * dz
            if outside2 > 0.0 and -math.sqrt(outside2) < self.depth:
                continue
            last = tips[-1]
            d = float(region.signed_distance(last))
            self._anchors[name] = (region, last.copy(), d)  # type: ignore[assignment]
            r2 = 0.0
            for a, b, c in zip(lo, hi, last.tolist(), strict=True):
                r2 += max(c - a, b - c) ** 2
            r = math.sqrt(r2)
            if r - d <= max(self.depth, self.margin):
                self.depth = max(self.depth, -d)
                continue
            for j, tip in enumerate(tips):
                self._observe_tip(tip, float(times[j]), {name: region})


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_forbidden_entrys_block_step_is_bitwise_its_numpy_reference(sim, seed: int) -> None:
    """The engine's block step of ``forbidden_entry`` (plain floats: the tips' bounding box
    from their coordinates) takes every decision its numpy reference takes: after every
    block of a tool tip that wanders near, along and into three regions, the same depth, the
    same entry, the same tips waiting for the batch's closest approach."""
    from hapto_sim.virtual_fixtures import BoxRegion, CapsuleRegion

    m, _ = sim
    spec = ForbiddenEntrySpec(
        **common("forbidden_entry", Role.FAILURE), fixtures=("a", "b", "c"), margin=0.004
    )
    from hapto_sim.tasks.predicates import judge_kernels

    fast, ref, boxed = ForbiddenEntry(spec, m), _ReferenceEntry(spec, m), ForbiddenEntry(spec, m)
    kernels = judge_kernels()  # the engine's compiled box of the tips (when built)
    box = (ctypes.c_double * 9)()
    regions = {
        "a": SphereRegion((0.3, 0.0, 1.0), 0.05),
        "b": CapsuleRegion((-0.3, 0.2, 1.0), (-0.1, 0.3, 1.1), 0.03),
        "c": BoxRegion((0.0, -0.3, 0.9), (0.05, 0.02, 0.04), (0.9, 0.1, 0.3, 0.2)),
    }
    rng = np.random.default_rng(seed)
    rows = np.zeros((10, 40))  # the tips are a strided view, as the engine's record rows
    tip = np.array([0.1, 0.1, 1.0])
    goal = np.array([0.3, 0.0, 1.0])
    kinds = set()
    for k in range(3000):
        if k % 60 == 0:  # a new goal now and then: near, onto or into a region
            goal = list(regions.values())[k // 60 % 3].bounds()[0] + rng.uniform(-0.05, 0.1, 3)
        n = int(rng.integers(1, 11)) if k % 7 == 0 else 10
        for j in range(n):
            tip = tip + 0.02 * (goal - tip) + rng.normal(0.0, 0.0015, 3)
            rows[j, 19:22] = tip
        rows[:n, 0] = 0.01 * k + 0.001 * np.arange(n)
        tips, times = rows[:n, 19:22], rows[:n, 0]
        before = len(fast._pending), dict(fast._anchors)
        fast._observe_block(tips, times, regions, float(times[-1]))
        ref._observe_block(tips, times, regions, float(times[-1]))
        if kernels is not None:
            kernels.tip_box(rows.ctypes.data + 8 * 19, rows.shape[1], n, ctypes.addressof(box))
            boxed._observe_block(tips, times, regions, float(times[-1]), box[:])
            assert boxed.depth == ref.depth and boxed.first == ref.first, k
            assert boxed._pending == fast._pending
        kinds.add("pending" if len(fast._pending) > before[0] else "other")
        moved = any(fast._anchors[n] is not before[1].get(n) for n in fast._anchors)
        kinds.add("anchor" if moved else "other")
        assert fast.depth == ref.depth and fast.first == ref.first, k
        assert [(a, b, list(c)) for a, b, c in fast._pending] == [
            (a, b, c.tolist()) for a, b, c in ref._pending
        ]
        if k % 10 == 9:  # a batch's end
            fast.flush()
            ref.flush()
            boxed.flush()
            assert fast.depth == ref.depth == (boxed.depth if kernels else ref.depth), k
    assert fast.first is not None and {"pending", "anchor", "other"} <= kinds


TWO_MOVERS = """
<mujoco>
  <option gravity="0 0 0"/>
  <worldbody>
    <body name="left" pos="-0.2 0 0">
      <freejoint/>
      <geom name="left_box" type="box" size="0.02 0.02 0.1" pos="0 0.05 0" euler="20 0 10"/>
      <geom name="left_cap" type="capsule" fromto="0 0 0 0.1 0 0.05" size="0.015"/>
    </body>
    <body name="right" pos="0.2 0 0">
      <freejoint/>
      <geom name="right_box" type="box" size="0.03 0.02 0.08" pos="0 -0.04 0" euler="0 30 0"/>
      <geom name="right_ell" type="ellipsoid" size="0.04 0.02 0.03" pos="-0.05 0 0.02"/>
    </body>
  </worldbody>
</mujoco>
"""


def _two_movers() -> tuple[mujoco.MjModel, mujoco.MjData, ClearanceSpec]:
    """TWO_MOVERS, its data and a clearance between its bodies."""
    m = mujoco.MjModel.from_xml_string(TWO_MOVERS)
    spec = ClearanceSpec(
        **common("clearance", Role.FAILURE),
        group_a=GroupSpec("left", ("left",)),
        group_b=GroupSpec("right", ("right",)),
        min=0.02,
        every=0.01,
    )
    return m, mujoco.MjData(m), spec


class _Counted:
    """A function that counts its calls."""

    def __init__(self, fn: object) -> None:
        self.fn, self.calls = fn, 0

    def __call__(self, *args: object) -> float:
        self.calls += 1
        return self.fn(*args)  # type: ignore[operator, no-any-return]


def test_clearance_skips_a_sample_only_while_both_groups_provably_stay_beyond() -> None:
    """Both groups move, toward each other and apart again (episodes of 200 samples, a fresh
    predicate each): after every sample the clearance is exactly the smallest brute-force
    minimum so far, although most samples skip every pair at once (the near pairs' least
    bound less twice the largest move: it fails with once)."""
    m, d, spec = _two_movers()
    rng = np.random.default_rng(5)
    unit = np.array([1.0, 0.0, 0.0, 0.0])
    poses = [(np.array([-0.2, 0.0, 0.0]), unit.copy()), (np.array([0.2, 0.0, 0.0]), unit.copy())]
    geom_distance = mujoco.mj_geomDistance
    counted = _Counted(geom_distance)
    idle = near = 0
    for k in range(4000):
        if k % 200 == 0:
            p, running = make_predicate(spec, m), math.inf
        toward = k % 200 < 100
        for side, (pos, quat) in enumerate(poses):
            step = 0.0007 if toward == (side == 0) else -0.0007
            pos += np.array([step, 0.0, 0.0]) + rng.normal(0.0, 0.0003, 3)
            omega = rng.normal(0.0, 0.004, 3)
            angle = float(np.linalg.norm(omega))
            dq = np.zeros(4)
            mujoco.mju_axisAngle2Quat(dq, omega / max(angle, 1e-12), angle)
            mujoco.mju_mulQuat(quat, dq, quat.copy())
            mujoco.mju_normalize4(quat)
        d.qpos[:3], d.qpos[3:7] = poses[0]
        d.qpos[7:10], d.qpos[10:14] = poses[1]
        mujoco.mj_forward(m, d)
        before = counted.calls
        mujoco.mj_geomDistance = counted
        try:
            p.update(d, float(k))  # 1 s apart: every update is a sample
        finally:
            mujoco.mj_geomDistance = geom_distance
        idle += counted.calls == before
        brute = min(geom_distance(m, d, i, j, p.distmax, None) for i, j in p.pairs)
        running = min(running, brute)
        assert p.value == running, k
        near += 0.0 < brute < p.distmax
    assert near > 1000 and idle > 1000  # they came near; many samples asked no pair


def _clearance_state(p: object) -> tuple[object, ...]:
    """Everything a clearance's sample leaves behind: its result, its time, and the arrays of
    its samples (the gate's and bounds' numbers, the poses, the moves), as bytes."""
    g = p._geoms  # type: ignore[attr-defined]
    counts, numbers = g.arrays
    return (
        p.value,  # type: ignore[attr-defined]
        p._where,  # type: ignore[attr-defined]
        p.samples,  # type: ignore[attr-defined]
        p.next_t,  # type: ignore[attr-defined]
        p._gate.state(),  # type: ignore[attr-defined]
        *(a.tobytes() for a in (counts, numbers, g.lower, g.reference, g.buffer, g.squares)),
        g.moves.tobytes(),
        g.near[: counts[4]].tobytes(),
    )


class _Twins:
    """A clearance with its compiled sample and its Python reference (``compiled=False``),
    fed alike; :meth:`observe` asserts that both are left in the same state, bit for bit, and
    counts what the samples did (a new broad phase, the near pairs gone through, all skipped
    at once; an unbounded near pair)."""

    def __init__(self, spec: ClearanceSpec, m: mujoco.MjModel) -> None:
        from hapto_sim.tasks.predicates import judge_kernels

        if judge_kernels() is None:
            pytest.skip("the compiled clearance sample is not built")
        self.spec, self.model = spec, m
        self.redone = self.gone_through = self.skipped = self.unbounded = 0
        self.reset()

    def reset(self) -> None:
        from hapto_sim.tasks.predicates import Clearance

        self.fast = Clearance(self.spec, self.model)
        self.slow = slow = Clearance(self.spec, self.model, compiled=False)
        near_pairs = slow._near_pairs

        def counted(*args: object) -> int:
            self.gone_through += 1
            return near_pairs(*args)  # type: ignore[arg-type]

        slow._near_pairs = counted  # type: ignore[method-assign]

    def observe(self, d: mujoco.MjData, t: float, extra: object = None) -> None:
        gate = self.fast._gate
        before = gate.state()
        self.fast._observe(d, t, extra)  # type: ignore[arg-type]
        assert self.fast._geoms.views[5] is not None  # the compiled sample ran
        gone_through, samples = self.gone_through, self.slow.samples
        self.slow._observe(d, t, extra)  # type: ignore[arg-type]
        self.skipped += self.gone_through == gone_through and self.slow.samples > samples
        assert _clearance_state(self.fast) == _clearance_state(self.slow), self.fast.samples
        after = gate.state()
        self.redone += after[:3] != before[:3]
        self.unbounded += after[3] == -math.inf


def test_clearances_compiled_sample_is_its_python_one_while_the_geoms_tumble() -> None:
    """Geoms that turn and come near a plane (unbounded) and a post, now and then jumping:
    after every sample the compiled clearance sample and its Python reference hold the same
    value, place, bounds, broad phase, poses and moves, bit for bit (many new broad phases;
    the near pairs one by one in every sample, the plane's always among them)."""
    m, d, spec = _tumbler()
    twins = _Twins(spec, m)
    for k in _tumble(m, d, 8, 1500, -0.35):  # (down to the floor)
        if k % 150 == 0:
            twins.reset()
        twins.observe(d, float(k))
    # The plane is unbounded (its pairs always near, never bounded): no sample skips all.
    assert twins.redone > 20 and twins.gone_through == 1500 and twins.unbounded == 1500


def test_clearances_compiled_sample_is_its_python_one_between_two_movers() -> None:
    """Two free bodies moving toward each other and apart (boxes, a capsule, an ellipsoid):
    the compiled sample and its Python reference stay bit for bit alike after every sample."""
    m, d, spec = _two_movers()
    rng = np.random.default_rng(6)
    twins = _Twins(spec, m)
    for k in range(1200):
        if k % 300 == 0:
            twins.reset()
            offset = rng.normal(0.0, 0.01, m.nq)
        phase = (k % 300) / 300.0
        d.qpos[:] = 0.0
        d.qpos[3] = d.qpos[10] = 1.0
        d.qpos[0], d.qpos[7] = -0.2 + 0.15 * phase, 0.2 - 0.15 * phase
        d.qpos[:] += offset + rng.normal(0.0, 0.0005, m.nq)
        mujoco.mj_forward(m, d)
        twins.observe(d, float(k))
    assert twins.redone > 4 and twins.gone_through > 100 and twins.skipped > 50


@pytest.mark.parametrize("task", ["b_insert_upper_pin", "d_disconnect_upper"])
def test_clearances_compiled_sample_is_its_python_one_on_a_real_task(task: str) -> None:
    """On a scripted task in the engine's block step, a compiled clearance and its Python
    reference, fed the blocks the run's own clearance is fed, hold the same state after every
    block, bit for bit, and the run's own (compiled) ends in that state too."""
    from hapto_sim.hydraulics import callbacks
    from hapto_sim.paths import TASKS_DIR
    from hapto_sim.session import ScriptedInputs, Session
    from hapto_sim.session.headless import step_source
    from hapto_sim.tasks.predicates import Clearance

    session = Session(load_task(TASKS_DIR / f"{task}.toml"), block_periods=10)
    session.start()
    run = session.run
    own = next(p for p in run.predicates if isinstance(p, Clearance))
    twins = _Twins(own.spec, run.model)
    observe = own._observe

    def both(data: mujoco.MjData, t: float, extra: object) -> None:
        observe(data, t, extra)  # type: ignore[arg-type]
        twins.observe(data, t, extra)

    own._observe = both  # type: ignore[method-assign]
    source = ScriptedInputs(run)
    try:
        with callbacks.installed():
            while run.steps < 9000 and step_source(session, source):
                pass
    finally:
        del own._observe
        session.close()
    assert _clearance_state(own) == _clearance_state(twins.slow)
    assert own.samples > 800 and twins.redone > 10 and twins.gone_through > 100
    assert twins.skipped > 300


def test_valve_saturations_compiled_count_is_its_numpy_one(sim) -> None:
    """The engine's compiled count of saturated periods over its record rows (any valve at
    |u| >= the threshold; NaN, as numpy's maximum, counts as not) equals ``valve_saturation``'s
    own count of the same rows."""
    from hapto_sim.tasks.predicates import judge_kernels

    kernels = judge_kernels()
    if kernels is None:
        pytest.skip("the compiled judging is not built")
    m, _ = sim
    spec = ValveSaturationSpec(**common("valve_saturation", Role.FAILURE), max_fraction=0.1)
    rng = np.random.default_rng(6)
    rows = np.zeros((100, 66))
    for trial in range(50):
        u = rng.normal(0.0, 6.0, (100, 6))
        u[rng.random((100, 6)) < 0.05] = 9.9  # exactly at the threshold
        u[rng.random((100, 6)) < 0.05] = -9.9
        u[rng.random((100, 6)) < 0.01] = np.nan
        rows[:, 43:49] = u
        j, n = int(rng.integers(0, 50)), int(rng.integers(1, 51))
        ref, fast = make_predicate(spec, m), make_predicate(spec, m)
        ref.update(None, 0.0, {"valve_voltages": rows[j : j + n, 43:49]})  # type: ignore[arg-type]
        at = rows.ctypes.data + 8 * (j * 66 + 43)
        fast.observe_count(n, kernels.count_beyond(at, 66, n, 6, fast.threshold))  # type: ignore[attr-defined]
        assert (fast.samples, fast.saturated) == (ref.samples, ref.saturated), trial
        assert 0 < ref.saturated < n or n < 5


def test_state_predicates_norm_is_numpys() -> None:
    """The state predicates' distances (_norm) are np.linalg.norm's to the last bit."""
    from hapto_sim.tasks.predicates import _norm

    rng = np.random.default_rng(13)
    for v in rng.normal(0.0, 1.0, (2000, 3)) * rng.uniform(1e-6, 10.0, (2000, 1)):
        assert _norm(v) == float(np.linalg.norm(v))


def test_the_block_judges_norms_are_numpys() -> None:
    """The compiled state predicates' two measures (``hapto_judge_norms``: |a − b| and
    (a − b) · axis) are bit for bit :func:`_norm` and numpy's ``@`` on 20,000 random vector
    triples of every scale; the load-time check (_norms_agree) passes here and fails for
    norms summed in another order."""
    from hapto_sim.tasks import predicates

    kernels = predicates.judge_kernels()
    if kernels is None:
        pytest.skip("the compiled judging is not built")
    lib = ctypes.CDLL(str(predicates.native.extension_path(predicates.__file__, "_judge")))
    norms = lib.hapto_judge_norms
    norms.restype, norms.argtypes = None, [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
    rng = np.random.default_rng(14)
    n = 20000
    v = rng.standard_normal((n, 9)) * np.exp(rng.uniform(-12.0, 5.0, (n, 3))).repeat(3, axis=1)
    out = np.zeros(2 * n)
    norms(v.ctypes.data, n, out.ctypes.data)
    for i in range(n):
        a, b, axis = v[i, :3], v[i, 3:6], v[i, 6:]
        assert out[2 * i] == predicates._norm(a - b) == float(np.linalg.norm(a - b)), i
        assert out[2 * i + 1] == float((a - b) @ axis), i
    assert predicates._norms_agree(norms) and kernels.judge_block is not None

    def right_first(at: int, count: int, into: int) -> None:  # (x² + (y² + z²))
        w = np.ctypeslib.as_array((ctypes.c_double * (9 * count)).from_address(at))
        r = np.ctypeslib.as_array((ctypes.c_double * (2 * count)).from_address(into))
        for k in range(count):
            x, y, z = (w[9 * k : 9 * k + 3] - w[9 * k + 3 : 9 * k + 6]).tolist()
            r[2 * k] = math.sqrt(x * x + (y * y + z * z))
            r[2 * k + 1] = float(
                (w[9 * k : 9 * k + 3] - w[9 * k + 3 : 9 * k + 6]) @ w[9 * k + 6 : 9 * k + 9]
            )

    assert not predicates._norms_agree(right_first)


def test_the_block_judge_falls_back_when_its_norms_are_not_numpys(monkeypatch) -> None:
    """A library whose norms differ from numpy's here is loaded without its block judge (one
    warning): the engine then judges with the predicates' own methods."""
    from hapto_sim.tasks import predicates

    if predicates.judge_kernels() is None:
        pytest.skip("the compiled judging is not built")
    monkeypatch.setattr(predicates, "_kernels", [])
    monkeypatch.setattr(predicates, "_norms_agree", lambda norms: False)
    with pytest.warns(RuntimeWarning, match="norms differ from numpy's"):
        kernels = predicates.judge_kernels()
    assert kernels is not None and kernels.judge_block is None and kernels.tip_box is not None


def test_the_block_judge_takes_the_state_predicates_as_their_own_observe(sim) -> None:
    """On 3,000 random states of the inline scene, the compiled block judge's state
    predicates (every class, both signs of a bound, both ends of a range, end and any time)
    end each block, once stored, with the value, best, ever and reference their own update
    gives, bit for bit; a block judge loaded again mid-way (a batch's start) goes on alike."""
    from hapto_sim.tasks import predicates
    from hapto_sim.tasks.predicates import BlockJudge

    kernels = predicates.judge_kernels()
    if kernels is None or kernels.judge_block is None:
        pytest.skip("the compiled judging is not built")
    m, d = sim
    anytime = {"when": When.ANY}
    specs = [
        JointDisplacementSpec(**common("joint_displacement"), joint="pin_slide", min=0.03),
        JointDisplacementSpec(**common("joint_displacement"), joint="pin_slide", min=-0.03),
        JointDisplacementSpec(
            **common("joint_displacement", **anytime), joint="pin_slide", min=0.03, abs=True
        ),
        JointRotationSpec(**common("joint_rotation", **anytime), joint="nut_turn", min_deg=30.0),
        BodyDistanceSpec(**common("body_distance"), body_a="pin", body_b="nut", min=0.45),
        BodyDistanceSpec(
            **common("body_distance", **anytime), body_a="pin", site="target", max=0.02
        ),
        BodyDistanceSpec(
            **common("body_distance", **anytime),
            body_a="stick_link",
            body_b="pin",
            min=0.3,
            max=0.6,
        ),
        BodyDisplacementSpec(**common("body_displacement", **anytime), body="pin", min=0.02),
        BodyDisplacementSpec(
            **common("body_displacement", **anytime), body="stick_link", axis=(0, 1, 0), min=-0.1
        ),
        SiteNearSpec(**common("site_near", **anytime), site_a="tip", site_b="target", max=0.6),
    ]
    mine, ref = ([make_predicate(s, m) for s in specs] for _ in range(2))
    rows = np.zeros((10, 40))
    judge = BlockJudge(kernels.judge_block, m, d, mine, [], {}, rows, (19, 0, 43, 6))
    assert len(judge.states) == len(specs) and not judge.rest
    rng = np.random.default_rng(15)
    names = ("pin_slide", "nut_turn", "stick_y")
    for k in range(3000):
        for name in names:
            d.qpos[m.joint(name).qposadr[0]] = rng.normal(0.0, 0.05 if name != "nut_turn" else 1.0)
        mujoco.mj_forward(m, d)
        rows[0, 0] = 0.01 * k
        seen = judge.block(0, 1)
        if seen:
            judge.settle(seen, rows[:1], slice(19, 22), 0)
        for p in ref:
            p.update(d, 0.01 * k)
        if k % 10 == 9:  # a batch's end, and the next one's start
            judge.store()
            for a, b in zip(mine, ref, strict=True):
                assert (a.value, a.best, a.ever) == (b.value, b.best, b.ever), (k, a.spec.name)
                ra, rb = getattr(a, "q0", None), getattr(b, "q0", None)
                pa, pb = getattr(a, "p0", None), getattr(b, "p0", None)
                assert ra == rb and (pa is None) == (pb is None), a.spec.name
                if pa is not None:
                    assert pa.tolist() == pb.tolist() and pa.dtype == pb.dtype
            judge.load()
    kinds = {(r.holds, r.value is not None) for r in (p.result() for p in ref)}
    assert {(True, True), (False, True)} <= kinds


def test_the_block_judge_counts_saturation_as_the_predicates_own(sim) -> None:
    """The compiled block judge's valve-saturation counts (every block's periods over the
    valve columns of the record rows; NaN, as numpy's maximum, counts as not saturated) are
    those of the predicates' own update with the same rows' voltages, and it flags a block
    exactly when one's fraction is beyond its bound (its ``holding``)."""
    from hapto_sim.tasks import predicates
    from hapto_sim.tasks.predicates import BlockJudge

    kernels = predicates.judge_kernels()
    if kernels is None or kernels.judge_block is None:
        pytest.skip("the compiled judging is not built")
    m, d = sim
    specs = [
        ValveSaturationSpec(
            **common("valve_saturation", Role.FAILURE), max_fraction=f, threshold_v=v
        )
        for f, v in ((0.6, 9.9), (0.999, 4.0), (0.5, 10.0))
    ]
    rng = np.random.default_rng(16)
    rows = np.zeros((100, 66))
    flagged = set()
    for trial in range(30):
        mine, ref = ([make_predicate(s, m) for s in specs] for _ in range(2))
        judge = BlockJudge(
            kernels.judge_block, m, d, [], [], {}, rows, (19, 0, 43, 6), saturation=mine
        )
        for _ in range(20):
            rows[:] = rng.normal(0.0, 6.0, rows.shape)  # (every column its own values)
            u = rows[:, 43:49]
            u[rng.random(u.shape) < 0.05] = 9.9  # exactly at the threshold
            u[rng.random(u.shape) < 0.01] = np.nan
            row, n = int(rng.integers(0, 90)), int(rng.integers(1, 11))
            seen = judge.block(row, n)
            for p in ref:
                p.update(None, 0.0, {"valve_voltages": rows[row : row + n, 43:49]})  # type: ignore[arg-type]
            judge.store_counts()
            for a, b in zip(mine, ref, strict=True):
                assert (a.samples, a.saturated) == (b.samples, b.saturated), trial
            assert bool(seen & 8) == any(p.holding() for p in ref), trial
            flagged.add(bool(seen & 8))
            judge.load()
    assert flagged == {True, False}
