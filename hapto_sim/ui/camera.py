"""Camera presets of one browser client: "Close-up", "Operator view", "Side view".

The poses are set on the client's camera (``client.camera``: position, look-at point, up
direction; world frame, z up):

* **Close-up** — :data:`CLOSE_UP_OFFSET` from the tool tip (0.45 m away, from behind, right and
  above the tool), looking at it, and *following* it: every :meth:`CameraPresets.follow` moves the
  camera by as much as the tip moved, so the trainee's own orbit and zoom are kept.
* **Operator view** — where the operator stands: behind the arm's right shoulder, a little
  above the work point, looking along the arm at it.
* **Side view** — square to the arm from its right, level with the work point, framing the arm
  and the string.

The work point is the tool tip at the start of the session.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

CLOSE_UP = "Close-up"
OPERATOR_VIEW = "Operator view"
SIDE_VIEW = "Side view"
#: Button labels, in panel order.
PRESETS: tuple[str, ...] = (CLOSE_UP, OPERATOR_VIEW, SIDE_VIEW)

#: Camera minus tool tip in the close-up [m].
CLOSE_UP_OFFSET = np.array([-0.30, -0.28, 0.20])
#: Camera minus work point in the operator view [m] (the arm's base is behind, at x ≈ 0).
OPERATOR_OFFSET = np.array([-1.9, -1.3, 0.7])
#: Camera minus the framed point in the side view [m].
SIDE_OFFSET = np.array([0.0, -4.2, 0.3])
#: The tip must move this far [m] before the close-up camera follows (fewer messages).
FOLLOW_STEP = 0.002


def preset_pose(name: str, tip: ArrayLike, work_point: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(camera position, look-at point) [m, world] of preset ``name``.

    Args:
        name: One of :data:`PRESETS`.
        tip: The tool tip now [m].
        work_point: The tool tip at the start of the session [m].

    Raises:
        KeyError: ``name`` is not a preset.
    """
    tip = np.asarray(tip, dtype=float)
    work = np.asarray(work_point, dtype=float)
    if name == CLOSE_UP:
        return tip + CLOSE_UP_OFFSET, tip
    if name == OPERATOR_VIEW:
        return work + OPERATOR_OFFSET, work
    if name == SIDE_VIEW:
        look = np.array([0.55 * work[0], work[1], work[2]])  # between the base and the tool
        return look + SIDE_OFFSET, look
    raise KeyError(f"no camera preset {name!r} (presets: {', '.join(PRESETS)})")


class CameraPresets:
    """The presets of one client's camera, and the close-up's following of the tool tip."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.active: str | None = None
        """The preset last chosen (None: the trainee's own camera)."""
        self._followed: FloatArray | None = None

    def apply(self, name: str, tip: Sequence[float], work_point: Sequence[float]) -> None:
        """Move the camera to preset ``name``."""
        position, look = preset_pose(name, tip, work_point)
        cam = self.client.camera
        with self.client.atomic():
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = tuple(position.tolist())  # moves the look-at point along
            cam.look_at = tuple(look.tolist())
        self.active = name
        self._followed = np.asarray(tip, dtype=float).copy() if name == CLOSE_UP else None

    def follow(self, tip: Sequence[float]) -> bool:
        """In the close-up, move the camera with the tool tip; True if it moved."""
        if self.active != CLOSE_UP or self._followed is None:
            return False
        tip_now = np.asarray(tip, dtype=float)
        delta = tip_now - self._followed
        if float(np.abs(delta).max()) < FOLLOW_STEP:
            return False
        cam = self.client.camera
        # Setting the position moves the look-at point along.
        cam.position = tuple((np.asarray(cam.position, dtype=float) + delta).tolist())
        self._followed = tip_now
        return True
