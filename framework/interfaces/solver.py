"""Solver plugins: estimate a prior's coefficients from observations."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from bayesmotion.interfaces.base import Plugin
from bayesmotion.interfaces.observation import Observation, ObservationBatch
from bayesmotion.interfaces.prior import Prior
from bayesmotion.segments.cutting import SegmentLayout


@dataclass
class Solution:
    """What a solver returns for a batch of N segments.

    ``coeffs (N, K)``: the solver's estimate. ``alternatives``: other estimates of the same
    shape under their names (the closed form adds ``"likelihood_only"``, the paper's
    Fig. 5c). ``converged (N,)``: False where the solver did not reach its tolerance.
    ``info``: anything else worth recording in results.json (JSON-serialisable).
    ``segments (N, D)``: the estimated segments when they are not ``prior.decode(coeffs)``
    (a constrained solver that leaves the prior's subspace to keep bone lengths exact).
    ``log_evidence (N,)``: where the solver solved a problem other than Eq. 7 over the
    coefficients (whole segments), the Laplace log evidence of each estimate under that
    problem, ``log int p(x) exp(-E_data(x)) dx`` with the prior normalised (constants
    shared by all priors on one basis may be left out): what weighs a mixture's
    components against each other. None: computed over the coefficients.
    ``components``: with a mixture prior solved component by component on whole segments,
    every component's answer (:class:`ComponentAnswers`); None otherwise.
    ``residual_std``: where whole segments were solved under the probabilistic PCA prior,
    its ``s`` (metres, each coordinate off the prior's subspace ``N(0, s^2)``): what lets a
    mixture's components be chosen along a sequence (``sequences.mixture``); None otherwise.
    """

    coeffs: np.ndarray
    alternatives: dict[str, np.ndarray] = field(default_factory=dict)
    converged: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    segments: np.ndarray | None = None
    log_evidence: np.ndarray | None = None
    components: ComponentAnswers | None = None
    residual_std: float | None = None

    def estimated_segments(self, prior: Prior) -> np.ndarray:
        """The segments ``(N, D)`` this solution stands for: ``segments`` where the solver
        left the prior's subspace, else ``prior``'s decoding of ``coeffs``."""
        return np.asarray(self.segments if self.segments is not None
                          else prior.decode(self.coeffs))


@dataclass(frozen=True)
class ComponentAnswers:
    """A mixture prior's answer per component, from a solve on whole segments, so that the
    pipeline can choose each segment's component along its sequence
    (:mod:`bayesmotion.inference.component_chain`) rather than segment by segment.

    ``segments (C, N, D)`` and ``coeffs (C, N, K)``: each component's estimate;
    ``log_weights (C, N)``: each segment's posterior log weights, normalised over the
    components; ``residual_std``: ``s`` of the probabilistic PCA prior the segments were
    solved under, each segment's coordinates off the prior's subspace being ``N(0, s^2)``;
    ``converged (C, N)``: whether each answer reached the solver's tolerance (None: all).
    """

    segments: np.ndarray
    coeffs: np.ndarray
    log_weights: np.ndarray
    residual_std: float
    converged: np.ndarray | None = None


class Solver(Plugin):
    """Estimates coefficients for a batch of segments at once."""

    kind: ClassVar[str] = "solver"

    def check(self, observation: Observation) -> None:
        """Refuse, before any data is loaded, what this solver cannot do with its own config
        and the run's observation model: a constraint it does not have, a noise model it
        does not minimise. Raise one :class:`~bayesmotion.errors.ConfigError` or
        :class:`~bayesmotion.errors.CapabilityError`. What declared capabilities cannot
        say, since it depends on the plugins' configs; no-op by default."""

    def prepare(self, train: np.ndarray, layout: SegmentLayout) -> None:
        """Learn what the solver needs from a fold's training segments ``(N, D)`` before it
        solves that fold (a constrained solver: bone lengths, how joints bend). No-op by
        default; called after the prior is fitted."""

    @abstractmethod
    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout) -> Solution:
        """Estimate the coefficients of every segment of ``batch``."""
