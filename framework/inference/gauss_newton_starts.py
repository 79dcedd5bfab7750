"""Gauss-Newton from several starts per segment: the problem of one solve, its starts in two
rounds, and the best few results per segment.

Why two rounds: the starts that exist before any solving (the prior's mean, the closed-form
estimate and its depth mirrors, a caller's own) run first, all segments and starts in one
batch; the starts that need a first answer (that answer mirrored in depth, where there was no
closed form to mirror; the previous segment's answer) run second, pruned against the first
round's best energies, so a hopeless fold costs only ``prune_after`` iterations.

Used by the ``gauss_newton`` solver (the best result per segment) and by ``casadi_ipopt``
(the best few, as warm starts for IPOPT under exact constraints).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from bayesmotion.inference.forms import has_linear_form
from bayesmotion.inference.gauss_newton import (
    CoefficientProblem,
    Options,
    SegmentProblem,
    minimise,
)
from bayesmotion.inference.kinematic_constraints import (
    LearntConstraints,
    Penalties,
    PenaltyWeights,
    project_bone_lengths,
    stick_tree,
)
from bayesmotion.inference.least_squares_terms import ObservationTerms
from bayesmotion.inference.segment_prior import SegmentGaussian
from bayesmotion.inference.solver_starts import (
    closed_form_estimates,
    depth_mirrored_starts,
    moment_matched,
)
from bayesmotion.interfaces import Observation, ObservationBatch, Prior
from bayesmotion.segments.cutting import SegmentLayout

#: The start kinds, in the order they are tried.
#: ``linear_gaussian`` is the moment-matched Gaussian's exact posterior mean (what a closed-
#: form solver computes), where the observation is linear and Gaussian.
START_KINDS = ("prior_mean", "linear_gaussian", "mirrored", "warm")


@dataclass
class Plan:
    """The problem of one solve and how segments become its unknowns and back."""

    problem: CoefficientProblem | SegmentProblem
    segment_space: bool
    used: list[str]

    def to_theta(self, prior: Prior, segments: np.ndarray) -> np.ndarray:
        if self.segment_space:
            return self.problem.retract(np.asarray(segments, dtype=np.float64))
        return prior.encode(segments)

    def to_segments(self, prior: Prior, theta: np.ndarray) -> np.ndarray:
        return theta if self.segment_space else prior.decode(theta)

    def log_evidence(self, segments: np.ndarray) -> np.ndarray | None:
        """Each segment's Laplace log evidence under the whole-segment problem
        (:meth:`SegmentProblem.log_evidence`); None for the coefficients' (whose evidence
        :mod:`bayesmotion.inference.mixture_components` computes itself); NaN for a
        segment with no finite answer."""
        if not self.segment_space:
            return None
        segments = np.asarray(segments, dtype=np.float64)
        finite = np.flatnonzero(np.all(np.isfinite(segments), axis=1))
        evidence = np.full(len(segments), np.nan)
        if len(finite):
            evidence[finite] = self.problem.log_evidence(segments[finite], finite)
        return evidence


def make_plan(prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout, learnt: LearntConstraints | None, used: list[str],
              weights: PenaltyWeights, floor_margin: float, segment_space: bool,
              residual_std: float | None) -> Plan:
    """The problem: coefficients, or whole segments under the probabilistic PCA prior with
    ``residual_std``; the constraints ``used`` as penalties, bone lengths held exactly by
    retraction (:func:`bayesmotion.inference.kinematic_constraints.project_bone_lengths`)."""
    terms = ObservationTerms(observation, layout)
    penalties = (Penalties(learnt, tuple(used), weights, floor_margin) if used else None)
    if not segment_space:
        return Plan(CoefficientProblem(prior, terms, batch, layout, penalties), False, used)
    retraction = None
    if "bone_lengths" in used:
        tree = stick_tree(layout.sticks, layout.n_markers)
        lengths = learnt.bone_lengths

        def retraction(theta: np.ndarray) -> np.ndarray:
            return layout.flatten(project_bone_lengths(layout.unflatten(theta), lengths, tree))
    problem = SegmentProblem(SegmentGaussian.from_prior(prior, residual_std), terms, batch,
                             layout, penalties, retraction)
    return Plan(problem, True, used)


@dataclass
class Candidates:
    """The best ``keep`` results per segment, best first: ``theta (N, keep, P)``,
    ``energy (N, keep)`` (+inf where fewer were found), ``converged``, ``start`` names;
    per segment ``iterations`` and ``seconds`` over all its starts; ``tally`` of starts
    tried and pruned; ``out_of_time`` when a budget stopped a round."""

    theta: np.ndarray
    energy: np.ndarray
    converged: np.ndarray
    start: list[list[str]]
    iterations: np.ndarray
    seconds: np.ndarray
    tally: Counter = field(default_factory=Counter)
    out_of_time: bool = False

    def offer(self, row: int, energy: float, theta: np.ndarray, converged: bool, name: str,
              tolerance: float) -> None:
        """Keep this result if it is among the row's best (distinct by energy)."""
        energies = self.energy[row]
        if np.any(np.abs(energies - energy) <= tolerance * max(1.0, abs(energy))):
            return                          # the same minimum again
        place = int(np.searchsorted(energies, energy))
        if place >= len(energies):
            return
        self.energy[row, place + 1:] = energies[place:-1].copy()
        self.theta[row, place + 1:] = self.theta[row, place:-1].copy()
        self.converged[row, place + 1:] = self.converged[row, place:-1].copy()
        self.start[row][place + 1:] = self.start[row][place:-1]
        self.energy[row, place], self.theta[row, place] = energy, theta
        self.converged[row, place], self.start[row][place] = converged, name


def solve_from_starts(plan: Plan, prior: Prior, observation: Observation,
                      batch: ObservationBatch, layout: SegmentLayout, starts: list[str],
                      options: Options, max_seconds_per_segment: float | None = None,
                      initial: np.ndarray | None = None, batch_size: int = 64,
                      keep: int = 1,
                      progress: Callable[[int], None] | None = None) -> Candidates:
    """Minimise from every start of ``starts`` (kinds of :data:`START_KINDS`) and
    ``initial`` (coefficients per segment), ``batch_size`` segments at a time; the best
    ``keep`` per segment. ``progress(n)`` is told each time n more segments are done."""
    n, k = len(batch), prior.n_components
    matched = moment_matched(prior)
    mean_coeffs = np.zeros(k) if matched is None else matched[0]
    closed = None
    if {"linear_gaussian", "mirrored"} & set(starts) and matched is not None and \
            has_linear_form(observation):
        closed = prior.decode(closed_form_estimates(prior, observation, batch, layout)[0])
    view = observation.view_direction()
    dim = layout.dim if plan.segment_space else k
    found = Candidates(np.zeros((n, keep, dim)), np.full((n, keep), np.inf),
                       np.zeros((n, keep), dtype=bool), [[""] * keep for _ in range(n)],
                       np.zeros(n, dtype=np.int64), np.zeros(n))
    for first in range(0, n, batch_size):
        chunk = np.arange(first, min(n, first + batch_size))
        budget = (None if max_seconds_per_segment is None
                  else max_seconds_per_segment * len(chunk))
        chunk_started = time.perf_counter()

        def run(round_starts: list[tuple[str, np.ndarray, np.ndarray]]) -> None:
            if not round_starts:
                return
            rows = np.concatenate([r for _, r, _ in round_starts])
            theta = np.concatenate([plan.to_theta(prior, s) for _, _, s in round_starts])
            labels = [name for name, r, _ in round_starts for _ in r]
            left = (None if budget is None
                    else max(budget - (time.perf_counter() - chunk_started), 1e-3))
            result = minimise(plan.problem, theta, rows, replace(options, max_seconds=left),
                              found.energy[:, 0])
            found.out_of_time |= result.out_of_time
            found.tally["tried"] += len(rows)
            found.tally["pruned"] += int(result.pruned.sum())
            np.add.at(found.iterations, rows, result.iterations)
            np.add.at(found.seconds, rows, result.seconds)
            for j in np.argsort(result.energy, kind="stable"):
                if result.pruned[j] or not np.isfinite(result.energy[j]):
                    continue
                found.offer(rows[j], float(result.energy[j]), result.theta[j],
                            bool(result.converged[j]), labels[j], options.tolerance)

        mean_segments = np.broadcast_to(prior.decode(mean_coeffs[None]),
                                        (len(chunk), layout.dim))
        first_round: list[tuple[str, np.ndarray, np.ndarray]] = []
        if "prior_mean" in starts:
            first_round.append(("prior_mean", chunk, np.array(mean_segments)))
        if closed is not None and "linear_gaussian" in starts:
            first_round.append(("linear_gaussian", chunk, closed[chunk]))
        if closed is not None and "mirrored" in starts:
            first_round += [(f"mirrored_{i}", chunk, m) for i, m in
                            enumerate(depth_mirrored_starts(closed[chunk], layout, view))]
        if initial is not None:
            first_round.append(("initial", chunk, prior.decode(initial[chunk])))
        if not first_round:
            first_round.append(("prior_mean", chunk, np.array(mean_segments)))
        run(first_round)
        second_round: list[tuple[str, np.ndarray, np.ndarray]] = []
        solved = chunk[np.isfinite(found.energy[chunk, 0])]
        if closed is None and "mirrored" in starts and len(solved):
            source = plan.to_segments(prior, found.theta[solved, 0])
            second_round += [(f"mirrored_{i}", solved, m) for i, m in
                             enumerate(depth_mirrored_starts(source, layout, view))]
        if "warm" in starts:
            after = chunk[(chunk > 0) & np.isfinite(found.energy[np.maximum(chunk - 1, 0), 0])]
            if len(after):
                second_round.append(("warm", after,
                                     plan.to_segments(prior, found.theta[after - 1, 0])))
        run(second_round)
        if progress is not None:
            progress(len(chunk))
    return found
