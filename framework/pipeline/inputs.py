"""The run's data: the clips of its sources (and video), the folds, the test segments.

Clips are checked where they enter (only finite positions, unique names, one marker
layout or a marker set to map them to), bones optionally rescaled to the training mean,
and cut into normalised segments. A user's video, or their keypoint detections, become the
one test sequence.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bayesmotion.config.schema import ExperimentConfig, SegmentsConfig
from bayesmotion.data.bones import bone_lengths, rescale_bones
from bayesmotion.data.clip import Clip
from bayesmotion.data.input_files import load_npz
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.interfaces import ObservationBatch, Source
from bayesmotion.pipeline.keypoint_input import keypoint_clips, synthetic_tracks
from bayesmotion.pipeline.state import SelectedPlugin
from bayesmotion.pipeline.video_input import video_clip
from bayesmotion.plugin_manager import PluginRegistry
from bayesmotion.segments.cutting import SegmentSet, cut_segments, normalize_segments
from bayesmotion.segments.folds import Fold, make_folds

log = logging.getLogger(__name__)


@dataclass
class Inputs:
    """The clips a run trains and tests on, its folds, and a user's video frames."""

    train_pool: dict[str, Clip]
    test_pool: dict[str, Clip]
    folds: list[Fold]
    video_frames: np.ndarray | None
    normalize_bones: bool = False
    #: Per test sequence, the user's keypoint detections of it (``keypoints.path``).
    keypoint_tracks: dict = field(default_factory=dict)

    def fold_clips(self, fold: Fold) -> tuple[list[Clip], list[Clip]]:
        """A fold's training and test clips (bones rescaled to the training mean when
        ``markers.normalize_bones``)."""
        train = [self.train_pool[name] for name in fold.train]
        test = [self.test_pool[name] for name in fold.test]
        if self.normalize_bones:
            train, test = _normalized_bones(train, test)
        return train, test


def load_inputs(cfg: ExperimentConfig, plugins: dict[str, SelectedPlugin],
                registry: PluginRegistry, observes_images: bool,
                observation_name: str, camera: Any = None) -> Inputs:
    """Load the source (and test source, or the user's video) and make the folds."""
    train_pool = _map_markers(_load_clips(plugins["source"].make(), float(cfg.fps)), cfg,
                              registry)
    if "test_source" in plugins:
        test_source: Source = plugins["test_source"].make()
        test_pool = _map_markers(_load_clips(test_source, float(cfg.fps), "test_source"),
                                 cfg, registry)
        _check_same_markers(train_pool, test_pool)
        unknown = [name for name in cfg.split.test if name not in test_pool]
        if unknown:
            raise ConfigError("split.test", f"unknown test sequence(s) {unknown}; the test "
                                            f"source has {', '.join(test_pool)}")
        folds = [Fold(tuple(train_pool), tuple(cfg.split.test or test_pool))]
    else:
        test_pool = train_pool
        _check_same_markers(train_pool, {})
        folds = make_folds(list(train_pool), cfg.split.mode.value, list(cfg.split.test))
    video_frames = None
    if cfg.video.source == "file":
        if not observes_images:
            raise ConfigError("video.path", f"observation '{observation_name}' does not "
                                            f"observe images; choose an observation that "
                                            f"does ({registry.providing('observation', 'images')}"
                                            f"), or experiment=video")
        if "test_source" in plugins:
            raise ConfigError("video.path", "the video is the test sequence: leave out "
                                            "test_source")
        reference = next(iter(train_pool.values()))
        video, video_frames = video_clip(
            str(cfg.video.path), float(cfg.fps), reference.marker_names, reference.sticks,
            max_frames=int(cfg.video.max_frames),
            max_bytes=int(float(cfg.video.max_gigabytes) * 2 ** 30))
        test_pool = {video.name: video}
        folds = [Fold(tuple(train_pool), (video.name,))]
    extra = _more_training_clips(plugins, cfg, registry, train_pool)
    if extra:
        folds = [Fold(fold.train + tuple(extra), fold.test) for fold in folds]
        train_pool = {**train_pool, **extra}     # the test pool keeps the source's own
    tracks = {}
    if cfg.keypoints.synthetic.enabled:
        if cfg.keypoints.path:
            raise ConfigError("keypoints.synthetic.enabled", "synthetic detections replace "
                                                             "keypoints.path: choose one")
        if "recording_camera" not in plugins:
            raise ConfigError("recording_camera", "synthetic detections are drawn through "
                                                  "a camera: choose one with "
                                                  "recording_camera=NAME")
        tested = {name for fold in folds for name in fold.test}
        test_pool, tracks = synthetic_tracks(
            {name: clip for name, clip in test_pool.items() if name in tested},
            cfg.keypoints, plugins["recording_camera"].make(), int(cfg.seed))
    if cfg.keypoints.path:
        if "test_source" in plugins or cfg.video.source == "file":
            raise ConfigError("keypoints.path", "the detections are the test sequence: "
                                                "leave out test_source and video.path")
        reference = next(iter(train_pool.values()))
        people = keypoint_clips(cfg.keypoints, float(cfg.fps), reference.marker_names,
                                reference.sticks, camera)
        for clip, _ in people:
            if clip.name in train_pool:
                raise ConfigError("keypoints.path", f"the detections are called "
                                                    f"'{clip.name}', as a training clip; "
                                                    f"rename the file")
        test_pool = {clip.name: clip for clip, _ in people}
        tracks = {clip.name: track for clip, track in people}
        folds = [Fold(tuple(train_pool), tuple(test_pool))]
    return Inputs(train_pool, test_pool, folds, video_frames, bool(cfg.markers.normalize_bones),
                  tracks)


def _more_training_clips(plugins: dict[str, SelectedPlugin], cfg: ExperimentConfig,
                         registry: PluginRegistry, train_pool: dict[str, Clip]
                         ) -> dict[str, Clip]:
    """The clips of every ``sources.NAME``, which join each fold's training clips: marker
    set applied, the same points as the source's, names not already taken."""
    extra: dict[str, Clip] = {}
    for key, selected in plugins.items():
        if not key.startswith("sources."):
            continue
        clips = _map_markers(_load_clips(selected.make(), float(cfg.fps), key), cfg,
                             registry)
        _check_same_markers(train_pool, clips)
        taken = sorted((set(train_pool) | set(extra)) & set(clips))
        if taken:
            raise ConfigError(key, f"clip name(s) {taken} are taken by another source's "
                                   f"clips; every training clip needs its own name")
        extra.update(clips)
        log.info("%s: %d more training clip(s) (%s)", key, len(clips), ", ".join(clips))
    return extra


def test_segments(inputs: Inputs, cfg: ExperimentConfig) -> list[tuple[Fold, SegmentSet]]:
    """Every fold with its cut test segments; a fold whose test sequences are shorter than
    a segment is skipped (said in the log), and a run with none left is refused."""
    tests = []
    for fold in inputs.folds:
        test = cut(inputs.fold_clips(fold)[1], cfg.segments, test_sequences=True)
        if len(test) == 0:
            log.warning("test sequence(s) %s are shorter than a segment; fold skipped",
                        ", ".join(fold.test))
            continue
        tests.append((fold, test))
    if not tests:
        raise ConfigError("segments.length", f"no test sequence is as long as a segment "
                                             f"({cfg.segments.length} frames)")
    return tests


def _load_clips(source: Source, fps: float, key: str = "source") -> dict[str, Clip]:
    """The source's clips by name; ``key``: where the source is configured (``source``,
    ``test_source``, ``sources.NAME``), which its own errors are re-keyed to (a source
    plugin names its options as ``source.OPTION``, not knowing where it was chosen)."""
    try:
        clips = source.load(fps)
    except ConfigError as error:
        if key == "source" or not (error.key == "source" or error.key.startswith("source.")):
            raise
        raise ConfigError(key + error.key[len("source"):], error.reason) from None
    if not clips:
        raise ConfigError(key, f"source '{source.name}' produced no clips")
    by_name: dict[str, Clip] = {}
    for clip in clips:
        _check_clip_values(clip, source.name)
        if clip.name in by_name:
            raise DataError(clip.origin or source.name,
                            f"two clips are called '{clip.name}'; sequence names must be "
                            f"unique")
        by_name[clip.name] = clip
    return by_name


def _check_clip_values(clip: Clip, source: str) -> None:
    """A clip must show something, and only finite positions (NaN is a gap)."""
    where = clip.origin or f"source '{source}', sequence '{clip.name}'"
    markers = np.asarray(clip.markers, dtype=np.float64)
    if markers.size and not np.isfinite(markers).any() and not np.isinf(markers).any():
        raise DataError(where, f"every marker is missing in every frame ({clip.n_frames} "
                               f"frames of gaps): nothing to learn from or test on")
    infinite = np.isinf(markers)
    if infinite.any():
        frame = int(np.argwhere(infinite)[0][0])
        raise DataError(where, "holds infinite marker positions", frame=frame)


def cut(clips: list[Clip], options: SegmentsConfig, *, test_sequences: bool = False
        ) -> SegmentSet:
    """The clips cut into segments and normalised as ``segments`` says; test sequences
    also get a last segment on their last frames where ``segments.cover_end`` asks."""
    segments = cut_segments(clips, options.length, options.stride,
                            test_sequences and options.cover_end)
    normalized = normalize_segments(segments.segments, segments.layout,
                                    options.normalize.value)
    return SegmentSet(normalized, segments.sequence, segments.start, segments.layout)



def load_observations_file(path: str, n_segments: int, n_values: int) -> ObservationBatch:
    """Observations saved by an earlier run (or by hand): ``observations (N, R)`` and an
    optional boolean ``mask``; without a mask every value must be finite."""
    data = load_npz(path, "observations file")
    if "observations" not in data:
        raise DataError(path, f"no array 'observations' (it has: {', '.join(data)})")
    try:
        values = np.asarray(data["observations"], dtype=np.float64)
        mask = np.asarray(data["mask"], dtype=bool) if "mask" in data else None
    except (TypeError, ValueError) as exc:
        raise DataError(path, f"'observations' and 'mask' must be numbers ({exc})") from None
    if values.shape != (n_segments, n_values):
        raise DataError(path, f"'observations' has shape {values.shape}, but this run's "
                              f"test segments need ({n_segments}, {n_values})")
    if mask is None:
        mask = np.ones(values.shape, dtype=bool)
    elif mask.shape != values.shape:
        raise DataError(path, f"'mask' has shape {mask.shape}, 'observations' {values.shape}")
    batch = ObservationBatch(values, mask)
    batch.validate(source=str(path))
    return batch


def _map_markers(clips: dict[str, Clip], cfg: ExperimentConfig,
                 registry: PluginRegistry) -> dict[str, Clip]:
    """Every clip mapped to the configured marker set (none configured: unchanged)."""
    if not cfg.markers.set:
        return clips
    marker_set = registry.marker_set(cfg.markers.set)
    return {name: marker_set.apply(clip) for name, clip in clips.items()}


def _check_same_markers(train: dict[str, Clip], test: dict[str, Clip]) -> None:
    """One experiment needs one marker layout; different ones need a marker set."""
    reference = next(iter(train.values()))
    for clip in [*train.values(), *test.values()]:
        if clip.marker_names != reference.marker_names:
            raise ConfigError(
                "markers.set", f"clip '{clip.name}' has the points "
                f"{', '.join(clip.marker_names)} but clip '{reference.name}' has "
                f"{', '.join(reference.marker_names)}; choose a marker set both map to, "
                f"such as markers.set=common (`bayesmotion plugins` lists the sets)")


def _normalized_bones(train: list[Clip], test: list[Clip]) -> tuple[list[Clip], list[Clip]]:
    """Every clip rescaled to the mean bone lengths of the training clips."""
    sticks = train[0].sticks
    if not sticks:
        raise ConfigError("markers.normalize_bones", "the clips have no sticks, so they have "
                                                     "no bones to rescale")
    target = np.nanmean([bone_lengths(c.markers, sticks) for c in train], axis=0)

    def rescaled(clip: Clip) -> Clip:
        return Clip(clip.name, rescale_bones(clip.markers, sticks, target), clip.fps,
                    clip.marker_names, clip.sticks, clip.origin, clip.metadata)

    return [rescaled(c) for c in train], [rescaled(c) for c in test]


def without_nan(segments: SegmentSet) -> tuple[SegmentSet, int]:
    """Training segments with a missing marker are left out (the prior needs whole ones)."""
    complete = np.isfinite(segments.segments).all(axis=1)
    return segments.select(complete), int((~complete).sum())
