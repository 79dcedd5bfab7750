"""A Gaussian prior over whole segments: the coefficients' Gaussian plus an isotropic residual.

Why: K coefficients cannot hold every bone's length in every frame (170 equalities for 10
frames of the 17-stick DeepMimic figure against K = 50 unknowns), so a solver that keeps
bone lengths must let the segment leave the prior's subspace. Probabilistic PCA (Tipping and
Bishop) says how far: ``x = m + U alpha + r`` with ``alpha ~ N(mu, S)`` and ``r ~ N(0, s^2 I)``,
``s`` what the K modes leave unexplained per dimension in the training data. Integrating
alpha out gives ``x ~ N(m + U mu, U S U^T + s^2 I)``, whose precision, for an orthonormal
``Q`` spanning ``U`` (``U = Q R``, ``S_Q = R S R^T``), is

    P = s^-2 I - Q C Q^T,    C = s^-2 I - (S_Q + s^2 I)^-1

a scaled identity minus a rank-K term: a solver adds its block-diagonal data curvature to
``s^-2 I`` and solves with the Woodbury identity (:meth:`SegmentGaussian.solve`), at the cost
of block solves plus one ``K x K`` system. ``s -> 0`` recovers the subspace prior.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache

import numpy as np

from bayesmotion.errors import CapabilityError, ConfigError
from bayesmotion.interfaces import Prior


class Formulation(str, Enum):
    """What a solver takes as unknowns: ``coefficients`` (alpha only, Eq. 7 as printed),
    ``segment`` (the whole segment under this module's prior, which bone lengths in every
    frame need), ``auto`` (segment when bone lengths are constrained)."""

    auto = "auto"
    coefficients = "coefficients"
    segment = "segment"

    def resolve(self, constraints: list[str]) -> "Formulation":
        """``auto`` made concrete for the constraints in use."""
        if self is Formulation.auto:
            return (Formulation.segment if "bone_lengths" in constraints
                    else Formulation.coefficients)
        return self


def residual_std_for(setting: float | None, train: np.ndarray | None, prior: Prior) -> float:
    """``s``: the config's (``solver.residual_std``), else :func:`subspace_residual_std` of
    the training segments a solver kept in ``prepare``."""
    if setting is not None:
        return float(setting)
    if train is None:
        raise ConfigError("solver.residual_std", "the segment formulation needs the "
                          "training data (call prepare) or solver.residual_std")
    return subspace_residual_std(train, prior)


def subspace_residual_std(train: np.ndarray, prior: Prior) -> float:
    """``s``: the root mean square of the training segments' residual off the prior's
    basis, per remaining dimension (probabilistic PCA's maximum-likelihood noise)."""
    centred = np.asarray(train, dtype=np.float64) - prior.mean_
    basis = prior.basis_
    residual = centred - (centred @ np.linalg.pinv(basis).T) @ basis.T
    dof = (len(centred) - 1) * max(basis.shape[0] - basis.shape[1], 1)
    return float(np.sqrt(max(np.sum(residual ** 2) / dof, 1e-12)))


#: Rows from which :meth:`SegmentGaussian.solve` splits its work over two threads.
PARALLEL_ROWS = 32


@lru_cache(maxsize=1)
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=2, thread_name_prefix="segment-solve")


@dataclass(frozen=True)
class SegmentGaussian:
    """``x ~ N(centre, Q S_Q Q^T + s^2 I)`` held as ``P = s^-2 I - Q C Q^T``.

    ``centre (D,)``, ``q (D, K)`` orthonormal, ``c (K, K)``, ``residual_std`` (s).
    """

    centre: np.ndarray
    q: np.ndarray
    c: np.ndarray
    residual_std: float
    c_inverse: np.ndarray
    #: ``(S_Q + s^2 I)^-1``: the precision within the span, for the energy and gradient.
    in_span: np.ndarray
    #: ``log det (Q S_Q Q^T + s^2 I)`` and ``log det C``, for the Laplace evidence.
    log_det_covariance: float
    log_det_c: float

    @classmethod
    def from_prior(cls, prior: Prior, residual_std: float) -> "SegmentGaussian":
        """The segment prior of a single-Gaussian prior (``"gaussian"``) and ``s``."""
        if "gaussian" not in prior.capabilities:
            raise CapabilityError(f"prior '{prior.name}' is not one Gaussian: a prior over "
                                  f"whole segments needs 'gaussian' (a mixture is solved "
                                  f"one component at a time)")
        if not (np.isfinite(residual_std) and residual_std > 0):
            raise ValueError(f"residual_std must be finite and positive, got {residual_std}")
        mixture = prior.gaussian_mixture()
        mu = np.asarray(mixture.means[0], dtype=np.float64)
        covariance = np.asarray(mixture.covariances[0], dtype=np.float64)
        q, r = np.linalg.qr(np.asarray(prior.basis_, dtype=np.float64))
        covariance_q = r @ covariance @ r.T
        # In the eigenbasis of S_Q, C's eigenvalues are l / (s^2 (l + s^2)): computed so,
        # not as the difference s^-2 - 1/(l + s^2), which cancels for the small modes.
        values, vectors = np.linalg.eigh(0.5 * (covariance_q + covariance_q.T))
        values = np.maximum(values, np.finfo(float).tiny)
        s2 = residual_std ** 2
        c_values = values / (s2 * (values + s2))
        c = (vectors * c_values) @ vectors.T
        c_inverse = (vectors / c_values) @ vectors.T
        in_span = (vectors / (values + s2)) @ vectors.T
        log_det = float(np.sum(np.log(values + s2)) + (q.shape[0] - q.shape[1]) * np.log(s2))
        return cls(prior.mean_ + prior.basis_ @ mu, q, c, float(residual_std), c_inverse,
                   in_span, log_det, float(np.sum(np.log(c_values))))

    def log_normaliser(self) -> float:
        """``-log det(covariance) / 2``: the log density's constant without its
        ``-D/2 log 2 pi`` (which a Laplace evidence's integral cancels)."""
        return -0.5 * self.log_det_covariance

    def log_det_curvature(self, blocks: np.ndarray) -> np.ndarray:
        """``log det(s^-2 I + G - Q C Q^T)`` per row, ``G`` block diagonal given by its
        blocks ``(N, L, b, b)``: the determinant lemma, ``log det A + log det C +
        log det(C^-1 - Q^T A^-1 Q)`` with ``A = G + s^-2 I``, in block solves and one
        ``K x K`` determinant (the dense ``D x D`` one would cost ``D^3`` a segment)."""
        n, length, width, _ = blocks.shape
        k = self.q.shape[1]
        a = blocks + np.eye(width) / self.residual_std ** 2
        chol = np.linalg.cholesky(a)
        log_det_a = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=2, axis2=3)), axis=(1, 2))
        a_inv_q = np.linalg.solve(a, np.broadcast_to(self.q.reshape(length, width, k),
                                                     (n, length, width, k)))
        middle = self.c_inverse[None] - self.q.T @ a_inv_q.reshape(n, -1, k)
        return log_det_a + self.log_det_c + np.linalg.slogdet(middle)[1]

    def _split(self, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.atleast_2d(segments) - self.centre
        projected = d @ self.q
        return d - projected @ self.q.T, projected

    def energy(self, segments: np.ndarray) -> np.ndarray:
        """``(x - centre)^T P (x - centre) / 2`` per row (the constant left out), as
        ``|d_perp|^2 / s^2 + p^T (S_Q + s^2 I)^-1 p`` (no cancellation within the span)."""
        perpendicular, projected = self._split(segments)
        return 0.5 * (np.sum(perpendicular ** 2, axis=1) / self.residual_std ** 2
                      + np.einsum("nk,kl,nl->n", projected, self.in_span, projected))

    def gradient(self, segments: np.ndarray) -> np.ndarray:
        perpendicular, projected = self._split(segments)
        return perpendicular / self.residual_std ** 2 + projected @ self.in_span @ self.q.T

    def solve_inplace(self, diagonal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """``(B - Q C Q^T)^-1 rhs`` per row, ``B`` block diagonal given by its blocks
        ``diagonal (N, L, b, b)`` (``s^-2 I`` and any damping included; overwritten), ``rhs
        (N, D)``.

        By Woodbury: ``B^-1 rhs + B^-1 Q (C^-1 - Q^T B^-1 Q)^-1 Q^T B^-1 rhs``; the middle
        matrix is positive definite whenever the whole is (``Q^T B^-1 Q <= s^2 I < C^-1``).
        Many rows are split over two threads (numpy's batched solves release the GIL; the
        rows are independent problems).
        """
        n = len(diagonal)
        if n < PARALLEL_ROWS:
            return self._solve(diagonal, rhs)
        half = n // 2
        parts = list(_pool().map(self._solve, (diagonal[:half], diagonal[half:]),
                                 (rhs[:half], rhs[half:])))
        return np.concatenate(parts)

    def _solve(self, diagonal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        n, length, width, _ = diagonal.shape
        k = self.q.shape[1]
        stacked = np.empty((n, length, width, 1 + k))
        stacked[..., 0] = rhs.reshape(n, length, width)
        stacked[..., 1:] = self.q.reshape(length, width, k)
        solved = np.linalg.solve(diagonal, stacked)                      # (N, L, b, 1 + K)
        first = solved[..., 0].reshape(n, -1)                            # B^-1 rhs
        b_inv_q = solved[..., 1:].reshape(n, -1, k)                      # B^-1 Q
        middle = self.c_inverse[None] - self.q.T @ b_inv_q
        correction = np.linalg.solve(middle, (first @ self.q)[..., None])
        return first + (b_inv_q @ correction)[..., 0]

    def rank_k_quadratic(self, step: np.ndarray) -> np.ndarray:
        """``step^T Q C Q^T step`` per row: what the prior's precision takes away from
        ``s^-2 |step|^2``."""
        projected = step @ self.q
        return np.einsum("nk,kl,nl->n", projected, self.c, projected)
