"""Solver ``closed_form``: the exact posterior mean of paper Eq. 5, batched.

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

from framework import linear_gaussian
from framework.hookspecs import hookimpl
from framework.interfaces import (Observation, ObservationBatch, PluginConfig, Prior,
                                  Solution, Solver)
from framework.segments import SegmentLayout


def mask_patterns(mask: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The distinct rows of ``mask (N, R)``, each with the indices of the rows that have it.

    Rows are compared as packed bytes: sorting 10,000 boolean rows with ``np.unique(axis=0)``
    costs more than the whole solve.
    """
    if mask.all():
        return [(mask[0], np.arange(len(mask)))]
    groups: dict[bytes, list[int]] = {}
    for index, key in enumerate(np.packbits(mask, axis=1)):
        groups.setdefault(key.tobytes(), []).append(index)
    return [(mask[rows[0]], np.asarray(rows)) for rows in groups.values()]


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
        "prior": frozenset({"gaussian"}),
        "observation": frozenset({"linear", "gaussian_noise"}),
    }

    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout) -> Solution:
        batch.validate()
        projection = observation.matrix(layout)
        noise_var = observation.noise_std(layout) ** 2
        prior_var = prior.gaussian_mixture().covariances[0]
        design_all = projection @ prior.basis_
        offset = projection @ prior.mean_
        coeffs = np.zeros((len(batch), prior.n_components))
        ml = np.zeros_like(coeffs)
        forms = set()
        patterns = mask_patterns(batch.mask)
        for pattern, rows in patterns:
            design = design_all[pattern]
            if pattern.all():   # the usual case: a view, not a gathered copy
                residuals = batch.values[rows] - offset
            else:
                residuals = batch.values[np.ix_(rows, np.flatnonzero(pattern))] - offset[pattern]
            post = linear_gaussian.posterior(design, prior_var, noise_var[pattern],
                                             GainForm(self.config.form).value)
            forms.add(post.form)
            coeffs[rows] = residuals @ post.gain.T
            if self.config.likelihood_only:
                ml[rows] = linear_gaussian.likelihood_only(design, residuals,
                                                           noise_var[pattern])
        alternatives = {"likelihood_only": ml} if self.config.likelihood_only else {}
        return Solution(coeffs, alternatives, np.ones(len(batch), dtype=bool),
                        {"forms": sorted(forms),
                         "missing_patterns": len(patterns)})


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [ClosedFormSolver]
