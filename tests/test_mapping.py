"""Master ↔ slave workspace mapping (Fig. 4.1) and the clutch (indexing)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidParameter
from hapto_sim.master import ClutchedMapping, WorkspaceMapping, quaternion_to_matrix
from hapto_sim.virtual_fixtures import GuidanceFixture, LinePath, SpringParams

finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
vec = st.tuples(finite, finite, finite).map(np.array)
quat = st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 0.1)
scale = st.floats(0.05, 50.0)
FAST = settings(max_examples=200, deadline=None)


@st.composite
def mappings(draw: st.DrawFn) -> WorkspaceMapping:
    return WorkspaceMapping(scale=draw(scale), rotation=draw(quat), offset=draw(vec))


@FAST
@given(m=mappings(), p=vec)
def test_round_trip_master_slave_master(m: WorkspaceMapping, p: np.ndarray) -> None:
    np.testing.assert_allclose(m.to_master(m.to_slave(p)), p, atol=1e-9)
    np.testing.assert_allclose(m.to_slave(m.to_master(p)), p, atol=1e-9)
    inv = m.inverse()
    np.testing.assert_allclose(inv.to_slave(p), m.to_master(p), atol=1e-9)
    np.testing.assert_allclose(m.compose(inv).to_slave(p), p, atol=1e-9)


@FAST
@given(m=mappings(), p=vec, q=vec)
def test_similarity_scales_distances_and_maps_vectors(
    m: WorkspaceMapping, p: np.ndarray, q: np.ndarray
) -> None:
    d_master = float(np.linalg.norm(p - q))
    d_slave = float(np.linalg.norm(m.to_slave(p) - m.to_slave(q)))
    assert d_slave == pytest.approx(m.scale * d_master, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(m.vector_to_slave(p - q), m.to_slave(p) - m.to_slave(q), atol=1e-9)
    np.testing.assert_allclose(m.vector_to_master(m.vector_to_slave(p)), p, atol=1e-9)


def test_quaternion_wxyz_and_batch() -> None:
    s = np.sqrt(0.5)
    m = WorkspaceMapping(scale=2.0, rotation=(s, 0.0, 0.0, s), offset=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(m.rotation, quaternion_to_matrix((s, 0, 0, s)))
    np.testing.assert_allclose(m.to_slave((1.0, 0.0, 0.0)), [1.0, 2.0, 0.0], atol=1e-12)
    batch = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(m.to_slave(batch), [[1.0, 2.0, 0.0], [1.0, 0.0, 2.0]], atol=1e-12)
    same = WorkspaceMapping(scale=2.0, rotation=m.rotation, offset=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(same.to_slave(batch), m.to_slave(batch))


def test_from_points() -> None:
    m = WorkspaceMapping.from_points((0.01, 0.0, 0.0), (1.5, 0.2, 0.8), scale=10.0)
    np.testing.assert_allclose(m.to_slave((0.01, 0.0, 0.0)), [1.5, 0.2, 0.8])
    np.testing.assert_allclose(m.to_slave((0.02, 0.0, 0.0)), [1.6, 0.2, 0.8])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"scale": 0.0},
        {"scale": -1.0},
        {"scale": float("nan")},
        {"rotation": np.diag([1.0, 1.0, -1.0])},  # reflection
        {"rotation": np.ones((3, 3))},
        {"rotation": (0.0, 0.0, 0.0, 0.0)},
        {"rotation": (1.0, 0.0)},
        {"offset": (0.0, 1.0)},
        {"offset": (0.0, np.inf, 0.0)},
    ],
)
def test_invalid_mapping_raises(kwargs: dict) -> None:
    with pytest.raises(InvalidParameter):
        WorkspaceMapping(**kwargs)


def test_mapping_is_immutable() -> None:
    m = WorkspaceMapping(offset=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        m.offset[0] = 5.0
    with pytest.raises(AttributeError):
        m.scale = 2.0  # type: ignore[misc]


def test_clutch_holds_and_reindexes_without_jump() -> None:
    s = np.sqrt(0.5)
    base = WorkspaceMapping(scale=5.0, rotation=(s, 0.0, 0.0, s), offset=(1.0, 2.0, 0.5))
    clutch = ClutchedMapping(base)
    m0 = np.array([0.01, 0.0, 0.0])
    target0 = clutch.slave_target(m0)
    np.testing.assert_allclose(target0, base.to_slave(m0))
    clutch.disengage()
    assert not clutch.engaged
    for m in (np.array([0.05, 0.03, 0.0]), np.array([-0.06, 0.02, 0.04])):
        np.testing.assert_allclose(clutch.slave_target(m), target0)  # held
    m1 = np.array([-0.06, 0.02, 0.04])
    clutch.engage(m1)
    assert clutch.engaged and clutch.revision == 1
    np.testing.assert_allclose(clutch.slave_target(m1), target0, atol=1e-12)  # no jump
    dm = np.array([0.002, -0.001, 0.003])
    np.testing.assert_allclose(
        clutch.slave_target(m1 + dm) - target0, base.vector_to_slave(dm), atol=1e-12
    )
    # Scale and rotation are kept, only the offset is re-indexed.
    assert clutch.mapping.scale == 5.0
    np.testing.assert_allclose(clutch.mapping.rotation, base.rotation)
    assert float(np.linalg.norm(clutch.mapping.offset - base.offset)) > 0.1
    clutch.engage(m1 + dm)  # already engaged: no re-index
    assert clutch.revision == 1


def test_clutch_start_disengaged() -> None:
    clutch = ClutchedMapping(WorkspaceMapping(offset=(1.0, 0.0, 0.0)), engaged=False)
    np.testing.assert_allclose(clutch.slave_target((0.5, 0.5, 0.5)), [1.0, 0.0, 0.0])
    clutch.set_engaged(True, (0.5, 0.5, 0.5))
    np.testing.assert_allclose(clutch.slave_target((0.6, 0.5, 0.5)), [1.1, 0.0, 0.0])
    clutch.set_engaged(False, (0.6, 0.5, 0.5))
    np.testing.assert_allclose(clutch.held_target, [1.1, 0.0, 0.0])


def test_slave_path_mapped_onto_master_space() -> None:
    """Section 4.1: a slave-space path is mapped onto the haptic device to make the fixture."""
    m = WorkspaceMapping(scale=10.0, rotation=(0.8, 0.0, 0.0, 0.6), offset=(1.2, -0.4, 0.9))
    slave_fixture = GuidanceFixture(
        LinePath((1.0, 0.0, 1.0), (1.5, 0.0, 1.0)), SpringParams(tolerance=0.02)
    )
    master_fixture = slave_fixture.transformed(m.inverse())
    assert master_fixture.path.length == pytest.approx(0.05)
    assert master_fixture.spring.tolerance == pytest.approx(0.002)
    # A master point whose image is on the slave path is on the master path, and vice versa.
    on_slave = np.array([1.25, 0.0, 1.0])
    out = master_fixture.evaluate(m.to_master(on_slave))
    assert out.distance == pytest.approx(0.0, abs=1e-12)
    off = m.to_master(on_slave + [0.0, 0.1, 0.0])  # 10 cm off in slave space
    assert master_fixture.evaluate(off).distance == pytest.approx(0.01)
