"""The whole-sequence posterior: a mean and covariance for every frame of a clip.

Each test segment's posterior (the Laplace approximation at its estimate,
:mod:`bayesmotion.inference.laplace`) is a Gaussian over its own frames only. A sequence's
posterior is built from them in two steps:

1. **Blend** (:func:`blend_posterior`): every frame is covered by the segments that hold
   it, each already shifted along the line of sight as the blended track places it
   (:func:`bayesmotion.segments.sequences.align_depths`). With the blend's own triangular
   weights ``w_i`` (summing to one on the frame) the frame's distribution is the mixture of
   the segments' marginals, moment-matched: mean ``sum_i w_i m_i``, which is exactly the
   blended track, and covariance ``sum_i w_i (S_i + (m_i - m)(m_i - m)^T)``, so segments that
   disagree widen it.
   The same mixture gives the cross-covariance of consecutive frames' errors
   (``lag_covariance``), from the segments holding both.
2. **Smooth** (:func:`smooth`): the blended frames become measurements ``m_t = x_t + e_t``
   of a linear Gaussian chain ``x_t = x_{t-1} + w_t``, ``w_t ~ N(0, Q)`` with ``Q`` the
   covariance of one frame's step in the training motion (:func:`step_covariance`, turned
   about the vertical so it holds for any heading). The measurement errors are not
   independent: frames of one segment share its observations and its prior, so its error
   (above all the depth a single view leaves open) persists from frame to frame. They are
   modelled as they are, a first-order autoregression ``e_{t+1} = A_t e_t + n_t`` with
   ``A_t = C_{t+1,t} R_t^-1`` and ``cov n_t = R_{t+1} - A_t R_t A_t^T`` from the blend's own
   covariances (Bryson and Henrikson's coloured measurement noise, by augmenting the state
   to ``(x_t, e_t)``). The Kalman filter forward and the Rauch-Tung-Striebel pass backward
   then give every frame's mean and covariance given every frame of the clip, without
   counting one segment's evidence once per frame. The random walk is a second, weak prior
   beside the segments' own (its steps are the training motion's): what the smoothed
   covariance can still overstate; the run reports the calibration of both
   (``sequences`` in results.json).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.segments.cutting import blend_segments, blend_weights, rotation_about_vertical

#: A floor on every error variance (metres^2): the segments' posteriors live in the prior's
#: K-dimensional subspace, so a frame's covariance can be singular; a tenth of a millimetre
#: keeps the filter's systems solvable and changes no reported deviation visibly.
VARIANCE_FLOOR = 1e-8


@dataclass(frozen=True)
class FramePosterior:
    """A Gaussian per frame: ``mean (T, M, 3)`` and ``covariance (T, 3M, 3M)`` over the
    frame's marker coordinates (x, y, z of marker 0, then marker 1, ...); for a blend also
    ``lag_covariance (T - 1, 3M, 3M)``, the covariance of frame t+1's error with frame t's
    (NaN where no segment holds both)."""

    mean: np.ndarray
    covariance: np.ndarray
    lag_covariance: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        """``(T, M, 3)``: each coordinate's standard deviation."""
        variance = np.diagonal(self.covariance, axis1=1, axis2=2)
        return np.sqrt(np.maximum(variance, 0.0)).reshape(self.mean.shape)


def step_covariance(tracks: list[np.ndarray], n_azimuths: int = 24) -> np.ndarray:
    """``(3M, 3M)``: the second moment of a frame's step ``x_t - x_{t-1}`` over training
    tracks ``(T, M, 3)``, each step turned to ``n_azimuths`` headings about the vertical
    (steps with a missing marker left out): the random walk's step covariance."""
    steps = []
    for track in tracks:
        step = np.diff(np.asarray(track, dtype=np.float64), axis=0)
        steps.append(step[np.isfinite(step).all(axis=(1, 2))])
    step = np.concatenate(steps) if steps else np.zeros((0, 0, 3))
    if len(step) < 2:
        raise ValueError("the training tracks hold fewer than 2 steps with every marker")
    n_coords = step.shape[1] * 3
    covariance = np.zeros((n_coords, n_coords))
    for angle in np.arange(n_azimuths) * 360.0 / n_azimuths:
        turned = (step @ rotation_about_vertical(angle).T).reshape(len(step), -1)
        covariance += turned.T @ turned / len(turned)
    return covariance / n_azimuths


def frame_blocks(basis: np.ndarray, coefficient_covariance: np.ndarray,
                 n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Each segment's posterior covariance of each of its frames ``(N, L, 3M, 3M)`` and of
    each frame t+1 with frame t ``(N, L - 1, 3M, 3M)``: blocks of ``U S U^T`` for ``basis U
    (D, K)``, or one per segment ``(N, D, K)``, and coefficient covariances ``S (N, K, K)``."""
    k = basis.shape[-1]
    if basis.ndim == 2:
        by_frame = basis.reshape(n_frames, -1, k)                         # (L, 3M, K)
        own = np.einsum("lak,nkj,lbj->nlab", by_frame, coefficient_covariance, by_frame,
                        optimize=True)
        lag = np.einsum("lak,nkj,lbj->nlab", by_frame[1:], coefficient_covariance,
                        by_frame[:-1], optimize=True)
        return own, lag
    by_frame = basis.reshape(len(basis), n_frames, -1, k)                 # (N, L, 3M, K)
    own = np.einsum("nlak,nkj,nlbj->nlab", by_frame, coefficient_covariance, by_frame,
                    optimize=True)
    lag = np.einsum("nlak,nkj,nlbj->nlab", by_frame[:, 1:], coefficient_covariance,
                    by_frame[:, :-1], optimize=True)
    return own, lag


def blend_posterior(placed: np.ndarray, own: np.ndarray, lag: np.ndarray,
                    starts: np.ndarray, n_frames: int) -> FramePosterior:
    """Each frame's moment-matched mixture of the segments covering it (module docstring,
    step 1) from the depth-aligned segments ``placed (S, L, M, 3)`` and their blocks
    (:func:`frame_blocks`); frames no segment covers are NaN. The mean is the blended track
    (the same triangular weights)."""
    n_segments, length, n_markers, _ = placed.shape
    n_coords = n_markers * 3
    ramp = blend_weights(length)
    weight = np.zeros(n_frames)
    pair_weight = np.zeros(max(n_frames - 1, 0))
    for start in starts:
        weight[start:start + length] += ramp
        pair_weight[start:start + length - 1] += ramp[:-1]
    flat = placed.reshape(n_segments, length, n_coords)
    mean = blend_segments(placed, starts, n_frames).reshape(n_frames, n_coords)
    covariance = np.zeros((n_frames, n_coords, n_coords))
    lag_covariance = np.zeros((max(n_frames - 1, 0), n_coords, n_coords))
    for segment, block, cross, start in zip(flat, own, lag, starts):
        spread = segment - mean[start:start + length]
        share = ramp / weight[start:start + length]
        covariance[start:start + length] += share[:, None, None] * (
            block + spread[:, :, None] * spread[:, None, :])
        pair = ramp[:-1] / pair_weight[start:start + length - 1]
        lag_covariance[start:start + length - 1] += pair[:, None, None] * (
            cross + spread[1:, :, None] * spread[:-1, None, :])
    covariance[weight == 0] = np.nan
    lag_covariance[~(pair_weight > 0)] = np.nan
    return FramePosterior(mean.reshape(n_frames, n_markers, 3), covariance, lag_covariance)


def smooth(blended: FramePosterior, step: np.ndarray) -> FramePosterior:
    """Every frame given the whole clip (module docstring, step 2), run over each stretch of
    frames that segments cover (frames between stretches, and outside, stay NaN)."""
    if blended.lag_covariance is None:
        raise ValueError("smoothing needs the blend's lag covariances (blend_posterior)")
    n_frames = len(blended.mean)
    means = blended.mean.reshape(n_frames, -1)
    measured = np.isfinite(means).all(axis=1) & np.isfinite(blended.covariance).all(axis=(1, 2))
    linked = np.isfinite(blended.lag_covariance).all(axis=(1, 2))
    mean = np.full_like(means, np.nan)
    covariance = np.full_like(blended.covariance, np.nan)
    t = 0
    while t < n_frames:
        if not measured[t]:
            t += 1
            continue
        end = t + 1
        while end < n_frames and measured[end] and linked[end - 1]:
            end += 1
        mean[t:end], covariance[t:end] = _coloured_smoother(
            means[t:end], blended.covariance[t:end], blended.lag_covariance[t:end - 1], step)
        t = end
    return FramePosterior(mean.reshape(blended.mean.shape), covariance)


def _coloured_smoother(measurements: np.ndarray, error_cov: np.ndarray, lag_cov: np.ndarray,
                       step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman filter and Rauch-Tung-Striebel smoother of ``x_t = x_{t-1} + w_t`` seen
    as ``m_t = x_t + e_t`` with autoregressive errors, on the augmented state ``(x, e)``;
    the first frame's ``x`` is diffuse (known only through ``m_0``)."""
    n_frames, n = measurements.shape
    floor = VARIANCE_FLOOR * np.eye(n)
    error_cov = error_cov + floor
    zero, eye = np.zeros((n, n)), np.eye(n)
    observe = np.hstack([eye, eye])                                     # m = x + e
    states = np.zeros((n_frames, 2 * n))
    covs = np.zeros((n_frames, 2 * n, 2 * n))
    predicted_states = np.zeros_like(states)
    predicted_covs = np.zeros_like(covs)
    transitions = np.zeros((n_frames, 2 * n, 2 * n))
    states[0, :n] = measurements[0]
    covs[0] = np.block([[error_cov[0], -error_cov[0]], [-error_cov[0], error_cov[0]]])
    for t in range(1, n_frames):
        carry = np.linalg.solve(error_cov[t - 1], lag_cov[t - 1].T).T   # A = C R^-1
        fresh = error_cov[t] - carry @ error_cov[t - 1] @ carry.T
        fresh = _nearest_covariance(fresh) + floor
        transition = np.block([[eye, zero], [zero, carry]])
        transitions[t] = transition
        predicted = transition @ covs[t - 1] @ transition.T + np.block(
            [[step, zero], [zero, fresh]])
        predicted_states[t] = transition @ states[t - 1]
        predicted_covs[t] = predicted
        innovation = observe @ predicted @ observe.T
        gain = np.linalg.solve(innovation, observe @ predicted).T
        states[t] = predicted_states[t] + gain @ (measurements[t]
                                                   - observe @ predicted_states[t])
        updated = predicted - gain @ innovation @ gain.T
        covs[t] = 0.5 * (updated + updated.T)
    smoothed, smoothed_covs = states.copy(), covs.copy()
    for t in range(n_frames - 2, -1, -1):
        gain = np.linalg.lstsq(predicted_covs[t + 1], transitions[t + 1] @ covs[t],
                               rcond=None)[0].T
        smoothed[t] = states[t] + gain @ (smoothed[t + 1] - predicted_states[t + 1])
        updated = covs[t] + gain @ (smoothed_covs[t + 1] - predicted_covs[t + 1]) @ gain.T
        smoothed_covs[t] = 0.5 * (updated + updated.T)
    return smoothed[:, :n], smoothed_covs[:, :n, :n]


def _nearest_covariance(matrix: np.ndarray) -> np.ndarray:
    """The symmetric positive semi-definite matrix nearest ``matrix`` (negative eigenvalues
    set to zero): the blend's pairs come from mixtures whose weights differ slightly from
    the frames' own, so ``R_{t+1} - A R_t A^T`` can be a little indefinite."""
    values, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
    return (vectors * np.maximum(values, 0.0)) @ vectors.T


def coverage(mean: np.ndarray, std: np.ndarray, truth: np.ndarray,
             view: np.ndarray | None) -> dict:
    """The fraction of true coordinates within one and two standard deviations of ``mean``
    (all ``(T, M, 3)``), overall and per axis (x, y, z), after removing the one depth
    offset along ``view`` that a single view cannot see (as the sequence-aligned MPJPE
    does); ``coordinates_counted``: how many entered."""
    error = mean - truth
    seen = np.isfinite(error).all(axis=-1) & np.isfinite(std).all(axis=-1)
    if not seen.any():
        return {"fraction_within_1sd": None, "fraction_within_2sd": None,
                "fraction_within_1sd_by_axis": None, "fraction_within_2sd_by_axis": None,
                "coordinates_counted": 0}
    if view is not None:
        view = np.asarray(view, dtype=np.float64) / np.linalg.norm(view)
        error = error - float((error @ view)[seen].mean()) * view
    ratio = np.abs(error[seen]) / np.maximum(std[seen], 1e-12)              # (n, 3)
    return {"fraction_within_1sd": float(np.mean(ratio <= 1.0)),
            "fraction_within_2sd": float(np.mean(ratio <= 2.0)),
            "fraction_within_1sd_by_axis": np.mean(ratio <= 1.0, axis=0).tolist(),
            "fraction_within_2sd_by_axis": np.mean(ratio <= 2.0, axis=0).tolist(),
            "coordinates_counted": int(ratio.size)}
