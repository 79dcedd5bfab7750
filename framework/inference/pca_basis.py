"""A PCA basis of motion segments: the mean, the basis motions and their variances.

Both Gaussian priors of the paper's kind stand on it (the PCA Gaussian directly, a mixture
on its coefficients), and a third party's prior can too, so it is the framework's rather
than one plugin's. Stack the N training segments, subtract their mean, take the thin SVD
``X - m = U S V^T`` and keep K columns of V (the basis motions); the coefficients have
variances ``s_k^2 / (N - 1)`` (docs/math.md). :meth:`PcaBasis.partial_fit` gets the same
basis from a stream of chunks through the running mean and scatter
(:mod:`bayesmotion.inference.streaming_pca`), for training sets too large to stack.
"""

from __future__ import annotations

import logging

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.inference.streaming_pca import ScatterAccumulator

log = logging.getLogger(__name__)

#: Modes whose variance is below this fraction of the largest are numerically absent.
RANK_TOLERANCE = 1e-12


def explained_variance_ratio(singular_values: np.ndarray) -> np.ndarray:
    """Each mode's share of the centred segments' variance, from their singular values."""
    squares = np.asarray(singular_values, dtype=np.float64) ** 2
    return squares / squares.sum()


class PcaBasis:
    """The PCA of training segments ``(N, D)``, keeping K modes.

    K is ``n_components``, or, when ``explained_variance`` is given, the smallest K that
    explains that fraction of the variance. ``key`` is the config key the choice came
    from, named in the errors (``prior.n_components`` for a prior's own options).

    Learnt state: ``mean_ (D,)``, ``basis_ (D, K)``, ``variances_ (K,)``,
    ``singular_values_ (min(N, D),)``, ``explained_variance_ratio_``, ``n_samples_``; after
    :meth:`partial_fit` also ``accumulator_`` (the running mean and ``D x D`` scatter;
    ``None`` after :meth:`fit`).
    """

    def __init__(self, n_components: int | None = None,
                 explained_variance: float | None = None, key: str = "prior") -> None:
        self.n_components = n_components
        self.explained_variance = explained_variance
        self.key = key

    def fit(self, segments: np.ndarray) -> "PcaBasis":
        """The thin SVD of the centred training segments ``(N, D)``; returns ``self``.

        Discards the running statistics of any earlier :meth:`partial_fit` calls.
        """
        segments = np.asarray(segments, dtype=np.float64)
        n_samples, _ = segments.shape
        if n_samples < 2:
            raise ConfigError("segments", f"the prior needs at least 2 training segments, "
                                          f"got {n_samples}")
        mean = segments.mean(axis=0)
        _, singular_values, vt = np.linalg.svd(segments - mean, full_matrices=False)
        self.accumulator_ = None
        return self._set_fitted_state(mean, singular_values, vt.T, n_samples)

    def partial_fit(self, segments: np.ndarray) -> "PcaBasis":
        """Add a chunk of training segments ``(n, D)`` to the running mean and scatter
        (:class:`~bayesmotion.inference.streaming_pca.ScatterAccumulator`: centred chunk
        statistics merged by Chan, Golub and LeVeque's pairwise update, never raw sums of
        squares) and refit from them; returns ``self``.

        After every call the basis is fitted on every segment seen so far, as :meth:`fit`
        would be on them stacked (the same attributes, the same choice of K, the same
        errors: a fixed K needs more segments seen than K; a call refused for that keeps
        its chunk, so the next one can succeed), like scikit-learn's ``IncrementalPCA``.
        A chunk of another D, an empty one, or one with NaN or infinite values is refused
        (``ValueError``) and leaves the state as it was. :meth:`fit` keeps no scatter, so
        ``partial_fit`` after ``fit`` is refused rather than silently forgetting the data.

        Memory is ``D^2`` numbers whatever the number of segments; each call costs one
        eigendecomposition of the ``D x D`` scatter besides the chunk's ``n D^2``, so
        chunks of many thousands of rows amortise it. Axes come with their
        largest-magnitude entry positive (:meth:`fit` keeps the SVD's signs).

        Numerical caveat: the eigendecomposition of the scatter ``(X - m)^T (X - m)``
        squares the condition number that the SVD of ``X - m`` works with. A variance
        ``v_k`` comes out with an absolute error of about ``eps * v_1`` (the SVD: about
        ``eps * sqrt(v_1 v_k)``), so modes below about ``1e-8 v_1`` lose relative
        accuracy, and modes below the rank tolerance (``1e-12 v_1``) are counted as absent
        by both. On the embedded clips (K = 50 modes over 3.3 decades of variance) the
        two agree to about 1e-13 (tests/test_streaming_prior.py checks 1e-8).
        """
        chunk = np.asarray(segments, dtype=np.float64)
        accumulator = getattr(self, "accumulator_", None)
        if accumulator is None and hasattr(self, "mean_"):
            raise ValueError(
                "the basis was fitted by fit(), which keeps no running scatter, so "
                "partial_fit cannot continue it: stream every chunk through partial_fit "
                "from the start, or fit() on all the segments")
        if chunk.ndim != 2 or len(chunk) == 0:
            raise ValueError(f"partial_fit needs a chunk of segments (n, D) with n >= 1, got "
                             f"shape {chunk.shape}")
        if accumulator is None:
            accumulator = ScatterAccumulator(chunk.shape[1])
        accumulator.update(chunk)    # refuses a chunk of another D or with NaN / inf
        self.accumulator_ = accumulator
        n_samples = accumulator.count
        if n_samples < 2:
            raise ConfigError("segments", f"the prior needs at least 2 training segments, "
                                          f"got {n_samples} so far")
        variances, axes = accumulator.principal_axes()
        kept = min(n_samples, accumulator.dim)     # the thin SVD's number of values
        return self._set_fitted_state(accumulator.mean.copy(),
                                      np.sqrt(variances[:kept] * (n_samples - 1)),
                                      axes[:, :kept], n_samples)

    def _set_fitted_state(self, mean: np.ndarray, singular_values: np.ndarray,
                          axes: np.ndarray, n_samples: int) -> "PcaBasis":
        """The fitted state from the mean ``(D,)``, the singular values ``(r,)`` of the
        centred segments in decreasing order and their principal axes ``(D, r)`` as
        columns; shared by :meth:`fit` (from the SVD) and :meth:`partial_fit` (from the
        scatter's eigendecomposition): the variances, K, the basis, the spectrum."""
        dim = len(mean)
        variances = singular_values**2 / (n_samples - 1)
        if not variances[0] > 0:
            raise ConfigError("segments", f"the {n_samples} training segments are all the "
                                          f"same; a prior needs varied motion")
        self.mean_ = mean
        self.singular_values_ = singular_values
        self.explained_variance_ratio_ = explained_variance_ratio(singular_values)
        rank = int(np.sum(variances > RANK_TOLERANCE * variances[0]))
        k = self._choose_k(rank, n_samples, dim)
        self.basis_ = axes[:, :k].copy()
        self.variances_ = variances[:k].copy()
        self.n_samples_ = n_samples
        log.debug("PCA basis: K=%d of rank %d, %.1f%% of the variance", k, rank,
                  100 * self.explained_variance_ratio_[:k].sum())
        return self

    def _choose_k(self, rank: int, n_samples: int, dim: int) -> int:
        if self.explained_variance is not None:
            cumulative = np.cumsum(self.explained_variance_ratio_[:rank])
            return int(min(np.searchsorted(cumulative, self.explained_variance - 1e-12) + 1,
                           rank))
        key = f"{self.key}.n_components"
        if self.n_components is None:
            raise ConfigError(key, "set n_components or explained_variance")
        if self.n_components > rank:
            raise ConfigError(
                key,
                f"K={self.n_components} is more than the training data allows: {n_samples} "
                f"segments of dimension {dim} have rank {rank} (at most N-1 = "
                f"{n_samples - 1}); use {key}<={rank} or {self.key}.explained_variance")
        return int(self.n_components)

    def state(self) -> dict[str, np.ndarray | int]:
        """The learnt attributes by name, for a prior that exposes them as its own."""
        return {name: getattr(self, name) for name in
                ("mean_", "basis_", "variances_", "singular_values_",
                 "explained_variance_ratio_", "n_samples_")}
