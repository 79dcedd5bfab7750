"""A user's 2-D keypoint detections as the run's test sequence (``keypoints.path``).

The detections are read in their format (:mod:`bayesmotion.keypoints.formats`), one person
is chosen and followed through every frame (:mod:`bayesmotion.keypoints.tracking`), and the
track is resampled to the experiment's rate (the nearest detected frame in time, as a
video's frames are): it becomes a test sequence without truth, whose markers are all
unknown, and the track reaches the observation through its context.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.keypoints.formats import read_detections
from bayesmotion.keypoints.tracking import KeypointTrack, follow_person

log = logging.getLogger(__name__)


def keypoint_clip(options: Any, fps: float, marker_names: tuple[str, ...],
                  sticks: tuple[tuple[int, int], ...], camera: Any = None
                  ) -> tuple[Clip, KeypointTrack]:
    """The detections at ``options.path`` (the ``keypoints`` config) as a clip without
    truth and the chosen person's track, both at the experiment's ``fps``."""
    image_size = options.image_size
    if image_size is None and camera is not None:
        image_size = camera.image_size()
    detections = read_detections(options.path, str(options.format), options.layout,
                                 max_frames=int(options.max_frames),
                                 image_size=None if image_size is None else tuple(image_size))
    name = Path(str(options.path)).stem or "keypoints"
    track = follow_person(detections, name, str(options.person), options.person_point)
    rate = options.fps or track.fps
    if rate is None:
        log.info("keypoints %s: no frame rate given (keypoints.fps); taken as the "
                 "experiment's %g fps", options.path, fps)
        rate = fps
    duration = track.n_frames / float(rate)
    count = max(int(np.ceil(duration * fps - 1e-9)), 1)
    picks = np.minimum(np.round(np.arange(count) / fps * float(rate)).astype(int),
                       track.n_frames - 1)
    resampled = KeypointTrack(track.name, track.layout, track.pixels[picks],
                              track.confidence[picks], track.chosen[picks], float(fps),
                              track.source)
    found = int((track.chosen >= 0).sum())
    log.info("keypoints %s: %d frames at %g fps (person found on %d), %d at the "
             "experiment's %g fps; layout %s", options.path, track.n_frames, rate, found,
             count, fps, track.layout.name)
    markers = np.full((count, len(marker_names), 3), np.nan)
    clip = Clip(name, markers, float(fps), tuple(marker_names), tuple(sticks),
                str(options.path), {"keypoints_fps": float(rate)})
    return clip, resampled


def synthetic_tracks(test_pool: dict[str, Clip], options: Any, camera: Any,
                     rng: np.random.Generator) -> tuple[dict[str, Clip], dict[str, KeypointTrack]]:
    """Every test clip placed at the world's origin (where the recording camera looks) and
    its detections drawn through ``camera`` (:mod:`bayesmotion.keypoints.synthetic`), written
    as OpenPose JSON to a scratch folder and read back, as a user's files would be."""
    import tempfile

    from bayesmotion.keypoints.layouts import layout_named
    from bayesmotion.keypoints.synthetic import (
        DetectorNoise,
        detected_points,
        placed_at_origin,
        write_openpose,
    )

    layout = layout_named(options.layout or "BODY_25B")
    synthetic = options.synthetic
    noise = DetectorNoise(float(synthetic.noise_px), float(synthetic.missing_fraction),
                          float(synthetic.outlier_fraction), float(synthetic.outlier_px))
    clips, tracks = {}, {}
    with tempfile.TemporaryDirectory(prefix="bayesmotion-keypoints-") as scratch:
        for name, clip in test_pool.items():
            placed = placed_at_origin(clip)
            folder = write_openpose(Path(scratch) / name, name,
                                    detected_points(placed, camera, layout, noise, rng))
            detections = read_detections(folder, "openpose", layout.name)
            clips[name] = placed
            tracks[name] = follow_person(detections, name, fps=placed.fps)
    log.info("keypoints: %d test clip(s) seen by camera '%s' as a detector would (%.1f px, "
             "%.0f %% dropped, %.0f %% outliers), through OpenPose JSON", len(clips),
             camera.name, noise.noise_px, 100 * noise.missing_fraction,
             100 * noise.outlier_fraction)
    return clips, tracks


def reference_markers(train_clips: list[Clip], most: int = 4000) -> np.ndarray:
    """Up to ``most`` frames of the training clips, evenly spread, without gaps: the
    typical figures a camera's free parameters are fitted against."""
    frames = np.concatenate([c.markers for c in train_clips])
    frames = frames[np.isfinite(frames).all(axis=(1, 2))]
    step = max(1, len(frames) // most)
    return frames[::step]
