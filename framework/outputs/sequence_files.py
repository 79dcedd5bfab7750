"""Whole sequences out of a run: blended tracks, the fitted figure, exports, Fig. 7, video.

Per test sequence (docs/math.md, "Whole sequences"): the overlapped segment estimates
are blended into one ``(T, M, 3)`` track with each segment's depth offset set for
continuity (:mod:`bayesmotion.segments.sequences`), the cylinder figure is fitted to it
(:mod:`bayesmotion.outputs.body_fit`) when ``outputs.figure_fit``, and both are written by
the exporters of ``outputs.formats`` under ``sequences/NAME.EXT`` (those that write the
markers always, those that write the fitted figure where there is one). Where the experiment
observed video (``video`` in the fold's context), the paper's Fig. 7 strips and a
side-by-side MP4 go to ``figures/``; where it read 2-D keypoint detections, how far the
track seen through each view's camera is from them (:mod:`bayesmotion.outputs.keypoint_fit`).

The numbers come back for results.json: per sequence the MPJPE of the blended track and of
the fitted figure against the truth (raw, and with one depth offset for the whole sequence
removed: what continuity leaves), the figure's fit residual, and the run's metrics over the
track, each frame once (:func:`bayesmotion.pipeline.evaluation.track_metric_summary`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bayesmotion.interfaces import MarkerTrack, MetricContext
from bayesmotion.outputs.keypoint_fit import keypoint_fit, write_keypoint_figures
from bayesmotion.pipeline.evaluation import track_metric_summary
from bayesmotion.progress import progress

if TYPE_CHECKING:
    from bayesmotion.pipeline.state import RunState

log = logging.getLogger(__name__)

#: scipy's relative tolerances for the figure fit: the tracks it is fitted to are estimates
#: with errors of centimetres, so stopping at a relative change of 1e-6 leaves the fitted
#: figure within micrometres of its exact least-squares optimum, at a fraction of the cost.
FIT_TOLERANCE = 1e-6


def _depth_aligned_error_mm(estimate: np.ndarray, truth: np.ndarray,
                            view: np.ndarray | None) -> tuple[float | None, float | None]:
    """Mean per-joint error (mm) raw, and after removing one depth offset per sequence;
    None where there is no truth (a user's video)."""
    seen = np.all(np.isfinite(estimate), axis=-1) & np.all(np.isfinite(truth), axis=-1)
    if not seen.any():
        return None, None
    difference = np.where(seen[..., None], estimate - truth, 0.0)
    raw = float(np.linalg.norm(difference, axis=-1)[seen].mean() * 1000.0)
    if view is None:
        return raw, raw
    offset = float((difference @ view)[seen].mean())
    aligned = float(np.linalg.norm(difference - offset * view, axis=-1)[seen].mean() * 1000.0)
    return raw, aligned


def sequence_tracks(state: RunState, name: str = "bayes") -> dict[str, tuple[np.ndarray, Any]]:
    """Per test sequence, the blended track ``(T, M, 3)`` of estimator ``name`` and its fold."""
    from bayesmotion.segments.sequences import assemble_all

    tracks = {}
    for fold in state.folds:
        frames = {n: state.test_clips[n].n_frames for n in dict.fromkeys(fold.test.sequence)}
        assembled = assemble_all(fold.estimates[name], fold.test.sequence, fold.test.start,
                                 state.layout, frames, state.observation.unseen_offset())
        for sequence, track in assembled.items():
            tracks[sequence] = (track, fold)
    return tracks


#: A track whose keypoints land a median further than this from the detections (pixels)
#: was lifted through the wrong camera or world, or from other pixels: said in the log
#: (a detector's own error is a few pixels; Pose2Sim's demo lifts to 3 to 12).
FAR_PX = 50.0


def warn_if_far(reprojection: dict, sequence: str, view: str) -> None:
    """Warn when the exported track, seen through its camera, lands far from its
    detections: the one check of a lift from real footage that needs no truth."""
    median = reprojection.get("median_px")
    if median is not None and median > FAR_PX:
        log.warning("%s, seen through the camera of %s, lands a median %.0f px from its "
                    "detections (90%% within %.0f px): check the camera (camera.path, "
                    "camera.name, camera.up, camera.unit_m, its pose) and that the "
                    "detections are of this video", sequence, view, median,
                    reprojection.get("p90_px") or median)


def write_sequence_outputs(state: RunState, run_dir: Path) -> tuple[dict, list[Path]]:
    """Write every test sequence's track, figure and (for video) Fig. 7 and MP4; return the
    numbers for results.json and the figure files written."""
    from bayesmotion.outputs.body_fit import FigureModel, fit_figure

    options = state.cfg.outputs
    view = state.observation.view_direction()
    folder = run_dir / "sequences"
    if state.exporters:
        folder.mkdir(parents=True, exist_ok=True)       # an exporter writes into it
    summary: dict[str, dict] = {}
    figures: list[Path] = []
    model = None
    if options.figure_fit and state.layout.sticks:
        model = FigureModel.from_sticks(state.layout.marker_names, state.layout.sticks)
    for sequence, (track, fold) in progress(sequence_tracks(state).items(),
                                            desc="sequences", unit="sequence"):
        clip = state.test_clips[sequence]
        item: dict[str, Any] = {"frames": int(track.shape[0])}
        truth = fold.test_markers[sequence]
        raw, aligned = _depth_aligned_error_mm(track, truth, view)
        item.update(track_mpjpe_mm=raw, track_mpjpe_sequence_aligned_mm=aligned)
        posterior = fold.sequence_posteriors.get(sequence)
        scored = track_metric_summary(state.metrics, track, truth,
                                      MetricContext(state.layout, view),
                                      None if posterior is None else posterior.std)
        if scored:
            item["metrics"] = scored
        fitted = None
        figure_markers = None
        covered = np.all(np.isfinite(track), axis=(1, 2))
        if model is not None and covered.any():
            # The frames some segment covers (a clip's last few may be left over): the
            # figure is fitted to those, and the BVH holds them.
            fitted = fit_figure(track[covered], model, clip.fps, tolerance=FIT_TOLERANCE)
            figure_markers = np.full_like(track, np.nan)
            figure_markers[covered] = fitted.positions()
            raw, aligned = _depth_aligned_error_mm(figure_markers, truth, view)
            item.update(figure_mpjpe_mm=raw, figure_mpjpe_sequence_aligned_mm=aligned,
                        figure_fit_rms_mm=1000.0 * fitted.rms,
                        figure_lengths_m=fitted.lengths.tolist(),
                        figure_fit_s=fitted.seconds)
        extra = {}
        if posterior is not None:
            item["posterior"] = _posterior_summary(posterior, track, truth, view)
            extra = {"posterior_mean": posterior.mean, "posterior_sigma": posterior.std,
                     "posterior_covariance": posterior.covariance}
        exported = MarkerTrack(track, clip.marker_names, clip.fps, state.layout.sticks, fitted,
                               **extra)
        for exporter in state.exporters:
            if "markers" in exporter.capabilities or fitted is not None:
                exporter.write(folder / f"{sequence}{exporter.extension}", exported)
        context = fold.context
        if context is not None and sequence in context.frames:
            figures += _video_figures(state, run_dir, sequence, context, track,
                                      figure_markers, truth)
        views = [(label, keypoint_fit(track, tuple(state.layout.marker_names),
                                      tracks[sequence], camera))
                 for label, camera, tracks in fold.keypoint_views if sequence in tracks]
        views = [(label, fit) for label, fit in views if fit is not None]
        if views:
            reprojections = {label: fit.summary() for label, fit in views}
            for label, reprojection in reprojections.items():
                warn_if_far(reprojection, sequence, label)
            item["reprojection"] = reprojections[views[0][0]]
            if len(views) > 1:
                item["reprojection_views"] = reprojections
            figures += write_keypoint_figures(views[0][1], tuple(state.layout.sticks),
                                              float(state.cfg.fps), run_dir / "figures",
                                              sequence)
        summary[sequence] = item
    return summary, figures


def _posterior_summary(posterior, track: np.ndarray, truth: np.ndarray,
                       view: np.ndarray | None) -> dict[str, Any]:
    """results.json ``sequences.NAME.posterior``: the kind, the mean standard deviation
    (mm), the MPJPE of the posterior's mean, and the calibration of the exported posterior
    and of the blend's own (:func:`~bayesmotion.inference.sequence_posterior.coverage`)."""
    from bayesmotion.config.schema import SequencePosteriorKind
    from bayesmotion.inference.sequence_posterior import coverage

    raw, aligned = _depth_aligned_error_mm(posterior.mean, truth, view)
    summary: dict[str, Any] = {
        "kind": posterior.kind.value,
        "mean_std_mm": float(np.nanmean(posterior.std) * 1000.0),
        "mean_mpjpe_mm": raw, "mean_mpjpe_sequence_aligned_mm": aligned,
        **coverage(posterior.mean, posterior.std, truth, view)}
    if posterior.kind is not SequencePosteriorKind.blended:
        blended = coverage(track, posterior.blended_std, truth, view)
        blended.pop("coordinates_counted")
        summary["blended"] = {"mean_std_mm": float(np.nanmean(posterior.blended_std) * 1000.0),
                              **blended}
    return summary


def _video_figures(state: RunState, run_dir: Path, sequence: str, context, track: np.ndarray,
                   figure_markers: np.ndarray | None, truth: np.ndarray) -> list[Path]:
    from bayesmotion.outputs import video_panels as video_figures

    frames = context.frames[sequence]
    covered = np.all(np.isfinite(track), axis=(1, 2))
    keep = np.flatnonzero(covered)
    if not len(keep):
        return []
    renderer = state.plugins["video_renderer"].make() if "video_renderer" in state.plugins \
        else None
    drawn = figure_markers if figure_markers is not None else track
    views = video_figures.panels(frames[keep], track[keep], drawn[keep], state.layout.sticks,
                                 context.camera, renderer, truth[keep])
    written = video_figures.write_fig7(run_dir / "figures", views, float(state.cfg.fps),
                                       frames=keep, has_truth=np.isfinite(truth).any())
    if state.cfg.video.write_mp4:
        written.append(video_figures.write_side_by_side(
            run_dir / "figures" / f"{sequence}_side_by_side.mp4", views, float(state.cfg.fps)))
    return written
