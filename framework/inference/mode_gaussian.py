"""The density of PCA-mode coefficients: independent Gaussians of the modes' variances.

Priors that put the paper's Gaussian on the coefficients of K principal modes (of marker
positions, ``pca_gaussian``; of bone directions, ``bone_directions``) share everything
but how the modes are learnt and decoded: this mixin gives them the density, the energy
and its gradient, sampling, the Gaussian for exact solvers and the fewest segments a fit
needs, from the learnt ``variances_ (K,)`` and the config's ``n_components`` and
``explained_variance``.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.interfaces import GaussianMixture


class ModeGaussian:
    """Mixin for a :class:`~bayesmotion.interfaces.Prior` whose coefficients are
    independent, zero-mean Gaussians with variances ``variances_``."""

    variances_: np.ndarray

    def log_density(self, coeffs: np.ndarray) -> np.ndarray:
        coeffs = np.atleast_2d(coeffs)
        return -0.5 * (np.sum(coeffs**2 / self.variances_, axis=1)
                       + np.sum(np.log(2 * np.pi * self.variances_)))

    def energy(self, coeffs: np.ndarray) -> np.ndarray:
        """``alpha^T Lam^-1 alpha / 2``, the prior term of paper Eq. 7."""
        return 0.5 * np.sum(np.atleast_2d(coeffs) ** 2 / self.variances_, axis=1)

    def energy_gradient(self, coeffs: np.ndarray) -> np.ndarray:
        return np.atleast_2d(coeffs) / self.variances_

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.standard_normal((n, len(self.variances_))) * np.sqrt(self.variances_)

    def gaussian_mixture(self) -> GaussianMixture:
        k = len(self.variances_)
        return GaussianMixture(np.ones(1), np.zeros((1, k)), np.diag(self.variances_)[None])

    def min_fit_segments(self) -> int:
        """A fixed K needs K + 1 segments (rank at most N - 1); K by explained variance
        follows the data, so any two do."""
        config = self.config
        fixed = config.explained_variance is None and config.n_components
        return max(2, int(config.n_components) + 1) if fixed else 2
