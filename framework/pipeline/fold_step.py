"""One fold of a run: fit the prior, observe the test segments, solve, analyse.

Each step's result is checked where it is made (the fitted prior's parameters, the
solution's shapes and values, every estimate), so a NaN is named at its source rather
than found in the metrics.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bayesmotion.config.schema import (
    ExperimentConfig,
    MixtureChoice,
    SegmentsConfig,
    SequenceInference,
)
from bayesmotion.data.clip import Clip
from bayesmotion.errors import CapabilityError, ConfigError, NumericalError, ObservationError
from bayesmotion.finite import check_array, nonfinite_rows
from bayesmotion.inference.component_chain import choose_along_sequences
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import (
    Camera,
    Observation,
    ObservationBatch,
    ObservationContext,
    Prior,
    Renderer,
    Solution,
    Solver,
)
from bayesmotion.pipeline.blend_restart import RestartReport, restart_from_blend
from bayesmotion.pipeline.inputs import Inputs, cut, without_nan
from bayesmotion.pipeline.keypoint_input import camera_named, reference_markers, view_tracks
from bayesmotion.pipeline.keypoint_views import KeypointViews
from bayesmotion.pipeline.posterior_analysis import analyse_posterior
from bayesmotion.pipeline.selection import observation_keys
from bayesmotion.pipeline.sequence_inference import INDEPENDENT_ESTIMATOR, infer_signs
from bayesmotion.pipeline.state import PRIMARY_ESTIMATOR, FoldResult, SelectedPlugin
from bayesmotion.pipeline.video_input import real_context, synthetic_context
from bayesmotion.pipeline.whole_sequence import sequence_posteriors
from bayesmotion.progress import progress
from bayesmotion.segments.cutting import (
    SegmentLayout,
    SegmentSet,
    augment_by_rotation,
    iter_segment_chunks,
    normalize_segments,
)
from bayesmotion.segments.folds import Fold

log = logging.getLogger(__name__)


@dataclass
class FoldModels:
    """The plugins every fold uses, made once per run (the prior is made per fold)."""

    prior: SelectedPlugin
    solver: Solver
    camera: Observation                 # the experiment's ``observation``, analysed alone
    observation: Observation            # with every model under ``observations`` added
    renderer: Renderer | None = None
    video_renderer: Renderer | None = None
    image_renderers: str = ""           # the installed ones, for an error's hint
    camera_model: Camera | None = None  # ``camera``: what image points are projected by
    camera_plugin: SelectedPlugin | None = None   # to make it for another camera (views)
    observes_images: bool = False
    reduced: dict[str, tuple[Observation, Callable]] = field(default_factory=dict)


def run_fold(index: int, fold: Fold, test: SegmentSet, seed: np.random.SeedSequence,
             models: FoldModels, inputs: Inputs, cfg: ExperimentConfig,
             file_batch: ObservationBatch | None, timings: dict[str, float]) -> FoldResult:
    """Compute one fold; ``file_batch``: its rows of ``observations_file``, if given;
    ``timings`` gains the seconds of each step."""
    layout = test.layout
    fit_rng, observe_rng = (np.random.default_rng(s) for s in seed.spawn(2))
    train_clips, test_clips = inputs.fold_clips(fold)
    tick = time.perf_counter()
    prior: Prior = models.prior.make()
    n_train, dropped = fit_prior(prior, models.solver, train_clips,
                                 [float(a) for a in cfg.segments.augment_angles_deg],
                                 cfg.segments, layout, fit_rng)
    check_prior(prior, index)
    if dropped:
        log.info("fold %d: %d training segment(s) with missing markers left out", index + 1,
                 dropped)
    timings["fit_s"] += time.perf_counter() - tick

    tick = time.perf_counter()
    views = fold_views(fold, models, inputs, cfg)
    context = fold_context(fold, models, inputs, cfg, train_clips, test_clips, views)
    observation = models.observation
    observation.bind(context)
    views_dropped = views.agree(cfg.keypoints.consensus.gate_px,
                                float(cfg.keypoints.consensus.min_confidence))
    if file_batch is not None:
        batch = file_batch
    else:
        frames = {name: clip.n_frames for name, clip in inputs.test_pool.items()}
        batch = observation.observe(test, observe_rng, frames)
    batch.validate(source=f"observations of {', '.join(fold.test)}")
    agreement = prediction_agreement(models.camera, batch, test)
    timings["observe_s"] += time.perf_counter() - tick

    tick = time.perf_counter()
    solver = models.solver
    test_frames = {clip.name: clip.n_frames for clip in test_clips}

    def estimate(part: Observation, part_batch: ObservationBatch, label: str = ""
                 ) -> tuple[Solution, Solution, RestartReport | None]:
        """The solver's answer for ``part``'s energy as the run's options shape it (the
        mixture's components chosen along the sequences, blend_restart), the solution as
        first solved, and the restart's report: the same method for the primary
        observation and for each ``compare_without`` one, so a comparison differs only by
        the observation left out."""
        def solve(initial: np.ndarray | None = None, how: str = "") -> Solution:
            named = f"solver '{solver.name}'{label}{how}"
            solution = (solver.solve(prior, part, part_batch, layout) if initial is None
                        else solver.solve(prior, part, part_batch, layout, initial=initial))
            check_solution(solution, test, part_batch, prior.n_components, named)
            if solution.components is not None and \
                    cfg.sequences.mixture is MixtureChoice.along_sequence:
                solution = components_along_sequences(solution, test, part.unseen_offset())
                check_solution(solution, test, part_batch, prior.n_components,
                               f"{named} (components along the sequences)")
            return solution

        first = solve()
        if cfg.sequences.inference is not SequenceInference.blend_restart:
            return first, first, None
        solution, report = restart_from_blend(
            lambda initial: solve(initial, " (sequences.inference=blend_restart)"), prior,
            first, test, layout, test_frames, part.unseen_offset(),
            int(cfg.sequences.restart_rounds))
        return solution, first, report

    solution, first, restart = estimate(observation, batch)
    extra, extra_restarts, reduced = {}, {}, {}
    for label, (part, columns) in models.reduced.items():
        part.bind(context)
        reduced[label] = part, batch_columns(batch, columns(layout))
        extra[label], _, report = estimate(*reduced[label], f" ({label})")
        if report is not None:
            extra_restarts[label] = report
    timings["solve_s"] += time.perf_counter() - tick

    tick = time.perf_counter()
    analysis = None
    camera, view = models.camera, observation.view_direction()
    if "gaussian" in prior.capabilities and "linear" in camera.capabilities \
            and view is not None and "nonlinear_decode" not in prior.capabilities:
        analysis = analyse_posterior(
            prior.gaussian_mixture().covariances[0], camera.matrix(layout) @ prior.basis_,
            camera.noise_std(layout) ** 2, prior.basis_, layout, view)
    posterior_std, posterior_covariance = laplace_posterior(prior, observation, batch,
                                                            layout, solution)
    timings["analysis_s"] += time.perf_counter() - tick

    estimates = _estimates(prior, solution, extra)
    if restart is not None:     # blend_restart: the segments as first solved, to compare
        estimates[INDEPENDENT_ESTIMATOR] = first.estimated_segments(prior)
    for name, estimate in estimates.items():
        check_rows(estimate, f"estimate '{name}' (prior '{prior.name}' decoding solver "
                             f"'{solver.name}''s coefficients)", test, batch)
    whole = {}
    # A track rebuilt by sequence inference does not carry the segments' posterior.
    if posterior_covariance is not None and \
            cfg.sequences.inference is not SequenceInference.bone_signs:
        tick = time.perf_counter()
        whole = sequence_posteriors(
            estimates[PRIMARY_ESTIMATOR], solution.coeffs, posterior_covariance, prior, test,
            observation.unseen_offset(), train_clips, test_frames, cfg.sequences)
        timings["analysis_s"] += time.perf_counter() - tick
    signs = {}
    if cfg.sequences.inference is SequenceInference.bone_signs:
        tick = time.perf_counter()
        estimates[INDEPENDENT_ESTIMATOR] = estimates[PRIMARY_ESTIMATOR]
        estimates[PRIMARY_ESTIMATOR], signs = infer_signs(
            estimates[PRIMARY_ESTIMATOR], test, batch, observation, train_clips, cfg.sequences)
        check_rows(estimates[PRIMARY_ESTIMATOR], "estimate after sequences.inference",
                   test, batch)
        for label, (part, part_batch) in reduced.items():     # compare_without alike
            estimates[label], _ = infer_signs(estimates[label], test, part_batch, part,
                                              train_clips, cfg.sequences)
            check_rows(estimates[label], f"estimate '{label}' after sequences.inference",
                       test, part_batch)
        # The Laplace posterior belongs to the per-segment solution, not to the rebuilt one.
        posterior_std = None
        timings["sequence_s"] = timings.get("sequence_s", 0.0) + time.perf_counter() - tick
    return FoldResult(index, fold, prior, n_train, test, batch, solution, analysis, estimates,
                      dropped, context, extra, agreement, posterior_std, signs, whole,
                      views_dropped, track_truths(test, test_clips, cfg, observation),
                      restart, extra_restarts, views.each())


def track_truths(test: SegmentSet, test_clips: list[Clip], cfg: ExperimentConfig,
                 observation: Observation) -> dict[str, np.ndarray]:
    """What each test sequence's blended track is scored against: the clip's markers, or,
    where the segments are normalised (``segments.normalize=center``: each its own
    centroid removed), the truth's segments blended as the estimates' are, so that a track
    of centred segments is not scored against the world's positions."""
    if cfg.segments.normalize.value == "none":
        return {clip.name: clip.markers for clip in test_clips}
    from bayesmotion.segments.sequences import assemble_all

    frames = {clip.name: clip.n_frames for clip in test_clips}
    return assemble_all(test.segments, test.sequence, test.start, test.layout, frames,
                        observation.unseen_offset())


def laplace_posterior(prior: Prior, observation: Observation, batch: ObservationBatch,
                      layout: SegmentLayout, solution: Solution
                      ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Each coordinate's posterior standard deviation ``(N, D)`` at the solution and the
    coefficients' posterior covariance ``(N, K, K)`` (Laplace); None, None where the
    observation gives no Gauss-Newton terms (no Jacobian) or the curvature is singular."""
    from bayesmotion.inference.laplace import coefficient_covariance, coordinate_std

    try:
        covariance = coefficient_covariance(prior, observation, batch, layout,
                                            solution.coeffs)
    except (CapabilityError, np.linalg.LinAlgError) as exc:
        log.info("no posterior standard deviations: %s", exc)
        return None, None
    std = coordinate_std(prior, covariance, solution.coeffs)
    return (std, covariance) if np.all(np.isfinite(std)) else (None, None)


def fold_views(fold: Fold, models: FoldModels, inputs: Inputs, cfg: ExperimentConfig
               ) -> KeypointViews:
    """The fold's keypoint views: the test sequences' detections (``keypoints.path``) and
    whatever further views' observations read while they are bound."""
    tracks = {name: inputs.keypoint_tracks[name] for name in fold.test
              if name in inputs.keypoint_tracks}
    return KeypointViews(tracks, models.camera_model, functools.partial(
        view_tracks, cfg.keypoints, float(cfg.fps), dict(tracks)))


def fold_context(fold: Fold, models: FoldModels, inputs: Inputs, cfg: ExperimentConfig,
                 train_clips: list[Clip], test_clips: list[Clip],
                 views: KeypointViews | None = None) -> ObservationContext:
    """What the observation sees in this fold: the user's video, a rendered one, or the
    keypoint views (:func:`fold_views` unless given) and the renderer."""
    if inputs.video_frames is not None:
        return real_context(models.observation, inputs.test_pool[fold.test[0]],
                            inputs.video_frames, cfg.video, models.renderer, train_clips)
    if models.observes_images:
        return synthetic_context(models.observation, test_clips, cfg.video, models.renderer,
                                 models.video_renderer, models.image_renderers)
    if views is None:
        views = fold_views(fold, models, inputs, cfg)
    return ObservationContext(
        renderer=models.renderer, camera_model=models.camera_model, keypoints=views.tracks,
        reference_markers=reference_markers(train_clips) if models.camera_model else None,
        marker_names=tuple(train_clips[0].marker_names),
        camera_named=(None if models.camera_plugin is None else
                      functools.partial(camera_named, models.camera_plugin)),
        read_keypoints=views.read)


def components_along_sequences(solution: Solution, test: SegmentSet,
                               offset_direction: np.ndarray | None) -> Solution:
    """The solution with each segment's mixture component chosen along its sequence
    (:func:`bayesmotion.inference.component_chain.choose_along_sequences`); results.json
    says which segments changed from their own heaviest component."""
    answers = solution.components
    choice = choose_along_sequences(answers, test.sequence, test.start, test.layout,
                                    offset_direction)
    rows = np.arange(len(choice))
    own = np.argmax(answers.log_weights, axis=0)
    info = dict(solution.info, mixture_choice={
        "along_sequence": True, "component_per_segment": choice.tolist(),
        "changed_from_heaviest": int(np.sum(choice != own))})
    log.info("mixture components chosen along the sequences: %d of %d segment(s) changed",
             int(np.sum(choice != own)), len(choice))
    converged = (solution.converged if answers.converged is None
                 else answers.converged[choice, rows])
    return dataclasses.replace(solution, coeffs=answers.coeffs[choice, rows],
                               segments=answers.segments[choice, rows], converged=converged,
                               info=info)


def _estimates(prior: Prior, solution: Solution, extra: dict[str, Solution]
               ) -> dict[str, np.ndarray]:
    """Every estimator's segments ``(N, D)``: the solver's primary one, its alternatives
    (the likelihood-only estimate), and each ``compare_without`` solve."""
    estimates = {PRIMARY_ESTIMATOR: solution.estimated_segments(prior)}
    estimates.update({name: prior.decode(c) for name, c in solution.alternatives.items()})
    estimates.update({label: other.estimated_segments(prior) for label, other in extra.items()})
    return estimates


def check_prior(prior: Prior, fold: int) -> None:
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
        for index, covariance in enumerate(np.asarray(mixture.covariances)):
            try:
                np.linalg.cholesky(0.5 * (covariance + covariance.T))
            except np.linalg.LinAlgError:
                # A mode of zero variance (a coordinate the training never moves) makes the
                # posterior's algebra singular: refused here, with its name, not later.
                variances = np.diag(covariance)
                raise NumericalError(
                    f"{what}: gaussian_mixture().covariances[{index}] is not positive "
                    f"definite (its smallest variance {variances.min():.3g} on mode "
                    f"{int(np.argmin(variances))}): a prior needs every mode's variance "
                    f"above zero") from None


def fit_prior(prior: Prior, solver: Solver, clips: list[Clip], angles: list[float],
              options: SegmentsConfig, layout: SegmentLayout, rng: np.random.Generator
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
    prior.prepare(layout)
    chunk_rows = options.fit_chunk
    if chunk_rows is None:
        train, dropped = without_nan(cut(augment_by_rotation(clips, angles), options))
        if dropped and len(train) < 2:
            raise missing_markers_error(clips, dropped, len(train))
        prior.fit(train.segments, rng)
        solver.prepare(train.segments, layout)
        return len(train), dropped
    chunk_rows = int(chunk_rows)
    needs_train = type(solver).prepare is not Solver.prepare
    dropped = 0
    if needs_train:
        log.info("solver '%s' learns from the stacked training segments (prepare), so they "
                 "are cut at once; the prior is still fitted chunk by chunk", solver.name)
        train, dropped = without_nan(cut(augment_by_rotation(clips, angles), options))
        chunks = (train.select(slice(i, i + chunk_rows))
                  for i in range(0, len(train), chunk_rows))
    else:
        mode = options.normalize.value

        def complete(piece: SegmentSet) -> SegmentSet:
            nonlocal dropped
            normalized = normalize_segments(piece.segments, piece.layout, mode)
            whole = np.isfinite(normalized).all(axis=1)
            dropped += int((~whole).sum())
            return SegmentSet(normalized, piece.sequence, piece.start,
                              piece.layout).select(whole)

        chunks = iter_segment_chunks(clips, angles, options.length, options.stride,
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
        if dropped:
            raise missing_markers_error(clips, dropped, n_train)
        raise ConfigError("segments", f"the prior needs at least 2 training segments, got "
                                      f"{n_train}")
    if needs_train:
        solver.prepare(train.segments, layout)
    return n_train, dropped


def missing_markers_error(clips: list[Clip], dropped: int, kept: int) -> ConfigError:
    """Why (almost) no training segment is whole: the markers the training clips miss in
    every frame, else those they miss most, so that the user can choose a marker set
    without them."""
    names = clips[0].marker_names
    missing = np.mean(np.concatenate(
        [~np.isfinite(clip.markers).all(axis=-1) for clip in clips], axis=0), axis=0)
    everywhere = [n for n, share in zip(names, missing) if share == 1.0]
    if everywhere:
        what = f"{', '.join(everywhere)} missing in every frame of the training clips"
    else:
        worst = np.argsort(-missing)[:3]
        what = "markers missing in some frames (most often " + ", ".join(
            f"{names[i]} in {100 * missing[i]:.0f}%" for i in worst if missing[i] > 0) + ")"
    return ConfigError("markers.set", f"{dropped} training segment(s) have a marker missing "
                                      f"and are left out, {kept} left to fit the prior on "
                                      f"(2 at least): {what}; choose a marker set without "
                                      f"them (bayesmotion plugins lists the sets)")


def prediction_agreement(primary: Observation, batch: ObservationBatch,
                         test: SegmentSet) -> dict | None:
    """The primary observation's prediction at the true segments against the observed
    values (its first columns): for an image observation, how well the renderer's model
    explains the video (docs/math.md: pyrender frames against the analytic blur)."""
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


def reduced_observations(cfg: ExperimentConfig, plugins: dict[str, SelectedPlugin]) -> dict:
    """``compare_without``: per left-out observation name, the observation without it and
    a function giving the batch columns it keeps (the parts' values sit side by side)."""
    names = list(cfg.compare_without or [])
    if not names:
        return {}
    keys = observation_keys(plugins)
    labels = [key.split(".", 1)[1] for key in keys[1:]]
    unknown = [name for name in names if name not in labels]
    if unknown:
        raise ConfigError("compare_without", f"unknown observation name(s) {unknown}; the "
                                             f"experiment's extra observations are "
                                             f"{labels or 'none'} (under `observations`)")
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
        kept = [key for key in keys if key != left_out]
        part = (models[kept[0]] if len(kept) == 1 else
                CompositeObservation([models[key] for key in kept], kept))
        reduced[f"without_{name}"] = (part, columns_without(left_out))
    return reduced


def batch_columns(batch: ObservationBatch, columns: np.ndarray) -> ObservationBatch:
    """The observations of ``batch`` restricted to ``columns`` (one part of several summed)."""
    return ObservationBatch(batch.values[:, columns], batch.mask[:, columns],
                            None if batch.noise_std is None else batch.noise_std[:, columns])


def check_rows(values: np.ndarray, what: str, test: SegmentSet,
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


def check_solution(solution: Solution, test: SegmentSet, batch: ObservationBatch,
                    n_coeffs: int, solver: str) -> None:
    """The shapes a solver promised, and only finite numbers in them; ``solver`` names
    it (``"solver 'scipy'"``)."""
    n_segments = len(test)
    for name, coeffs in [("coeffs", solution.coeffs), *solution.alternatives.items()]:
        if np.shape(coeffs) != (n_segments, n_coeffs):
            raise ObservationError(f"{solver} returned {name} of shape "
                                   f"{np.shape(coeffs)}, expected ({n_segments}, {n_coeffs})")
        check_rows(coeffs, f"{solver}: {name}", test, batch)
    if solution.segments is not None:
        check_rows(solution.segments, f"{solver}: segments", test, batch)
