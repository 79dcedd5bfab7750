"""The weak-perspective approximation of a camera, fitted to detections.

Far from a small figure, any camera is close to ``pixels = s A x + c``: its image axes ``A``
(2 x 3, per metre), one scale ``s`` (pixels per metre at the figure's distance) and an
offset ``c``. The scale: under orthography no limb's image is longer than the limb times the
scale, and the limb most nearly parallel to the image reaches it, so per frame the largest
ratio of a limb's detected length to its typical length (the training figures' median) is
the scale; the median over frames resists noise and foreshortened frames. Only the long
limbs (thighs, shins, upper arms, the trunk: at least half the longest) take part: a short
limb's image is a few pixels, where the detector's noise is a large fraction of it, and its
typical length is the least certain (a head's keypoints mean different points to
different figures; measured: with CMU's figures learnt too, the neck-to-head limb alone put
the walk's scale at 579 px/m against the true 375).

The offset puts the median of the detections' centroids where the typical figures' centroid
projects.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.errors import ConfigError, ObservationError
from bayesmotion.interfaces.camera import FigureReference

#: Limbs shorter than this (metres) in the typical figure say nothing about the scale ...
MIN_LIMB_M = 0.05
#: ... nor do those shorter than this fraction of its longest limb.
LONG_LIMB_FRACTION = 0.5


class NoScaleSeen(ObservationError):
    """The detections show no long limb with both ends, so they fix no scale: what to do
    about it is the caller's to say (a camera's own scale option, more detections)."""


def fit_weak_perspective(axes: np.ndarray, reference: FigureReference,
                         scale: float | None = None) -> tuple[float, np.ndarray]:
    """``(s, c (2,))`` for image axes ``axes (2, 3)``; a given ``scale`` is kept. Without
    one, :class:`NoScaleSeen` where the detections fix none."""
    pixels, points = reference.pixels, reference.points
    if scale is None:
        pairs = np.array(reference.limbs, dtype=np.int64).reshape(-1, 2)
        a, b = pairs[:, 0], pairs[:, 1]
        typical = np.nanmedian(np.linalg.norm(points[:, a] - points[:, b], axis=-1), axis=0)
        seen = np.linalg.norm(pixels[:, a] - pixels[:, b], axis=-1)           # (T, S)
        long_enough = typical > max(MIN_LIMB_M, LONG_LIMB_FRACTION * np.nanmax(typical, initial=0))
        with np.errstate(invalid="ignore", divide="ignore"):
            ratios = np.where(long_enough, seen / typical, np.nan)
        per_frame = np.max(np.where(np.isfinite(ratios), ratios, -np.inf), axis=1) \
            if ratios.size else np.zeros(0)
        per_frame = per_frame[np.isfinite(per_frame) & (per_frame > 0)]
        if not len(per_frame):
            raise NoScaleSeen("the detections show no long limb with both ends")
        scale = float(np.median(per_frame))
    with np.errstate(invalid="ignore"):
        centroids = np.nanmean(pixels, axis=1)
    centroid_2d = np.nanmedian(centroids, axis=0)
    centroid_3d = np.nanmean(points.reshape(-1, 3), axis=0)
    offset = centroid_2d - float(scale) * np.asarray(axes) @ centroid_3d
    if not np.all(np.isfinite(offset)):
        raise ConfigError("keypoints.path", "no frame of the detections holds a keypoint the "
                                            "prior's markers match")
    return float(scale), offset
