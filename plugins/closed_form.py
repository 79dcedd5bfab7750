"""Solver ``closed_form``: the exact posterior mean of paper Eq. 5, batched.

For a mixture prior the posterior is again a mixture, exactly (docs/math.md): each
component gives a Gaussian posterior by Eq. 5/6, weighted by how well it explains the
observations; the estimate is the heaviest component's mean (the prior's ``estimate=map``)
or the mixture mean (``mmse``), and the other one comes along as an alternative.

Every estimate is an affine map of the observed values whose matrix depends only on which
values were observed (and their noise), not on the values: ``y @ M + b``. So a batch of N
segments costs one gain per missing-value pattern (a K x K or R x R factorisation) and then
one matrix product over the segments, chunk by chunk, with every estimate's columns side by
side in ``M`` (each mixture component's posterior mean, the likelihood-only estimate of paper
Fig. 5c, what weighs the components, and a column of ones whose non-finite sum is how NaN or
infinite observations are found without another pass over the data). The chunks bound the
working memory; the product runs at the speed of the BLAS (``benchmarks/closed_form.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import numpy as np
from scipy.special import logsumexp

from bayesmotion.config.checks import number
from bayesmotion.errors import CapabilityError
from bayesmotion.hookspecs import hookimpl
from bayesmotion.inference import linear_gaussian
from bayesmotion.inference.forms import has_heavy_tails
from bayesmotion.inference.linear_gaussian import mask_patterns
from bayesmotion.inference.mixture_components import mixture_estimate
from bayesmotion.interfaces import (
    GaussianMixture,
    Observation,
    ObservationBatch,
    PluginConfig,
    Prior,
    Solution,
    Solver,
)
from bayesmotion.progress import progress_bar
from bayesmotion.segments.cutting import SegmentLayout


class GainForm(str, Enum):
    """``covariance``: Eq. 5 as printed (an R x R solve); ``information``: the K x K form;
    ``auto``: whichever is smaller. Both are exact."""

    auto = "auto"
    covariance = "covariance"
    information = "information"


class Precision(str, Enum):
    """Arithmetic of the product over segments. ``float32`` moves half the bytes and runs
    the BLAS about twice as fast; the estimate then carries float32 rounding, about
    ``R * 6e-8`` of ``|y| @ |gain|`` at worst (values are best near the origin, in metres).
    Gains and evidence are always computed in float64."""

    float64 = "float64"
    float32 = "float32"


@dataclass
class ClosedFormConfig(PluginConfig):
    form: GainForm = GainForm.auto
    # Also return the likelihood-only estimate, pinv(P U) (y - P m), paper Fig. 5c.
    likelihood_only: bool = True
    precision: Precision = Precision.float64
    # Segments per matrix product: the working memory is about chunk_segments x R values;
    # a few thousand rows keep the BLAS at full speed.
    chunk_segments: int = number(4096, ge=1, le=10_000_000)


@dataclass(frozen=True)
class AffineMap:
    """Every estimate for one missing-value pattern: ``values @ matrix + bias``, the
    estimates' columns side by side; ``columns[name]`` says which are whose."""

    matrix: np.ndarray
    bias: np.ndarray
    columns: dict[str, slice]

    def apply(self, values: np.ndarray) -> np.ndarray:
        """``values @ matrix + bias`` in float64, the product in the matrix's precision."""
        if values.dtype != self.matrix.dtype:
            values = values.astype(self.matrix.dtype)
        product = np.asarray(values @ self.matrix, dtype=np.float64)
        product += self.bias
        return product


class _Columns:
    """Collects named blocks of columns for an :class:`AffineMap`."""

    def __init__(self) -> None:
        self.matrices: list[np.ndarray] = []
        self.biases: list[np.ndarray] = []
        self.columns: dict[str, slice] = {}
        self.width = 0

    def add(self, name: str, matrix: np.ndarray, bias: np.ndarray) -> None:
        self.matrices.append(matrix)
        self.biases.append(bias)
        self.columns[name] = slice(self.width, self.width + matrix.shape[1])
        self.width += matrix.shape[1]

    def build(self, dtype: np.dtype) -> AffineMap:
        matrix = np.ascontiguousarray(np.hstack(self.matrices), dtype=dtype)
        return AffineMap(matrix, np.concatenate(self.biases), self.columns)


@dataclass(frozen=True)
class _Component:
    """What weighs one mixture component, from the information ``A^T Sigma^-1 r``."""

    log_weight: float
    mean: np.ndarray
    information_of_mean: np.ndarray   # H mu, with H = A^T Sigma^-1 A
    mean_information_mean: float      # mu^T H mu


class ClosedFormSolver(Solver):
    """Posterior mean (and covariance) for a Gaussian prior and a linear Gaussian observation."""

    name: ClassVar[str] = "closed_form"
    Config: ClassVar[type] = ClosedFormConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"batched", "exact"})
    requires: ClassVar[dict] = {
        "prior": frozenset({"gaussian_mixture"}),
        "observation": frozenset({"linear", "gaussian_noise"}),
    }
    # Eq. 5 is exact only where the segments are linear in the coefficients.
    refuses: ClassVar[dict] = {"prior": frozenset({"nonlinear_decode"})}

    def check(self, observation: Observation) -> None:
        if has_heavy_tails(observation):
            raise CapabilityError(f"the closed form is the posterior of Gaussian noise; "
                                  f"observation '{observation.name}' has heavy-tailed noise: "
                                  f"use solver=gauss_newton or solver=scipy")

    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout) -> Solution:
        self.check(observation)
        projection = observation.matrix(layout)
        mixture = prior.gaussian_mixture()
        design_all = projection @ prior.basis_
        offset_all = projection @ prior.mean_
        out = _Estimates(len(mixture.weights), len(batch), prior.n_components,
                         self.config.likelihood_only)
        if batch.noise_std is None:   # the model's noise on every row: one pattern per mask
            model_noise = observation.noise_std(layout)
            patterns = mask_patterns(batch.mask)
        else:
            model_noise = None
            patterns = mask_patterns(batch.mask, batch.noise_std)
        with progress_bar(len(batch), desc="closed_form", unit="segment") as bar:
            for pattern, rows in patterns:
                columns = np.flatnonzero(pattern)
                noise = model_noise if model_noise is not None else batch.noise_std[rows[0]]
                design, offset = design_all[columns], offset_all[columns]
                noise_var = noise[columns] ** 2
                affine, components = self._affine_map(design, offset, noise_var, mixture,
                                                      out.forms)
                for at, block in self._blocks(batch, rows, columns):
                    estimates = affine.apply(block)
                    if not np.isfinite(estimates[:, affine.columns["finite"]]).all():
                        batch.validate()   # names the first bad value
                    for c in range(len(mixture.weights)):
                        out.means[c, at] = estimates[:, affine.columns[f"component {c}"]]
                    if out.likelihood_only is not None:
                        out.likelihood_only[at] = estimates[:, affine.columns["likelihood_only"]]
                    if len(mixture.weights) > 1:
                        out.log_weights[:, at] = self._log_weights(
                            estimates, affine, components, mixture, design, offset, noise_var,
                            block)
                    bar.update(len(block))
        return self._solution(prior, out, len(patterns))

    def _blocks(self, batch: ObservationBatch, rows: np.ndarray, columns: np.ndarray):
        """``(where, values)`` chunk by chunk: the rows' observed values, ``where`` indexing
        the batch. A view of the batch when every value of every row is observed."""
        every_value = len(columns) == batch.values.shape[1]
        every_row = len(rows) == len(batch)
        step = int(self.config.chunk_segments)
        for start in range(0, len(rows), step):
            stop = min(start + step, len(rows))
            if every_value:
                at = slice(start, stop) if every_row else rows[start:stop]
                yield at, batch.values[at]
            else:
                at = rows[start:stop]
                yield at, batch.values[np.ix_(at, columns)]

    def _affine_map(self, design: np.ndarray, offset: np.ndarray, noise_var: np.ndarray,
                    mixture: GaussianMixture, forms: set[str]
                    ) -> tuple[AffineMap, list[_Component] | None]:
        """Gains of one pattern, as the columns of one affine map of the observed values."""
        blocks = _Columns()
        n_components = len(mixture.weights)
        # Mixture weights from A^T Sigma^-1 r (K more columns) need Sigma^-1; with a
        # noise-free value they are computed from the residuals instead.
        informative = n_components > 1 and bool(np.all(noise_var > 0))
        components: list[_Component] | None = [] if informative else None
        if informative:
            weighted = design / noise_var[:, None]             # Sigma^-1 A
            information = design.T @ weighted                  # H = A^T Sigma^-1 A
        for c in range(n_components):
            mean = mixture.means[c]
            post = linear_gaussian.posterior(design, mixture.covariances[c], noise_var,
                                             GainForm(self.config.form).value)
            forms.add(post.form)
            # mu + G (y - offset - A mu) = y G^T + (mu - G (offset + A mu))
            blocks.add(f"component {c}", post.gain.T, mean - post.gain @ (offset + design @ mean))
            if informative:
                logdet_prior = np.linalg.slogdet(mixture.covariances[c])[1]
                logdet_post = np.linalg.slogdet(post.covariance)[1]
                h_mean = information @ mean
                components.append(_Component(
                    float(np.log(mixture.weights[c]) - 0.5 * (logdet_prior - logdet_post)),
                    mean, h_mean, float(mean @ h_mean)))
        if informative:
            blocks.add("information", weighted, -offset @ weighted)
        if self.config.likelihood_only:
            estimate = linear_gaussian.likelihood_only_matrix(design, noise_var)
            blocks.add("likelihood_only", estimate, -offset @ estimate)
        blocks.add("finite", np.ones((len(design), 1)), np.zeros(1))
        return blocks.build(np.dtype(Precision(self.config.precision).value)), components

    @staticmethod
    def _log_weights(out: np.ndarray, affine: AffineMap, components: list[_Component] | None,
                     mixture: GaussianMixture, design: np.ndarray, offset: np.ndarray,
                     noise_var: np.ndarray, block: np.ndarray) -> np.ndarray:
        """``log w_c + log N(r; A mu_c, A Lam_c A^T + Sigma)`` per segment, up to a term
        common to all components (which the normalisation removes).

        With ``b = A^T Sigma^-1 r``, posterior means ``m_c`` and ``d_c = m_c - mu_c``, the
        Woodbury identity and the determinant lemma give the Mahalanobis term as
        ``|r|^2_Sigma - 2 mu_c.b + mu_c^T H mu_c - (b - H mu_c).d_c`` and the log
        determinant as ``log|Sigma| + log|Lam_c| - log|Q_c|``: K-sized work per segment,
        nothing more over the R observed values.
        """
        n_components = len(mixture.weights)
        if components is None:   # a noise-free observed value: Sigma^-1 does not exist
            residuals = block - offset
            return np.stack([np.log(mixture.weights[c]) + linear_gaussian.log_evidence(
                design, mixture.covariances[c], noise_var,
                residuals - mixture.means[c] @ design.T) for c in range(n_components)])
        b = out[:, affine.columns["information"]]
        weights = np.empty((n_components, len(out)))
        for c, comp in enumerate(components):
            d = out[:, affine.columns[f"component {c}"]] - comp.mean
            quadratic = (-2.0 * (b @ comp.mean) + comp.mean_information_mean
                         - np.einsum("nk,nk->n", b - comp.information_of_mean, d))
            weights[c] = comp.log_weight - 0.5 * quadratic
        return weights

    def _solution(self, prior: Prior, out: "_Estimates", n_patterns: int) -> Solution:
        alternatives = ({} if out.likelihood_only is None
                        else {"likelihood_only": out.likelihood_only})
        info = {"forms": sorted(out.forms), "missing_patterns": n_patterns,
                "precision": Precision(self.config.precision).value}
        means, n = out.means, out.means.shape[1]
        if means.shape[0] == 1:
            return Solution(means[0], alternatives, np.ones(n, dtype=bool), info)
        weights = np.exp(out.log_weights - logsumexp(out.log_weights, axis=0))   # (C, N)
        heaviest = means[np.argmax(weights, axis=0), np.arange(n)]
        mixture_mean = np.einsum("cn,cnk->nk", weights, means)
        mmse = mixture_estimate(prior) == "mmse"
        coeffs = mixture_mean if mmse else heaviest
        alternatives["heaviest_component" if mmse else "mixture_mean"] = (
            heaviest if mmse else mixture_mean)
        info["posterior_weight_of_heaviest_component_mean"] = float(weights.max(0).mean())
        return Solution(coeffs, alternatives, np.ones(n, dtype=bool), info)


class _Estimates:
    """What a solve fills in, segment rows by pattern and chunk: each component's posterior
    mean ``(C, N, K)``, their log weights ``(C, N)``, the likelihood-only estimate."""

    def __init__(self, n_components: int, n: int, k: int, likelihood_only: bool) -> None:
        self.means = np.zeros((n_components, n, k))
        self.log_weights = np.zeros((n_components, n))
        self.likelihood_only = np.zeros((n, k)) if likelihood_only else None
        self.forms: set[str] = set()


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [ClosedFormSolver]
