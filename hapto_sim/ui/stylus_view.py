"""The simulated haptic device in the scene: its stylus, its workspace and the haptic force.

The operator's hand is a transform gizmo (added per client by the app); this view draws what the
*device* does with it, in the world: the session (:meth:`hapto_sim.session.Session.snapshot`)
maps the stylus and its force through the fixed hand mapping (the mapping at the start of the
session, master origin ↔ start tool tip, so the clutch does not move the drawing); this view
only draws the points and vectors it is given:

* the stylus: a blue pen whose tip is the device position (stylus dynamics (3.1) plus the fixture
  force, so it lags the gizmo and is pulled by the fixtures);
* the device workspace (160 × 120 × 120 mm, scaled by the mapping) as a wireframe box;
* the fixtures' haptic force on the stylus as an arrow (``arrow_scale`` m per N in the scene)
  with a label giving its magnitude in newtons;
* in the bilateral mode, the felt environment force (estimated from the chamber pressures,
  scaled) as a second, orange arrow with its own label ("felt |F| = … N"), so the trainee sees
  which part of the force is the guidance and which is the work.
"""

from __future__ import annotations

import numpy as np
import viser
import viser.transforms as vtf
from numpy.typing import ArrayLike, NDArray

from hapto_sim.session.engine import Workspace

FloatArray = NDArray[np.float64]

#: Arrow length per newton of haptic force [m/N] (scene).
ARROW_SCALE = 0.05
#: RGB of the stylus, the workspace box and the force arrow.
STYLUS_COLOUR = (40, 90, 230)
WORKSPACE_COLOUR = (90, 120, 200)
FORCE_COLOUR = (230, 40, 200)
#: RGB of the felt-force arrow (bilateral mode).
FELT_COLOUR = (245, 140, 20)


class StylusView:
    """Device stylus, workspace box and force arrow under ``root``.

    Args:
        server: The viser server (its shared scene).
        workspace: The device workspace in the world (:attr:`hapto_sim.session.Session.workspace`).
        root: Scene-node prefix.
        arrow_scale: Arrow length per newton [m/N].
    """

    def __init__(
        self,
        server: viser.ViserServer,
        workspace: Workspace,
        *,
        root: str = "/device",
        arrow_scale: float = ARROW_SCALE,
    ) -> None:
        self.server = server
        self.root = root
        self.arrow_scale = float(arrow_scale)
        scene = server.scene
        wxyz = vtf.SO3.from_matrix(np.asarray(workspace.rotation)).wxyz
        start = np.asarray(workspace.centre, dtype=float)
        with server.atomic():
            self.workspace = scene.add_box(
                f"{root}/workspace",
                color=WORKSPACE_COLOUR,
                dimensions=tuple(float(v) for v in workspace.size),
                wireframe=True,
                position=start,
                wxyz=wxyz,
            )
            self.stylus = scene.add_frame(f"{root}/stylus", show_axes=False, position=start)
            scene.add_icosphere(
                f"{root}/stylus/tip", radius=0.015, color=STYLUS_COLOUR, subdivisions=2
            )
            scene.add_cylinder(
                f"{root}/stylus/pen",
                radius=0.008,
                height=0.16,
                color=(60, 110, 240),
                position=(0.0, 0.0, 0.08),
            )
            self.arrow = scene.add_arrows(
                f"{root}/stylus/force",
                points=np.zeros((1, 2, 3), dtype=np.float32),
                colors=np.array(FORCE_COLOUR, dtype=np.uint8),
                shaft_radius=0.006,
                head_radius=0.014,
                head_length=0.03,
            )
            self.label = scene.add_label(
                f"{root}/stylus/force_label", "|F| = 0.00 N", position=(0.0, 0.0, 0.2)
            )
            self.felt_arrow = scene.add_arrows(
                f"{root}/stylus/felt_force",
                points=np.zeros((1, 2, 3), dtype=np.float32),
                colors=np.array(FELT_COLOUR, dtype=np.uint8),
                shaft_radius=0.006,
                head_radius=0.014,
                head_length=0.03,
            )
            self.felt_label = scene.add_label(
                f"{root}/stylus/felt_label", "felt |F| = 0.00 N", position=(0.0, 0.0, 0.26)
            )
        self.position: FloatArray = start
        self.force_magnitude = 0.0
        self.felt_magnitude = 0.0
        self._force = np.zeros(3)
        self._felt = np.zeros(3)
        self._sent = False

    def update(self, stylus: ArrayLike, force: ArrayLike, felt: ArrayLike | None = None) -> bool:
        """Place the stylus at ``stylus`` [m, world] and draw the fixture force and the felt
        environment force (bilateral mode; None: zero) [N, world direction].

        Returns:
            True if anything was sent (the stylus moved by > 1 µm or a force changed).
        """
        pos = np.asarray(stylus, dtype=float)
        f = np.asarray(force, dtype=float)
        g = np.zeros(3) if felt is None else np.asarray(felt, dtype=float)
        magnitude = float(np.linalg.norm(f))
        felt_magnitude = float(np.linalg.norm(g))
        if (
            np.abs(pos - self.position).max() < 1e-6
            and np.abs(f - self._force).max() < 1e-4
            and np.abs(g - self._felt).max() < 1e-4
            and self._sent
        ):
            return False
        with self.server.atomic():
            self.stylus.position = pos
            self.arrow.points = np.array([[np.zeros(3), f * self.arrow_scale]], dtype=np.float32)
            self.felt_arrow.points = np.array(
                [[np.zeros(3), g * self.arrow_scale]], dtype=np.float32
            )
            if abs(magnitude - self.force_magnitude) > 0.005:
                self.label.text = f"|F| = {magnitude:.2f} N"
            if abs(felt_magnitude - self.felt_magnitude) > 0.005:
                self.felt_label.text = f"felt |F| = {felt_magnitude:.2f} N"
        self.position = pos
        self.force_magnitude = magnitude
        self.felt_magnitude = felt_magnitude
        self._force = f
        self._felt = g
        self._sent = True
        return True

    def remove(self) -> None:
        """Remove every node."""
        with self.server.atomic():
            for h in (
                self.arrow,
                self.label,
                self.felt_arrow,
                self.felt_label,
                self.stylus,
                self.workspace,
            ):
                h.remove()
