"""Task-file loader: a valid file loads into a frozen spec; malformed files give one clear error."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hapto_sim.exceptions import InvalidInput
from hapto_sim.tasks import (
    FixtureKind,
    FixtureType,
    JointDisplacementSpec,
    PhaseEnd,
    TaskFileError,
    Tool,
    When,
    load_task,
    load_tasks,
)
from hapto_sim.tasks.spec import CollisionSpec, ForbiddenEntrySpec, TimeoutSpec
from hapto_sim.virtual_fixtures import CirclePath, FixtureMode, GuidanceFixture, LinePath

MINIMAL = """\
[task]
name = "pull_pin"
scene = "scene.xml"
tool = "hook"
timeout = 30.0
"""

FULL = """\
[task]
name = "c_pull_upper"
title = "Pull the upper cotter pin out"
scene = "scene.xml"
tool = "hook"
timeout = 40.0
seed = 3

[mapping]
scale = 4.0
rotation = [1.0, 0.0, 0.0, 0.0]
offset = "auto"
anchor_site = "pin_eye"

[groups]
stick = ["hotstick_link", "hook*"]
energised = ["conductor"]

[[fixtures]]
name = "pull_line"
type = "guidance"
kind = "sloped_line"
sites = ["pin_eye"]
heading = 1.5707963
length = 0.08
slope = 0.05
tolerance = 0.003

[[fixtures]]
name = "keep_off"
type = "forbidden"
kind = "capsule"
mode = "admittance"
points = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.5]]
radius = 0.09

[[fixtures]]
name = "nut_circle"
type = "guidance"
kind = "circle"
capture = true
capture_phase = "approach"

[[phases]]
name = "approach"
instructions = "Bring the hook to the pin's eye."
fixtures = ["keep_off"]

[[phases]]
name = "task"
fixtures = ["pull_line", "keep_off", "nut_circle"]
until = "predicate"
predicate = "pin_out"

[[phases]]
name = "return"
until = "duration"
duration = 5.0

[[success]]
name = "pin_out"
kind = "joint_displacement"
joint = "pin_slide"
min = 0.03
abs = true

[[failure]]
kind = "collision"
group_a = "stick"
group_b = "energised"

[[failure]]
kind = "timeout"

[[failure]]
kind = "forbidden_entry"
margin = 0.005

[operator]
tremor_amplitude = 0.0003

[[operator.waypoints]]
t = 0.0
master = [0.0, 0.0, 0.0]

[[operator.waypoints]]
t = 4.0
site = "pin_eye"
offset = [0.0, -0.05, 0.0]
button = true

[[operator.waypoints]]
t = 5.0
site = "pin_eye"
button = true

[[operator.waypoints]]
t = 6.0
site = "pin_eye"
phase = "task"

[[operator.waypoints]]
t = 12.0
phase = "return"
master = [0.0, 0.0, 0.0]
"""


@pytest.fixture()
def models(tmp_path: Path) -> Path:
    d = tmp_path / "models"
    d.mkdir()
    (d / "scene.xml").write_text("<mujoco/>")
    (d / "other.xml").write_text("<mujoco/>")
    return d


def write(tmp_path: Path, text: str, name: str = "task.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def load(tmp_path: Path, models: Path, text: str, name: str = "task.toml"):
    return load_task(write(tmp_path, text, name), models_dir=models)


# -- valid files -----------------------------------------------------------------------------
def test_minimal_file_loads_with_defaults(tmp_path: Path, models: Path) -> None:
    task = load(tmp_path, models, MINIMAL)
    assert task.name == "pull_pin"
    assert task.title == "pull_pin"
    assert task.tool is Tool.HOOK
    assert task.timeout == 30.0
    assert task.control_rate == 1000.0
    assert task.seed == 0
    assert task.scene == (models / "scene.xml").resolve()
    assert task.fixtures == () and task.phases == () and task.operator is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        task.name = "x"  # type: ignore[misc]


def test_full_file_loads(tmp_path: Path, models: Path) -> None:
    task = load(tmp_path, models, FULL)
    assert task.mapping.offset is None and task.mapping.anchor_site == "pin_eye"
    mapping = task.mapping.build(lambda name: np.array([1.0, 2.0, 3.0]))
    assert np.allclose(mapping.to_slave(np.zeros(3)), [1.0, 2.0, 3.0])
    assert mapping.scale == 4.0

    line, keep, circle = task.fixtures
    assert line.kind is FixtureKind.SLOPED_LINE and line.n_points == 1
    assert line.spring.tolerance == 0.003 and line.spring.stiffness == 500.0
    assert keep.type is FixtureType.FORBIDDEN and keep.mode is FixtureMode.ADMITTANCE
    assert keep.spring.tolerance == 0.0  # regions default to no tolerance
    assert circle.capture and circle.n_points == 2 and circle.capture_phase == "approach"

    built = line.build(resolve_site=lambda name: np.array([0.0, 0.0, 1.0]))
    assert isinstance(built, GuidanceFixture) and isinstance(built.path, LinePath)
    assert built.path.length == pytest.approx(0.08)
    assert math.atan(built.path.slope) == pytest.approx(0.05, rel=1e-6)
    captured = circle.build([np.array([0.0, 0.0, 1.0]), np.array([0.05, 0.0, 1.0])])
    assert isinstance(captured.path, CirclePath) and captured.path.radius == pytest.approx(0.05)

    assert [p.name for p in task.phases] == ["approach", "task", "return"]
    assert task.phases[1].until is PhaseEnd.PREDICATE and task.phases[2].duration == 5.0
    (pin_out,) = task.success
    assert isinstance(pin_out, JointDisplacementSpec)
    assert pin_out.when is When.END and pin_out.phase == "task" and pin_out.abs
    collision, timeout, entry = task.failure
    assert isinstance(collision, CollisionSpec) and collision.group_b.patterns == ("conductor",)
    assert isinstance(timeout, TimeoutSpec) and timeout.timeout == 40.0  # the task's timeout
    assert isinstance(entry, ForbiddenEntrySpec) and entry.fixtures == ("keep_off",)
    assert task.operator is not None
    assert task.operator.waypoints[0].phase == "approach"  # first phase filled in
    assert task.operator.tremor_frequency == (8.0, 12.0)


def test_composite_task_loads_steps(tmp_path: Path, models: Path) -> None:
    write(tmp_path, MINIMAL.replace("pull_pin", "c_pull"), "c_pull.toml")
    write(tmp_path, MINIMAL.replace("pull_pin", "b_insert"), "b_insert.toml")
    composite = """\
[task]
name = "change_insulator"
steps = ["c_pull.toml", "b_insert"]
"""
    task = load(tmp_path, models, composite, "change.toml")
    assert task.is_composite
    assert [s.name for s in task.steps] == ["c_pull", "b_insert"]
    assert task.timeout == 60.0 and task.tool is None


def test_load_tasks_reads_directory_sorted(tmp_path: Path, models: Path) -> None:
    d = tmp_path / "tasks"
    d.mkdir()
    for name in ("b_two", "a_one"):
        (d / f"{name}.toml").write_text(MINIMAL.replace("pull_pin", name))
    tasks = load_tasks(d, models_dir=models)
    assert [t.name for t in tasks] == ["a_one", "b_two"]
    (d / "c_dup.toml").write_text(MINIMAL.replace("pull_pin", "a_one"))
    with pytest.raises(TaskFileError, match="duplicate task name 'a_one'"):
        load_tasks([d], models_dir=models)


# -- malformed files -------------------------------------------------------------------------
FIXTURE = """
[[fixtures]]
name = "pull_line"
type = "guidance"
kind = "line"
points = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]
"""
PHASE = """
[[phases]]
name = "approach"
"""

BAD: list[tuple[str, str, str]] = [
    # (id, file text, expected message fragment)
    (
        "unknown key with suggestion",
        MINIMAL + FIXTURE + "tolerence = 0.002\n",
        "fixtures[0].tolerence: unknown key 'tolerence' (did you mean 'tolerance'?)",
    ),
    (
        "unknown top-level table",
        MINIMAL + "[fixture]\nname = 'x'\n",
        "fixture: unknown key 'fixture' (did you mean 'fixtures'?)",
    ),
    (
        "wrong type",
        MINIMAL + FIXTURE + "stiffness = 'abc'\n",
        "fixtures[0].stiffness: expected a number [N/m], got 'abc'",
    ),
    (
        "bool is not a number",
        MINIMAL.replace("30.0", "true"),
        "task.timeout: expected a number [s], got true",
    ),
    (
        "missing field",
        MINIMAL.replace('tool = "hook"\n', ""),
        "task.tool: missing required key 'tool'",
    ),
    ("missing [task]", FIXTURE, "task: missing required table [task]"),
    (
        "bad enum with suggestion",
        MINIMAL.replace('"hook"', '"hok"'),
        "task.tool: expected one of 'hook', 'u_tool', 'socket_wrench', got 'hok' "
        "(did you mean 'hook'?)",
    ),
    (
        "kind of the wrong fixture type",
        MINIMAL + FIXTURE.replace('"line"', '"sphere"'),
        "fixtures[0].kind: expected one of 'line', 'horizontal_line'",
    ),
    (
        "bad vector length",
        MINIMAL + FIXTURE.replace("[0.1, 0.0, 0.0]", "[0.1, 0.0]"),
        "fixtures[0].points[1]: expected an array of 3 numbers [x, y, z], got an array of 2",
    ),
    (
        "non-finite number",
        MINIMAL + FIXTURE + "stiffness = inf\n",
        "fixtures[0].stiffness: expected a finite number, got inf",
    ),
    (
        "nan in a vector",
        MINIMAL + FIXTURE.replace("[0.1, 0.0, 0.0]", "[0.1, nan, 0.0]"),
        "fixtures[0].points[1][1]: expected a finite number, got nan",
    ),
    (
        "negative tolerance",
        MINIMAL + FIXTURE + "tolerance = -0.001\n",
        "fixtures[0].tolerance: expected a number in [0, 0.5] [m], got -0.001",
    ),
    (
        "wrong point count",
        MINIMAL + FIXTURE.replace(", [0.1, 0.0, 0.0]", ""),
        "fixtures[0].points: expected 2 point(s) for kind 'line', got 1",
    ),
    (
        "key of another kind",
        MINIMAL + FIXTURE + "radius = 0.1\n",
        "fixtures[0].radius: key 'radius' does not apply to kind 'line'",
    ),
    (
        "two geometry sources",
        MINIMAL + FIXTURE + "sites = ['a', 'b']\n",
        "fixtures[0].sites: expected exactly one of 'points', 'sites' or 'capture = true'",
    ),
    (
        "undefined fixture reference",
        MINIMAL + FIXTURE + PHASE + "fixtures = ['pul_line']\n",
        "phases[0].fixtures[0]: undefined fixture 'pul_line' (did you mean 'pull_line'?) "
        "(defined: 'pull_line')",
    ),
    (
        "bad phase name",
        MINIMAL + PHASE.replace('"approach"', '"two words"'),
        "phases[0].name: expected an identifier",
    ),
    (
        "duplicate phase",
        MINIMAL + PHASE + PHASE,
        "phases[1].name: duplicate phase name 'approach'",
    ),
    (
        "undefined capture phase",
        MINIMAL
        + PHASE
        + FIXTURE.replace("points = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]", "capture = true")
        + "capture_phase = 'aproach'\n",
        "fixtures[0].capture_phase: undefined phase 'aproach' (did you mean 'approach'?)",
    ),
    (
        "undefined group",
        MINIMAL + "[groups]\narm = ['base_link']\n[[failure]]\nkind = 'collision'\n"
        "group_a = 'arm'\ngroup_b = 'line'\n",
        "failure[0].group_b: undefined group 'line'",
    ),
    (
        "unknown predicate kind",
        MINIMAL + "[[success]]\nkind = 'joint_displacment'\njoint = 'j'\nmin = 0.1\n",
        "success[0].kind: expected one of 'joint_displacement', 'joint_rotation', "
        "'body_distance', 'body_displacement', 'site_near', got 'joint_displacment' "
        "(did you mean 'joint_displacement'?)",
    ),
    (
        "failure kind used as success",
        MINIMAL + "[[success]]\nkind = 'collision'\n",
        "got 'collision' (a failure kind: put it under [[failure]])",
    ),
    (
        "key of another predicate kind",
        MINIMAL + "[[success]]\nkind = 'site_near'\nsite_a = 'a'\nsite_b = 'b'\nmax = 0.1\n"
        "min_deg = 3\n",
        "success[0].min_deg: unknown key 'min_deg'",
    ),
    (
        "undefined phase predicate",
        MINIMAL + PHASE + "until = 'predicate'\npredicate = 'pin_out'\n",
        "phases[0].predicate: undefined success predicate 'pin_out'",
    ),
    (
        "waypoint phase out of order",
        MINIMAL
        + PHASE
        + PHASE.replace("approach", "task")
        + "[operator]\n[[operator.waypoints]]\nt = 0.0\nmaster = [0, 0, 0]\nphase = 'task'\n"
        "[[operator.waypoints]]\nt = 1.0\nmaster = [0, 0, 0]\nphase = 'approach'\n",
        "operator.waypoints[1].phase: expected phases in the order of [[phases]]",
    ),
    (
        "waypoint times not increasing",
        MINIMAL + "[operator]\n[[operator.waypoints]]\nt = 1.0\nmaster = [0, 0, 0]\n"
        "[[operator.waypoints]]\nt = 1.0\nmaster = [0, 0, 0]\n",
        "operator.waypoints[1].t: expected times increasing, got 1 after 1",
    ),
    (
        "slave waypoint while clutch pressed",
        MINIMAL + "[operator]\n[[operator.waypoints]]\nt = 0.0\nmaster = [0, 0, 0]\n"
        "clutch_pressed = true\n[[operator.waypoints]]\nt = 1.0\nposition = [0, 0, 1]\n",
        "operator.waypoints[1].position: expected 'master' coordinates while the clutch",
    ),
    (
        "missing button presses for capture",
        MINIMAL
        + PHASE
        + FIXTURE.replace("points = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]", "capture = true")
        + "capture_phase = 'approach'\n"
        + "[operator]\n[[operator.waypoints]]\nt = 0.0\nmaster = [0, 0, 0]\nbutton = true\n",
        "operator.waypoints: expected 2 button press(es) during phase 'approach' for the "
        "captured fixtures ('pull_line': 2), got 1",
    ),
    (
        "bad rotation",
        MINIMAL + "[mapping]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]\n",
        "mapping.rotation: expected a quaternion [w, x, y, z] or a 3x3 array of rows",
    ),
    (
        "auto offset without anchor",
        MINIMAL + "[mapping]\noffset = 'auto'\n",
        "mapping.anchor_site: missing required key 'anchor_site'",
    ),
    (
        "scene not found",
        MINIMAL.replace("scene.xml", "liveline/nope.xml"),
        "task.scene: expected an MJCF file relative to",
    ),
    (
        "array of tables expected",
        MINIMAL + "fixtures = 3\n",
        "fixtures: unknown key 'fixtures'",  # top-level keys belong in tables
    ),
]


@pytest.mark.parametrize(("text", "fragment"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_malformed_file_names_file_key_and_expectation(
    tmp_path: Path, models: Path, text: str, fragment: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(TaskFileError) as info:
        load_task(path, models_dir=models)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert fragment in message, message
    assert "\n" not in message
    assert isinstance(info.value, InvalidInput)


def test_toml_syntax_error_names_line(tmp_path: Path, models: Path) -> None:
    text = MINIMAL + "\n[[fixtures]]\nname = pull_line\n"
    path = write(tmp_path, text)
    with pytest.raises(TaskFileError) as info:
        load_task(path, models_dir=models)
    line = text.splitlines().index("name = pull_line") + 1
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}: line {line}, column ")
    assert "invalid TOML" in str(info.value)


def test_composite_rejects_cycles_and_own_tables(tmp_path: Path, models: Path) -> None:
    cyc = '[task]\nname = "loop"\nsteps = ["loop.toml"]\n'
    with pytest.raises(TaskFileError, match=r"task.steps\[0\]: step 'loop.toml' includes itself"):
        load(tmp_path, models, cyc, "loop.toml")
    write(tmp_path, MINIMAL, "a.toml")
    own = '[task]\nname = "c"\nsteps = ["a"]\n' + PHASE
    with pytest.raises(TaskFileError, match="phases: a composite task"):
        load(tmp_path, models, own, "c.toml")
    (models / "other.xml").write_text("<mujoco/>")
    write(tmp_path, MINIMAL.replace("scene.xml", "other.xml").replace("pull_pin", "b"), "b.toml")
    mixed = load(tmp_path, models, '[task]\nname = "c"\nsteps = ["a", "b"]\n', "c.toml")
    # Steps keep their own scenes (tool heads are swapped between sub-tasks).
    assert [s.scene.name for s in mixed.steps] == ["scene.xml", "other.xml"]


def test_missing_file_is_task_file_error(tmp_path: Path) -> None:
    with pytest.raises(TaskFileError, match="nope.toml: task file not found"):
        load_task(tmp_path / "nope.toml")


def test_documented_example_loads(tmp_path: Path, models: Path) -> None:
    doc = (Path(__file__).resolve().parent.parent / "docs" / "task-files.md").read_text()
    example = doc.split("## Example", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    (models / "liveline").mkdir()
    (models / "liveline" / "scene_hook.xml").write_text("<mujoco/>")
    task = load(tmp_path, models, example, "c_pull_upper.toml")
    assert task.name == "c_pull_upper" and task.tool is Tool.HOOK
    assert [p.name for p in task.phases] == ["approach", "task", "return"]
    assert task.operator is not None and task.operator.waypoints[2].phase == "task"
    assert task.mapping.master_anchor == (0.0, -0.04, 0.0)


# -- shared pieces: include and sweep ----------------------------------------------------------
FRAGMENT = """\
[mapping]
scale = 5.0
rotation = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]

[groups]
arm = ["turret_link", "hotstick_link"]
energised = ["string"]

[[fixtures]]
name = "keepout"
type = "forbidden"
kind = "capsule"
points = [[2.6, -1.0, 1.192], [2.6, 1.0, 1.192]]
radius = 0.05

[[failure]]
kind = "collision"
group_a = "arm"
group_b = "energised"

[[failure]]
kind = "timeout"
"""


def test_include_merges_tables_and_arrays(tmp_path: Path, models: Path) -> None:
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "common.toml").write_text(FRAGMENT)
    text = (
        'include = ["shared/common.toml"]\n'
        + MINIMAL
        + "[mapping]\noffset = [2.3, 0.0, 1.8]\n"
        + "[[fixtures]]\nname = 'keepout'\nradius = 0.08\n"  # adjusts the shared fixture
        + FIXTURE
        + "[[failure]]\nkind = 'forbidden_entry'\n"
    )
    task = load(tmp_path, models, text)
    assert task.mapping.scale == 5.0 and task.mapping.offset == (2.3, 0.0, 1.8)
    assert task.mapping.rotation[0] == (0.0, 1.0, 0.0)
    assert set(task.groups) == {"arm", "energised"}
    assert [f.name for f in task.fixtures] == ["keepout", "pull_line"]
    assert task.fixtures[0].radius == 0.08  # type: ignore[attr-defined]
    assert [p.kind for p in task.failure] == ["collision", "timeout", "forbidden_entry"]
    assert task.failure[2].fixtures == ("keepout",)  # type: ignore[attr-defined]


def test_errors_in_included_content_name_the_fragment(tmp_path: Path, models: Path) -> None:
    (tmp_path / "shared").mkdir()
    bad = tmp_path / "shared" / "common.toml"
    bad.write_text(FRAGMENT.replace("radius = 0.05", "radius = -1.0"))
    path = write(tmp_path, 'include = ["shared/common.toml"]\n' + MINIMAL)
    with pytest.raises(TaskFileError) as info:
        load_task(path, models_dir=models)
    assert str(info.value) == (
        f"{path}: fixtures[0].radius (from {bad.resolve()}): expected a number in (0, 10] [m], "
        "got -1.0"
    )
    bad.write_text("[task]\nname = 'x'\n")
    with pytest.raises(TaskFileError, match="a fragment cannot have 'task'"):
        load_task(path, models_dir=models)
    missing = write(tmp_path, 'include = ["nope.toml"]\n' + MINIMAL, "m.toml")
    with pytest.raises(TaskFileError, match=r"include\[0\]: expected a fragment file, 'nope.toml'"):
        load_task(missing, models_dir=models)


def test_sweep_turns_a_site_offset_about_the_site(tmp_path: Path, models: Path) -> None:
    text = (
        MINIMAL
        + "[operator]\n[[operator.waypoints]]\nt = 0.0\nmaster = [0, 0, 0]\n"
        + "[[operator.waypoints]]\nt = 1.0\nsite = 'bolt'\noffset = [-0.06, 0.0, 0.01]\n"
        + "sweep = { turn_deg = 90.0, duration = 1.0, every = 0.25 }\n"
        + "[[operator.waypoints]]\nt = 3.0\nmaster = [0, 0, 0]\n"
    )
    task = load(tmp_path, models, text)
    assert task.operator is not None
    wps = task.operator.waypoints
    assert [w.t for w in wps] == [0.0, 1.0, 1.25, 1.5, 1.75, 2.0, 3.0]
    last = wps[5].point
    assert last is not None and last.site == "bolt"
    assert np.allclose(last.offset, [0.0, -0.06, 0.01])  # a quarter turn counter-clockwise
    assert np.allclose(wps[3].point.offset, [-0.06 / math.sqrt(2), -0.06 / math.sqrt(2), 0.01])  # type: ignore[union-attr]
    early = text.replace("t = 3.0", "t = 1.5")
    with pytest.raises(
        TaskFileError,
        match=r"waypoints\[2\].t: expected times increasing, got 1.5 "
        r"after 2 \(a sweep's end\)",
    ):
        load(tmp_path, models, early)
    uneven = text.replace("duration = 1.0", "duration = 1.1")
    with pytest.raises(TaskFileError, match="sweep.duration: expected duration a whole multiple"):
        load(tmp_path, models, uneven)


def test_shipped_tasks_share_the_liveline_fragment() -> None:
    tasks_dir = Path(__file__).resolve().parent.parent / "tasks"
    for f in sorted(tasks_dir.glob("[a-d]_*.toml")):
        text = f.read_text()
        assert 'include = ["shared/liveline.toml"]' in text, f
        assert "[groups]" not in text and "[[failure]]" not in text, f
    for name in ("a_loosen_nut", "a_tighten_nut"):
        task = load_task(tasks_dir / f"{name}.toml")
        assert task.operator is not None and len(task.operator.waypoints) == 50
        assert "sweep" in (tasks_dir / f"{name}.toml").read_text()


# -- the registries ----------------------------------------------------------------------------
def test_every_registered_kind_is_complete() -> None:
    """A kind is one model in its registry, with a builder or an evaluator, and a docs row."""
    from hapto_sim.tasks import FIXTURE_KINDS, PREDICATE_KINDS
    from hapto_sim.tasks.predicates import EVALUATORS

    doc = (Path(__file__).resolve().parent.parent / "docs" / "task-files.md").read_text()
    assert set(FIXTURE_KINDS) == set(FixtureKind)
    for kind, model in FIXTURE_KINDS.items():
        assert model.kind_value() == kind.value
        assert f"| `{kind.value}` |" in doc, kind
        own = {"_fixture", "path", "region"} & set(vars(model))
        assert own or any(
            {"_fixture", "path", "region"} & set(vars(b)) for b in model.__mro__[1:-1]
        )
    for kind, model in PREDICATE_KINDS.items():
        assert model.kind_value() == kind and model in EVALUATORS, kind
        assert f"| `{kind}` |" in doc, kind


@pytest.mark.parametrize("kind", sorted(k.value for k in FixtureKind))
def test_every_fixture_kind_loads_and_builds(tmp_path: Path, models: Path, kind: str) -> None:
    """One minimal entry per kind (from the registry's point counts) validates and builds."""
    import trimesh

    from hapto_sim.tasks import FIXTURE_KINDS
    from hapto_sim.tasks.spec import GUIDANCE_KINDS

    model = FIXTURE_KINDS[FixtureKind(kind)]
    ftype = "guidance" if FixtureKind(kind) in GUIDANCE_KINDS else "forbidden"
    n = model.POINT_COUNTS[0]
    lines = ['name = "f"', f'type = "{ftype}"', f'kind = "{kind}"']
    if n:
        pts = [[0.1 * i, 0.05 * (i % 2), 1.0 + 0.1 * (i // 2)] for i in range(n)]
        lines.append(f"points = {pts}")
    extra = {
        "sphere": "radius = 0.1",
        "capsule": "radius = 0.1",
        "box": "half_extents = [0.1, 0.1, 0.1]",
    }
    if kind in extra:
        lines.append(extra[kind])
    if kind == "mesh":
        trimesh.creation.icosphere(radius=0.1).export(models / "ball.stl")
        lines.append('file = "ball.stl"')
    task = load(tmp_path, models, MINIMAL + "[[fixtures]]\n" + "\n".join(lines) + "\n")
    built = task.fixtures[0].build()
    assert built.name == "f"
