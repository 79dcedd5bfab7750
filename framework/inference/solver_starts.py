"""Starting points for the iterative solvers: several, because the energy has several minima.

Under orthography every bone's depth is ambiguous in sign, so Eq. 7 has a minimum for each
way of folding the limbs towards or away from the camera. The starts are the prior mean,
the closed-form (linear-Gaussian) estimate where there is one, and copies of that estimate
with depth mirrored for the whole figure and for each limb; a solver runs from each and
keeps the lowest energy.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.inference import linear_gaussian
from bayesmotion.inference.linear_gaussian import mask_patterns
from bayesmotion.interfaces import Observation, ObservationBatch, Prior
from bayesmotion.segments.cutting import SegmentLayout


def limbs(sticks: tuple[tuple[int, int], ...], n_markers: int) -> list[tuple[int, list[int]]]:
    """The limbs of a stick figure: (attachment marker, markers of the limb).

    A limb is a branch that leaves a junction (a marker with three or more sticks, such as
    the pelvis or the chest) and ends in a leaf (a hand, a toe, the head top). Figures
    without junctions have no limbs.
    """
    neighbours: dict[int, list[int]] = {i: [] for i in range(n_markers)}
    for a, b in sticks:
        neighbours[a].append(b)
        neighbours[b].append(a)
    junctions = {m for m, n in neighbours.items() if len(n) >= 3}
    found = []
    for junction in sorted(junctions):
        for first in neighbours[junction]:
            if first in junctions:
                continue
            chain, previous, current = [], junction, first
            while True:
                chain.append(current)
                onward = [n for n in neighbours[current] if n != previous]
                if len(onward) != 1 or onward[0] in junctions:
                    break
                previous, current = current, onward[0]
            if len(neighbours[chain[-1]]) == 1:      # a branch that ends in a leaf
                found.append((junction, chain))
    return found


def mirror_depth(frames: np.ndarray, view_direction: np.ndarray,
                 markers: list[int] | None = None, about: int | None = None) -> np.ndarray:
    """``frames (..., L, M, 3)`` with the depth of ``markers`` reflected, frame by frame.

    The reflection is about the depth of marker ``about`` (for a limb, where it attaches),
    or about the figure's mean depth when mirroring the whole figure; what the camera sees
    does not change.
    """
    d = np.asarray(view_direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    out = np.array(frames, dtype=np.float64, copy=True)
    depth = out @ d                                          # (..., L, M)
    centre = depth.mean(axis=-1, keepdims=True) if about is None else depth[..., about:about + 1]
    chosen = slice(None) if markers is None else markers
    change = np.zeros_like(depth)
    change[..., chosen] = -2.0 * (depth[..., chosen] - centre)
    return out + change[..., None] * d


def depth_mirrored_starts(estimate: np.ndarray, layout: SegmentLayout,
                          view_direction: np.ndarray | None) -> list[np.ndarray]:
    """Segments ``(N, D)`` mirrored in depth: the whole figure, then each limb alone."""
    if view_direction is None:
        return []
    frames = layout.unflatten(estimate)
    mirrored = [mirror_depth(frames, view_direction)]
    for attachment, limb in limbs(layout.sticks, layout.n_markers):
        mirrored.append(mirror_depth(frames, view_direction, limb, attachment))
    return [layout.flatten(m) for m in mirrored]


def moment_matched(prior: Prior) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean ``(K,)`` and covariance ``(K, K)`` of the prior's Gaussian mixture, or None."""
    if not {"gaussian", "gaussian_mixture"} & prior.capabilities:
        return None
    try:
        mixture = prior.gaussian_mixture()
    except NotImplementedError:
        return None
    weights = np.asarray(mixture.weights, dtype=np.float64)
    means = np.asarray(mixture.means, dtype=np.float64)
    mean = weights @ means
    centred = means - mean
    covariance = (np.einsum("c,cij->ij", weights, np.asarray(mixture.covariances))
                  + np.einsum("c,ci,cj->ij", weights, centred, centred))
    return mean, 0.5 * (covariance + covariance.T)


def closed_form_estimates(prior: Prior, observation: Observation, batch: ObservationBatch,
                          layout: SegmentLayout) -> tuple[np.ndarray, int]:
    """Posterior means ``(N, K)`` under the prior's moment-matched Gaussian, and the number
    of gains computed (one per mask and noise pattern).

    With ``alpha ~ N(mu, S)`` and ``r = y - P m = A alpha + e`` the posterior mean is
    ``mu + G (r - A mu)``, ``G`` the gain of
    :func:`bayesmotion.inference.linear_gaussian.posterior`: exact for a single Gaussian (the
    ``closed_form`` solver's answer), a start for a mixture. The batch's own noise
    (``noise_std``) is honoured. A nonlinear observation gives its linear stand-in
    (:func:`bayesmotion.inference.forms.linear_form`): the start of iterative solvers.
    """
    from bayesmotion.inference.forms import linear_form

    observation, batch = linear_form(observation, batch, layout)
    mu, covariance = moment_matched(prior)
    projection = observation.matrix(layout)
    design = projection @ prior.basis_
    offset = projection @ prior.mean_ + design @ mu
    noise = observation.batch_noise_std(batch, layout)
    prior_cov = (np.diag(covariance) if not np.any(covariance - np.diag(np.diag(covariance)))
                 else covariance)
    estimates = np.empty((len(batch), prior.n_components))
    groups = mask_patterns(batch.mask, observation.batch_noise_std(batch, layout))
    for _, rows in groups:
        observed = np.flatnonzero(batch.mask[rows[0]])
        residuals = batch.values[np.ix_(rows, observed)] - offset[observed]
        post = linear_gaussian.posterior(design[observed], prior_cov,
                                         noise[rows[0], observed] ** 2)
        estimates[rows] = mu + residuals @ post.gain.T
    return estimates, len(groups)


def checked_initial(initial: np.ndarray, n_segments: int, n_components: int) -> np.ndarray:
    """A caller's start per segment (``solve(..., initial=...)``), refused unless it is
    finite coefficients ``(n_segments, n_components)``."""
    initial = np.asarray(initial, dtype=np.float64)
    if initial.shape != (n_segments, n_components) or not np.all(np.isfinite(initial)):
        raise ValueError(f"initial must be finite coefficients ({n_segments}, "
                         f"{n_components}), got shape {initial.shape}")
    return initial
