"""Conversions from file conventions to the project's axes (x right, y depth, z up)."""

from __future__ import annotations

import numpy as np

#: A y-up file (BVH, ASF/AMC, many C3D) to the project's z-up: (x, y, z) -> (x, -z, y).
#: A proper rotation (+90 degrees about x, determinant +1); a figure facing the file's +z
#: ends up facing -y, towards a camera at azimuth 0.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0],
                         [0.0, 1.0, 0.0]])


def y_up_to_z_up(points: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` of a y-up file in the project's z-up axes."""
    return np.asarray(points, dtype=np.float64) @ Y_UP_TO_Z_UP.T
