"""Solver ``gauss_newton``: Levenberg-Marquardt on Eq. 7, every segment and start at once.

The energy of Eq. 7 is the prior's plus a sum of squares, so its Gauss-Newton curvature
(the prior's exact Hessian plus ``J^T W J``) costs one Jacobian of the observations, which
the models already give (markers and springs: their matrix; edge sensors: the renderer's
Jacobian, frame by frame). :mod:`bayesmotion.inference.gauss_newton` takes damped Newton
steps with it for all problems of a run together: one vectorised step per iteration for
every (segment, start), each with its own damping and convergence test. On a linear
Gaussian observation the first undamped step is the closed form's answer; the solver meets
it to the tolerance (``tests/test_gauss_newton.py``: 1e-8 relative).

Starts (``starts``), as the other iterative solvers, because a single view leaves every
bone's depth sign open: ``prior_mean``; ``closed_form`` (the moment-matched Gaussian's
posterior mean, where the observation is linear and Gaussian); ``mirrored`` (that estimate,
or else the best of the first round, mirrored in depth for the whole figure and each limb);
``warm`` (the previous segment's solution: segments arrive in order along each sequence);
and the caller's own (``solve(..., initial=...)``, what an interactive session passes: the
segment's last solution). After ``prune_after`` iterations a start whose energy is more
than ``prune_margin`` above its segment's best is dropped (``exp(-50)`` less probable by
default): most mirrored folds are hopeless after a few steps.

Constraints (``constraints``: bone_lengths, hinges, floor, contact) are learnt from the
training segments as the constrained solver's are, and enter as follows. Bone lengths are held
exactly by a retraction: after every step each frame's bones along a spanning tree of the
sticks are set to their training length, keeping their directions (a stick that closes a
cycle keeps a least-squares penalty, ``bone_length_std``). Hinges and the floor are one-sided
penalties with stated standard deviations (``hinge_std``, ``floor_std``); contact is
two-sided, each frame's lowest foot marker on the floor within ``contact_std``, its
Jacobian at whichever foot is lowest at the current step (IPOPT has no such row: it is
not smooth where the feet swap). Why not a penalty
for the bones too: a stiff one admits only short steps along the curved set of poses that
keep their lengths (measured on jump: 320 iterations did not converge where the retraction
converges within 40), and a soft one stretches them. Bone lengths need the segment itself
as the unknown (K coefficients cannot keep 170 lengths), under the probabilistic PCA prior
(:mod:`bayesmotion.inference.segment_prior`), as ``casadi_ipopt``'s segment formulation;
``formulation=auto`` takes it then. results.json reports the largest violation of each
constraint, to compare with IPOPT's exact ones.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass
from enum import Enum
from typing import ClassVar, Optional

import numpy as np

from bayesmotion import ConfigError, PluginConfig, hookimpl, items, number
from bayesmotion.inference.gauss_newton import Options
from bayesmotion.inference.gauss_newton_starts import Plan, make_plan, solve_from_starts
from bayesmotion.inference.kinematic_constraints import (
    CONSTRAINT_KINDS,
    CONTACT,
    LearntConstraints,
    PenaltyWeights,
    check_constraint_kinds,
    constraint_plan,
    constraint_violations,
    learn_constraints,
)
from bayesmotion.inference.mixture_components import MixtureStrategy, solve_with_mixture, strategy
from bayesmotion.inference.segment_prior import Formulation, residual_std_for
from bayesmotion.inference.solver_starts import checked_initial, moment_matched
from bayesmotion.interfaces import Observation, ObservationBatch, Prior, Solution, Solver
from bayesmotion.progress import progress_bar
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)


class StartName(str, Enum):
    """The kinds of starting point (module docstring)."""

    prior_mean = "prior_mean"
    closed_form = "closed_form"
    mirrored = "mirrored"
    warm = "warm"


#: The framework's names of the starts (its closed-form start is named for the estimate
#: it is, a linear Gaussian posterior mean).
_FRAMEWORK_START = {StartName.prior_mean: "prior_mean", StartName.closed_form: "linear_gaussian",
                    StartName.mirrored: "mirrored", StartName.warm: "warm"}


@dataclass
class GaussNewtonConfig(PluginConfig):
    # Starting points, in this order (module docstring).
    starts: list[StartName] = items(lambda: list(StartName), max_items=8)
    # With the caller's own start (solve(..., initial=...): an interactive session's last
    # solution), only these starts are tried besides it: re-solving after a click stays
    # near the solution the user is correcting.
    starts_with_initial: list[StartName] = items(list, max_items=8)
    # Constraints, any of bone_lengths, hinges, floor, contact (learnt from the training
    # segments; contact: each frame's lowest foot on the floor, within contact_std).
    constraints: list[str] = items(list, max_items=8)
    formulation: Formulation = Formulation.auto
    # Per-dimension residual std (metres) of the segment formulation; None: from training.
    residual_std: Optional[float] = number(None, gt=0, le=1e3)
    # Standard deviations of the penalties: a bone off its length (metres; only sticks
    # that close a cycle, the others are held exactly), a hinge bent the wrong way (its
    # value over the typical one, about the sine of the bend), a foot below the floor (m).
    bone_length_std: float = number(PenaltyWeights.bone_length_m, gt=0, le=1e3)
    hinge_std: float = number(PenaltyWeights.hinge, gt=0, le=1e3)
    floor_std: float = number(PenaltyWeights.floor_m, gt=0, le=1e3)
    # How far each frame's lowest foot marker may be from the floor, either way (metres):
    # about the spread of the training frames' lowest foot heights (their robust std is
    # 0.032 m on the DeepMimic clips).
    contact_std: float = number(PenaltyWeights.contact_m, gt=0, le=10)
    # The floor: this percentile of the training foot heights, minus a margin (metres).
    floor_percentile: float = number(0.5, ge=0, le=100)
    floor_margin: float = number(0.0, ge=-10, le=10)
    # Converged when a step's predicted decrease is below tolerance * max(1, |E|) (in
    # nats: 1e-9 of an energy of 500 is 5e-7). On linear Gaussian observations it meets
    # closed_form to ~2e-11 relative in the coefficients.
    tolerance: float = number(1e-9, gt=0, le=1)
    max_iterations: int = number(200, ge=1, le=1_000_000)
    # The time budget per segment (seconds); segments still running when a batch's budget
    # (this times its segments) is spent are reported as not converged. None: no budget.
    max_seconds: Optional[float] = number(None, gt=0, le=1e6)
    # After prune_after iterations, drop starts more than prune_margin above the best
    # energy of their segment (0: never prune).
    prune_after: int = number(5, ge=0, le=1_000_000)
    prune_margin: float = number(50.0, gt=0, le=1e12)
    # Segments solved together (memory: a segment's start holds L blocks of (3M)^2).
    batch_size: int = number(64, ge=1, le=1_000_000)
    # A prior with several Gaussian components: one problem per component, Laplace-
    # weighted (components), or the mixture's own energy (energy).
    mixture: MixtureStrategy = MixtureStrategy.components


class GaussNewtonSolver(Solver):
    """Batched Levenberg-Marquardt on Eq. 7 with multiple starts and pruning."""

    name: ClassVar[str] = "gauss_newton"
    Config: ClassVar[type] = GaussNewtonConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"iterative", "multi_start", "batched", "constraints", "warm_start"})
    requires: ClassVar[dict] = {"observation": frozenset({"gradient"})}

    def __init__(self, config: GaussNewtonConfig | None = None) -> None:
        super().__init__(config)
        self.learnt_: LearntConstraints | None = None
        self.train_: np.ndarray | None = None
        self.skipped_: dict[str, str] = {}      # constraints asked for but not usable, why

    # ---------------------------------------------------------------- config
    def check(self, observation: Observation) -> None:
        self._check_config()

    def _check_config(self) -> None:
        cfg = self.config
        check_constraint_kinds(list(cfg.constraints), (*CONSTRAINT_KINDS, CONTACT))
        try:
            [StartName(s) for s in [*cfg.starts, *cfg.starts_with_initial]]
            Formulation(cfg.formulation)
        except ValueError as error:
            raise ConfigError("solver", str(error)) from None
        if not cfg.starts:
            raise ConfigError("solver.starts", "needs at least one start; the starts are "
                                               f"{', '.join(s.value for s in StartName)}")
        strategy(cfg.mixture)

    def prepare(self, train: np.ndarray, layout: SegmentLayout) -> None:
        """Learn the constraints (bone lengths, hinge signs, floor) and keep the training
        segments for the segment formulation's residual std."""
        self._check_config()
        train = np.asarray(train, dtype=np.float64)
        train = train[np.all(np.isfinite(train), axis=1)]
        if len(train) < 2:
            raise ConfigError("solver", f"gauss_newton needs at least 2 complete training "
                                        f"segments, got {len(train)}")
        self.train_ = train
        self.learnt_ = learn_constraints(train, layout, float(self.config.floor_percentile))

    def _plan(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout) -> Plan:
        cfg = self.config
        used, self.skipped_ = constraint_plan(list(cfg.constraints), self.learnt_, layout)
        segment_space = (Formulation(cfg.formulation).resolve(used)
                         is Formulation.segment)
        if segment_space and "nonlinear_decode" in prior.capabilities:
            raise ConfigError("solver.constraints", f"bone_lengths (the segment "
                                                    f"formulation) solves whole segments under "
                                                    f"a Gaussian over positions; prior "
                                                    f"'{prior.name}' is not one (its decode is "
                                                    f"not linear): leave bone_lengths out of "
                                                    f"solver.constraints and "
                                                    f"solver.formulation at auto")
        if segment_space and "gaussian" not in prior.capabilities:
            raise ConfigError("solver.mixture", f"the segment formulation (bone lengths) "
                                                f"solves one Gaussian at a time; prior "
                                                f"'{prior.name}' is a mixture: use "
                                                f"solver.mixture=components")
        residual = (residual_std_for(cfg.residual_std, self.train_, prior) if segment_space
                    else None)
        weights = PenaltyWeights(float(cfg.bone_length_std), float(cfg.hinge_std),
                                 float(cfg.floor_std), float(cfg.contact_std))
        return make_plan(prior, observation, batch, layout, self.learnt_, used, weights,
                         float(cfg.floor_margin), segment_space, residual)

    # ---------------------------------------------------------------- solving
    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout, initial: np.ndarray | None = None) -> Solution:
        """Every segment of ``batch`` from every start; ``initial (N, K)``: the caller's
        own start per segment (e.g. its last solution), tried with the others."""
        self._check_config()
        batch.validate()
        if initial is not None:
            initial = checked_initial(initial, len(batch), prior.n_components)
        return solve_with_mixture(lambda p: self._solve(p, observation, batch, layout, initial),
                                  self.config.mixture, prior, observation, batch, layout)

    def _solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
               layout: SegmentLayout, initial: np.ndarray | None) -> Solution:
        started = time.perf_counter()
        cfg = self.config
        plan = self._plan(prior, observation, batch, layout)
        n = len(batch)
        names = [_FRAMEWORK_START[StartName(s)] for s in
                 (cfg.starts if initial is None else cfg.starts_with_initial)]
        options = Options(max_iterations=int(cfg.max_iterations),
                          tolerance=float(cfg.tolerance), prune_after=int(cfg.prune_after),
                          prune_margin=float(cfg.prune_margin))
        with progress_bar(total=n, desc="gauss_newton", unit="segment") as bar:
            found = solve_from_starts(plan, prior, observation, batch, layout,
                                      list(dict.fromkeys(names)), options, cfg.max_seconds,
                                      initial, int(cfg.batch_size), 1, bar.update)
        best_energy, converged = found.energy[:, 0], found.converged[:, 0]
        segments = plan.to_segments(prior, found.theta[:, 0])
        missing = ~np.isfinite(best_energy)
        if missing.any():
            log.warning("gauss_newton: %d segment(s) ended at a non-finite energy from every "
                        "start; the prior mean is returned", int(missing.sum()))
            matched = moment_matched(prior)
            mean = np.zeros(prior.n_components) if matched is None else matched[0]
            segments[missing] = prior.decode(mean[None])
        coeffs = prior.encode(segments)
        if not plan.segment_space:      # the coefficients themselves, not re-encoded
            coeffs = np.where(missing[:, None], coeffs, found.theta[:, 0])
        elapsed = time.perf_counter() - started
        failures = int(n - converged.sum())
        if failures:
            log.warning("gauss_newton: %d of %d segment(s) did not converge%s", failures, n,
                        " (out of time)" if found.out_of_time else "")
        won = [row[0] for row in found.start]
        info = {
            "formulation": "segment" if plan.segment_space else "coefficients",
            "residual_std_m": (float(plan.problem.segment_prior.residual_std)
                               if plan.segment_space else None),
            "constraints": plan.used,
            "constraints_skipped": dict(self.skipped_),
            "starts_tried": int(found.tally["tried"]),
            "starts_pruned": int(found.tally["pruned"]),
            "start_won": dict(Counter(won)),
            "iterations_total": int(found.iterations.sum()),
            "failures": failures,
            "out_of_time": bool(found.out_of_time),
            "segments": n,
            "seconds": elapsed,
            "seconds_per_segment": elapsed / max(n, 1),
            "per_segment": {"iterations": found.iterations.tolist(),
                            "seconds": [float(s) for s in found.seconds],
                            "converged": converged.tolist(),
                            "start": won,
                            "energy": [float(e) if np.isfinite(e) else None
                                       for e in best_energy]},
        }
        if plan.used:
            info["constraint_violations"] = constraint_violations(
                layout.unflatten(segments), self.learnt_, plan.used, float(cfg.floor_margin))
        log.info("gauss_newton: %d segment(s), %d starts (%d pruned), %d iterations, %d not "
                 "converged, %.3g s", n, found.tally["tried"], found.tally["pruned"],
                 found.iterations.sum(), failures, elapsed)
        return Solution(coeffs, {}, converged, info,
                        segments if plan.segment_space else None,
                        plan.log_evidence(segments), residual_std=info["residual_std_m"])


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [GaussNewtonSolver]
