"""A prior free to stand anywhere: the segment's position as three broad coefficients.

A prior learnt from motion capture also learns where the clips were recorded; a figure seen
by a calibrated camera stands wherever that camera's world puts it. Centring each training
segment on its centroid (over frames and markers) removes the position from what is learnt,
and three unit directions moving every point along x, y or z, each with an isotropic
Gaussian of standard deviation ``std`` metres, give it back as coefficients: orthogonal to
every mode of centred segments (whose points sum to zero per axis), so the closed form and
every solver treat the position as they treat any other mode. A coefficient ``c`` moves the
figure by ``c / sqrt(n)`` (n points), so its variance is ``std^2 n``.
"""

from __future__ import annotations

import numpy as np


def centred(segments: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
    """Segments ``(N, D)`` less each one's centroid (D = points x 3, xyz last). ``points``:
    the indices of the points that are positions (a prior in other coordinates, whose
    other points are differences): only they are moved, by their own centroid. None: all."""
    segments = np.asarray(segments, dtype=np.float64)
    grouped = segments.reshape(len(segments), -1, 3)
    chosen = slice(None) if points is None else np.asarray(points)
    out = np.array(grouped, copy=True)
    out[:, chosen] -= grouped[:, chosen].mean(axis=1, keepdims=True)
    return out.reshape(segments.shape)


def translation_modes(dim: int, std: float, points: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``(moves (D, 3), variances (3,))``: the unit directions moving a segment of ``dim``
    coordinates along x, y and z (its ``points`` only, as :func:`centred`; None: all), and
    their coefficients' variances."""
    n_points = dim // 3
    chosen = np.arange(n_points) if points is None else np.asarray(points)
    moves = np.zeros((n_points, 3, 3))
    moves[chosen] = np.eye(3) / np.sqrt(len(chosen))
    return moves.reshape(dim, 3), np.full(3, float(std) ** 2 * len(chosen))
