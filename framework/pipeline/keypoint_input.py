"""A user's 2-D keypoint detections as the run's test sequence (``keypoints.path``).

The detections are read in their format (:mod:`bayesmotion.keypoints.formats`), one person
(or, ``keypoints.person=all``, each) is chosen and followed through every frame
(:mod:`bayesmotion.keypoints.tracking`), and the track is resampled to the experiment's
rate (the nearest detected frame in time, as a video's frames are): it becomes a test
sequence without truth, whose markers are all unknown, and the track reaches the
observation through its context.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError
from bayesmotion.keypoints.formats import Detections, read_detections
from bayesmotion.keypoints.tracking import (
    KeypointTrack,
    choosing_frame,
    follow_person,
    people_on,
)

log = logging.getLogger(__name__)


def read_track(options: Any, fps: float, path: str, person: str,
               point: list[float] | None, camera: Any = None,
               n_frames: int | None = None, frame: int | None = None,
               key: str = "keypoints", frames_of: np.ndarray | None = None) -> KeypointTrack:
    """The detections at ``path`` (in the ``keypoints`` config's format and layout), one
    person followed, resampled to the experiment's ``fps`` (the nearest detected frame in
    time); ``n_frames`` cuts or pads (frames without detections) to a given length;
    ``frames_of``: another view's frame numbers, which these detections are matched with
    first (:func:`on_frames`). ``key``: where the path and person options sit in the
    config, for the errors."""
    detections = _read(options, path, camera)
    if frames_of is not None:
        detections = on_frames(detections, frames_of)
    name = Path(str(path)).stem or "keypoints"
    track = follow_person(detections, name, str(person), point, frame=frame, key=key)
    return _resampled(track, options, fps, path, camera, n_frames)


def read_every_track(options: Any, fps: float, path: str, camera: Any = None,
                     frame: int | None = None, key: str = "keypoints"
                     ) -> list[KeypointTrack]:
    """``keypoints.person=all``: every person on the frame the people are chosen on
    (``frame``, else the first with anyone), each followed as one person is and named
    ``NAME_personI`` (I their index on that frame), resampled as :func:`read_track`'s."""
    detections = _read(options, path, camera)
    name = Path(str(path)).stem or "keypoints"
    count = people_on(detections, choosing_frame(detections, frame, key))
    tracks = [follow_person(detections, f"{name}_person{index}", str(index), None,
                            frame=frame, key=key) for index in range(count)]
    return [_resampled(track, options, fps, path, camera, None) for track in tracks]


def _read(options: Any, path: str, camera: Any):
    image_size = options.image_size
    if image_size is None and camera is not None:
        image_size = camera.image_size()
    return read_detections(path, str(options.format), options.layout,
                           max_frames=int(options.max_frames),
                           image_size=None if image_size is None else tuple(image_size),
                           confidence_scale=float(options.confidence_scale))


def _resampled(track: KeypointTrack, options: Any, fps: float, path: str, camera: Any,
               n_frames: int | None) -> KeypointTrack:
    """``track`` at the experiment's ``fps`` (the nearest detected frame in time), checked
    against the camera's image; ``n_frames`` cuts or pads to a given length."""
    if camera is not None and camera.image_size() is not None:
        check_image_extent(track.pixels, tuple(camera.image_size()), str(path))
    rate = options.fps or track.fps
    if rate is None:
        log.warning("keypoints %s: no frame rate given (keypoints.fps); taken as the "
                    "experiment's %g fps", path, fps)
        rate = fps
    duration = track.n_frames / float(rate)
    count = max(int(np.ceil(duration * fps - 1e-9)), 1) if n_frames is None else n_frames
    picks = np.round(np.arange(count) / fps * float(rate)).astype(int)
    beyond = picks >= track.n_frames
    picks = np.minimum(picks, track.n_frames - 1)
    pixels, confidence = track.pixels[picks], track.confidence[picks]
    chosen = np.where(beyond, -1, track.chosen[picks])
    pixels[beyond], confidence[beyond] = np.nan, 0.0
    found = int((track.chosen >= 0).sum())
    log.info("keypoints %s: %d frames at %g fps (%s found on %d), %d at the "
             "experiment's %g fps; layout %s", path, track.n_frames, rate, track.name, found,
             count, fps, track.layout.name)
    return KeypointTrack(track.name, track.layout, pixels, confidence, chosen, float(fps),
                         track.source, track.recording_numbers)


#: Detections further outside the image than this share of its size count as outside.
EXTENT_MARGIN = 0.1
#: Warned about when more than this share of the detections lie outside the image.
OUTSIDE_SHARE = 0.05


def check_image_extent(pixels: np.ndarray, size: tuple[int, int], path: str) -> None:
    """Warn when many of the followed detections ``pixels (T, J, 2)`` lie outside the
    calibrated image ``size`` (width, height): what detections made on a larger copy of the
    video, or on one turned a quarter, look like; or when they are coordinates normalised
    to the image rather than pixels. The camera would see the figure at the wrong place and
    scale without any error. (A smaller copy cannot be told from a person standing in a
    corner.)"""
    found = pixels[np.isfinite(pixels).all(axis=-1)]
    if len(found) == 0:
        return
    if np.abs(found).max() <= 1.0:
        # No person spans two pixels: these are coordinates normalised to the image.
        log.warning("keypoints %s: every coordinate lies within [-1, 1], as normalised ones "
                    "do (OpenPose's --keypoint_scale 3 or 4 writes them so); the pixels of "
                    "the camera's %d x %d image are needed (OpenPose's default, "
                    "--keypoint_scale 0)", path, size[0], size[1])
        return
    bounds = np.array(size, dtype=np.float64)
    outside = ((found < -EXTENT_MARGIN * bounds)
               | (found > (1 + EXTENT_MARGIN) * bounds)).any(axis=1)
    if outside.mean() > OUTSIDE_SHARE:
        extent = found.max(axis=0)
        log.warning("keypoints %s: %.0f%% of the detections lie outside the camera's %d x %d "
                    "image (they reach %.0f x %.0f px): were they detected on a video of "
                    "another size or turned? The pixels must be the calibration's", path,
                    100 * outside.mean(), size[0], size[1], extent[0], extent[1])


def on_frames(detections: Detections, numbers: np.ndarray) -> Detections:
    """``detections`` on the frames numbered ``numbers`` (the first view's), each frame
    matched by its number, as :func:`~bayesmotion.keypoints.formats.fill_gaps` places
    frames in time within one view: a camera whose files start later (OpenPose's
    ``--frame_first``, leading files removed) is not shifted against the others. Frames it
    has no file for are empty. Recordings that share no number (ids of their own) are
    matched in their order, with a warning."""
    own, numbers = np.asarray(detections.frame_numbers), np.asarray(numbers)
    count = min(len(own), len(numbers))
    if np.array_equal(own[:count], numbers[:count]):
        return detections                   # in step already: frame i is frame i
    where = {int(n): i for i, n in enumerate(own)}
    rows = np.array([where.get(int(n), -1) for n in numbers])
    if (rows < 0).all():
        log.warning("keypoints %s: its frames are numbered %d to %d and the first view's "
                    "%d to %d; sharing no number, they are matched in their order",
                    detections.source, own.min(), own.max(), numbers.min(), numbers.max())
        return detections
    points = np.full((len(numbers),) + detections.points.shape[1:], np.nan)
    points[..., 2] = 0.0
    points[rows >= 0] = detections.points[rows[rows >= 0]]
    log.warning("keypoints %s: its frames (numbered %d to %d) are matched with the first "
                "view's (%d to %d) by number, %d of them in common: a frame's number is its "
                "time (files renumbered after trimming would not be)", detections.source,
                own.min(), own.max(), numbers.min(), numbers.max(), int((rows >= 0).sum()))
    return dataclasses.replace(detections, points=points, frame_numbers=numbers.copy())


def view_tracks(options: Any, fps: float, first: dict[str, KeypointTrack], path: str,
                person: str, point: list[float] | None, camera: Any = None,
                frame: int | None = None, *, key: str) -> dict[str, KeypointTrack]:
    """A second view's track of every test sequence (the one user's recording), its frames
    matched by number with the first view's (``first``, by sequence) and as long;
    ``key``: the view's options in the config (``observations.NAME``)."""
    if len(first) != 1:
        raise ConfigError("observations", "a second view's detections (path) belong to "
                                          "the one recording of keypoints.path")
    (sequence, track), = first.items()
    return {sequence: read_track(options, fps, path, person, point, camera, track.n_frames,
                                 frame, key=key, frames_of=track.recording_numbers)}


def camera_named(selected: Any, name: str | None, key: str = "camera.name") -> Any:
    """The experiment's camera plugin (``camera``), made for the camera ``name`` of its
    calibration file; a name the file does not hold is refused under ``key`` (a further
    view's ``observations.NAME.camera_name``)."""
    config = selected.config
    if not (dataclasses.is_dataclass(config) and hasattr(config, "name")
            and getattr(config, "path", None)):
        raise ConfigError("camera.path", f"camera '{selected.cls.name}' is not read from a "
                                         f"calibration file, so it has no other cameras")
    try:
        return selected.cls(dataclasses.replace(config, name=name))
    except ConfigError as error:
        if error.key != "camera.name":
            raise
        raise ConfigError(key, error.reason) from None


def keypoint_clips(options: Any, fps: float, marker_names: tuple[str, ...],
                   sticks: tuple[tuple[int, int], ...], camera: Any = None
                   ) -> list[tuple[Clip, KeypointTrack]]:
    """The detections at ``options.path`` (the ``keypoints`` config) as clips without truth
    and the chosen person's track (every person's, ``person=all``), at the experiment's
    ``fps``: one test sequence per person."""
    if str(options.person) == "all":
        tracks = read_every_track(options, fps, str(options.path), camera,
                                  frame=options.person_frame)
    else:
        tracks = [read_track(options, fps, str(options.path), str(options.person),
                             options.person_point, camera, frame=options.person_frame)]
    out = []
    for track in tracks:
        markers = np.full((track.n_frames, len(marker_names), 3), np.nan)
        out.append((Clip(track.name, markers, float(fps), tuple(marker_names), tuple(sticks),
                         str(options.path), {"detections": str(options.path)}), track))
    return out


def synthetic_tracks(test_pool: dict[str, Clip], options: Any, camera: Any,
                     seed: int) -> tuple[dict[str, Clip], dict[str, KeypointTrack]]:
    """Every test clip placed at the world's origin (where the recording camera looks) and
    its detections drawn through ``camera`` (:mod:`bayesmotion.keypoints.synthetic`), written
    as OpenPose JSON to a scratch folder and read back, as a user's files would be. Each
    clip's detector noise comes from its own stream (the run's seed and the clip's name), so
    a clip is seen the same whichever others are tested with it."""
    import tempfile
    import zlib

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
            rng = np.random.default_rng(np.random.SeedSequence(
                [seed, 0x6B70, zlib.crc32(name.encode("utf-8"))]))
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
