"""The PCA prior's statistics from a stream of segments, without holding them all.

Why: the full CMU database cut into segments is millions of rows of D = L * M * 3 values;
the batch fit's SVD needs them all in memory at once. The mean and the scatter
``sum (x - m)(x - m)^T`` need only ``D + D^2`` numbers, accumulated chunk by chunk and
merged exactly (Chan, Golub and LeVeque's pairwise update, stable where a running sum of
squares would cancel); the basis and variances are then the eigendecomposition of the
scatter, as the SVD gives them: ``X - m = U S V^T`` has ``V`` for eigenvectors and ``S^2``
for eigenvalues of the scatter. The scatter squares the condition number that the SVD works
with, so a variance is found to about ``eps`` times the largest (the SVD: ``eps`` times the
geometric mean of the two); :meth:`bayesmotion.inference.pca_basis.PcaBasis.partial_fit` says
what that means for a prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ScatterAccumulator:
    """Running count, mean ``(D,)`` and scatter ``(D, D)`` of the rows seen so far."""

    dim: int
    count: int = 0
    mean: np.ndarray = field(init=False)
    scatter: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.mean = np.zeros(self.dim)
        self.scatter = np.zeros((self.dim, self.dim))

    def update(self, chunk: np.ndarray) -> "ScatterAccumulator":
        """Add the rows of ``chunk (n, D)``; returns ``self``."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != self.dim:
            raise ValueError(f"a chunk must be (n, {self.dim}), got shape {chunk.shape}")
        if not np.all(np.isfinite(chunk)):
            raise ValueError("a chunk holds NaN or infinite values; leave incomplete "
                             "segments out before accumulating")
        n = len(chunk)
        if n == 0:
            return self
        chunk_mean = chunk.mean(axis=0)
        centred = chunk - chunk_mean
        chunk_scatter = centred.T @ centred
        total = self.count + n
        delta = chunk_mean - self.mean
        self.scatter += chunk_scatter + np.outer(delta, delta) * (self.count * n / total)
        self.mean += delta * (n / total)
        self.count = total
        return self

    def principal_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Variances ``(D,)`` (descending, scatter eigenvalues over N - 1) and the axes
        ``(D, D)`` as columns, each with its largest-magnitude entry positive."""
        if self.count < 2:
            raise ValueError(f"needs at least 2 rows, got {self.count}")
        eigenvalues, vectors = np.linalg.eigh(0.5 * (self.scatter + self.scatter.T))
        order = np.argsort(eigenvalues)[::-1]
        eigenvalues, vectors = np.clip(eigenvalues[order], 0.0, None), vectors[:, order]
        signs = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(self.dim)])
        return eigenvalues / (self.count - 1), vectors * np.where(signs == 0, 1.0, signs)
