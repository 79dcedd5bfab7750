"""The posterior around an estimate: the Laplace approximation of paper Eq. 7.

Near its minimum the energy ``E(alpha) = E_prior(alpha) + |(f(x(alpha)) - y) / sigma|^2 / 2``
is close to a quadratic, whose curvature ``H = U^T J^T W J U + d^2 E_prior`` (the
Gauss-Newton curvature of the observations, through the basis ``U``, plus the prior's) is the
inverse covariance of a Gaussian posterior. For a linear Gaussian observation and a single
Gaussian prior it is the exact posterior covariance of paper Eq. 6; for a camera with
perspective, the linearisation at the estimate. Marginal variances of every coordinate of
every marker follow from ``U H^-1 U^T``'s diagonal, which is what says how well each joint
is known (a single view: depth far less than the image plane; more cameras: less).
"""

from __future__ import annotations

import numpy as np

from bayesmotion.inference.forms import prior_curvature, prior_decode_jacobian
from bayesmotion.inference.least_squares_terms import ObservationTerms
from bayesmotion.interfaces import Observation, ObservationBatch, Prior
from bayesmotion.segments.cutting import SegmentLayout


def coefficient_covariance(prior: Prior, observation: Observation, batch: ObservationBatch,
                           layout: SegmentLayout, coeffs: np.ndarray) -> np.ndarray:
    """``(N, K, K)``: the posterior covariance of the coefficients at ``coeffs (N, K)``."""
    coeffs = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
    segments = prior.decode(coeffs)
    terms = ObservationTerms(observation, layout)(segments, batch)
    basis_by_frame = prior_decode_jacobian(prior, coeffs).reshape(
        (-1, layout.n_frames, layout.n_markers * 3, prior.n_components))
    curvature = terms.reduced_curvature(basis_by_frame) + prior_curvature(prior, coeffs)
    curvature = 0.5 * (curvature + np.swapaxes(curvature, 1, 2))
    return np.linalg.inv(curvature)


def coordinate_std(prior: Prior, covariance: np.ndarray,
                   coeffs: np.ndarray | None = None) -> np.ndarray:
    """``(N, D)``: each coordinate's posterior standard deviation, ``sqrt(diag(U S U^T))``
    (``U`` the decode's Jacobian at ``coeffs`` for a prior whose decode is not linear)."""
    jacobian = prior.basis_ if coeffs is None else prior_decode_jacobian(prior, coeffs)
    if jacobian.ndim == 3:
        variance = np.einsum("ndk,nkl,ndl->nd", jacobian, covariance, jacobian, optimize=True)
    else:
        variance = np.einsum("dk,nkl,dl->nd", jacobian, covariance, jacobian, optimize=True)
    return np.sqrt(np.maximum(variance, 0.0))

