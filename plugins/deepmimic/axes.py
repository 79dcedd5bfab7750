"""The one change of axes from DeepMimic's to the project's.

DeepMimic (and its pybullet port): X is the character's forward direction in the rest pose,
Y up, Z to the character's right. The project (docs/architecture.md, "Conventions"): x right, y
depth away from the camera, z up, with the orthographic camera looking along +y.

Mapping project ``(x, y, z) = (-Z, -X, Y)``: up stays up, the character's forward becomes -y
(it faces the camera), and its right becomes -x (seen from the camera, a person facing you
has their right hand on your left). The matrix has determinant +1: a proper rotation, so no
figure is mirrored and left and right limbs keep their names.
"""

from __future__ import annotations

import numpy as np

#: ``project = DEEPMIMIC_TO_PROJECT @ deepmimic`` for a column vector (rows: x, y, z).
DEEPMIMIC_TO_PROJECT: np.ndarray = np.array([
    [0.0, 0.0, -1.0],   # x = -Z
    [-1.0, 0.0, 0.0],   # y = -X
    [0.0, 1.0, 0.0],    # z =  Y
])
DEEPMIMIC_TO_PROJECT.setflags(write=False)


def to_project_axes(points: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` in DeepMimic axes, returned in the project's axes (a new array)."""
    return np.asarray(points, dtype=np.float64) @ DEEPMIMIC_TO_PROJECT.T
