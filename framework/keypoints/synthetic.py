"""Detections drawn from motion capture, as a detector would write them (experiment=keypoints).

A test clip is moved (horizontally, its motion untouched) to stand on the world's origin,
where the recording camera (``recording_camera``) looks; its keypoints
(:mod:`bayesmotion.keypoints.marker_map`) are projected by that camera; each keypoint gets a
confidence and noise that grows as the confidence falls (``noise_px / confidence``), some
are dropped (OpenPose's 0, 0, 0) and some are outliers, thrown up to ``outlier_px`` away
with a low confidence, as a detector's mistakes mostly are; then the frames are written as
OpenPose JSON files, which the run reads back through the same reader as a user's files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError
from bayesmotion.keypoints.layouts import KeypointLayout
from bayesmotion.keypoints.marker_map import keypoint_weights

#: Confidences of detected keypoints, and of outliers (mostly below a lifter's threshold).
INLIER_CONFIDENCE = (0.6, 1.0)
OUTLIER_CONFIDENCE = (0.05, 0.35)


@dataclass(frozen=True)
class DetectorNoise:
    noise_px: float
    missing_fraction: float
    outlier_fraction: float
    outlier_px: float


def placed_at_origin(clip: Clip) -> Clip:
    """The clip moved horizontally so that its markers' mean lies over the world's origin
    (heights kept)."""
    shift = np.zeros(3)
    shift[:2] = -np.nanmean(clip.markers.reshape(-1, 3), axis=0)[:2]
    return Clip(clip.name, clip.markers + shift, clip.fps, clip.marker_names, clip.sticks,
                clip.origin, dict(clip.metadata))


def detected_points(clip: Clip, camera: Any, layout: KeypointLayout, noise: DetectorNoise,
                    rng: np.random.Generator) -> np.ndarray:
    """``(T, J, 3)``: x, y, confidence of every keypoint of ``layout`` on every frame,
    (0, 0, 0) where the detector found nothing (no marker for it, dropped, or out of the
    camera's image)."""
    weights, used = keypoint_weights(layout.names, tuple(clip.marker_names))
    if not used:
        raise ConfigError("markers.set", f"no keypoint of layout {layout.name} matches the "
                                         f"markers ({', '.join(clip.marker_names)}); use "
                                         f"markers.set=common")
    points = np.einsum("jm,tmk->tjk", weights, clip.markers)
    pixels = camera.project(points)                                          # (T, J', 2)
    n_frames, n_used = pixels.shape[:2]
    confidence = rng.uniform(*INLIER_CONFIDENCE, (n_frames, n_used))
    pixels = pixels + rng.standard_normal(pixels.shape) * (noise.noise_px / confidence)[..., None]
    outlier = rng.random((n_frames, n_used)) < noise.outlier_fraction
    angle = rng.uniform(0, 2 * np.pi, outlier.sum())
    radius = rng.uniform(0.3, 1.0, outlier.sum()) * noise.outlier_px
    pixels[outlier] += np.stack([np.cos(angle), np.sin(angle)], axis=1) * radius[:, None]
    confidence[outlier] = rng.uniform(*OUTLIER_CONFIDENCE, outlier.sum())
    dropped = (rng.random((n_frames, n_used)) < noise.missing_fraction) | \
        ~np.isfinite(pixels).all(axis=-1)
    size = camera.image_size()
    if size is not None:
        dropped |= (pixels[..., 0] < 0) | (pixels[..., 0] > size[0] - 1) | \
            (pixels[..., 1] < 0) | (pixels[..., 1] > size[1] - 1)
    out = np.zeros((n_frames, len(layout), 3))
    index = [layout.index(name) for name in used]
    out[:, index, :2] = np.where(dropped[..., None], 0.0, pixels)
    out[:, index, 2] = np.where(dropped, 0.0, confidence)
    return out


def write_openpose(folder: Path, name: str, points: np.ndarray) -> Path:
    """One OpenPose JSON file per frame, ``NAME_000000000000_keypoints.json``, one person."""
    folder.mkdir(parents=True, exist_ok=True)
    for t, frame in enumerate(points):
        people = [{"person_id": [-1], "pose_keypoints_2d": [round(float(v), 4)
                                                            for v in frame.ravel()],
                   "face_keypoints_2d": [], "hand_left_keypoints_2d": [],
                   "hand_right_keypoints_2d": []}]
        (folder / f"{name}_{t:012d}_keypoints.json").write_text(
            json.dumps({"version": 1.3, "people": people}))
    return folder
