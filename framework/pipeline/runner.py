"""The experiment runner: config -> plugins -> data -> folds -> estimates -> outputs.

One run (DESIGN section 2): check the config (every key known, every number in its declared
range) and the plugin combination, load the source's clips, split them by sequence into
folds, and for each fold fit the prior on the (augmented) training segments, observe the
test segments, solve, and score. A NaN or an infinity is caught at the step that made it
(the clips, the fitted prior, the solution, the estimates, the metrics) and named there.
Outputs are written only when everything has been computed and checked, into the run
directory's staging folder, which is then committed (:mod:`bayesmotion.outputs.run_directory`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from bayesmotion.pipeline.posterior_analysis import PosteriorAnalysis, analyse_posterior
from bayesmotion.data.bones import bone_lengths, rescale_bones
from bayesmotion.capabilities import check_combination
from bayesmotion.data.clip import Clip
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.config.checks import check_known_keys, check_values, hydra_error
from bayesmotion.errors import ConfigError, DataError, NumericalError, ObservationError
from bayesmotion.finite import check_array, check_results, first_nonfinite, nonfinite_rows
from bayesmotion.segments.folds import Fold, make_folds
from bayesmotion.data.input_files import load_npz
from bayesmotion.interfaces import (Observation, ObservationBatch, ObservationContext, Plugin,
                                  Prior, Solution, Solver, Source)
from bayesmotion.pipeline.logs import log_tail
from bayesmotion.pipeline.metrics import mpjpe_summary
from bayesmotion.outputs.sequence_files import check_outputs_config
from bayesmotion.pipeline.video_input import (needs_images, real_context, synthetic_context,
                                   video_clip)
from bayesmotion.plugin_manager import PluginRegistry
from bayesmotion.progress import progress
from bayesmotion.outputs.run_directory import Terminated, failure_record, transaction
from bayesmotion.segments.cutting import (SegmentLayout, SegmentSet, augment_by_rotation,
                                          cut_segments, iter_segment_chunks, normalize_segments)

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
PLUGIN_KINDS = ("source", "test_source", "prior", "observation", "solver", "renderer",
                "video_renderer")
#: Config groups that select a plugin of another kind (see plugin_manager.ALIASES).
GROUP_KIND = {"test_source": "source", "video_renderer": "renderer"}
PRIMARY_ESTIMATOR = "bayes"


@dataclass
class SelectedPlugin:
    cls: type[Plugin]
    config: Any

    def make(self) -> Any:
        return self.cls(self.config)


def plugin_config(kind: str, node: Any, cls: type[Plugin]) -> Any:
    """The plugin's dataclass config from the composed config node."""
    obj = OmegaConf.to_object(node) if isinstance(node, DictConfig) else node
    if isinstance(obj, cls.Config):
        return obj
    if isinstance(obj, dict):
        try:
            return cls.Config(**obj)
        except TypeError as exc:
            raise ConfigError(kind, f"does not fit plugin '{cls.name}': {exc}") from None
    raise ConfigError(kind, f"expected the config of plugin '{cls.name}', got {obj!r}")


def check_config(cfg: DictConfig, registry: PluginRegistry) -> None:
    """Refuse a key that no config dataclass has (``+prior.n_componets=30``) and any
    number that is not finite or lies outside its declared bounds, naming the key."""
    names = {info.cls.Config: f"{info.kind} '{info.name}'" for info in registry}
    check_known_keys(cfg, names=names)
    try:
        values = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as exc:
        raise hydra_error(exc) from None
    if dataclasses.is_dataclass(values):
        check_values(values)


def select_plugins(cfg: DictConfig, registry: PluginRegistry) -> dict[str, SelectedPlugin]:
    """The plugin class and config of every kind in ``cfg``; an impossible combination is
    refused here, before any data is touched."""
    selected = {}
    for kind in PLUGIN_KINDS:
        node = cfg.get(kind)
        if node is None:
            continue
        name = node.get("plugin") if isinstance(node, DictConfig) else None
        plugin_kind = GROUP_KIND.get(kind, kind)
        if not name:
            raise ConfigError(kind, f"no plugin selected; choose one with {kind}=NAME "
                                    f"(available: {', '.join(registry.names(plugin_kind))})")
        cls = registry.get(plugin_kind, name)
        selected[kind] = SelectedPlugin(cls, plugin_config(kind, node, cls))
    for kind in ("source", "prior", "observation", "solver"):
        if kind not in selected:
            raise ConfigError(kind, f"an experiment needs a {kind}; choose one with "
                                    f"{kind}=NAME (available: {', '.join(registry.names(kind))})")
    classes = {kind: s.cls for kind, s in selected.items()}
    check_combination(classes)
    for label, node in (cfg.get("observations") or {}).items():
        name = node.get("plugin") if isinstance(node, DictConfig) else None
        key = f"observations.{label}"
        if not name:
            raise ConfigError(key, "no plugin selected; add one with "
                                   f"+observation@{key}=NAME")
        cls = registry.get("observation", name)
        selected[key] = SelectedPlugin(cls, plugin_config(key, node, cls))
        check_combination({**classes, "observation": cls})   # every part meets the solver
    return selected


def observation_parts(plugins: dict[str, SelectedPlugin]) -> list[Observation]:
    """The experiment's observation models: ``observation`` first, then ``observations``."""
    return [plugins["observation"].make()] + [
        selected.make() for key, selected in plugins.items()
        if key.startswith("observations.")]


@dataclass
class FoldResult:
    """Everything one fold produced."""

    index: int
    fold: Fold
    prior: Prior
    n_train: int
    test: SegmentSet
    batch: ObservationBatch
    solution: Solution
    analysis: PosteriorAnalysis | None
    estimates: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (N, D)
    train_dropped: int = 0          # training segments left out for missing markers
    context: ObservationContext | None = None   # the renderer, camera and video it saw
    extra_solutions: dict[str, Solution] = field(default_factory=dict)   # compare_without
    # How well the primary observation model's prediction at the truth matches what was
    # observed (Pearson correlation and RMS of the residual over the observed values).
    agreement: dict | None = None


@dataclass
class RunState:
    """What the outputs are made from."""

    cfg: DictConfig
    plugins: dict[str, SelectedPlugin]
    observation: Observation
    clips: dict[str, Clip]          # the training source's clips
    test_clips: dict[str, Clip]     # the test source's (the same dict without one)
    layout: SegmentLayout
    folds: list[FoldResult]
    timings: dict[str, float]


def _load_clips(source: Source, fps: float) -> dict[str, Clip]:
    clips = source.load(fps)
    if not clips:
        raise ConfigError("source", f"source '{source.name}' produced no clips")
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


def _check_prior(prior: Prior, fold: int) -> None:
    """A fitted prior's parameters must be finite: a NaN here would spread everywhere."""
    what = f"prior '{prior.name}' fitted for fold {fold + 1}"
    check_array(prior.mean_, f"{what}: mean_")
    check_array(prior.basis_, f"{what}: basis_")
    for name, values in prior.learnt_arrays().items():
        check_array(values, f"{what}: {name}")
    if "gaussian_mixture" in prior.capabilities:
        mixture = prior.gaussian_mixture()
        for name in ("weights", "means", "covariances"):
            check_array(getattr(mixture, name), f"{what}: gaussian_mixture().{name}")


def _cut(clips: list[Clip], cfg: DictConfig) -> SegmentSet:
    segments = cut_segments(clips, cfg.segments.length, cfg.segments.stride)
    normalized = normalize_segments(segments.segments, segments.layout,
                                    _value(cfg.segments.normalize))
    return SegmentSet(normalized, segments.sequence, segments.start, segments.layout)


def _value(option: Any) -> str:
    return getattr(option, "value", option)


def _check_segment_config(cfg: DictConfig) -> None:
    if cfg.segments.length < 2:
        raise ConfigError("segments.length", f"must be at least 2 frames, got "
                                             f"{cfg.segments.length}")
    if cfg.segments.stride < 1:
        raise ConfigError("segments.stride", f"must be at least 1, got {cfg.segments.stride}")
    if not cfg.segments.augment_angles_deg:
        raise ConfigError("segments.augment_angles_deg",
                          "needs at least one angle (0 keeps the data as it is)")
    if not cfg.fps > 0:
        raise ConfigError("fps", f"must be positive, got {cfg.fps}")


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


def _map_markers(clips: dict[str, Clip], cfg: DictConfig,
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


def _without_nan(segments: SegmentSet) -> tuple[SegmentSet, int]:
    """Training segments with a missing marker are left out (the prior needs whole ones)."""
    complete = np.isfinite(segments.segments).all(axis=1)
    return segments.select(complete), int((~complete).sum())


def _check_fit_chunk(cfg: DictConfig, plugins: dict[str, SelectedPlugin],
                     registry: PluginRegistry) -> None:
    """``segments.fit_chunk`` streams the training segments to ``prior.partial_fit``: the
    prior must declare ``"partial_fit"``, and a chunk must be able to fit it (more
    segments than a fixed K), since every call leaves a fitted prior."""
    chunk = cfg.segments.get("fit_chunk")
    if chunk is None:
        return
    prior = plugins["prior"]
    if "partial_fit" not in prior.cls.capabilities:
        streaming = [name for name in registry.names("prior")
                     if "partial_fit" in registry.get("prior", name).capabilities]
        raise ConfigError(
            "segments.fit_chunk", f"prior '{prior.cls.name}' cannot be fitted from a stream "
            f"of chunks: it does not declare 'partial_fit'; set segments.fit_chunk=null to "
            f"fit it on the stacked training segments, or choose a prior that streams "
            f"({', '.join(streaming) or 'none is installed'})")
    low = prior.make().min_fit_segments()
    if chunk < low:
        raise ConfigError("segments.fit_chunk", f"must be at least {low}, the fewest segments "
                                                f"prior '{prior.cls.name}' can fit with its "
                                                f"config: every chunk refits it, got {chunk}")


def fit_prior(prior: Prior, solver: Solver, clips: list[Clip], angles: list[float],
              cfg: DictConfig, layout: SegmentLayout, rng: np.random.Generator
              ) -> tuple[int, int]:
    """Fit a fold's prior on its training clips (turned by ``angles``, cut, normalised,
    without the segments that miss a marker) and let the solver learn from them; returns
    the numbers of training segments used and left out.

    ``segments.fit_chunk`` null: ``prior.fit`` on the segments stacked. An integer: the
    segments are streamed to ``prior.partial_fit`` that many at a time
    (:func:`~bayesmotion.segments.cutting.iter_segment_chunks`), never all held, unless the solver
    learns from them in ``prepare`` (casadi_ipopt: bone lengths, hinges, floor, the
    residual std), which needs them stacked: they are then cut at once for it, and the
    prior still gets them in chunks.
    """
    chunk_rows = cfg.segments.get("fit_chunk")
    if chunk_rows is None:
        train, dropped = _without_nan(_cut(augment_by_rotation(clips, angles), cfg))
        prior.fit(train.segments, rng)
        solver.prepare(train.segments, layout)
        return len(train), dropped
    chunk_rows = int(chunk_rows)
    needs_train = type(solver).prepare is not Solver.prepare
    dropped = 0
    if needs_train:
        log.info("solver '%s' learns from the stacked training segments (prepare), so they "
                 "are cut at once; the prior is still fitted chunk by chunk", solver.name)
        train, dropped = _without_nan(_cut(augment_by_rotation(clips, angles), cfg))
        chunks = (train.select(slice(i, i + chunk_rows))
                  for i in range(0, len(train), chunk_rows))
    else:
        mode = _value(cfg.segments.normalize)

        def complete(piece: SegmentSet) -> SegmentSet:
            nonlocal dropped
            normalized = normalize_segments(piece.segments, piece.layout, mode)
            whole = np.isfinite(normalized).all(axis=1)
            dropped += int((~whole).sum())
            return SegmentSet(normalized, piece.sequence, piece.start,
                              piece.layout).select(whole)

        chunks = iter_segment_chunks(clips, angles, cfg.segments.length, cfg.segments.stride,
                                     chunk_rows, complete)
    n_train = 0
    for chunk in progress(chunks, desc="prior: streaming", unit="chunk"):
        try:
            prior.partial_fit(chunk.segments, rng)
        except ConfigError as exc:
            more = n_train == 0 and next(chunks, None) is not None
            if not more:
                raise
            raise ConfigError("segments.fit_chunk", f"prior '{prior.name}' cannot be fitted "
                                                    f"on the first {len(chunk)} segments alone "
                                                    f"({exc}); every chunk refits it, so make "
                                                    f"segments.fit_chunk larger") from exc
        n_train += len(chunk)
    if n_train < 2:
        raise ConfigError("segments", f"the prior needs at least 2 training segments, got "
                                      f"{n_train}")
    if needs_train:
        solver.prepare(train.segments, layout)
    return n_train, dropped


def run_folds(cfg: DictConfig, registry: PluginRegistry) -> RunState:
    """Compute every fold of the experiment; nothing is written."""
    started = time.perf_counter()
    timings = {"load_s": 0.0, "fit_s": 0.0, "observe_s": 0.0, "solve_s": 0.0,
               "analysis_s": 0.0}
    if registry.broken:
        # Said once, in the run's log; the listing says why (discovery runs before any
        # logging is set up, and a broken plugin must not add lines to every error).
        log.warning("%d installed plugin(s) are broken and left out: %s (`bayesmotion "
                    "plugins` says why)", len(registry.broken),
                    ", ".join(b.name for b in registry.broken))
    check_config(cfg, registry)
    plugins = select_plugins(cfg, registry)
    _check_segment_config(cfg)
    _check_fit_chunk(cfg, plugins, registry)
    check_outputs_config(cfg.outputs)
    if cfg.video.source not in ("rendered", "file"):
        raise ConfigError("video.source", f"must be rendered or file, got "
                                          f"'{cfg.video.source}'")
    if cfg.video.source == "file" and not cfg.video.path:
        raise ConfigError("video.path", "give the video to observe: video.path=FILE (a "
                                        "video file or a folder of images)")
    source: Source = plugins["source"].make()
    parts = observation_parts(plugins)
    camera: Observation = parts[0]       # the paper's analysis is of the camera alone
    observation: Observation = parts[0] if len(parts) == 1 else CompositeObservation(parts)
    solver: Solver = plugins["solver"].make()
    renderer = plugins["renderer"].make() if "renderer" in plugins else None
    video_renderer = (plugins["video_renderer"].make() if "video_renderer" in plugins
                      else None)
    images = needs_images(observation)
    reduced = _reduced_observations(cfg, plugins)

    tick = time.perf_counter()
    train_pool = _map_markers(_load_clips(source, float(cfg.fps)), cfg, registry)
    if "test_source" in plugins:
        test_source: Source = plugins["test_source"].make()
        test_pool = _map_markers(_load_clips(test_source, float(cfg.fps)), cfg, registry)
        _check_same_markers(train_pool, test_pool)
        unknown = [name for name in cfg.split.test if name not in test_pool]
        if unknown:
            raise ConfigError("split.test", f"unknown test sequence(s) {unknown}; the test "
                                            f"source has {', '.join(test_pool)}")
        folds = [Fold(tuple(train_pool), tuple(cfg.split.test or test_pool))]
    else:
        test_pool = train_pool
        _check_same_markers(train_pool, {})
        folds = make_folds(list(train_pool), _value(cfg.split.mode), list(cfg.split.test))
    video_frames = None
    if cfg.video.source == "file":
        if not images:
            raise ConfigError("video.path", f"observation '{observation.name}' does not "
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
    timings["load_s"] = time.perf_counter() - tick
    angles = [float(a) for a in cfg.segments.augment_angles_deg]

    def fold_clips(fold: Fold) -> tuple[list[Clip], list[Clip]]:
        train = [train_pool[name] for name in fold.train]
        test = [test_pool[name] for name in fold.test]
        if cfg.markers.normalize_bones:
            train, test = _normalized_bones(train, test)
        return train, test

    tests = []
    for fold in folds:
        test = _cut(fold_clips(fold)[1], cfg)
        if len(test) == 0:
            log.warning("test sequence(s) %s are shorter than a segment; fold skipped",
                        ", ".join(fold.test))
            continue
        tests.append((fold, test))
    if not tests:
        raise ConfigError("segments.length", f"no test sequence is as long as a segment "
                                             f"({cfg.segments.length} frames)")
    layout = tests[0][1].layout
    file_batch = None
    if cfg.observations_file:
        n_values = observation.predict(np.zeros((1, layout.dim)), layout).shape[1]
        file_batch = load_observations_file(cfg.observations_file,
                                            sum(len(t) for _, t in tests), n_values)
    view = observation.view_direction()
    test_frames = {name: clip.n_frames for name, clip in test_pool.items()}
    seeds = np.random.SeedSequence(int(cfg.seed)).spawn(len(tests))
    results: list[FoldResult] = []
    offset = 0
    for index, ((fold, test), seed) in enumerate(
            zip(progress(tests, desc="folds", unit="fold"), seeds)):
        fit_rng, observe_rng = (np.random.default_rng(s) for s in seed.spawn(2))
        tick = time.perf_counter()
        prior: Prior = plugins["prior"].make()
        n_train, dropped = fit_prior(prior, solver, fold_clips(fold)[0], angles, cfg, layout,
                                     fit_rng)
        _check_prior(prior, index)
        if dropped:
            log.info("fold %d: %d training segment(s) with missing markers left out",
                     index + 1, dropped)
        timings["fit_s"] += time.perf_counter() - tick

        tick = time.perf_counter()
        if video_frames is not None:
            context = real_context(observation, test_pool[fold.test[0]], video_frames,
                                   cfg.video, renderer, fold_clips(fold)[0])
        elif images:
            context = synthetic_context(observation, fold_clips(fold)[1], cfg.video, renderer,
                                        video_renderer, registry.providing("renderer", "images"))
        else:
            context = ObservationContext(renderer=renderer)
        observation.bind(context)
        if file_batch is not None:
            rows = slice(offset, offset + len(test))
            batch = ObservationBatch(file_batch.values[rows], file_batch.mask[rows])
        else:
            batch = observation.observe(test, observe_rng, test_frames)
        batch.validate(source=f"observations of {', '.join(fold.test)}")
        agreement = prediction_agreement(camera, batch, test)
        offset += len(test)
        timings["observe_s"] += time.perf_counter() - tick

        tick = time.perf_counter()
        solution = solver.solve(prior, observation, batch, layout)
        _check_solution(solution, test, batch, prior.n_components, f"solver '{solver.name}'")
        extra = {}
        for label, (part, columns) in reduced.items():
            part.bind(context)
            reduced_batch = _columns(batch, columns(layout))
            extra[label] = solver.solve(prior, part, reduced_batch, layout)
            _check_solution(extra[label], test, reduced_batch, prior.n_components,
                            f"solver '{solver.name}' ({label})")
        timings["solve_s"] += time.perf_counter() - tick

        tick = time.perf_counter()
        analysis = None
        if "gaussian" in prior.capabilities and "linear" in camera.capabilities \
                and view is not None:
            analysis = analyse_posterior(
                prior.gaussian_mixture().covariances[0],
                camera.matrix(layout) @ prior.basis_,
                camera.noise_std(layout) ** 2, prior.basis_, layout, view)
        timings["analysis_s"] += time.perf_counter() - tick

        primary = solution.segments if solution.segments is not None else prior.decode(
            solution.coeffs)
        estimates = {PRIMARY_ESTIMATOR: np.asarray(primary)}
        estimates.update({name: prior.decode(c) for name, c in solution.alternatives.items()})
        for label, other in extra.items():
            estimates[label] = np.asarray(other.segments if other.segments is not None
                                          else prior.decode(other.coeffs))
        for name, estimate in estimates.items():
            _check_rows(estimate, f"estimate '{name}' (prior '{prior.name}' decoding "
                                  f"solver '{solver.name}''s coefficients)", test, batch)
        results.append(FoldResult(index, fold, prior, n_train, test, batch, solution,
                                  analysis, estimates, dropped, context, extra, agreement))
        log.info("fold %d/%d: test %s, %d train / %d test segments", index + 1, len(tests),
                 ", ".join(fold.test), n_train, len(test))
    timings["compute_s"] = time.perf_counter() - started
    return RunState(cfg, plugins, observation, train_pool, test_pool, layout, results, timings)


def prediction_agreement(primary: Observation, batch: ObservationBatch,
                         test: SegmentSet) -> dict | None:
    """The primary observation's prediction at the true segments against the observed
    values (its first columns): for an image observation, how well the renderer's model
    explains the video (DESIGN section 1: pyrender frames against the analytic blur)."""
    if not np.all(np.isfinite(test.segments)):
        return None
    predicted = primary.predict(test.segments, test.layout)
    columns = predicted.shape[1]
    observed, mask = batch.values[:, :columns], batch.mask[:, :columns]
    a, b = predicted[mask], observed[mask]
    if len(a) < 2 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return {"correlation": float(np.corrcoef(a, b)[0, 1]),
            "residual_rms": float(np.sqrt(np.mean((a - b) ** 2))), "values": int(len(a))}


def _reduced_observations(cfg: DictConfig, plugins: dict[str, SelectedPlugin]) -> dict:
    """``compare_without``: per left-out observation name, the observation without it and
    a function giving the batch columns it keeps (the parts' values sit side by side)."""
    names = list(cfg.get("compare_without") or [])
    if not names:
        return {}
    labels = [key.split(".", 1)[1] for key in plugins if key.startswith("observations.")]
    unknown = [name for name in names if name not in labels]
    if unknown:
        raise ConfigError("compare_without", f"unknown observation name(s) {unknown}; the "
                                             f"experiment's extra observations are "
                                             f"{labels or 'none'} (under `observations`)")
    keys = ["observation"] + [f"observations.{label}" for label in labels]
    models = {key: plugins[key].make() for key in keys}

    def columns_without(left_out: str):
        def columns(layout: SegmentLayout) -> np.ndarray:
            edges = np.cumsum([0] + [len(models[key].noise_std(layout)) for key in keys])
            return np.concatenate([np.arange(edges[i], edges[i + 1])
                                   for i, key in enumerate(keys) if key != left_out])
        return columns

    reduced = {}
    for name in names:
        left_out = f"observations.{name}"
        parts = [models[key] for key in keys if key != left_out]
        part = parts[0] if len(parts) == 1 else CompositeObservation(parts)
        reduced[f"without_{name}"] = (part, columns_without(left_out))
    return reduced


def _columns(batch: ObservationBatch, columns: np.ndarray) -> ObservationBatch:
    return ObservationBatch(batch.values[:, columns], batch.mask[:, columns],
                            None if batch.noise_std is None else batch.noise_std[:, columns])


def _check_rows(values: np.ndarray, what: str, test: SegmentSet,
                batch: ObservationBatch) -> None:
    """Refuse per-segment results with NaN or infinite rows, naming the first segment and
    how large its observations are (values near 1e300 overflow any solver)."""
    bad = nonfinite_rows(values)
    if not len(bad):
        return
    row = int(bad[0])
    observed = np.abs(batch.values[row][batch.mask[row]])
    largest = f"; its largest observed value is {observed.max():.3g}" if observed.size else ""
    raise NumericalError(f"{what}: NaN or infinite values for {len(bad)} of {len(values)} "
                         f"segments (first: sequence '{test.sequence[row]}', frame "
                         f"{int(test.start[row])}{largest})")


def _check_solution(solution: Solution, test: SegmentSet, batch: ObservationBatch,
                    n_coeffs: int, solver: str) -> None:
    """The shapes a solver promised, and only finite numbers in them; ``solver`` names
    it (``"solver 'scipy'"``)."""
    n_segments = len(test)
    for name, coeffs in [("coeffs", solution.coeffs), *solution.alternatives.items()]:
        if np.shape(coeffs) != (n_segments, n_coeffs):
            raise ObservationError(f"{solver} returned {name} of shape "
                                   f"{np.shape(coeffs)}, expected ({n_segments}, {n_coeffs})")
        _check_rows(coeffs, f"{solver}: {name}", test, batch)
    if solution.segments is not None:
        _check_rows(solution.segments, f"{solver}: segments", test, batch)


def estimator_metrics(state: RunState) -> dict:
    """MPJPE per estimator, raw and depth-aligned, over all folds and per sequence."""
    layout = state.layout
    truth = layout.unflatten(np.concatenate([f.test.segments for f in state.folds]))
    if not np.isfinite(truth).any():        # a user's video: nothing to score against
        return {}
    sequence = np.concatenate([f.test.sequence for f in state.folds])
    names = list(state.folds[0].estimates)
    view = state.observation.view_direction()
    metrics = {}
    for name in names:
        estimate = np.concatenate([f.estimates[name] for f in state.folds])
        metrics[name] = mpjpe_summary(layout.unflatten(estimate), truth, sequence, view)
        where = first_nonfinite(metrics[name])
        if where is not None:       # finite estimates so large that their errors overflow
            observed = np.concatenate([np.abs(f.batch.values[f.batch.mask]) for f in
                                       state.folds])
            raise NumericalError(
                f"the MPJPE of estimate '{name}' is not finite ({where}): the estimates "
                f"reach {np.abs(estimate).max():.3g} m, from observations that reach "
                f"{observed.max():.3g}")
    return metrics


@contextlib.contextmanager
def blas_threads(threads: int | None):
    """Run with at most ``threads`` BLAS/OpenMP threads (None: the library's own count).

    A fold's problems are small (a few hundred segments of a few hundred values), where a
    multi-threaded BLAS loses more to waking and spinning its threads than it gains: on 2
    cores the default run computes in 0.73 s with one thread and 2.25 s with two
    (benchmarks/README.md)."""
    if threads is None:
        yield
        return
    if int(threads) < 1:
        raise ConfigError("blas_threads", f"must be at least 1 (or null for the BLAS "
                                          f"library's default), got {threads}")
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(threads)):
        yield


def write_run(cfg: DictConfig, registry: PluginRegistry, directory: Path) -> dict:
    """Compute the experiment of ``cfg`` and write its outputs into ``directory``; returns
    the content of results.json. Nothing is written until every number is computed and
    checked to be finite (:func:`bayesmotion.finite.check_results`)."""
    from bayesmotion.outputs import results as run_outputs

    started = time.perf_counter()
    with blas_threads(cfg.get("blas_threads")):
        state = run_folds(cfg, registry)
        metrics = estimator_metrics(state)
        results = run_outputs.build_results(state, metrics)
        results["timings"]["total_s"] = time.perf_counter() - started
        check_results(results)
        run_outputs.write_outputs(state, results, Path(directory))
    return results


def run_complete(registry: PluginRegistry, run_dir: Path, results: dict) -> None:
    """Tell the plugins that a run finished (``bayesmotion_run_complete``); a reporting
    plugin that fails, even by ``sys.exit``, is logged and does not undo the run."""
    try:
        registry.manager.hook.bayesmotion_run_complete(run_dir=Path(run_dir), results=results)
    except (KeyboardInterrupt, Terminated):
        raise
    except BaseException:
        log.exception("a bayesmotion_run_complete hook failed")


def run_experiment(cfg: DictConfig, registry: PluginRegistry, run_dir: Path, *,
                   setup: Callable[[Path], None] | None = None, overrides: Sequence[str] = (),
                   job: int | str | None = None) -> dict:
    """Run the experiment of ``cfg`` into ``run_dir`` and return results.json's content.

    The run directory is locked for the run, the outputs are written into a staging
    folder and committed when all are written (:mod:`bayesmotion.outputs.run_directory`); any
    failure leaves ``failure.json`` alone in ``run_dir`` (with ``overrides`` and ``job``)
    and is re-raised. ``setup(staging)`` adds files of the caller's before the run starts
    (the command line: Hydra's config copy and the run's log).
    """
    run_dir = Path(run_dir)
    with log_tail() as tail:
        def describe(exc: BaseException) -> dict:
            return failure_record(exc, overrides=overrides, job=job, log_tail=tail.lines())

        with transaction(run_dir, describe) as staging:
            if setup is not None:
                setup(staging)
            results = write_run(cfg, registry, staging)
    log.info("wrote %s", run_dir)
    run_complete(registry, run_dir, results)
    return results


__all__ = ["FoldResult", "RunState", "run_complete", "run_experiment", "run_folds",
           "select_plugins", "write_run"]
