"""Points captured with the Stylus button, drawn in the scene with their count ("2 of 2").

The session says what was captured in the phase in progress and how many points its captured
fixtures take (:class:`~hapto_sim.session.run.CaptureProgress`); this view draws each point as a
small pink sphere numbered in press order, a label "k of n" at the newest one, and the text the
panel shows under the Stylus button (:func:`capture_text`). The fixture itself appears, in the
:class:`~hapto_sim.ui.fixture_view.FixtureView`, as soon as it has its points.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser

from hapto_sim.ui.legend import CAPTURE_COLOUR

#: Radius of a captured-point marker [m].
MARKER_RADIUS = 0.012


def capture_text(
    points: int,
    needed: int,
    fixtures: Sequence[str],
    built: Sequence[str],
    task_captures: bool,
    error: str | None = None,
) -> str:
    """What the Stylus button does now, as markdown.

    Args:
        points: Points captured in this phase.
        needed: Points this phase's captured fixtures take (0: none).
        fixtures: Those fixtures.
        built: Those already defined.
        task_captures: Whether any phase of the task captures points.
        error: Why the last points were rejected, if they were.
    """
    if needed == 0:
        if task_captures:
            return "_The Stylus button captures nothing in this phase._"
        return "_This task captures no points: the Stylus button does nothing here._"
    names = ", ".join(f"`{n}`" for n in fixtures)
    shown = min(points, needed)
    text = f"**Captured {shown} of {needed}** point(s) for {names}."
    if points > needed:
        text += f" ({points - needed} extra press(es) ignored.)"
    if built and len(built) == len(fixtures):
        text += " Defined: it acts from the next phase (press Next phase)."
    else:
        text += " Put the tool on the point and press the Stylus button."
    if error:
        text += f" **Not defined:** {error}."
    return text


class CaptureView:
    """Markers of the captured points under ``root``."""

    def __init__(self, server: viser.ViserServer, *, root: str = "/captures") -> None:
        self.server = server
        self.root = root
        self._handles: list[viser.SceneNodeHandle] = []
        self._shown: tuple[tuple[tuple[float, ...], ...], int] = ((), 0)

    def update(self, points: Sequence[Sequence[float]], needed: int) -> bool:
        """Draw ``points`` [m, world] and "k of needed"; True if anything was sent."""
        key = (tuple(tuple(float(v) for v in p) for p in points), int(needed))
        if key == self._shown:
            return False
        self.remove()
        scene = self.server.scene
        pts = key[0]
        with self.server.atomic():
            for i, p in enumerate(pts):
                self._handles.append(
                    scene.add_icosphere(
                        f"{self.root}/p{i}",
                        radius=MARKER_RADIUS,
                        color=CAPTURE_COLOUR,
                        subdivisions=1,
                        position=p,
                    )
                )
            if pts and needed > 0:
                top = np.asarray(pts[-1]) + np.array([0.0, 0.0, 0.04])
                self._handles.append(
                    scene.add_label(
                        f"{self.root}/count",
                        f"{min(len(pts), needed)} of {needed}",
                        position=tuple(top.tolist()),
                    )
                )
        self._shown = key
        return True

    def remove(self) -> None:
        """Remove every marker."""
        for h in self._handles:
            h.remove()
        self._handles = []
        self._shown = ((), 0)
