"""Prior ``pca_gaussian``: the paper's Gaussian over PCA coefficients of motion segments.

The basis is :class:`bayesmotion.PcaBasis` (the thin SVD of the centred training segments,
K modes kept); the coefficients are Gaussian with the modes' variances ``s_k^2 / (N - 1)``.
``partial_fit`` gets the same prior from a stream of chunks, for training sets too large to
stack. With ``residual`` it is probabilistic PCA (Tipping and Bishop, 1999): the ``D - K``
directions the modes leave out get one variance, the mean the training segments have there
(the maximum-likelihood ``sigma^2``), so the covariance is ``W W^T + sigma^2 I`` with the ML
``W``; its basis is then complete (``D`` columns: the modes, then an orthonormal basis of
the rest), which every solver takes as it is, the closed form still exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np
import scipy.linalg

from bayesmotion import PcaBasis, PluginConfig, Prior, hookimpl, number
from bayesmotion.inference.free_position import centred, translation_modes
from bayesmotion.inference.mode_gaussian import ModeGaussian


@dataclass
class PcaGaussianConfig(PluginConfig):
    # K, the number of basis motions kept (the paper used 50) ...
    n_components: Optional[int] = number(50, ge=1, le=100_000)
    # ... or, when set, the smallest K that explains this fraction of the variance.
    explained_variance: Optional[float] = number(None, gt=0, le=1)
    # The figure may stand anywhere: each training segment is centred on its own centroid
    # and the segment's position gets an isotropic Gaussian of this standard deviation
    # (metres, per axis) as three more coefficients (bayesmotion.inference.free_position),
    # so a figure far from where the training clips were recorded (a calibrated camera's
    # world) costs the prior nothing. null: the position is learnt with the rest (the
    # paper's prior).
    translation_std: Optional[float] = number(None, gt=0, le=1e4)
    # Probabilistic PCA: the directions the K modes leave out get the training segments'
    # mean variance there instead of none, so a motion outside the modes is unlikely rather
    # than impossible. The prior then has D coefficients (slower iterative solves).
    residual: bool = False


class PcaGaussianPrior(ModeGaussian, Prior):
    """Gaussian prior over the coefficients of a PCA basis of motion segments.

    Learnt state: the basis's (``mean_ (D,)``, ``basis_ (D, K)``, ``variances_ (K,)``,
    ``singular_values_ (min(N, D),)``, ``explained_variance_ratio_``, ``n_samples_``),
    ``pca_`` (the :class:`bayesmotion.PcaBasis` itself) and ``accumulator_`` (the running
    mean and ``D x D`` scatter after :meth:`partial_fit`, else ``None``).
    Fitted at once (:meth:`fit`, the SVD) or from a stream of chunks (:meth:`partial_fit`,
    capability ``"partial_fit"``).
    """

    name: ClassVar[str] = "pca_gaussian"
    Config: ClassVar[type] = PcaGaussianConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian", "gaussian_mixture", "sampling", "density", "gradient", "casadi",
         "partial_fit"})

    def fit(self, segments: np.ndarray, rng: np.random.Generator | None = None
            ) -> "PcaGaussianPrior":
        """The thin SVD of the centred training segments ``(N, D)``
        (:meth:`bayesmotion.PcaBasis.fit`); returns ``self``. Discards the running
        statistics of any earlier :meth:`partial_fit` calls."""
        self.pca_ = self._basis().fit(self._centred(segments))
        return self._take(self.pca_)

    def partial_fit(self, segments: np.ndarray, rng: np.random.Generator | None = None
                    ) -> "PcaGaussianPrior":
        """Add a chunk of training segments ``(n, D)`` and refit from every segment seen so
        far, as :meth:`fit` would on them stacked (:meth:`bayesmotion.PcaBasis.partial_fit`
        says how, what it refuses, and its numerical caveat); returns ``self``."""
        if getattr(self, "pca_", None) is None:
            self.pca_ = self._basis()
        # Kept before the call: a call refused for too few segments keeps its chunk.
        return self._take(self.pca_.partial_fit(self._centred(segments)))

    def _basis(self) -> PcaBasis:
        return PcaBasis(self.config.n_components, self.config.explained_variance, key="prior")

    def _centred(self, segments: np.ndarray) -> np.ndarray:
        """The segments less their centroids when the position is free (translation_std)."""
        return segments if self.config.translation_std is None else centred(segments)

    def _take(self, pca: PcaBasis) -> "PcaGaussianPrior":
        for name, value in pca.state().items():
            setattr(self, name, value)
        self.accumulator_ = pca.accumulator_
        if self.config.translation_std is not None:
            # The position as three more modes (bayesmotion.inference.free_position).
            moves, variances = translation_modes(self.basis_.shape[0],
                                                 self.config.translation_std)
            self.basis_ = np.hstack([self.basis_, moves])
            self.variances_ = np.concatenate([self.variances_, variances])
        self.residual_variance_ = None
        if self.config.residual:
            self._add_residual(pca)
        return self

    def _add_residual(self, pca: PcaBasis) -> None:
        """The complement of the basis as more modes of one variance: the mean of the
        sample covariance's eigenvalues left out (Tipping and Bishop's ML ``sigma^2``)."""
        n_samples = int(pca.n_samples_)
        eigenvalues = np.asarray(pca.singular_values_, dtype=np.float64) ** 2 / max(
            n_samples - 1, 1)
        kept = int(pca.basis_.shape[1])
        complement = scipy.linalg.null_space(self.basis_.T)
        if complement.shape[1] == 0:
            return
        # Eigenvalues past the data's rank are zero: the mean is over every direction left.
        variance = float(eigenvalues[kept:].sum() / complement.shape[1])
        variance = max(variance, 1e-12 * float(np.max(self.variances_)))
        self.residual_variance_ = variance
        self.basis_ = np.hstack([self.basis_, complement])
        self.variances_ = np.concatenate([self.variances_,
                                          np.full(complement.shape[1], variance)])

    def learnt_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"variances": self.variances_, "singular_values": self.singular_values_}
        if self.residual_variance_ is not None:
            arrays["residual_variance"] = np.array([self.residual_variance_])
        return arrays

    def casadi_energy(self, coeffs):
        import casadi

        return 0.5 * casadi.sumsqr(coeffs / casadi.DM(np.sqrt(self.variances_)))


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [PcaGaussianPrior]
