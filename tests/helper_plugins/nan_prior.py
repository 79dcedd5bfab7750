"""A test plugin: a Gaussian prior whose fit gives a NaN mean (as a prior fitted on bad
numbers would), to check that the run names the prior and fails before writing."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import GaussianMixture, PluginConfig, Prior


@dataclass
class NanPriorConfig(PluginConfig):
    n_components: int = 3


class NanPrior(Prior):
    name: ClassVar[str] = "nan_prior"
    Config: ClassVar[type] = NanPriorConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"gaussian", "gaussian_mixture"})

    def fit(self, segments, rng):
        k = self.config.n_components
        self.mean_ = np.full(segments.shape[1], np.nan)
        self.basis_ = np.eye(segments.shape[1], k)
        self.variances_ = np.ones(k)
        return self

    def gaussian_mixture(self):
        k = self.config.n_components
        return GaussianMixture(np.ones(1), np.zeros((1, k)), np.eye(k)[None])

    def log_density(self, coeffs):
        return -0.5 * np.sum(np.asarray(coeffs) ** 2, axis=1)

    def sample(self, n, rng):
        return rng.standard_normal((n, self.config.n_components))


@hookimpl
def bayesmotion_plugins():
    return [NanPrior]
