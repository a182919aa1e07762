"""The 6-DOF hydraulic arm (``models/arm/arm.xml``) seen by Pinocchio, built from the same MJCF.

Pinocchio's MJCF importer reads the first top-level body of ``arm.xml`` (the whole arm, hot stick
included), its joints, limits, inertias and every site (as an operational frame); it ignores the
tendons, actuators and sensors (TOOLCHAIN.md). :class:`ArmKinematics` adds what the rest of
hapto_sim needs on top: the joint order shared with MuJoCo, forward kinematics and position
Jacobians of named sites. Pinocchio quaternions are xyzw, MuJoCo's wxyz: this module hands out
rotation matrices only, so no conversion is needed.

Also here: :func:`motor_arm_spec`, the same arm with plain torque motors on its joints instead of
hydraulic actuators, for benchmark comparisons.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from hapto_sim.exceptions import InvalidInput
from hapto_sim.paths import MODELS_DIR

#: The arm alone (robot only, Menagerie style).
ARM_XML: Path = MODELS_DIR / "arm" / "arm.xml"
#: The arm with floor and light.
ARM_SCENE_XML: Path = MODELS_DIR / "arm" / "scene.xml"
#: Hydraulic parameters of the arm's actuators (hapto_sim.hydraulics.config).
ARM_HYDRAULICS_TOML: Path = MODELS_DIR / "arm" / "hydraulics.toml"

#: Joint names, θ1 … θ6 (Section 3.1): base yaw, shoulder, elbow and wrist pitch, wrist yaw,
#: tool roll.
ARM_JOINTS: tuple[str, ...] = (
    "base_joint",
    "shoulder_joint",
    "elbow_joint",
    "wrist_pitch_joint",
    "wrist_yaw_joint",
    "tool_roll_joint",
)
#: Actuator names, one per joint (named after it).
ARM_ACTUATORS: tuple[str, ...] = tuple(j.removesuffix("_joint") for j in ARM_JOINTS)
#: Pin-to-pin tendons of the three pitch cylinders, by actuator name.
ARM_CYLINDERS: Mapping[str, str] = {
    "shoulder": "shoulder_cylinder",
    "elbow": "elbow_cylinder",
    "wrist_pitch": "wrist_pitch_cylinder",
}
#: Torque limits [N·m] of the plain-motor variant: about the torque of each hydraulic actuator
#: at supply pressure and its smallest moment arm (models/arm/README.md).
MOTOR_TORQUE_LIMITS: Mapping[str, float] = {
    "base": 2000.0,
    "shoulder": 5000.0,
    "elbow": 5000.0,
    "wrist_pitch": 3000.0,
    "wrist_yaw": 500.0,
    "tool_roll": 170.0,
}


def load_pinocchio_model(path: str | Path = ARM_XML) -> pin.Model:
    """Build the Pinocchio model of an MJCF file (``pin.buildModelFromMJCF``).

    Args:
        path: MJCF file whose first top-level body is the robot. Default: ``arm.xml``.

    Raises:
        InvalidInput: the file is missing or Pinocchio cannot read it.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidInput(f"MJCF file not found: {path}")
    try:
        return pin.buildModelFromMJCF(str(path))
    except (RuntimeError, ValueError) as exc:
        raise InvalidInput(f"Pinocchio cannot read {path}: {exc}") from exc


class ArmKinematics:
    """Forward kinematics and site Jacobians of the arm, with MuJoCo ↔ Pinocchio joint mapping.

    Pinocchio's configuration ``q`` follows its joint tree; for ``arm.xml`` that is the MuJoCo
    qpos order too, but the mapping is derived by joint name and never assumed.

    Args:
        path: MJCF file. Default: ``models/arm/arm.xml``.

    Raises:
        InvalidInput: the model has a joint that is not a 1-DOF joint (free and ball joints would
            need the xyzw/wxyz quaternion conversion, which this class does not do).
    """

    def __init__(self, path: str | Path = ARM_XML) -> None:
        self.path = Path(path)
        self.model: pin.Model = load_pinocchio_model(self.path)
        self.data: pin.Data = self.model.createData()
        names = []
        for jid in range(1, self.model.njoints):
            joint = self.model.joints[jid]
            if joint.nq != 1 or joint.nv != 1:
                raise InvalidInput(
                    f"{self.path}: joint {self.model.names[jid]!r} has nq={joint.nq}; only 1-DOF "
                    "joints are supported"
                )
            names.append(self.model.names[jid])
        self.joint_names: tuple[str, ...] = tuple(names)
        """Joint names in Pinocchio's q order."""
        self.site_names: tuple[str, ...] = tuple(
            f.name for f in self.model.frames if f.type == pin.FrameType.OP_FRAME
        )
        """Every MJCF site of the robot (Pinocchio operational frames)."""

    # ------------------------------------------------------------------------- joints
    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return int(self.model.nq)

    @property
    def lower(self) -> np.ndarray:
        """Lower joint limits [rad], Pinocchio order."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def upper(self) -> np.ndarray:
        """Upper joint limits [rad], Pinocchio order."""
        return np.array(self.model.upperPositionLimit)

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in Pinocchio's q."""
        if not self.model.existJointName(name):
            raise InvalidInput(f"{self.path}: no joint named {name!r} (have {self.joint_names})")
        return int(self.model.joints[self.model.getJointId(name)].idx_q)

    def mujoco_qpos_indices(self, mj_model: mujoco.MjModel) -> np.ndarray:
        """For each Pinocchio q coordinate, its index in MuJoCo's qpos (``q = qpos[idx]``).

        Raises:
            InvalidInput: a joint of the Pinocchio model is missing from ``mj_model``.
        """
        idx = np.empty(self.nq, dtype=int)
        for name in self.joint_names:
            jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise InvalidInput(f"MuJoCo model has no joint {name!r} (from {self.path})")
            idx[self.joint_index(name)] = mj_model.jnt_qposadr[jid]
        return idx

    def q_from_mujoco(self, mj_model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
        """Pinocchio configuration [rad] from a MuJoCo qpos (which may hold other bodies)."""
        return np.asarray(qpos, dtype=float)[self.mujoco_qpos_indices(mj_model)]

    def q_to_mujoco(
        self, mj_model: mujoco.MjModel, q: np.ndarray, qpos: np.ndarray | None = None
    ) -> np.ndarray:
        """MuJoCo qpos with the arm's coordinates set from Pinocchio's ``q`` [rad].

        Args:
            mj_model: The MuJoCo model.
            q: Pinocchio configuration.
            qpos: qpos to start from (other bodies' coordinates kept). Default ``qpos0``.
        """
        out = np.array(mj_model.qpos0 if qpos is None else qpos, dtype=float)
        out[self.mujoco_qpos_indices(mj_model)] = self._check_q(q)
        return out

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the joint limits [rad]."""
        return rng.uniform(self.lower, self.upper)

    # ------------------------------------------------------------------------- sites
    def frame_id(self, site: str) -> int:
        """Pinocchio frame id of MJCF site ``site``."""
        if site not in self.site_names:
            raise InvalidInput(f"{self.path}: no site named {site!r} (have {self.site_names})")
        return int(self.model.getFrameId(site))

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InvalidInput(f"q must have shape ({self.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise InvalidInput(f"q must be finite, got {q}")
        return q

    def site_pose(self, q: np.ndarray, site: str) -> pin.SE3:
        """World pose of ``site`` at configuration ``q`` [rad] (translation [m])."""
        fid = self.frame_id(site)
        pin.framesForwardKinematics(self.model, self.data, self._check_q(q))
        return pin.SE3(self.data.oMf[fid])

    def site_position(self, q: np.ndarray, site: str) -> np.ndarray:
        """World position of ``site`` [m], shape (3,)."""
        return self.site_pose(q, site).translation.copy()

    def site_rotation(self, q: np.ndarray, site: str) -> np.ndarray:
        """World orientation of ``site`` as a rotation matrix (columns: site axes), (3, 3)."""
        return self.site_pose(q, site).rotation.copy()

    def site_positions(self, q: np.ndarray, sites: Sequence[str] | None = None) -> np.ndarray:
        """World positions [m] of several sites (default: all), shape (n, 3), one FK pass."""
        names = self.site_names if sites is None else tuple(sites)
        ids = [self.frame_id(s) for s in names]
        pin.framesForwardKinematics(self.model, self.data, self._check_q(q))
        return np.array([self.data.oMf[i].translation for i in ids])

    def site_jacobian(self, q: np.ndarray, site: str) -> np.ndarray:
        """Jacobian of the site's world position, d p / d q [m/rad], shape (3, nv).

        The linear part of Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian, i.e. the same
        quantity as MuJoCo's ``mj_jacSite`` ``jacp``.
        """
        fid = self.frame_id(site)
        q = self._check_q(q)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        jac = pin.getFrameJacobian(
            self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(jac[:3, :])


def motor_arm_spec(
    path: str | Path = ARM_XML, torque_limits: Mapping[str, float] = MOTOR_TORQUE_LIMITS
) -> mujoco.MjSpec:
    """The arm with plain torque motors instead of the hydraulic actuators (benchmarks).

    Every actuator of ``path`` is replaced by a ``motor`` on its joint, with the same name
    (``base``, ``shoulder``, …), gear 1 and ``ctrlrange = ±torque_limits[name]`` [N·m]; ctrl is
    the joint torque. Bodies, joints, tendons, sites and sensors are those of ``arm.xml``
    (tendons stay as passive pin-to-pin lines). Compile with ``spec.compile()`` (or
    :func:`hapto_sim.hydraulics.compile_model` when hydraulic callbacks may be installed).

    Raises:
        InvalidInput: an actuator's joint cannot be found or has no torque limit.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidInput(f"MJCF file not found: {path}")
    spec = mujoco.MjSpec.from_file(str(path))
    targets: list[tuple[str, str]] = []
    for act in list(spec.actuators):
        name = act.name
        joint = f"{name}_joint"
        if spec.joint(joint) is None:
            raise InvalidInput(f"{path}: actuator {name!r} has no joint {joint!r}")
        if name not in torque_limits:
            raise InvalidInput(f"motor_arm_spec: no torque limit for actuator {name!r}")
        targets.append((name, joint))
        spec.delete(act)
    for name, joint in targets:
        limit = float(torque_limits[name])
        spec.add_actuator(
            name=name,
            target=joint,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gear=[1.0, 0, 0, 0, 0, 0],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-limit, limit],
        )
    spec.modelname = "hydraulic_arm_motors"
    return spec
