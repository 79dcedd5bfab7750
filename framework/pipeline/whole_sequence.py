"""The run's step that gives every test sequence its whole-sequence posterior.

From one fold's per-segment Laplace posteriors (the coefficients' covariances) the frames'
Gaussians are blended and smoothed over each sequence
(:mod:`bayesmotion.inference.sequence_posterior`); what ``sequences.posterior`` asks for is
kept for the outputs: each frame's standard deviations, the smoothed mean where smoothing
was asked for, and the full covariance only with ``sequences.export_covariance``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from bayesmotion.config.schema import SequencePosteriorKind, SequencesConfig
from bayesmotion.data.clip import Clip
from bayesmotion.inference.forms import prior_decode_jacobian
from bayesmotion.inference.sequence_posterior import (
    blend_posterior,
    frame_blocks,
    smooth,
    step_covariance,
)
from bayesmotion.interfaces import Prior
from bayesmotion.segments.cutting import SegmentSet
from bayesmotion.segments.sequences import align_depths

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequencePosterior:
    """One test sequence's posterior, as ``sequences.posterior`` chose it.

    ``kind``; ``mean (T, M, 3)``: the blended track (``blended``) or the smoothed mean
    (``smoothed``); ``std (T, M, 3)``; ``blended_std``: the blend's own deviations beside
    the smoothed ones (for the report); ``covariance (T, 3M, 3M)`` or None.
    """

    kind: SequencePosteriorKind
    mean: np.ndarray
    std: np.ndarray
    blended_std: np.ndarray
    covariance: np.ndarray | None


def sequence_posteriors(estimate: np.ndarray, coeffs: np.ndarray,
                        coefficient_covariance: np.ndarray, prior: Prior, test: SegmentSet,
                        unseen_offset: np.ndarray | None, train_clips: list[Clip],
                        n_frames: dict[str, int],
                        options: SequencesConfig) -> dict[str, SequencePosterior]:
    """Each test sequence's posterior from the segments' estimates ``(N, D)``, their
    coefficients ``(N, K)`` and the coefficients' covariances ``(N, K, K)``; empty when
    ``sequences.posterior=none``."""
    if options.posterior is SequencePosteriorKind.none:
        return {}
    layout = test.layout
    frames = estimate.reshape(len(estimate), layout.n_frames, layout.n_markers, 3)
    if not np.isfinite(frames).all():
        log.info("an estimate holds a missing coordinate: no whole-sequence posterior")
        return {}
    step = None
    if options.posterior is SequencePosteriorKind.smoothed:
        step = step_covariance([clip.markers for clip in train_clips])
    jacobian = prior_decode_jacobian(prior, coeffs)
    out = {}
    for name in dict.fromkeys(test.sequence.tolist()):
        rows = np.flatnonzero(test.sequence == name)
        starts = test.start[rows]
        own, lag = frame_blocks(jacobian if jacobian.ndim == 2 else jacobian[rows],
                                coefficient_covariance[rows], layout.n_frames)
        placed = align_depths(frames[rows], starts, unseen_offset)
        blended = blend_posterior(placed, own, lag, starts, n_frames[name])
        chosen = blended if step is None else smooth(blended, step)
        out[name] = SequencePosterior(
            options.posterior, chosen.mean, chosen.std, blended.std,
            chosen.covariance if options.export_covariance else None)
    return out
