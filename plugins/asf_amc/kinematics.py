"""Forward kinematics of an ASF skeleton driven by an AMC motion, vectorised over frames.

The standard Acclaim rule, as in CMU's own ASF/AMC viewer and the common readers:

* Every bone has a local frame, ``C``: the rotation of its ``axis`` angles, applied in the
  axis order (``XYZ``: about x first, so ``C = Rz @ Ry @ Rx``). Its ``direction`` and the
  AMC rotations are given in world axes and in that local frame respectively.
* A bone's AMC rotation ``M`` composes its rotation dofs in the order its ``dof`` line lists
  them (``dof rx ry rz``: about x first, ``M = Rz @ Ry @ Rx``).
* A bone's world rotation is ``W = W_parent @ C @ M @ C^-1``; its end is its start plus
  ``W @ direction * length``; its start is its parent's end (the root's position for the
  root's children).
* The root: position = ASF ``position`` + the AMC ``TX TY TZ``; world rotation
  ``W_root = C0 @ M0 @ C0^-1`` with ``M0`` the AMC ``RX RY RZ`` applied in the root's
  ``axis`` order and ``C0`` the root ``orientation`` in that order (zero in CMU's files,
  where this is the AMC rotation alone). With every AMC value zero the figure is in the
  ASF's rest pose, which is the meaning of the directions.

Rarely used dofs, for completeness: a bone's ``tx ty tz`` move its start by
``W_parent @ C @ t`` from the parent's end; ``l`` adds to its length.
"""

from __future__ import annotations

import math

import numpy as np

from bayesmotion.data.rotations import axis_rotation
from bayesmotion.plugins.asf_amc.amc import Motion
from bayesmotion.plugins.asf_amc.asf import Skeleton


#: Per axis: the axis, then the two coordinates its rotation mixes (right-handed).
def axis_rotations(axis: str, angles: np.ndarray) -> np.ndarray:
    """Rotations about the x, y or z axis by ``angles`` (radians) -> ``(..., 3, 3)``."""
    return axis_rotation(axis, angles)


def euler_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotations about the axes of ``order`` ("XYZ"), the first applied first.

    ``angles (..., len(order))`` in radians, one column per letter of ``order``; returns
    ``(..., 3, 3)`` = ``R_last @ ... @ R_first``.
    """
    angles = np.asarray(angles, dtype=np.float64)
    letters = order.lower()
    result = axis_rotations(letters[0], angles[..., 0])
    for k in range(1, len(letters)):
        result = axis_rotations(letters[k], angles[..., k]) @ result
    return result


def forward_kinematics(skeleton: Skeleton, motion: Motion) -> np.ndarray:
    """Positions ``(T, 1 + n_bones, 3)`` in file units and file axes (y up).

    Point 0 is the root's position, point ``1 + k`` the end of the ``k``-th bone of
    ``skeleton.bones`` (``lfemur``: the knee). Absurd (finite) inputs may overflow to
    infinities without a warning; the caller checks the result.
    """
    with np.errstate(all="ignore"):
        return _forward_kinematics(skeleton, motion)


def _forward_kinematics(skeleton: Skeleton, motion: Motion) -> np.ndarray:
    for name, count in skeleton.dof_counts().items():
        if count and motion.values.get(name, np.zeros((0, 0))).shape[1:] != (count,):
            raise ValueError(f"the motion {motion.path} was not read against the skeleton "
                             f"{skeleton.path} (values of '{name}')")
    asf_angle = 1.0 if skeleton.angle_unit == "rad" else math.pi / 180.0
    amc_unit = motion.angle_unit or skeleton.angle_unit
    amc_angle = 1.0 if amc_unit == "rad" else math.pi / 180.0
    n_frames = motion.n_frames
    positions = np.zeros((n_frames, 1 + len(skeleton.bones), 3), dtype=np.float64)

    root = skeleton.root
    values = motion.values["root"]
    channel = {dof: values[:, k] for k, dof in enumerate(root.order)}
    zeros = np.zeros(n_frames)
    translation = np.stack([channel.get(d, zeros) for d in ("tx", "ty", "tz")], axis=-1)
    rotation = np.stack([channel.get("r" + letter.lower(), zeros) for letter in root.axis_order],
                        axis=-1) * amc_angle
    c0 = euler_matrix(root.orientation * asf_angle, root.axis_order)
    world = {"root": c0 @ euler_matrix(rotation, root.axis_order) @ c0.T}
    ends = {"root": root.position[None, :] + translation}
    positions[:, 0] = ends["root"]

    column = {bone.name: 1 + k for k, bone in enumerate(skeleton.bones)}
    for name in skeleton.topological_order():
        bone = skeleton.bone(name)
        parent = skeleton.parents[name]
        c = euler_matrix(bone.axis * asf_angle, bone.axis_order)
        local = c
        bone_values = motion.values.get(name)
        rotations = [(dof[1], bone_values[:, k] * amc_angle)
                     for k, dof in enumerate(bone.dofs) if dof in ("rx", "ry", "rz")]
        if rotations:
            m = axis_rotations(*rotations[0])
            for letter, angle in rotations[1:]:
                m = axis_rotations(letter, angle) @ m
            local = c @ m
        rotation = world[parent] @ local @ c.T
        start = ends[parent]
        if bone_values is not None and any(d in ("tx", "ty", "tz") for d in bone.dofs):
            shift = np.stack([bone_values[:, bone.dofs.index(d)] if d in bone.dofs else zeros
                              for d in ("tx", "ty", "tz")], axis=-1)
            start = start + np.einsum("...ij,...j->...i", world[parent] @ c, shift)
        length = np.full(n_frames, bone.length)
        if bone_values is not None and "l" in bone.dofs:
            length = length + bone_values[:, bone.dofs.index("l")]
        offset = np.einsum("...ij,j->...i", rotation, bone.direction) * length[:, None]
        ends[name] = start + offset
        world[name] = rotation
        positions[:, column[name]] = ends[name]
    return positions
