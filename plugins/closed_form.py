"""Solver ``closed_form``: the exact posterior mean of paper Eq. 5, batched.

For a mixture prior the posterior is again a mixture, exactly (DESIGN section 1): each
component gives a Gaussian posterior by Eq. 5/6, weighted by how well it explains the
observations; the estimate is the heaviest component's mean (the prior's ``estimate=map``)
or the mixture mean (``mmse``), and the other one comes along as an alternative.

One gain matrix serves every segment observed with the same missing-value pattern, so a
batch of N segments costs one K x R (or R x R) factorisation per pattern and one matrix
product, instead of N solves. The likelihood-only estimate (paper Fig. 5c) comes along as an
alternative estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import numpy as np
from scipy.special import logsumexp

from framework import linear_gaussian
from framework.linear_gaussian import mask_patterns
from framework.mixture_components import mixture_estimate
from framework.hookspecs import hookimpl
from framework.interfaces import (Observation, ObservationBatch, PluginConfig, Prior,
                                  Solution, Solver)
from framework.segments import SegmentLayout


class GainForm(str, Enum):
    """``covariance``: Eq. 5 as printed (an R x R solve); ``information``: the K x K form;
    ``auto``: whichever is smaller. Both are exact."""

    auto = "auto"
    covariance = "covariance"
    information = "information"


@dataclass
class ClosedFormConfig(PluginConfig):
    form: GainForm = GainForm.auto
    # Also return the likelihood-only estimate, pinv(P U) (y - P m), paper Fig. 5c.
    likelihood_only: bool = True


class ClosedFormSolver(Solver):
    """Posterior mean (and covariance) for a Gaussian prior and a linear Gaussian observation."""

    name: ClassVar[str] = "closed_form"
    Config: ClassVar[type] = ClosedFormConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"batched", "exact"})
    requires: ClassVar[dict] = {
        "prior": frozenset({"gaussian_mixture"}),
        "observation": frozenset({"linear", "gaussian_noise"}),
    }

    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout) -> Solution:
        batch.validate()
        projection = observation.matrix(layout)
        noise = observation.batch_noise_std(batch, layout)
        mixture = prior.gaussian_mixture()
        design_all = projection @ prior.basis_
        offset = projection @ prior.mean_
        k = prior.n_components
        components = len(mixture.weights)
        means = np.zeros((components, len(batch), k))
        log_weights = np.zeros((components, len(batch)))
        ml = np.zeros((len(batch), k))
        forms = set()
        patterns = mask_patterns(batch.mask, noise)
        for pattern, rows in patterns:
            columns = np.flatnonzero(pattern)
            design = design_all[columns]
            noise_var = noise[rows[0], columns] ** 2
            if pattern.all():   # the usual case: no gathered copy of the values
                residuals = batch.values[rows] - offset
            else:
                residuals = batch.values[np.ix_(rows, columns)] - offset[columns]
            for c in range(components):
                post = linear_gaussian.posterior(design, mixture.covariances[c], noise_var,
                                                 GainForm(self.config.form).value)
                forms.add(post.form)
                innovation = residuals - mixture.means[c] @ design.T
                means[c, rows] = mixture.means[c] + innovation @ post.gain.T
                if components > 1:
                    log_weights[c, rows] = np.log(mixture.weights[c]) + linear_gaussian.log_evidence(
                        design, mixture.covariances[c], noise_var, innovation)
            if self.config.likelihood_only:
                ml[rows] = linear_gaussian.likelihood_only(design, residuals, noise_var)
        alternatives = {"likelihood_only": ml} if self.config.likelihood_only else {}
        info = {"forms": sorted(forms), "missing_patterns": len(patterns)}
        if components == 1:
            coeffs = means[0]
        else:
            weights = np.exp(log_weights - logsumexp(log_weights, axis=0))   # (C, N)
            heaviest = means[np.argmax(weights, axis=0), np.arange(len(batch))]
            mixture_mean = np.einsum("cn,cnk->nk", weights, means)
            mmse = mixture_estimate(prior) == "mmse"
            coeffs = mixture_mean if mmse else heaviest
            alternatives["heaviest_component" if mmse else "mixture_mean"] = (
                heaviest if mmse else mixture_mean)
            info["posterior_weight_of_heaviest_component_mean"] = float(weights.max(0).mean())
        return Solution(coeffs, alternatives, np.ones(len(batch), dtype=bool), info)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [ClosedFormSolver]
