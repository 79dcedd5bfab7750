"""Scoring a run's estimates with its metric plugins, overall and per sequence.

Every metric (:class:`bayesmotion.Metric`) gives one value per test segment; here they are
averaged over the segments it scored (a segment it cannot score, its value NaN, is left
out) overall and per sequence, for every estimator, into results.json's
``metrics``: ``{estimator: {KEY: mean, ..., "per_sequence": {sequence: {KEY: mean, ...,
"segments": n}}}}``, KEY the metric's :meth:`~bayesmotion.Metric.key` (``mpjpe_mm``).
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Sequence

import numpy as np

from bayesmotion.errors import NumericalError, PluginError
from bayesmotion.finite import first_nonfinite
from bayesmotion.interfaces import Metric, MetricContext
from bayesmotion.pipeline.state import PRIMARY_ESTIMATOR, RunState

log = logging.getLogger(__name__)


def _per_segment(metric: Metric, estimate: np.ndarray, truth: np.ndarray,
                 context: MetricContext) -> np.ndarray:
    """The metric's ``(N,)`` values of ``estimate`` against ``truth`` ``(N, L, M, 3)``,
    checked to be one per segment."""
    values = np.asarray(metric.per_segment(estimate, truth, context), dtype=float)
    if values.shape != (len(estimate),):
        raise PluginError(f"metric '{metric.name}' returned shape {values.shape} for "
                          f"{len(estimate)} segments; it must give one value per segment")
    return values


def _scored_mean(values: np.ndarray) -> float | None:
    """The mean over the segments a metric scored (NaN: one it left out,
    :func:`_left_out`); None where it scored none."""
    scored = values[~np.isnan(values)]
    return float(scored.mean()) if len(scored) else None


def _left_out(values: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``values (N,)`` with NaN kept only where the metric could not score a segment
    because its truth misses markers (a gap: the metric leaves it out); a NaN or an
    infinity of a segment whose truth is whole is numbers gone wrong (an estimate that
    overflowed), made infinite so that the run reports it rather than leaving it out."""
    whole = np.isfinite(truth).all(axis=tuple(range(1, truth.ndim)))
    return np.where(whole & ~np.isfinite(values), np.inf, values)


def metric_summary(metrics: Sequence[Metric], estimate: np.ndarray, truth: np.ndarray,
                   sequence: np.ndarray, context: MetricContext) -> dict:
    """Each metric's mean over all segments and per sequence, for one estimator's
    ``estimate`` against ``truth`` ``(N, L, M, 3)``; ``sequence (N,)`` names each segment's."""
    values, joints = {}, {}
    for metric in metrics:
        if "posterior" in metric.capabilities and context.posterior_std is None:
            continue
        values[metric.key()] = _left_out(_per_segment(metric, estimate, truth, context), truth)
        per_joint = metric.per_joint(estimate, truth, context)
        if per_joint is not None:
            per_joint = np.asarray(per_joint, dtype=float)
            if per_joint.shape != (len(estimate), context.layout.n_markers):
                raise PluginError(f"metric '{metric.name}' returned per-joint values of "
                                  f"shape {per_joint.shape}, expected (N, M)")
            seen = np.isfinite(per_joint)
            counts = seen.sum(axis=0)
            means = np.where(counts > 0, np.where(seen, per_joint, 0.0).sum(axis=0)
                             / np.maximum(counts, 1), np.nan)
            joints[metric.key()] = {name: (None if not np.isfinite(v) else float(v))
                                    for name, v in zip(context.layout.marker_names, means)}
    unscored = [key for key, v in values.items() if np.isnan(v).all()]
    if unscored:
        # A metric may leave a segment out (NaN: the markers it aligns on are missing);
        # one that can score none is left out of the summary, not a NaN in it.
        log.warning("metric(s) %s could score no segment (the markers they need are "
                    "missing) and are left out", ", ".join(unscored))
        values = {key: v for key, v in values.items() if key not in unscored}
    per_sequence = {}
    for name in dict.fromkeys(sequence.tolist()):
        rows = sequence == name
        entry = {key: _scored_mean(v[rows]) for key, v in values.items()}
        entry = {key: v for key, v in entry.items() if v is not None}
        entry["segments"] = int(rows.sum())
        per_sequence[name] = entry
    summary: dict = {key: _scored_mean(v) for key, v in values.items()}
    summary["per_sequence"] = per_sequence
    if joints:
        summary["per_joint"] = joints
    return summary


def estimator_metrics(state: RunState) -> dict:
    """Every estimator scored by every metric of the run, over all folds and per sequence
    (nothing where there is no truth: a user's video)."""
    layout = state.layout
    truth = layout.unflatten(np.concatenate([f.test.segments for f in state.folds]))
    if not np.isfinite(truth).any():        # a user's video: nothing to score against
        return {}
    sequence = np.concatenate([f.test.sequence for f in state.folds])
    names = list(state.folds[0].estimates)
    view = state.observation.view_direction()
    stds = [f.posterior_std for f in state.folds]
    primary_std = (layout.unflatten(np.concatenate(stds)) if all(s is not None for s in stds)
                   else None)
    metrics = {}
    for name in names:
        estimate = np.concatenate([f.estimates[name] for f in state.folds])
        context = MetricContext(layout, view, primary_std if name == PRIMARY_ESTIMATOR
                                else None)
        metrics[name] = metric_summary(state.metrics, layout.unflatten(estimate), truth,
                                       sequence, context)
        where = first_nonfinite(metrics[name])
        if where is not None:       # finite estimates so large that their errors overflow
            observed = np.concatenate([np.abs(f.batch.values[f.batch.mask]) for f in
                                       state.folds])
            raise NumericalError(
                f"the metrics of estimate '{name}' are not finite ({where}): the estimates "
                f"reach {np.abs(estimate).max():.3g} m, from observations that reach "
                f"{observed.max():.3g}")
    return metrics


def track_metric_summary(metrics: Sequence[Metric], track: np.ndarray, truth: np.ndarray,
                         context: MetricContext, posterior_std: np.ndarray | None = None
                         ) -> dict:
    """Each metric over one whole exported track ``(T, M, 3)`` against ``truth (T, M, 3)``,
    every frame with an estimate of every marker counted once (``frames``: how many).

    Why beside :func:`metric_summary`: overlapping segments cover a frame as often as the
    stride allows (twice at the default stride, once at a clip's ends), so the segments'
    mean weights a clip's middle above its ends; the field scores each frame of the output
    once. Each run of consecutive estimated frames is cut into pieces of the segments'
    length (the last of a run shorter), the metrics score the pieces, and each piece's
    value is weighted by what it averages: its frames, or for a metric of frame
    differences (:attr:`~bayesmotion.Metric.differences`) its differences, the pieces
    overlapping by the differences' order so that none across two pieces is lost (a piece
    too short to have any is left out of it).
    """
    track, truth = np.asarray(track, dtype=float), np.asarray(truth, dtype=float)
    counted = np.isfinite(track).all(axis=(1, 2))
    if not counted.any() or not np.isfinite(truth[counted]).any():
        return {}
    length = context.layout.n_frames
    edges = np.flatnonzero(np.diff(np.concatenate([[0], counted.astype(int), [0]])))
    totals: dict[str, list[float]] = {}
    for order in sorted({int(m.differences) for m in metrics}):
        if not 0 <= order < length:
            raise PluginError(f"metric(s) of frame differences of order {order}: a "
                              f"segment of {length} frames has none")
        ordered = [m for m in metrics if int(m.differences) == order]
        by_length: dict[int, list[int]] = {}
        for first, end in zip(edges[::2], edges[1::2]):
            for start in range(first, max(end - order, first + 1), length - order):
                by_length.setdefault(min(length, end - start), []).append(start)
        for size, starts in by_length.items():
            if size <= order:
                continue
            rows = np.asarray(starts)[:, None] + np.arange(size)
            std = None if posterior_std is None else np.asarray(posterior_std, float)[rows]
            piece_context = MetricContext(dataclasses.replace(context.layout, n_frames=size),
                                          context.view_direction, std)
            for metric in ordered:
                if "posterior" in metric.capabilities and std is None:
                    continue
                values = _per_segment(metric, track[rows], truth[rows], piece_context)
                scored = np.isfinite(values)
                total = totals.setdefault(metric.key(), [0.0, 0.0])
                total[0] += float(np.sum(values[scored]) * (size - order))
                total[1] += float(scored.sum() * (size - order))
    summary: dict = {key: value / weight for key, (value, weight) in totals.items() if weight}
    summary["frames"] = int(counted.sum())
    return summary


def track_metric_overall(per_sequence: dict[str, dict]) -> dict:
    """The tracks' metrics (:func:`track_metric_summary` of each sequence) over every
    counted frame of them all: each sequence's values weighted by its frames."""
    scored = [entry for entry in per_sequence.values() if entry.get("frames")]
    if not scored:
        return {}
    frames = sum(entry["frames"] for entry in scored)
    keys = dict.fromkeys(key for entry in scored for key in entry if key != "frames")
    out: dict = {}
    for key in keys:
        having = [entry for entry in scored if key in entry]
        out[key] = (sum(entry[key] * entry["frames"] for entry in having)
                    / sum(entry["frames"] for entry in having))
    out["frames"] = frames
    return out
