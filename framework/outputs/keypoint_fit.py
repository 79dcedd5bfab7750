"""How well a lifted track explains the 2-D detections it was lifted from.

A user's own footage has no truth to score against; what a run can still show is whether
its 3-D answer, seen through the calibrated camera, lands on the detector's keypoints. Per
test sequence and per view whose detections the run read (the fold's keypoint views,
:mod:`bayesmotion.pipeline.keypoint_views`), the blended track's keypoints (the markers'
weighted means of :mod:`bayesmotion.keypoints.marker_map`, as the observation compares
them) are projected through that view's camera and measured against every detection found
(confidence above zero; fused, those the views agreed on): the reprojection error in
pixels, per keypoint and per frame (results.json ``sequences.NAME.reprojection``, and
``reprojection_views`` for several views), and, for the experiment's own view, two
figures: the detections and the projected figure on a few frames, and the error over time.

The median and the 90th percentile lead, not the mean: detections include a detector's
outliers, which a heavy-tailed noise model is right to leave where they are.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.keypoints.marker_map import keypoint_positions
from bayesmotion.keypoints.tracking import KeypointTrack

log = logging.getLogger(__name__)

#: Frames drawn in the figure of detections against the projected figure.
FRAMES_DRAWN = 6


@dataclass(frozen=True)
class KeypointFit:
    """``errors_px (T, J)``: each detection's distance to the track's projected keypoint
    (NaN where either is missing), for the keypoints ``names``; ``projected (T, M, 2)``:
    every marker of the track in pixels; ``detected (T, J, 2)`` and ``confidence (T, J)``
    of those keypoints; ``limbs``: the layout's limbs between them, as index pairs."""

    names: tuple[str, ...]
    errors_px: np.ndarray
    projected: np.ndarray
    detected: np.ndarray
    confidence: np.ndarray
    limbs: tuple[tuple[int, int], ...] = ()

    def summary(self) -> dict[str, Any]:
        """results.json ``sequences.NAME.reprojection`` (pixels)."""
        seen = np.isfinite(self.errors_px)
        values = self.errors_px[seen]
        if not len(values):
            return {"keypoints_counted": 0, "frames_counted": 0, "median_px": None,
                    "p90_px": None, "rms_px": None, "per_keypoint_median_px": {}}
        per_keypoint = {name: float(np.median(column[np.isfinite(column)]))
                        for name, column in zip(self.names, self.errors_px.T)
                        if np.isfinite(column).any()}
        return {"keypoints_counted": int(seen.sum()),
                "frames_counted": int(seen.any(axis=1).sum()),
                "median_px": float(np.median(values)),
                "p90_px": float(np.percentile(values, 90)),
                "rms_px": float(np.sqrt(np.mean(values ** 2))),
                "per_keypoint_median_px": per_keypoint}


def keypoint_fit(track: np.ndarray, marker_names: tuple[str, ...], detections: KeypointTrack,
                 camera: Any) -> KeypointFit | None:
    """The track ``(T, M, 3)`` against one person's ``detections`` through ``camera`` (a
    :class:`~bayesmotion.interfaces.Camera`, bound); None where no keypoint of the layout
    is a point of these markers."""
    n_frames = min(len(track), len(detections.pixels))
    track = np.asarray(track[:n_frames], dtype=np.float64)
    points, names = keypoint_positions(track, tuple(marker_names), detections.layout.names)
    if not names:
        return None
    columns = [detections.layout.index(name) for name in names]
    detected = np.asarray(detections.pixels[:n_frames][:, columns], dtype=np.float64)
    confidence = np.asarray(detections.confidence[:n_frames][:, columns], dtype=np.float64)
    projected = _project(camera, track)
    keypoints = _project(camera, points)
    found = (confidence > 0) & np.isfinite(detected).all(axis=-1)
    errors = np.where(found, np.linalg.norm(keypoints - detected, axis=-1), np.nan)
    limbs = tuple((names.index(a), names.index(b)) for a, b in detections.layout.limbs
                  if a in names and b in names)
    return KeypointFit(names, errors, projected, np.where(found[..., None], detected, np.nan),
                       np.where(found, confidence, 0.0), limbs)


def _project(camera: Any, points: np.ndarray) -> np.ndarray:
    """``points (..., 3)`` in pixels, NaN where a point is not finite."""
    out = np.full(points.shape[:-1] + (2,), np.nan)
    finite = np.isfinite(points).all(axis=-1)
    if finite.any():
        out[finite] = camera.project(points[finite])
    return out


def write_keypoint_figures(fit: KeypointFit, sticks: tuple[tuple[int, int], ...],
                           fps: float, folder: Path, sequence: str) -> list[Path]:
    """``figures/NAME_keypoints.png`` (the detections and the projected figure on a few
    frames) and ``figures/NAME_reprojection.png`` (the error over time); none where no
    frame has both."""
    from bayesmotion.outputs.keypoint_plots import plot_keypoint_frames, plot_reprojection_error

    usable = np.flatnonzero(np.isfinite(fit.errors_px).any(axis=1)
                            & np.isfinite(fit.projected).all(axis=(1, 2)))
    if not len(usable):
        log.info("sequence %s: no frame with both an estimate and a detection to draw",
                 sequence)
        return []
    chosen = usable[np.unique(np.linspace(0, len(usable) - 1,
                                          min(FRAMES_DRAWN, len(usable))).round().astype(int))]
    return [plot_keypoint_frames(fit.projected[chosen], fit.detected[chosen],
                                 fit.confidence[chosen], fit.errors_px[chosen], chosen, sticks,
                                 fit.limbs, folder / f"{sequence}_keypoints.png"),
            plot_reprojection_error(fit.errors_px, fps, folder / f"{sequence}_reprojection.png")]
