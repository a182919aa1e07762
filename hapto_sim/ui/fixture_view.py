"""Virtual fixtures drawn in the viser scene (slave/world space), coloured by their state.

Guidance paths (lines, circles, polylines) are drawn as a thin centre line plus a translucent
*tolerance tube* (radius = the fixture's tolerance, at least :data:`MIN_TUBE_RADIUS` so it stays
visible); forbidden regions (spheres, capsules, boxes, meshes) as translucent solids.

:meth:`FixtureView.update` evaluates each fixture at the tool tip and sets its colour:

=========== ============================================= =============================
state       guidance path (distance d, tolerance tol)      forbidden region (signed s)
=========== ============================================= =============================
off         not active in the current phase (grey)         same
active      d ≤ tol: inside the tube (green)               s > approach distance (orange)
near        tol < d ≤ 2·tol: at the tube wall, the force   0 ≤ s ≤ ``approach_distance``
            acts (amber)                                   (20 mm, amber)
violated    d > 2·tol: off the path (red)                  s < 0: inside (red)
=========== ============================================= =============================

Each fixture also gets a name label in the scene, and :func:`legend_rows` lists what is drawn
(fixtures and the device's parts) with colour and state for the panel's legend.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from enum import StrEnum

import numpy as np
import trimesh
import trimesh.creation
import viser
from numpy.typing import NDArray

from hapto_sim.ui.mujoco_scene import simplified
from hapto_sim.virtual_fixtures import (
    BoxRegion,
    CapsuleRegion,
    CirclePath,
    Fixture,
    ForbiddenRegionFixture,
    GuidanceFixture,
    LinePath,
    MeshRegion,
    PolylinePath,
    SphereRegion,
)

FloatArray = NDArray[np.float64]

#: Smallest drawn tube radius [m] (a 2 mm tube is invisible at arm scale).
MIN_TUBE_RADIUS = 0.004
#: Points per circle.
CIRCLE_POINTS = 72


class FixtureState(StrEnum):
    """How close the tool tip is to violating a fixture (module docstring)."""

    OFF = "off"
    ACTIVE = "active"
    NEAR = "near"
    VIOLATED = "violated"


#: RGB per (kind, state).
COLOURS: dict[tuple[str, FixtureState], tuple[int, int, int]] = {
    ("guidance", FixtureState.OFF): (150, 150, 160),
    ("guidance", FixtureState.ACTIVE): (40, 190, 90),
    ("guidance", FixtureState.NEAR): (245, 180, 20),
    ("guidance", FixtureState.VIOLATED): (230, 40, 40),
    ("forbidden", FixtureState.OFF): (150, 150, 160),
    ("forbidden", FixtureState.ACTIVE): (240, 120, 40),
    ("forbidden", FixtureState.NEAR): (245, 200, 20),
    ("forbidden", FixtureState.VIOLATED): (230, 30, 30),
}


def path_points(path: object) -> FloatArray:
    """Points along a guidance path, in order [m] (closed circles repeat the first point)."""
    if isinstance(path, LinePath):
        return np.array([path.start, path.end])
    if isinstance(path, PolylinePath):
        return np.array(path.points)
    if isinstance(path, CirclePath):
        s = np.linspace(0.0, 1.0, CIRCLE_POINTS + 1)
        s[-1] = 0.0
        return np.array([path.point_at(float(v)) for v in s])
    if hasattr(path, "point_at"):
        return np.array([path.point_at(float(v)) for v in np.linspace(0.0, 1.0, 50)])
    raise TypeError(f"cannot draw path {type(path).__name__}")


def tube_mesh(points: FloatArray, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """A tube of ``radius`` [m] around the polyline ``points``: cylinders plus joint spheres."""
    parts = []
    for a, b in zip(points[:-1], points[1:], strict=True):
        if np.linalg.norm(b - a) < 1e-9:
            continue
        parts.append(trimesh.creation.cylinder(radius=radius, segment=[a, b], sections=sections))
    for p in points:
        ball = trimesh.creation.icosphere(subdivisions=1, radius=radius)
        ball.apply_translation(p)
        parts.append(ball)
    return trimesh.util.concatenate(parts)


def region_mesh(region: object) -> trimesh.Trimesh:
    """A triangle mesh of a forbidden region's boundary, world coordinates [m]."""
    if isinstance(region, SphereRegion):
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=region.radius)
        mesh.apply_translation(region.centre)
        return mesh
    if isinstance(region, CapsuleRegion):
        axis = region.end - region.start
        length = float(np.linalg.norm(axis))
        mesh = trimesh.creation.capsule(height=length, radius=region.radius, count=[24, 24])
        # trimesh's capsule runs along z, centred at the origin.
        z = np.array([0.0, 0.0, 1.0])
        rot = trimesh.geometry.align_vectors(z, axis / length) if length > 0 else np.eye(4)
        mesh.apply_transform(rot)
        mesh.apply_translation(0.5 * (region.start + region.end))
        return mesh
    if isinstance(region, BoxRegion):
        mesh = trimesh.creation.box(extents=2.0 * np.asarray(region.half_extents))
        tf = np.eye(4)
        tf[:3, :3] = np.asarray(region.rotation)
        tf[:3, 3] = region.centre
        mesh.apply_transform(tf)
        return mesh
    if isinstance(region, MeshRegion):
        return region.mesh.copy()
    raise TypeError(f"cannot draw region {type(region).__name__}")


def fixture_state(
    fixture: Fixture, tip: FloatArray, *, active: bool = True, approach_distance: float = 0.02
) -> FixtureState:
    """The state of ``fixture`` (slave coordinates) with the tool tip at ``tip`` [m]."""
    if not active:
        return FixtureState.OFF
    out = fixture.evaluate(tip)
    if isinstance(fixture, GuidanceFixture):
        tol = max(fixture.spring.tolerance, 1e-3)
        if out.distance <= tol:
            return FixtureState.ACTIVE
        return FixtureState.NEAR if out.distance <= 2.0 * tol else FixtureState.VIOLATED
    if out.distance < 0.0:
        return FixtureState.VIOLATED
    return FixtureState.NEAR if out.distance <= approach_distance else FixtureState.ACTIVE


class FixtureView:
    """The fixtures of a session in the scene, under ``root``.

    Args:
        server: The viser server (its shared scene).
        fixtures: Name → fixture, slave (world) coordinates.
        root: Scene-node prefix.
        approach_distance: Distance [m] from a forbidden region at which it turns amber.
        sections: Segments around a tolerance tube (fewer in the light rendering).
        labels: Draw each fixture's name beside it.
        max_faces: Decimate tubes and regions to at most this many triangles (None: keep).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        fixtures: Mapping[str, Fixture],
        *,
        root: str = "/fixtures",
        approach_distance: float = 0.02,
        sections: int = 16,
        labels: bool = True,
        max_faces: int | None = None,
    ) -> None:
        self.server = server
        self.max_faces = max_faces
        self.fixtures = dict(fixtures)
        self.root = root
        self.approach_distance = float(approach_distance)
        self.sections = int(sections)
        self.show_labels = labels
        self.nodes: dict[str, list[viser.SceneNodeHandle]] = {}
        self.labels: dict[str, viser.LabelHandle] = {}
        self.states: dict[str, FixtureState] = {}
        self._kind: dict[str, str] = {}
        with server.atomic():
            for i, (name, fixture) in enumerate(self.fixtures.items()):
                self._add(f"{root}/f{i}", name, fixture)

    def _add(self, node: str, name: str, fixture: Fixture) -> None:
        scene = self.server.scene
        if isinstance(fixture, GuidanceFixture):
            self._kind[name] = "guidance"
            pts = path_points(fixture.path)
            colour = np.array(COLOURS[("guidance", FixtureState.ACTIVE)], dtype=np.uint8)
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            line = scene.add_line_segments(f"{node}/path", segs, colour, thickness=0.004)
            radius = max(fixture.spring.tolerance, MIN_TUBE_RADIUS)
            tube = simplified(tube_mesh(pts, radius, self.sections), self.max_faces)
            anchor = pts[len(pts) // 2] if len(pts) > 2 else 0.5 * (pts[0] + pts[-1])
            mesh = scene.add_mesh_simple(
                f"{node}/tube",
                np.asarray(tube.vertices, dtype=np.float32),
                np.asarray(tube.faces, dtype=np.uint32),
                color=colour,
                opacity=0.3,
            )
            self.nodes[name] = [line, mesh]
        elif isinstance(fixture, ForbiddenRegionFixture):
            self._kind[name] = "forbidden"
            solid = simplified(region_mesh(fixture.region), self.max_faces)
            colour = np.array(COLOURS[("forbidden", FixtureState.ACTIVE)], dtype=np.uint8)
            mesh = scene.add_mesh_simple(
                f"{node}/region",
                np.asarray(solid.vertices, dtype=np.float32),
                np.asarray(solid.faces, dtype=np.uint32),
                color=colour,
                opacity=0.35,
            )
            self.nodes[name] = [mesh]
            lo, hi = solid.bounds
            anchor = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2]])
        else:
            return
        if self.show_labels:
            self.labels[name] = scene.add_label(
                f"{node}/label", name, position=tuple(np.asarray(anchor, dtype=float).tolist())
            )
        self.states[name] = FixtureState.ACTIVE

    def kind_label(self, name: str) -> str:
        """What fixture ``name`` is, e.g. "guidance line", "keep-out capsule"."""
        fixture = self.fixtures[name]
        if isinstance(fixture, GuidanceFixture):
            shape = type(fixture.path).__name__.removesuffix("Path")
            return f"guidance {_words(shape)}"
        if isinstance(fixture, ForbiddenRegionFixture):
            shape = type(fixture.region).__name__.removesuffix("Region")
            return f"keep-out {_words(shape)}"
        return type(fixture).__name__

    def colour(self, name: str) -> tuple[int, int, int]:
        """RGB fixture ``name`` is drawn with now."""
        return COLOURS[(self._kind[name], self.states[name])]

    def update(self, tip: FloatArray, active: Iterable[str]) -> dict[str, FixtureState]:
        """Colour every fixture by its state at the tool tip ``tip`` [m]; returns the states.

        Only fixtures whose state changed are sent.
        """
        on = set(active)
        changed = {}
        for name, fixture in self.fixtures.items():
            if name not in self.nodes:
                continue
            state = fixture_state(
                fixture, tip, active=name in on, approach_distance=self.approach_distance
            )
            if state is not self.states.get(name):
                changed[name] = state
        if changed:
            with self.server.atomic():
                for name, state in changed.items():
                    colour = np.array(COLOURS[(self._kind[name], state)], dtype=np.uint8)
                    for handle in self.nodes[name]:
                        if isinstance(handle, viser.LineSegmentsHandle):
                            handle.colors = np.broadcast_to(
                                colour, np.asarray(handle.points).shape
                            ).copy()
                        else:
                            handle.color = colour
                    self.states[name] = state
        return dict(self.states)

    def remove(self) -> None:
        """Remove every node."""
        with self.server.atomic():
            for handles in self.nodes.values():
                for h in handles:
                    h.remove()
            for label in self.labels.values():
                label.remove()
        self.nodes.clear()
        self.labels.clear()


def _words(camel: str) -> str:
    """ "SlopedLine" → "sloped line"."""
    return re.sub(r"(?<!^)(?=[A-Z])", " ", camel).lower()
