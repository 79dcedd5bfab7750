"""Exact Bayesian estimation for a Gaussian prior and a linear Gaussian observation.

With coefficients ``alpha ~ N(0, Lam)`` and observations ``r = A alpha + e``,
``e ~ N(0, diag(noise_var))`` (``r`` is ``y - P m``, ``A = P U``), the posterior is Gaussian
with mean ``G r`` and covariance ``Q`` (paper Eq. 5 and 6, docs/math.md). The gain
``G`` does not depend on the data, so one gain serves every segment of a batch.

Two exact forms: the covariance form inverts an R x R matrix (R observed values), the
information form a K x K one (K coefficients); ``"auto"`` takes the smaller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

FORMS = ("auto", "covariance", "information")


@dataclass(frozen=True)
class LinearGaussianPosterior:
    """``gain (K, R)``: posterior mean = gain @ r; ``covariance (K, K)``; the form used."""

    gain: np.ndarray
    covariance: np.ndarray
    form: str


def _as_covariance(prior_cov: np.ndarray) -> np.ndarray:
    prior_cov = np.asarray(prior_cov, dtype=np.float64)
    return np.diag(prior_cov) if prior_cov.ndim == 1 else prior_cov


def choose_form(n_coeffs: int, n_observed: int, form: str = "auto") -> str:
    """``information`` (a K x K solve) when there are no more coefficients than observed
    values, else ``covariance`` (an R x R solve): the smaller system; ``form`` forces one."""
    if form not in FORMS:
        raise ValueError(f"unknown form '{form}', expected one of {FORMS}")
    if form != "auto":
        return form
    return "information" if n_coeffs <= n_observed else "covariance"


def posterior(design: np.ndarray, prior_cov: np.ndarray, noise_var: np.ndarray,
              form: str = "auto") -> LinearGaussianPosterior:
    """Gain and covariance of the posterior over coefficients.

    Args:
        design: ``A (R, K)``, the observation of each coefficient.
        prior_cov: ``Lam``, either its diagonal ``(K,)`` or the full ``(K, K)`` matrix.
        noise_var: the noise variance of each observed value, ``(R,)`` (or a scalar).
        form: ``"covariance"`` (Eq. 5/6 as printed), ``"information"``, or ``"auto"``.
    """
    design = np.asarray(design, dtype=np.float64)
    n_obs, n_coeffs = design.shape
    noise_var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), (n_obs,))
    lam = _as_covariance(prior_cov)
    form = choose_form(n_coeffs, n_obs, form)
    if form == "covariance":
        lam_at = lam @ design.T                                  # (K, R)
        innovation = design @ lam_at + np.diag(noise_var)        # A Lam A^T + Sigma
        factor = scipy.linalg.cho_factor(innovation)
        gain = scipy.linalg.cho_solve(factor, lam_at.T).T        # Lam A^T S^-1
        covariance = lam - gain @ lam_at.T
    else:
        weighted = design / noise_var[:, None]                   # Sigma^-1 A
        diagonal = np.ndim(prior_cov) == 1
        precision = np.diag(1.0 / np.diag(lam)) if diagonal else np.linalg.inv(lam)
        precision = precision + design.T @ weighted              # Lam^-1 + A^T Sigma^-1 A
        factor = scipy.linalg.cho_factor(precision)
        covariance = scipy.linalg.cho_solve(factor, np.eye(n_coeffs))
        gain = scipy.linalg.cho_solve(factor, weighted.T)        # Q A^T Sigma^-1
    covariance = 0.5 * (covariance + covariance.T)
    return LinearGaussianPosterior(gain, covariance, form)


def log10_volume_ratio(prior_cov: np.ndarray, posterior_cov: np.ndarray) -> float:
    """log10 of ``sqrt(det Q / det Lam)``, the posterior's volume relative to the prior's."""
    _, logdet_q = np.linalg.slogdet(_as_covariance(posterior_cov))
    _, logdet_lam = np.linalg.slogdet(_as_covariance(prior_cov))
    return float(0.5 * (logdet_q - logdet_lam) / np.log(10.0))


def likelihood_only_matrix(design: np.ndarray, noise_var: np.ndarray | float = 1.0
                           ) -> np.ndarray:
    """``M (R, K)`` such that ``r @ M`` is the maximum-likelihood estimate without the
    prior (paper Fig. 5c): ``pinv(A) r`` for equal noise (the paper's), weighted by
    ``1 / noise_var`` otherwise.

    Values without noise (variance 0) have infinite weight: the estimate then fits them
    exactly (the minimum-norm solution of ``A_0 x = r_0``) and the others by weighted least
    squares within what that leaves free, the limit of the weighted problem.
    """
    design = np.asarray(design, dtype=np.float64)
    n_obs, n_coeffs = design.shape
    noise_var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), (n_obs,))
    exact = noise_var == 0
    matrix = np.zeros((n_coeffs, n_obs))
    scale = 1.0 / np.sqrt(noise_var[~exact])
    weighted = design[~exact] * scale[:, None]
    if not exact.any():
        return (np.linalg.pinv(weighted) * scale).T
    fit_exactly = np.linalg.pinv(design[exact])                      # (K, R0)
    _, singular, vt = np.linalg.svd(design[exact])
    tolerance = max(design.shape) * np.finfo(float).eps * (singular[0] if len(singular) else 0)
    free = vt[int(np.sum(singular > tolerance)):].T                  # null space of A_0
    within = free @ np.linalg.pinv(weighted @ free)                  # (K, R1)
    matrix[:, exact] = fit_exactly - within @ (design[~exact] * scale[:, None]) @ fit_exactly
    matrix[:, ~exact] = within * scale
    return matrix.T


def likelihood_only(design: np.ndarray, residuals: np.ndarray,
                    noise_var: np.ndarray | float = 1.0) -> np.ndarray:
    """The maximum-likelihood coefficients of ``residuals (N, R)``, ``(N, K)``: see
    :func:`likelihood_only_matrix`."""
    return residuals @ likelihood_only_matrix(design, noise_var)


def log_evidence(design: np.ndarray, prior_cov: np.ndarray, noise_var: np.ndarray,
                 innovations: np.ndarray) -> np.ndarray:
    """``log N(r; 0, A Lam A^T + diag(noise_var))`` per row of ``innovations (N, R)``.

    The marginal likelihood of the observations under one Gaussian (for a mixture
    component, ``r`` is the residual from its mean): what weighs the mixture posterior.
    """
    design = np.asarray(design, dtype=np.float64)
    lam = _as_covariance(prior_cov)
    noise_var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), (design.shape[0],))
    factor = scipy.linalg.cho_factor(design @ lam @ design.T + np.diag(noise_var))
    solved = scipy.linalg.cho_solve(factor, innovations.T).T
    logdet = 2.0 * np.sum(np.log(np.diag(factor[0])))
    mahalanobis = np.sum(innovations * solved, axis=1)
    return -0.5 * (mahalanobis + logdet + design.shape[0] * np.log(2 * np.pi))


def mask_patterns(mask: np.ndarray, noise: np.ndarray | None = None
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The distinct rows of ``mask (N, R)`` (and of the per-value ``noise``, when it varies
    between segments), each with the indices of the rows that have it: one gain serves a
    group.

    Rows are compared as bytes: sorting 10,000 boolean rows with ``np.unique(axis=0)`` costs
    more than the whole solve.
    """
    same_noise = noise is None or bool((noise == noise[0]).all())
    if mask.all() and same_noise:
        return [(mask[0], np.arange(len(mask)))]
    groups: dict[bytes, list[int]] = {}
    packed = np.packbits(mask, axis=1)
    for index, key in enumerate(packed):
        blob = key.tobytes() if same_noise else key.tobytes() + np.where(
            mask[index], noise[index], 0.0).tobytes()
        groups.setdefault(blob, []).append(index)
    return [(mask[rows[0]], np.asarray(rows)) for rows in groups.values()]
