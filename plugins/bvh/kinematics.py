"""Forward kinematics of a BVH hierarchy over all frames at once.

For every node j, parents first, with its parent's world pose ``(p, R)``:

    R_j = R * R_local(j)
    p_j = p + R @ t_local(j)

``R_local`` is the product of the joint's rotation channels in the order the file lists
them: for ``Zrotation Xrotation Yrotation`` it is ``Rz @ Rx @ Ry`` (intrinsic rotations,
scipy's ``Rotation.from_euler("ZXY", angles, degrees=True)``), the reading of every BVH
exporter and of bvhio. A joint
without rotation channels does not rotate relative to its parent.

``t_local`` is the joint's OFFSET in which every component that has a position channel is
replaced by that channel's value: the channels give the joint's position in its parent's
frame, not a displacement from the offset. This is what bvhio (and Blender's importer) do;
for CMU's files it makes no difference, since their roots have OFFSET 0 0 0 and no other
joint has position channels. End sites are the parent's pose applied to their OFFSET.

Each step is one vectorised operation over the frames; the loop runs over the joints only.
Positions stay in the file's units and axes (BVH: y up); :mod:`.source` converts them.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.data import rotations
from bayesmotion.errors import DataError
from bayesmotion.plugins.bvh.parser import BvhFile

_AXIS = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotation matrices by ``degrees`` about the x, y or z axis."""
    return rotations.axis_rotation(axis, np.deg2rad(np.asarray(degrees, dtype=np.float64)))


def local_rotation(channels: tuple[str, ...], values: np.ndarray) -> np.ndarray | None:
    """``(T, 3, 3)`` the joint's rotation relative to its parent (None: no rotation).

    The product of the rotation channels in the listed order, ``values`` being
    ``(T, len(channels))`` with angles in degrees. The same as scipy's
    ``Rotation.from_euler(listed axes in upper case, angles, degrees=True)``, computed as
    plain matrix products because scipy's version is several times slower here.
    """
    matrix = None
    for k, name in enumerate(channels):
        if name.endswith("rotation"):
            step = axis_rotation(name[0], values[:, k])
            matrix = step if matrix is None else matrix @ step
    return matrix


def local_translation(offset: tuple[float, float, float], channels: tuple[str, ...],
                      values: np.ndarray) -> np.ndarray:
    """``(T, 3)`` the joint's origin in its parent's frame: OFFSET, with position channels
    replacing their components (see the module docstring)."""
    translation = np.tile(np.asarray(offset, dtype=np.float64), (values.shape[0], 1))
    for k, name in enumerate(channels):
        if name.endswith("position"):
            translation[:, _AXIS[name[0]]] = values[:, k]
    return translation


def forward_kinematics(bvh: BvhFile) -> np.ndarray:
    """``(T, J, 3)`` world positions of every joint and end site, in file units and axes.

    Values so large that a position overflows are a :class:`DataError` naming the frame.
    """
    positions = np.empty((bvh.n_frames, len(bvh.joints), 3))
    rotations: list[np.ndarray | None] = []     # world rotation of each node; None: identity
    with np.errstate(over="ignore", invalid="ignore"):
        for j, (joint, column) in enumerate(zip(bvh.joints, bvh.channel_columns())):
            values = bvh.motion[:, column:column + len(joint.channels)]
            local_r = local_rotation(joint.channels, values)
            local_t = local_translation(joint.offset, joint.channels, values)
            if joint.parent < 0:
                positions[:, j] = local_t
                rotations.append(local_r)
                continue
            parent_r = rotations[joint.parent]
            if parent_r is None:
                positions[:, j] = positions[:, joint.parent] + local_t
                rotations.append(local_r)
            else:
                positions[:, j] = positions[:, joint.parent] + np.einsum(
                    "tij,tj->ti", parent_r, local_t)
                rotations.append(parent_r if local_r is None else parent_r @ local_r)
    finite = np.isfinite(positions).all(axis=(1, 2))
    if not finite.all():
        frame = int(np.flatnonzero(~finite)[0])
        raise DataError(bvh.path, "values so large that joint positions overflow",
                        line=bvh.line_of_frame(frame), frame=frame)
    return positions
