"""Iterative solvers on a mixture prior, one Gaussian component at a time.

Why: with a mixture prior ``p(alpha) = sum_c pi_c N(alpha; mu_c, Sig_c)`` the posterior is a
mixture too (docs/math.md), and the closed form reports the heaviest posterior
component's mean (or the mixture mean). Minimising Eq. 7 with the mixture's log-sum-exp
energy finds the posterior's *mode* instead, which is a different point wherever two
components share the weight. To report the same estimator as the closed form, and one that
keeps its meaning for nonlinear observations, an iterative solver can solve one Gaussian
problem per component and weight the answers by their evidence:

    alpha_c = argmin E_c(alpha),  E_c = -log pi_c - log N(alpha; mu_c, Sig_c) + E_obs(alpha)
    log w_c = -E_c(alpha_c) - 1/2 log det H_c + const,  H_c = Sig_c^-1 + (J U)^T W (J U)

(the Laplace approximation of ``int pi_c N_c(alpha) exp(-E_obs(alpha)) d alpha``; ``J`` the
observation's Jacobian at ``alpha_c``, ``W`` the observed values' inverse noise variances).
For a linear Gaussian observation the integrand is Gaussian, so ``alpha_c`` is the
component's exact posterior mean and ``w_c`` its exact posterior weight: the result equals
the closed form's to the solver's tolerance. For a nonlinear observation, or under a
constrained solver's constraints, ``w_c`` is the usual Laplace approximation.

A solver that solved whole segments instead (bone lengths need the probabilistic PCA prior
``N(x; c_c, Cov_c)`` of :mod:`bayesmotion.inference.segment_prior`) reports the same
evidence for the problem it solved, ``Solution.log_evidence`` (``H_c = Cov_c^-1 + G`` with
``G`` the data's and the penalties' curvature over the segment, the residual's energy in
``E_c``), and ``log w_c = log pi_c + log_evidence_c``. The coefficients' formula on such
solutions would weigh the components by a problem nobody solved: it drops the residual's
energy and the penalties (measured on the default experiment with every constraint and
the mixture: 197.8 mm depth-aligned by it, 190.2 mm by the segments' evidence). Such a
solve also returns every component's answer (``Solution.components``), from which the
pipeline chooses each segment's component along its sequence
(:mod:`bayesmotion.inference.component_chain`: 180.1 mm).

This module holds the per-component prior (an ordinary :class:`Prior` whose energy is one
component's, normalised) and the combination rule, so that every solver uses the same one.
"""

from __future__ import annotations

import logging
from enum import Enum
from typing import Callable, ClassVar

import numpy as np
import scipy.linalg
from scipy.special import logsumexp

from bayesmotion.errors import ConfigError
from bayesmotion.inference.forms import loss_columns, observation_jacobian
from bayesmotion.interfaces import GaussianMixture, Observation, ObservationBatch, Prior
from bayesmotion.interfaces.solver import ComponentAnswers, Solution
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

LOG_2PI = float(np.log(2.0 * np.pi))


class MixtureStrategy(str, Enum):
    """How an iterative solver treats a prior with several Gaussian components:
    ``components``: one Gaussian problem per component, weighted by its Laplace evidence
    (the closed form's estimator, exact for linear Gaussian observations); ``energy``:
    minimise Eq. 7 with the mixture's own energy (the posterior's mode)."""

    components = "components"
    energy = "energy"


def strategy(value: object, key: str = "solver.mixture") -> MixtureStrategy:
    """The strategy named by a config value, or a :class:`ConfigError` naming ``key``."""
    try:
        return MixtureStrategy(value)
    except ValueError:
        raise ConfigError(key, f"unknown mixture strategy '{value}'; choose from "
                               f"{', '.join(m.value for m in MixtureStrategy)}") from None


def mixture_estimate(prior: Prior) -> str:
    """``"map"`` (heaviest component's mean) or ``"mmse"`` (mixture mean): what the prior's
    Gaussian mixture asks for (:attr:`GaussianMixture.estimate`), ``map`` for priors
    without one."""
    if "gaussian_mixture" not in prior.capabilities:
        return "map"
    return str(prior.gaussian_mixture().estimate)


def mixture_of(prior: Prior) -> GaussianMixture | None:
    """The prior's Gaussian mixture when it has more than one component, else None."""
    if "gaussian_mixture" not in prior.capabilities:
        return None
    try:
        mixture = prior.gaussian_mixture()
    except NotImplementedError:
        return None
    return mixture if len(mixture.weights) > 1 else None


class ComponentPrior(Prior):
    """Component ``c`` of a mixture prior as a one-Gaussian prior with the same basis.

    Its energy is ``-log pi_c - log N(alpha; mu_c, Sig_c)`` with every constant kept, so that
    energies of different components compare (the Laplace weights need them). Not a
    registered plugin: a solver makes these from the fitted prior it is given.
    """

    name: ClassVar[str] = "mixture_component"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian", "gaussian_mixture", "gradient", "casadi", "density", "sampling"})

    def __init__(self, parent: Prior, mixture: GaussianMixture, index: int) -> None:
        super().__init__(parent.config)
        self.parent, self.index = parent, index
        self.mean_, self.basis_ = parent.mean_, parent.basis_
        self.weight_ = float(mixture.weights[index])
        self.component_mean_ = np.asarray(mixture.means[index], dtype=np.float64)
        covariance = np.asarray(mixture.covariances[index], dtype=np.float64)
        self.covariance_ = 0.5 * (covariance + covariance.T)
        self._chol = scipy.linalg.cholesky(self.covariance_, lower=True)
        self.precision_ = scipy.linalg.cho_solve((self._chol, True),
                                                 np.eye(len(self._chol)))
        k = len(self.component_mean_)
        self._constant = (-np.log(self.weight_) + np.sum(np.log(np.diag(self._chol)))
                          + 0.5 * k * LOG_2PI)

    def __repr__(self) -> str:
        return f"ComponentPrior({self.parent!r}, index={self.index})"

    def fit(self, segments: np.ndarray, rng: np.random.Generator) -> "ComponentPrior":
        raise TypeError("a mixture component is taken from a fitted prior, not fitted")

    def _whitened(self, coeffs: np.ndarray) -> np.ndarray:
        centred = np.atleast_2d(np.asarray(coeffs, dtype=np.float64)) - self.component_mean_
        return scipy.linalg.solve_triangular(self._chol, centred.T, lower=True).T

    def energy(self, coeffs: np.ndarray) -> np.ndarray:
        w = self._whitened(coeffs)
        return self._constant + 0.5 * np.sum(w * w, axis=1)

    def log_density(self, coeffs: np.ndarray) -> np.ndarray:
        """``log pi_c N_c(alpha)``: the component's share of the mixture density."""
        return -self.energy(coeffs)

    def energy_gradient(self, coeffs: np.ndarray) -> np.ndarray:
        centred = np.atleast_2d(np.asarray(coeffs, dtype=np.float64)) - self.component_mean_
        return centred @ self.precision_

    def casadi_energy(self, coeffs):
        import casadi

        inverse = scipy.linalg.solve_triangular(self._chol, np.eye(len(self._chol)),
                                                lower=True)
        w = casadi.mtimes(casadi.DM(inverse), coeffs - casadi.DM(self.component_mean_))
        return float(self._constant) + 0.5 * casadi.sumsqr(w)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.component_mean_ + rng.standard_normal((n, len(self._chol))) @ self._chol.T

    def gaussian_mixture(self) -> GaussianMixture:
        return GaussianMixture(np.ones(1), self.component_mean_[None],
                               self.covariance_[None])


def _data_hessians(prior: Prior, observation: Observation, batch: ObservationBatch,
                   layout: SegmentLayout, coeffs: np.ndarray) -> np.ndarray | None:
    """``(J U)^T W (J U)`` per segment ``(N, K, K)`` at ``coeffs``; None when the
    observation has no Jacobian (then only the prior's curvature enters the weights)."""
    if "linear" in observation.capabilities:
        designs = np.broadcast_to(observation.matrix(layout) @ prior.basis_,
                                  (len(batch),) + (batch.values.shape[1], prior.n_components))
    elif "gradient" in observation.capabilities:
        jacobian = np.asarray(observation_jacobian(observation, prior.decode(coeffs), layout))
        if jacobian.ndim == 2:
            jacobian = np.broadcast_to(jacobian, (len(batch),) + jacobian.shape)
        designs = jacobian @ prior.basis_
    else:
        return None
    noise = observation.batch_noise_std(batch, layout)
    weights = np.where(batch.mask, 1.0 / noise ** 2, 0.0)
    losses = loss_columns(observation, layout)
    if any(loss is not None for _, loss in losses):
        # Heavy-tailed noise: each value's reweighting at the solution (as Gauss-Newton's).
        reweighting = np.ones_like(weights)
        residual = observation.weighted_residuals(prior.decode(coeffs), batch, layout)
        for columns, loss in losses:
            reweighting[:, columns] = (1.0 if loss is None
                                       else loss.weights(residual[:, columns]))
        weights = weights * reweighting
    return np.einsum("nrk,nr,nrl->nkl", designs, weights, designs)


def laplace_log_weights(components: list[ComponentPrior], solutions: list[Solution],
                        observation: Observation, batch: ObservationBatch,
                        layout: SegmentLayout) -> np.ndarray:
    """``log w_c`` per component and segment ``(C, N)``, normalised over components:
    ``log pi_c`` plus each solution's own ``log_evidence`` where every solver reported one
    (the problem it solved was not Eq. 7 over the coefficients: whole segments), else the
    coefficients' Laplace evidence computed here."""
    log_weights = np.empty((len(components), len(batch)))
    if all(s.log_evidence is not None for s in solutions):
        for c, (component, solution) in enumerate(zip(components, solutions)):
            log_weights[c] = np.log(component.weight_) + np.asarray(solution.log_evidence)
        return log_weights - logsumexp(log_weights, axis=0)
    for c, (component, solution) in enumerate(zip(components, solutions)):
        energy = (component.energy(solution.coeffs)
                  + observation.energy(solution.estimated_segments(component), batch,
                                       layout))
        data = _data_hessians(component, observation, batch, layout, solution.coeffs)
        hessians = (component.precision_ if data is None
                    else component.precision_[None] + data)
        if hessians.ndim == 2:
            half_logdet = np.full(len(batch), np.sum(np.log(np.diag(
                scipy.linalg.cholesky(hessians, lower=True)))))
        else:
            half_logdet = np.sum(np.log(np.diagonal(np.linalg.cholesky(hessians),
                                                    axis1=1, axis2=2)), axis=1)
        log_weights[c] = -energy - half_logdet
    return log_weights - logsumexp(log_weights, axis=0)


def solve_by_component(solve_one: Callable[[Prior], Solution], prior: Prior,
                       mixture: GaussianMixture, observation: Observation,
                       batch: ObservationBatch, layout: SegmentLayout) -> Solution:
    """Solve each component's Gaussian problem with ``solve_one`` and combine them by their
    Laplace weights into the estimate the prior asks for (``map`` or ``mmse``); the other
    estimate is an alternative, as in the closed form."""
    components = [ComponentPrior(prior, mixture, c) for c in range(len(mixture.weights))]
    solutions = []
    for c, component in enumerate(components):
        log.debug("mixture component %d of %d (weight %.3f)", c + 1, len(components),
                  component.weight_)
        solutions.append(solve_one(component))
    log_weights = laplace_log_weights(components, solutions, observation, batch, layout)
    weights = np.exp(log_weights)
    rows = np.arange(len(batch))
    heaviest = np.argmax(weights, axis=0)
    coeffs = np.stack([s.coeffs for s in solutions])                   # (C, N, K)
    converged = np.stack([np.ones(len(batch), bool) if s.converged is None
                          else np.asarray(s.converged, bool) for s in solutions])
    map_coeffs = coeffs[heaviest, rows]
    mean_coeffs = np.einsum("cn,cnk->nk", weights, coeffs)
    mmse = mixture_estimate(prior) == "mmse"
    segments = answers = None
    if any(s.segments is not None for s in solutions):
        stacked = np.stack([s.estimated_segments(prior) for s in solutions])
        segments = (np.einsum("cn,cnd->nd", weights, stacked) if mmse
                    else stacked[heaviest, rows])
        residual_std = solutions[0].residual_std
        if not mmse and residual_std is not None and \
                all(s.log_evidence is not None for s in solutions):
            # Solved on whole segments: every answer, to be chosen along the sequence.
            answers = ComponentAnswers(stacked, coeffs, log_weights, residual_std, converged)
    info = {
        "mixture": "components",
        "mixture_estimate": "mmse" if mmse else "map",
        "posterior_weight_of_heaviest_component_mean": float(weights.max(0).mean()),
        "heaviest_component_per_segment": heaviest.tolist(),
        "components": [dict(s.info, weight=c.weight_) for s, c in zip(solutions, components)],
    }
    for key in ("failures", "segments", "seconds"):
        values = [s.info.get(key) for s in solutions]
        if all(isinstance(v, (int, float)) for v in values):
            info[key] = values[0] if key == "segments" else sum(values)
        elif all(isinstance(v, list) for v in values):
            info[key] = [dict(item, component=c) for c, v in enumerate(values) for item in v]
    if "seconds" in info and len(batch):
        info["seconds_per_segment"] = info["seconds"] / len(batch)
    return Solution(mean_coeffs if mmse else map_coeffs,
                    {"heaviest_component" if mmse else "mixture_mean":
                     map_coeffs if mmse else mean_coeffs},
                    converged.all(axis=0) if mmse else converged[heaviest, rows],
                    info, segments, components=answers)


def solve_with_mixture(solve_one: Callable[[Prior], Solution], mixture_strategy: object,
                       prior: Prior, observation: Observation, batch: ObservationBatch,
                       layout: SegmentLayout) -> Solution:
    """What an iterative solver's ``solve`` does with any prior: ``solve_one(prior)``, or,
    for a mixture under the ``components`` strategy, :func:`solve_by_component`."""
    mixture = mixture_of(prior)
    if mixture is not None and strategy(mixture_strategy) is MixtureStrategy.components:
        return solve_by_component(solve_one, prior, mixture, observation, batch, layout)
    return solve_one(prior)
