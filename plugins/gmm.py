"""Prior ``gmm``: a mixture of Gaussians over the PCA coefficients of motion segments.

``p(alpha) = sum_c pi_c N(alpha; mu_c, Sig_c)`` (docs/math.md, "The mixture prior"). The
basis is a :class:`bayesmotion.PcaBasis`, as the ``pca_gaussian`` prior's, so ``mean_``,
``basis_``, ``variances_``, ``singular_values_`` and ``explained_variance_ratio_`` mean the
same as there; the mixture is then fitted on the training coefficients by scikit-learn's
:class:`~sklearn.mixture.GaussianMixture` (EM with k-means initialisation).

Whitening. The PCA coefficients have very different scales (the variances ``lambda_k`` of a
motion basis span several decades), while scikit-learn's ``reg_covar`` adds one absolute
number to every diagonal entry and its k-means initialisation measures plain Euclidean
distances. So EM runs on the whitened coefficients ``z = alpha / sqrt(lambda)`` (unit
variance per mode over the training set), and the mixture is mapped back exactly:
``mu_c = sqrt(lambda) * mu_c^z``, ``Sig_c = D Sig_c^z D`` with ``D = diag(sqrt(lambda))``.
Consequences, all deliberate:

* ``reg_covar`` is what scikit-learn receives, unchanged; in coefficient space it adds
  ``reg_covar * lambda_k`` to the k-th diagonal entry of every component's covariance, i.e. it
  is relative to each mode's variance (the default 1e-6 is a millionth of it).
* ``covariance_type`` constrains the whitened covariances: ``diag`` and ``tied`` mean the same
  in both spaces; ``spherical`` means ``Sig_c = s_c^2 diag(lambda)`` (each component a scaled
  copy of the PCA Gaussian's shape), not ``s_c^2 I``, which would be meaningless across
  modes whose scales differ by orders of magnitude.
* The densities differ by the Jacobian: ``log p(alpha) = log p_z(alpha / sqrt(lambda)) -
  sum_k log sqrt(lambda_k)``; BIC values are reported in coefficient space (the same
  constant shift for every number of components, so the choice is unaffected).

Whatever ``covariance_type``, the learnt ``covariances_`` are full ``(C, K, K)`` matrices, so
solvers need only one code path. ``estimate`` does not change the fit: it tells the solvers
which point estimate to report from the (exact, mixture) posterior.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum
from typing import ClassVar, Optional

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from bayesmotion import (
    ConfigError,
    GaussianMixture,
    PcaBasis,
    PluginConfig,
    Prior,
    hookimpl,
    number,
    option,
)
from bayesmotion.inference.free_position import centred, translation_modes

log = logging.getLogger(__name__)

LOG_2PI = float(np.log(2.0 * np.pi))


class CovarianceType(str, Enum):
    """The constraint on each component's (whitened) covariance, scikit-learn's names:
    ``full`` (one full matrix per component), ``tied`` (one full matrix shared),
    ``diag`` (diagonal per component), ``spherical`` (a multiple of the PCA variances)."""

    full = "full"
    tied = "tied"
    diag = "diag"
    spherical = "spherical"


class MixtureEstimate(str, Enum):
    """Which point estimate a solver reports from the mixture posterior: ``map`` the mean
    of the heaviest posterior component (one coherent motion, MAP-like), ``mmse`` the
    posterior mixture mean (least squared error, but may average two depth-flipped poses)."""

    map = "map"
    mmse = "mmse"


@dataclass
class GmmConfig(PluginConfig):
    # K, the number of basis motions kept (as pca_gaussian's) ...
    n_components: Optional[int] = number(20, ge=1, le=100_000)
    # ... or, when set, the smallest K that explains this fraction of the variance.
    explained_variance: Optional[float] = number(None, gt=0, le=1)
    # C, the number of mixture components (ignored when select_by_bic is true).
    mixture_components: int = number(3, ge=1, le=1000)
    covariance_type: CovarianceType = CovarianceType.full
    # Passed unchanged to scikit-learn, which fits on whitened coefficients: in coefficient
    # space it adds reg_covar * lambda_k to the k-th diagonal entry of every covariance.
    reg_covar: float = number(1e-6, ge=0, le=1e6)
    # Seed of scikit-learn's k-means initialisation; the fit depends only on data and seed.
    seed: int = number(0, ge=0, lt=2 ** 32)
    # EM restarts (the best lower bound is kept) and iterations per restart.
    n_init: int = number(1, ge=1, le=1000)
    max_iter: int = number(100, ge=1, le=1_000_000)
    # Choose C in 1..max_mixture_components by the lowest BIC on the training coefficients.
    select_by_bic: bool = False
    max_mixture_components: int = number(8, ge=1, le=1000)
    # The point estimate solvers report: map (heaviest posterior component) or mmse.
    estimate: MixtureEstimate = MixtureEstimate.map
    # The figure may stand anywhere (as pca_gaussian's): the mixture is fitted to centred
    # segments and every component gets the same three position coefficients, an
    # isotropic Gaussian of this standard deviation (metres). null: learnt with the rest.
    translation_std: Optional[float] = number(None, gt=0, le=1e4)


class GmmPrior(Prior):
    """Gaussian mixture prior over the coefficients of a PCA basis of motion segments.

    Learnt state: the PCA basis (``mean_ (D,)``, ``basis_ (D, K)``, ``variances_ (K,)``,
    ``singular_values_``, ``explained_variance_ratio_``) and the mixture (``weights_ (C,)``,
    ``means_ (C, K)``, ``covariances_ (C, K, K)``, always full), plus ``mixture_components_``
    (C), ``bic_`` (BIC per C = 1..max when ``select_by_bic``, else the one fitted C's),
    ``converged_``, ``n_iter_`` and ``lower_bound_`` from scikit-learn.
    """

    name: ClassVar[str] = "gmm"
    Config: ClassVar[type] = GmmConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian_mixture", "sampling", "density", "gradient", "casadi"})

    # ---------------------------------------------------------------- fitting
    def fit(self, segments: np.ndarray, rng: np.random.Generator | None = None) -> "GmmPrior":
        """PCA basis, then EM on the whitened coefficients.

        ``rng`` is not consumed: EM's initialisation is seeded by ``config.seed``, so the
        prior does not shift the run's other random streams and a refit is identical.
        """
        cfg = self.config
        covariance_type = option(CovarianceType, cfg.covariance_type, "prior.covariance_type")
        option(MixtureEstimate, cfg.estimate, "prior.estimate")

        if cfg.translation_std is not None:
            segments = centred(segments)
        pca = PcaBasis(cfg.n_components, cfg.explained_variance, key="prior").fit(segments)
        for name, value in pca.state().items():
            setattr(self, name, value)
        n_samples = pca.n_samples_
        scale = np.sqrt(self.variances_)
        whitened = self.encode(segments) / scale
        # log|d alpha / d z|: converts whitened log-likelihoods to coefficient space.
        log_jacobian = float(np.sum(np.log(scale)))

        if cfg.select_by_bic:
            candidates = self._checked_count(cfg.max_mixture_components,
                                             "prior.max_mixture_components", n_samples)
            fits = [self._em(c, covariance_type, whitened) for c in range(1, candidates + 1)]
            bic = np.array([m.bic(whitened) for m in fits]) + 2 * n_samples * log_jacobian
            best = int(np.argmin(bic))
            model = fits[best]
            log.info("gmm: BIC chose C=%d of 1..%d (BIC %s)", best + 1, candidates,
                     np.array2string(bic, precision=1))
        else:
            count = self._checked_count(cfg.mixture_components, "prior.mixture_components",
                                        n_samples)
            model = self._em(count, covariance_type, whitened)
            bic = np.array([model.bic(whitened) + 2 * n_samples * log_jacobian])
        self.bic_ = bic
        self.mixture_components_ = int(model.n_components)
        self.converged_ = bool(model.converged_)
        self.n_iter_ = int(model.n_iter_)
        self.lower_bound_ = float(model.lower_bound_) - log_jacobian
        if not self.converged_:
            log.warning("gmm: EM did not converge in %d iterations (C=%d, K=%d); raise "
                        "prior.max_iter", cfg.max_iter, self.mixture_components_,
                        self.n_components)

        k = whitened.shape[1]
        starved = np.flatnonzero(model.weights_ * n_samples < k + 1)
        if covariance_type is CovarianceType.full and len(starved):
            # Fewer than K + 1 segments cannot determine a full K x K covariance: such a
            # component is held up only by reg_covar and its density is spuriously sharp.
            log.warning("gmm: component(s) %s carry fewer than K+1=%d of the %d training "
                        "segments; their covariance rests on reg_covar. Lower K or C, or "
                        "use covariance_type=diag", starved.tolist(), k + 1, n_samples)
        whitened_cov = _full_covariances(model, covariance_type, k)
        self.weights_ = np.asarray(model.weights_, dtype=np.float64).copy()
        self.means_ = model.means_ * scale
        self.covariances_ = whitened_cov * np.outer(scale, scale)
        if cfg.translation_std is not None:
            self._add_position(float(cfg.translation_std))
        self._factorise()
        log.debug("gmm: C=%d components (%s) on K=%d coefficients, weights %s",
                  self.mixture_components_, covariance_type.value, self.n_components,
                  np.array2string(self.weights_, precision=3))
        return self

    def _add_position(self, std: float) -> None:
        """Three position coefficients (bayesmotion.inference.free_position), the same
        zero-mean Gaussian in every component."""
        moves, variances = translation_modes(self.basis_.shape[0], std)
        count, k = self.means_.shape
        self.basis_ = np.hstack([self.basis_, moves])
        self.variances_ = np.concatenate([self.variances_, variances])
        self.means_ = np.hstack([self.means_, np.zeros((count, 3))])
        covariances = np.zeros((count, k + 3, k + 3))
        covariances[:, :k, :k] = self.covariances_
        covariances[:, k:, k:] = np.diag(variances)
        self.covariances_ = covariances

    @staticmethod
    def _checked_count(count: int, key: str, n_samples: int) -> int:
        if count < 1:
            raise ConfigError(key, f"must be at least 1, got {count}")
        if count > n_samples:
            raise ConfigError(key, f"{count} mixture components need at least as many "
                                   f"training segments, got {n_samples}")
        return int(count)

    def _em(self, count: int, covariance_type: CovarianceType, whitened: np.ndarray):
        from sklearn.mixture import GaussianMixture as SkGaussianMixture

        cfg = self.config
        try:
            return SkGaussianMixture(
                n_components=count, covariance_type=covariance_type.value,
                reg_covar=float(cfg.reg_covar), n_init=int(cfg.n_init),
                max_iter=int(cfg.max_iter), random_state=int(cfg.seed)).fit(whitened)
        except ValueError as exc:
            if "ill-defined empirical covariance" not in str(exc):
                raise
            # A component on too few segments (or on a flat direction) has a singular
            # covariance unless reg_covar keeps it away from zero.
            raise ConfigError(
                "prior.reg_covar", f"{count} components cannot be fitted with reg_covar="
                f"{float(cfg.reg_covar):g}: some covariance is singular; raise reg_covar "
                f"(1e-6 by default), or lower mixture_components or n_components") from None

    def _factorise(self) -> None:
        """Cholesky factors of the whitened covariances, from the public state.

        Everything downstream (density, gradient, CasADi, sampling) uses these, computed in
        the whitened space where the covariances are well-conditioned; deriving them from
        ``weights_``, ``means_``, ``covariances_`` keeps the public state authoritative.
        """
        self._scale = np.sqrt(self.variances_)
        self._log_jacobian = float(np.sum(np.log(self._scale)))
        self._white_means = self.means_ / self._scale
        white_cov = self.covariances_ / np.outer(self._scale, self._scale)
        white_cov = 0.5 * (white_cov + np.swapaxes(white_cov, 1, 2))
        self._white_chol = np.linalg.cholesky(white_cov)                   # (C, K, K) lower
        half_logdet = np.sum(np.log(np.diagonal(self._white_chol, axis1=1, axis2=2)), axis=1)
        k = self.means_.shape[1]
        # log pi_c - log sqrt det(2 pi Sig_c), Sig_c in coefficient space.
        self._log_norm = (np.log(self.weights_) - half_logdet - 0.5 * k * LOG_2PI
                          - self._log_jacobian)

    # ---------------------------------------------------------------- density
    def _component_terms(self, coeffs: np.ndarray, want_gradient: bool = False):
        """``l (N, C)`` the log of ``pi_c N(alpha; mu_c, Sig_c)``; with ``want_gradient``
        also ``Sig_c^-1 (alpha - mu_c)`` as ``(C, N, K)``."""
        z = np.atleast_2d(np.asarray(coeffs, dtype=np.float64)) / self._scale
        terms = np.empty((z.shape[0], len(self.weights_)))
        solved = [] if want_gradient else None
        for c, (mean, chol) in enumerate(zip(self._white_means, self._white_chol)):
            w = solve_triangular(chol, (z - mean).T, lower=True, check_finite=False)
            terms[:, c] = self._log_norm[c] - 0.5 * np.sum(w * w, axis=0)
            if want_gradient:
                v = solve_triangular(chol, w, lower=True, trans="T", check_finite=False)
                solved.append(v.T / self._scale)
        return terms, solved

    def log_density(self, coeffs: np.ndarray) -> np.ndarray:
        """Exact mixture log density, ``logsumexp_c`` of the component terms ``(N,)``."""
        terms, _ = self._component_terms(coeffs)
        return logsumexp(terms, axis=1)

    def responsibilities(self, coeffs: np.ndarray) -> np.ndarray:
        """Posterior component probabilities ``r_c(alpha)`` under the prior alone, ``(N, C)``."""
        terms, _ = self._component_terms(coeffs)
        return np.exp(terms - logsumexp(terms, axis=1, keepdims=True))

    def energy_gradient(self, coeffs: np.ndarray) -> np.ndarray:
        """``dE/dalpha = sum_c r_c(alpha) Sig_c^-1 (alpha - mu_c)``, ``(N, K)``."""
        terms, solved = self._component_terms(coeffs, want_gradient=True)
        resp = np.exp(terms - logsumexp(terms, axis=1, keepdims=True))
        return np.einsum("nc,cnk->nk", resp, np.stack(solved))

    def casadi_energy(self, coeffs):
        """``-log p(alpha)`` of a ``(K, 1)`` CasADi symbol, as a stable log-sum-exp.

        ``-(m + log sum_c exp(l_c - m))`` with ``m = max_c l_c``: exact for any ``m``, and
        its derivative does not depend on ``m``'s (the terms cancel), so AD stays exact.
        The inverse Cholesky factors and normalisers are constants (``casadi.DM``).
        """
        import casadi

        inv_scale = casadi.DM(1.0 / self._scale)
        terms = []
        for c, (mean, chol) in enumerate(zip(self._white_means, self._white_chol)):
            inv_chol = solve_triangular(chol, np.eye(len(mean)), lower=True)
            w = casadi.mtimes(casadi.DM(inv_chol), coeffs * inv_scale - casadi.DM(mean))
            terms.append(float(self._log_norm[c]) - 0.5 * casadi.sumsqr(w))
        if len(terms) == 1:
            return -terms[0]
        stacked = casadi.vertcat(*terms)
        top = casadi.mmax(stacked)
        return -(top + casadi.log(casadi.sum1(casadi.exp(stacked - top))))

    # ---------------------------------------------------------------- sampling
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` draws ``(n, K)``: a component by its weight, then its Gaussian, both from
        ``rng`` only (scikit-learn's ``sample`` would use its own random state)."""
        labels = rng.choice(len(self.weights_), size=n, p=self.weights_)
        white = rng.standard_normal((n, self.n_components))
        for c, (mean, chol) in enumerate(zip(self._white_means, self._white_chol)):
            rows = labels == c      # per component: no (n, K, K) gather of the factors
            white[rows] = mean + white[rows] @ chol.T
        return white * self._scale

    def gaussian_mixture(self) -> GaussianMixture:
        estimate = option(MixtureEstimate, self.config.estimate, "prior.estimate")
        return GaussianMixture(self.weights_, self.means_, self.covariances_, estimate.value)

    def learnt_arrays(self) -> dict[str, np.ndarray]:
        return {"variances": self.variances_, "singular_values": self.singular_values_,
                "mixture_weights": self.weights_, "bic": self.bic_}


def _full_covariances(model, covariance_type: CovarianceType, k: int) -> np.ndarray:
    """scikit-learn's covariances as full ``(C, K, K)`` matrices, whatever the type."""
    count = model.n_components
    cov = np.asarray(model.covariances_, dtype=np.float64)
    if covariance_type is CovarianceType.full:
        return cov.copy()
    if covariance_type is CovarianceType.tied:
        return np.repeat(cov[None], count, axis=0)
    if covariance_type is CovarianceType.diag:
        return cov[:, :, None] * np.eye(k)
    return cov[:, None, None] * np.eye(k)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [GmmPrior]
