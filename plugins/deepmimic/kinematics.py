"""Forward kinematics of a URDF joint tree driven by a DeepMimic motion, over all frames.

For every joint j in topological order, with its parent link's world pose (p, R):

    R_child = R * R_origin(rpy_j) * R_local(j)
    p_child = p + R @ (scale * xyz_j)

where R_local is the motion's quaternion for a spherical joint, the rotation by the motion's
angle about the joint axis for a revolute one, and the identity for a fixed one. The root
link's pose is the motion's root position and root rotation. The link frame of a child link
is its joint's frame (the URDF convention, and pybullet's ``getLinkState(...)[4]``), so the
position of link "right_knee" is the knee joint's centre. Each step is one vectorised
operation over all frames; the loop runs over the joints only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from bayesmotion.errors import DataError
from bayesmotion.plugins.deepmimic.motion_file import Motion
from bayesmotion.plugins.deepmimic.urdf import UrdfModel

#: The DeepMimic humanoid URDF is drawn at 4 times its size in metres.
URDF_SCALE: float = 0.25


@dataclass(frozen=True)
class LinkPoses:
    """World poses of every link over all frames, in the motion's (DeepMimic) axes.

    Attributes:
        positions: per link name, ``(T, 3)`` metres of the link frame's origin.
        rotations: per link name, a ``Rotation`` of length T (link frame to world).
    """

    positions: dict[str, np.ndarray]
    rotations: dict[str, Rotation]

    def point(self, link: str, local: np.ndarray) -> np.ndarray:
        """``(T, 3)`` world positions of a point fixed to ``link`` at ``local`` (metres)."""
        return self.positions[link] + self.rotations[link].apply(np.asarray(local, float))


def _wxyz_to_rotation(quat_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(quat_wxyz)[:, [1, 2, 3, 0]])


def forward_kinematics(model: UrdfModel, motion: Motion, scale: float = URDF_SCALE
                       ) -> LinkPoses:
    """Every link's world pose in every frame of ``motion``.

    ``scale`` multiplies the URDF's joint offsets (0.25 for the DeepMimic humanoid, whose
    URDF is at 4x). A movable joint with no channel in the motion is a :class:`DataError`
    naming the URDF: the skeleton and the motion do not belong together.
    """
    positions = {model.root_link: np.asarray(motion.root_position, dtype=np.float64)}
    rotations = {model.root_link: _wxyz_to_rotation(motion.rotations["root"])}
    for joint in model.joints:
        if joint.type == "fixed":
            local = None
        elif joint.type == "spherical":
            if joint.name not in motion.rotations:
                raise DataError(model.path, f"spherical joint '{joint.name}' has no "
                                            f"quaternion in {motion.path}")
            local = _wxyz_to_rotation(motion.rotations[joint.name])
        elif joint.type in ("revolute", "continuous"):
            if joint.name not in motion.angles:
                raise DataError(model.path, f"revolute joint '{joint.name}' has no angle "
                                            f"in {motion.path}")
            local = Rotation.from_rotvec(motion.angles[joint.name][:, None] * joint.axis)
        else:
            raise DataError(model.path, f"joint '{joint.name}': type '{joint.type}' is not "
                                        "supported by this forward kinematics")
        parent_p = positions[joint.parent]
        parent_r = rotations[joint.parent]
        positions[joint.child] = parent_p + parent_r.apply(scale * joint.xyz)
        rot = parent_r
        if np.any(joint.rpy):
            rot = rot * Rotation.from_euler("xyz", joint.rpy)  # URDF rpy: fixed axes x, y, z
        if local is not None:
            rot = rot * local
        rotations[joint.child] = rot
    return LinkPoses(positions, rotations)
