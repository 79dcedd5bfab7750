"""Elementary rotations, shared by the skeleton formats' forward kinematics."""

from __future__ import annotations

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: str, radians: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` by ``radians`` (any shape) about the x, y or z axis
    (either case), right-handed, acting on column vectors.

    Written out rather than through ``scipy.spatial.transform.Rotation``: building the
    matrices directly is several times faster for the per-frame, per-joint angles of a
    motion file, and the tests compare them with scipy's ``from_euler``.
    """
    radians = np.asarray(radians, dtype=np.float64)
    i = _AXES[axis.lower()]
    j, k = (i + 1) % 3, (i + 2) % 3
    cos, sin = np.cos(radians), np.sin(radians)
    matrices = np.zeros(radians.shape + (3, 3))
    matrices[..., i, i] = 1.0
    matrices[..., j, j] = cos
    matrices[..., k, k] = cos
    matrices[..., j, k] = -sin
    matrices[..., k, j] = sin
    return matrices
