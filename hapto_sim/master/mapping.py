"""Geometric mapping between the haptic (master) and manipulator (slave) workspaces.

Fig. 4.1 / Section 4.1: "the current position of the haptic device is mapped geometrically onto the
workspace of the hydraulic manipulator to be used as the desired position of the end-effector", and
conversely a path prescribed in the manipulator workspace "is then mapped geometrically onto the
position of the haptic device to generate a virtual fixture". The mapping is a similarity transform

    p_s = o + s · R · p_m,        p_m = Rᵀ (p_s − o) / s,

with a uniform scale s [-] (slave metres per master metre), a rotation R (3×3 or unit quaternion
w, x, y, z, the MuJoCo/viser order) and an offset o [m]. The scale is uniform on purpose: circles,
spheres and tolerance tubes then map onto circles, spheres and tubes, so a fixture can be moved
between the two spaces exactly (see :meth:`hapto_sim.virtual_fixtures.base.Fixture.transformed`).

:class:`ClutchedMapping` adds the clutch of a teleoperation console: while it is disengaged the
master moves freely and the slave target is held; on re-engagement the offset is re-indexed so that
the slave target continues from where it was held instead of jumping.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapto_sim.exceptions import InvalidParameter

FloatArray = NDArray[np.float64]

_ORTHONORMAL_TOL = 1e-6


def as_vector3(value: ArrayLike, name: str) -> FloatArray:
    """Return ``value`` as a read-only, finite float array of shape (3,).

    Args:
        value: Anything array-like with three finite entries.
        name: Name used in the error message.

    Raises:
        InvalidParameter: If the shape is not (3,) or an entry is not finite.
    """
    try:
        arr = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidParameter(f"{name} must be a 3-vector of numbers, got {value!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InvalidParameter(f"{name} must be a finite 3-vector, got {value!r}")
    arr.flags.writeable = False
    return arr


def quaternion_to_matrix(quaternion: ArrayLike) -> FloatArray:
    """Rotation matrix of a quaternion in (w, x, y, z) order (MuJoCo, viser).

    Args:
        quaternion: Four finite numbers; normalised here, must not be (near) zero.

    Raises:
        InvalidParameter: If the quaternion has the wrong shape, is not finite or is zero.
    """
    q = np.asarray(quaternion, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise InvalidParameter(f"quaternion must be 4 finite numbers (w, x, y, z), got {q!r}")
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise InvalidParameter("quaternion must be non-zero")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def as_rotation_matrix(rotation: ArrayLike | None, name: str = "rotation") -> FloatArray:
    """Return a read-only proper rotation matrix from a 3×3 matrix or a wxyz quaternion.

    Args:
        rotation: ``None`` (identity), a 3×3 rotation matrix, or a quaternion (w, x, y, z).
        name: Name used in the error message.

    Raises:
        InvalidParameter: If the matrix is not orthonormal with determinant +1.
    """
    if rotation is None:
        mat = np.eye(3)
    else:
        arr = np.asarray(rotation, dtype=np.float64)
        if arr.size == 4:
            mat = quaternion_to_matrix(arr)
        elif arr.shape == (3, 3):
            mat = arr.copy()
        else:
            raise InvalidParameter(
                f"{name} must be a 3x3 matrix or a quaternion (w, x, y, z), got shape {arr.shape}"
            )
    if not np.all(np.isfinite(mat)):
        raise InvalidParameter(f"{name} must be finite")
    if not np.allclose(mat.T @ mat, np.eye(3), atol=_ORTHONORMAL_TOL) or np.linalg.det(mat) < 0:
        raise InvalidParameter(f"{name} must be a proper rotation (orthonormal, det = +1)")
    mat.flags.writeable = False
    return mat


@dataclass(frozen=True, eq=False)
class WorkspaceMapping:
    """Similarity transform master → slave, ``p_s = offset + scale · R · p_m`` (Fig. 4.1).

    The same object serves as a generic point transform for fixtures
    (:meth:`apply`, :attr:`scale`, :attr:`rotation`), so that
    ``fixture.transformed(mapping.inverse())`` moves a slave-space fixture into master space.
    """

    scale: float = 1.0
    """s [-]: slave displacement per unit master displacement (uniform, > 0)."""
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    """R: master axes expressed in slave axes; a 3×3 matrix or a quaternion (w, x, y, z)."""
    offset: FloatArray = field(default_factory=lambda: np.zeros(3))
    """o [m]: slave position of the master origin."""

    def __post_init__(self) -> None:
        if (
            not isinstance(self.scale, (int, float))
            or isinstance(self.scale, bool)
            or not math.isfinite(self.scale)
            or self.scale <= 0.0
        ):
            raise InvalidParameter(
                f"WorkspaceMapping.scale must be a finite number > 0, got {self.scale!r}"
            )
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "rotation", as_rotation_matrix(self.rotation))
        object.__setattr__(self, "offset", as_vector3(self.offset, "WorkspaceMapping.offset"))
        # (s·R)ᵀ stored C-contiguous: ``p @ sr_t`` sums in a fixed order, which the compiled
        # loop (hapto_sim/teleop/_fast_step.c) repeats bitwise (``p @ sr.T`` goes through BLAS).
        sr_t = np.ascontiguousarray((self.scale * self.rotation).T)
        sr_t.flags.writeable = False
        object.__setattr__(self, "_sr_t", sr_t)
        inv = self.rotation.T / self.scale
        inv.flags.writeable = False
        object.__setattr__(self, "_inv", inv)

    # -- points ---------------------------------------------------------------------------
    def to_slave(self, master_point: ArrayLike) -> FloatArray:
        """Slave position [m] of a master position [m]; accepts (3,) or (n, 3)."""
        p = np.asarray(master_point, dtype=np.float64)
        return p @ self._sr_t + self.offset  # type: ignore[attr-defined]

    def to_master(self, slave_point: ArrayLike) -> FloatArray:
        """Master position [m] of a slave position [m]; accepts (3,) or (n, 3)."""
        p = np.asarray(slave_point, dtype=np.float64)
        return (p - self.offset) @ self._inv.T  # type: ignore[attr-defined]

    def apply(self, point: ArrayLike) -> FloatArray:
        """Apply the transform to a point: same as :meth:`to_slave`."""
        return self.to_slave(point)

    # -- free vectors (velocities, displacements) --------------------------------------------
    def vector_to_slave(self, master_vector: ArrayLike) -> FloatArray:
        """Slave vector (e.g. velocity [m/s]) of a master vector: ``s · R · v``."""
        return np.asarray(master_vector, dtype=np.float64) @ self._sr_t  # type: ignore[attr-defined]

    def vector_to_master(self, slave_vector: ArrayLike) -> FloatArray:
        """Master vector of a slave vector: ``Rᵀ v / s``."""
        return np.asarray(slave_vector, dtype=np.float64) @ self._inv.T  # type: ignore[attr-defined]

    # -- algebra ----------------------------------------------------------------------------
    def inverse(self) -> WorkspaceMapping:
        """The slave → master mapping as a :class:`WorkspaceMapping`."""
        rot_t = self.rotation.T
        return WorkspaceMapping(
            scale=1.0 / self.scale,
            rotation=rot_t,
            offset=-(rot_t @ self.offset) / self.scale,
        )

    def compose(self, inner: WorkspaceMapping) -> WorkspaceMapping:
        """Mapping ``p ↦ self(inner(p))``."""
        return WorkspaceMapping(
            scale=self.scale * inner.scale,
            rotation=self.rotation @ inner.rotation,
            offset=self.to_slave(inner.offset),
        )

    def with_offset(self, offset: ArrayLike) -> WorkspaceMapping:
        """Copy with another offset [m] (scale and rotation kept)."""
        return replace(self, offset=np.asarray(offset, dtype=np.float64))

    @classmethod
    def from_points(
        cls,
        master_point: ArrayLike,
        slave_point: ArrayLike,
        *,
        scale: float = 1.0,
        rotation: ArrayLike | None = None,
    ) -> WorkspaceMapping:
        """Mapping with the given scale and rotation that sends ``master_point`` to ``slave_point``.

        Args:
            master_point: A master position [m], e.g. the workspace centre.
            slave_point: The slave position [m] it must map to, e.g. the tool's home position.
            scale: s [-].
            rotation: R, 3×3 or quaternion (w, x, y, z); identity if ``None``.
        """
        probe = cls(scale=scale, rotation=np.eye(3) if rotation is None else rotation)
        offset = as_vector3(slave_point, "slave_point") - probe.vector_to_slave(
            as_vector3(master_point, "master_point")
        )
        return replace(probe, offset=offset)


class ClutchedMapping:
    """Master → slave mapping with a clutch (indexing), as on real teleoperation consoles.

    While engaged, ``slave_target = mapping.to_slave(master)``. While disengaged the slave target
    is held at its last engaged value whatever the master does. :meth:`engage` re-indexes the
    offset, ``o ← held − s · R · p_m``, so the slave target is continuous across the re-engagement
    (no jump). The mapping changes at each re-index; :attr:`revision` counts the changes so that
    callers holding master-space copies of slave-space fixtures know when to re-map them.

    Cost: one 3×3 product per :meth:`slave_target` call (a few µs).
    """

    def __init__(
        self,
        mapping: WorkspaceMapping | None = None,
        *,
        engaged: bool = True,
        master_position: Sequence[float] | FloatArray | None = None,
    ) -> None:
        """Create the clutch.

        Args:
            mapping: The initial master → slave mapping (identity if ``None``).
            engaged: Initial clutch state.
            master_position: Initial master position [m]; the held slave target starts at its
                image (the origin's image if ``None``).
        """
        self._mapping = WorkspaceMapping() if mapping is None else mapping
        start = np.zeros(3) if master_position is None else as_vector3(master_position, "master")
        self._held = self._mapping.to_slave(start)
        self._engaged = bool(engaged)
        self._revision = 0

    @property
    def mapping(self) -> WorkspaceMapping:
        """The current master → slave mapping (offset re-indexed at each engagement)."""
        return self._mapping

    @property
    def engaged(self) -> bool:
        """True while master motion moves the slave target."""
        return self._engaged

    @property
    def revision(self) -> int:
        """Number of times the mapping changed by re-indexing."""
        return self._revision

    @property
    def held_target(self) -> FloatArray:
        """The last slave target [m] (held while disengaged)."""
        return self._held.copy()

    def disengage(self) -> None:
        """Open the clutch: the slave target is frozen at its current value."""
        self._engaged = False

    def engage(self, master_position: ArrayLike) -> None:
        """Close the clutch at ``master_position`` [m], re-indexing the offset (no jump).

        Args:
            master_position: Current master position [m].
        """
        if self._engaged:
            return
        pm = as_vector3(master_position, "master_position")
        new_offset = self._held - self._mapping.vector_to_slave(pm)
        self._mapping = self._mapping.with_offset(new_offset)
        self._engaged = True
        self._revision += 1

    def set_engaged(self, engaged: bool, master_position: ArrayLike) -> None:
        """Set the clutch state (e.g. from a pedal or a stylus button) at ``master_position``."""
        if engaged:
            self.engage(master_position)
        else:
            self.disengage()

    def slave_target(self, master_position: ArrayLike) -> FloatArray:
        """Slave target [m] for the current master position [m]."""
        if self._engaged:
            self._held = self._mapping.to_slave(master_position)
        return self._held.copy()
