"""Prior ``pca_gaussian``: the paper's Gaussian over PCA coefficients of motion segments.

Stack the N training segments, subtract their mean, take the thin SVD
``X - m = U S V^T`` and keep K columns of U (the basis motions); the coefficients are
Gaussian with variances ``s_k^2 / (N - 1)`` (DESIGN section 1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from framework.errors import ConfigError
from framework.hookspecs import hookimpl
from framework.interfaces import GaussianMixture, PluginConfig, Prior

log = logging.getLogger(__name__)

# Modes whose variance is below this fraction of the largest are numerically absent.
RANK_TOLERANCE = 1e-12


@dataclass
class PcaGaussianConfig(PluginConfig):
    # K, the number of basis motions kept (the paper used 50) ...
    n_components: Optional[int] = 50
    # ... or, when set, the smallest K that explains this fraction of the variance.
    explained_variance: Optional[float] = None


class PcaGaussianPrior(Prior):
    """Gaussian prior over the coefficients of a PCA basis of motion segments."""

    name: ClassVar[str] = "pca_gaussian"
    Config: ClassVar[type] = PcaGaussianConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian", "gaussian_mixture", "sampling", "density", "gradient", "casadi"})

    def fit(self, segments: np.ndarray, rng: np.random.Generator | None = None
            ) -> "PcaGaussianPrior":
        segments = np.asarray(segments, dtype=np.float64)
        n_samples, dim = segments.shape
        if n_samples < 2:
            raise ConfigError("segments", f"the prior needs at least 2 training segments, "
                                          f"got {n_samples}")
        self.mean_ = segments.mean(axis=0)
        _, singular_values, vt = np.linalg.svd(segments - self.mean_, full_matrices=False)
        variances = singular_values**2 / (n_samples - 1)
        if not variances[0] > 0:
            raise ConfigError("segments", f"the {n_samples} training segments are all the "
                                          f"same; a prior needs varied motion")
        self.singular_values_ = singular_values
        self.explained_variance_ratio_ = variances / variances.sum()
        rank = int(np.sum(variances > RANK_TOLERANCE * variances[0]))
        k = self._choose_k(rank, n_samples, dim)
        self.basis_ = vt[:k].T.copy()
        self.variances_ = variances[:k].copy()
        self.n_samples_ = n_samples
        log.debug("pca_gaussian: K=%d of rank %d, %.1f%% of the variance", k, rank,
                  100 * self.explained_variance_ratio_[:k].sum())
        return self

    def _choose_k(self, rank: int, n_samples: int, dim: int) -> int:
        cfg = self.config
        if cfg.explained_variance is not None:
            if not 0 < cfg.explained_variance <= 1:
                raise ConfigError("prior.explained_variance",
                                  f"must be in (0, 1], got {cfg.explained_variance}")
            cumulative = np.cumsum(self.explained_variance_ratio_[:rank])
            return int(min(np.searchsorted(cumulative, cfg.explained_variance - 1e-12) + 1,
                           rank))
        if cfg.n_components is None:
            raise ConfigError("prior.n_components",
                              "set n_components or explained_variance")
        if cfg.n_components < 1:
            raise ConfigError("prior.n_components", f"must be at least 1, got "
                                                    f"{cfg.n_components}")
        if cfg.n_components > rank:
            raise ConfigError(
                "prior.n_components",
                f"K={cfg.n_components} is more than the training data allows: {n_samples} "
                f"segments of dimension {dim} have rank {rank} (at most N-1 = "
                f"{n_samples - 1}); use prior.n_components<={rank} or "
                f"prior.explained_variance")
        return int(cfg.n_components)

    def log_density(self, coeffs: np.ndarray) -> np.ndarray:
        coeffs = np.atleast_2d(coeffs)
        return -0.5 * (np.sum(coeffs**2 / self.variances_, axis=1)
                       + np.sum(np.log(2 * np.pi * self.variances_)))

    def energy(self, coeffs: np.ndarray) -> np.ndarray:
        """``alpha^T Lam^-1 alpha / 2``, the prior term of paper Eq. 7."""
        return 0.5 * np.sum(np.atleast_2d(coeffs) ** 2 / self.variances_, axis=1)

    def energy_gradient(self, coeffs: np.ndarray) -> np.ndarray:
        return np.atleast_2d(coeffs) / self.variances_

    def casadi_energy(self, coeffs):
        import casadi

        return 0.5 * casadi.sumsqr(coeffs / casadi.DM(np.sqrt(self.variances_)))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.standard_normal((n, self.n_components)) * np.sqrt(self.variances_)

    def gaussian_mixture(self) -> GaussianMixture:
        k = self.n_components
        return GaussianMixture(np.ones(1), np.zeros((1, k)), np.diag(self.variances_)[None])


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [PcaGaussianPrior]
