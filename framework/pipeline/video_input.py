"""The video an image observation sees in a fold: rendered from the truth or read from disk.

An observation declaring ``"images"`` (edge sensors) is bound, before each fold, to an
:class:`~bayesmotion.interfaces.ObservationContext`: the experiment's renderer (what it predicts
through), the fold's camera and the frames of every test sequence.

Synthetic video (``video.path`` null): the camera looks from the observation's azimuth and
frames the fold's test clips with ``video.margin`` to spare, as a camera operator would; the
frames are drawn from the true markers by ``video_renderer``. A real video: the frames are
read from ``video.path`` (:func:`bayesmotion.imaging.video_files.read_frames`) and become the one
test sequence.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import Observation, ObservationContext

log = logging.getLogger(__name__)


def needs_images(observation: Observation) -> bool:
    """Whether the observation, or a part of a composite, observes video frames."""
    parts = getattr(observation, "parts", [observation])
    return any("images" in part.capabilities for part in parts)


def azimuth_of(observation: Observation) -> float:
    """The camera azimuth (degrees) whose line of sight is the observation's."""
    view = observation.view_direction()
    if view is None:
        return 0.0
    return math.degrees(math.atan2(-float(view[0]), float(view[1])))


def synthetic_context(observation: Observation, test_clips: list[Clip], video_cfg: Any,
                      renderer: Any, video_renderer: Any, image_renderers: str = ""
                      ) -> ObservationContext:
    """The rendered video of ``test_clips`` and its camera (``image_renderers``: the
    installed renderers that draw images, for the error that asks for one)."""
    if video_renderer is None:
        choices = image_renderers or "`bayesmotion plugins` lists them"
        raise ConfigError("video_renderer", f"a synthetic video is drawn by a renderer with "
                                            f"'images' ({choices}): select one with "
                                            f"video_renderer=NAME, or give video.path")
    if "images" not in video_renderer.capabilities:
        raise ConfigError("video_renderer", f"renderer '{video_renderer.name}' draws no "
                                            f"images")
    markers = np.concatenate([clip.markers for clip in test_clips])
    camera = ImageCamera.framing(markers, azimuth_of(observation), int(video_cfg.width),
                                 int(video_cfg.height), float(video_cfg.margin))
    frames = {}
    for clip in test_clips:
        log.info("rendering %d frames of '%s' with %s", clip.n_frames, clip.name,
                 video_renderer.name)
        frames[clip.name] = np.asarray(video_renderer.render(clip.markers, clip.sticks, camera))
    return ObservationContext(renderer=renderer, camera=camera, frames=frames)


def video_clip(path: str, fps: float, marker_names: tuple[str, ...],
               sticks: tuple[tuple[int, int], ...], *, max_frames: int | None = None,
               max_bytes: int | None = None) -> tuple[Clip, np.ndarray]:
    """A user's video as a test sequence without truth: its frames at the experiment's
    ``fps`` (nearest frame in time) and a clip of the same length whose markers are all NaN
    (unknown), named by the file's stem. At most ``max_frames`` frames are read, and the
    resampled sequence keeps at most as many (a file that claims a rate of 0.001 fps would
    otherwise repeat each frame 20,000 times)."""
    from pathlib import Path

    from bayesmotion.imaging.video_files import MAX_FRAMES, read_frames

    # A folder of images (or a video whose file states no rate) has one image per frame of
    # the experiment: read at its rate, so that image k is frame k (a spring's frame).
    frames, video_fps = read_frames(path, fps, max_frames=max_frames, max_bytes=max_bytes)
    n_read = len(frames)
    limit = MAX_FRAMES if max_frames is None else int(max_frames)
    duration = len(frames) / video_fps
    count = int(min(np.ceil(duration * fps - 1e-9), limit))
    if duration * fps > limit + 1:
        log.warning("video %s: %d frames at %g fps are %.3g frames at the experiment's %g "
                    "fps; keeping the first %d (video.max_frames)", path, len(frames),
                    video_fps, duration * fps, fps, limit)
    picks = np.minimum(np.round(np.arange(count) * (1.0 / fps) * video_fps).astype(int),
                       len(frames) - 1)
    frames = frames[picks]
    name = Path(path).stem
    markers = np.full((len(frames), len(marker_names), 3), np.nan)
    log.info("video %s: %d frames at %g fps, %d at the experiment's %g fps", path,
             n_read, video_fps, len(frames), fps)
    return Clip(name, markers, float(fps), tuple(marker_names), tuple(sticks), str(path),
                {"video_fps": float(video_fps)}), frames


def fit_camera(points: dict[str, tuple[float, float]], width: int, height: int,
               azimuth_deg: float, video_cfg: Any, train_clips: list[Clip]) -> ImageCamera:
    """The camera of a real video, from the user's clicks on its first frame.

    Scale: under orthography a stick's image is never longer than the stick, so
    ``pixels / metres`` of each clicked stick is a lower bound of the scale; the largest
    bound (the stick most nearly parallel to the image) is taken, with the training
    figures' median stick lengths (``video.pixels_per_metre`` overrides it). Centre: the
    clicked points' centroid is placed where the training figures' centroid of the same
    markers lies in the image plane on average, so the figure starts where the prior
    expects it.
    """
    reference = train_clips[0]
    names, sticks = reference.marker_names, reference.sticks
    unknown = sorted(set(points) - set(names))
    if unknown:
        raise ConfigError("observations", f"the points clicked on the video name unknown "
                                          f"marker(s) {unknown}; the markers are "
                                          f"{', '.join(names)}")
    scale = video_cfg.pixels_per_metre
    if scale is None:
        lengths = np.nanmedian(np.concatenate(
            [np.linalg.norm(c.markers[:, [a for a, _ in sticks]]
                            - c.markers[:, [b for _, b in sticks]], axis=-1)
             for c in train_clips]), axis=0)
        bounds = [np.hypot(points[names[a]][0] - points[names[b]][0],
                           points[names[a]][1] - points[names[b]][1]) / lengths[s]
                  for s, (a, b) in enumerate(sticks)
                  if names[a] in points and names[b] in points and lengths[s] > 0]
        if not bounds:
            raise ConfigError("video.pixels_per_metre", "a real video needs its scale: give "
                                                        "video.pixels_per_metre, or points "
                                                        "clicked in pixels on frame 0 (an "
                                                        "observation holding them) for both "
                                                        "ends of at least one stick")
        scale = max(bounds)
    if not (np.isfinite(scale) and scale > 0):
        raise ConfigError("video.pixels_per_metre", f"must be positive, got {scale}")
    given = getattr(video_cfg, "centre_m", None)
    if given is not None:
        if len(given) != 2:
            raise ConfigError("video.centre_m", f"the image centre's point of the image plane "
                                                f"(right, height) in metres: two numbers, got "
                                                f"{list(given)}")
        return ImageCamera(azimuth_deg, width, height, float(scale),
                           (float(given[0]), float(given[1])))
    clicked = [names.index(n) for n in points]
    if not clicked:
        return ImageCamera(azimuth_deg, width, height, float(scale))
    u, v = np.mean([points[names[i]] for i in clicked], axis=0)
    right, _, up = ImageCamera(azimuth_deg).axes
    training = np.concatenate([c.markers[:, clicked] for c in train_clips]).reshape(-1, 3)
    training = training[np.all(np.isfinite(training), axis=1)]
    x, z = float(np.mean(training @ right)), float(np.mean(training @ up))
    centre = (x - (u - (width - 1) / 2.0) / scale, z + (v - (height - 1) / 2.0) / scale)
    return ImageCamera(azimuth_deg, width, height, float(scale), centre)


def real_context(observation: Observation, clip: Clip, frames: np.ndarray, video_cfg: Any,
                 renderer: Any, train_clips: list[Clip]) -> ObservationContext:
    """The user's video, its camera fitted to the first frame's clicks."""
    height, width = frames.shape[1:3]
    camera = fit_camera(observation.clicked_pixels(clip.name, 0), width, height,
                        azimuth_of(observation), video_cfg, train_clips)
    log.info("video camera: %.1f pixels per metre, centre (%.2f, %.2f) m", camera.pixels_per_metre,
             *camera.centre)
    return ObservationContext(renderer=renderer, camera=camera, frames={clip.name: frames})
