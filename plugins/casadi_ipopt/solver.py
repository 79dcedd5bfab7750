"""Solver ``casadi_ipopt``: the energy of paper Eq. 7 under bone-length, hinge and floor
constraints, minimised by IPOPT through CasADi from several starting points.

Why a constrained solver: under orthography each bone's depth is ambiguous in sign, and the
single Gaussian resolves the ambiguity poorly on activities it has not seen (docs/math.md,
"The energy of the iterative solvers"). Constant bone lengths, one-way knees and feet above the
floor rule out many of the wrong foldings; starting from each folding (depth-mirrored starts) and
keeping the lowest energy picks among the rest.

Two formulations (config ``formulation``):

* ``coefficients``: Eq. 7 exactly: the unknowns are alpha ``(K,)`` and the segment is
  ``x = m + U alpha``. Without constraints its minimum is the closed-form posterior mean.
  It cannot hold bone lengths in every frame: that is ``L * n_sticks`` equalities (170 for
  10 frames of the 18-marker DeepMimic figure) against K unknowns (50), no segment in the
  span of the basis satisfies them (IPOPT stops with Not_Enough_Degrees_Of_Freedom), and the
  solver refuses the combination with a :class:`ConfigError`.
* ``segment``: the segment ``x (D,)`` has its own unknowns, tied to the basis by the
  probabilistic-PCA residual ``r = x - m - U alpha`` with energy ``|r|^2 / (2 s^2)`` (``s``:
  the per-dimension standard deviation that the K modes leave unexplained in the training
  data, or config ``residual_std``). For a Gaussian prior the minimum over alpha is then the
  full-rank prior ``x ~ N(m, U Lam U^T + s^2 I)``, so the constraints can hold exactly;
  ``s -> 0`` recovers ``coefficients``. ``Solution.coeffs`` is the projection
  ``U^T (x - m)``; the constrained segment itself is ``Solution.segments`` (see
  :class:`ConstrainedSolution`): ``prior.decode(coeffs)`` drops the residual and with it the
  exact bone lengths.

``auto`` (the default) takes ``segment`` when bone lengths are constrained and
``coefficients`` otherwise.

One NLP per fold and constraint set: alpha, x (and the residual, and the squared bone
lengths when they are estimated) as variables, the observations ``y`` and weights
``w = mask / sigma^2`` as parameters, so one built NLP serves every segment and every start
of a batch, and every later batch of the same fold. ``x`` is a variable in both formulations,
tied to alpha by linear equalities whose constant Jacobian ``[-U, I]`` is written out: that
keeps every Hessian sparse and the build short (with ``x = m + U alpha`` expanded into the
objective the build and the solves were several times slower: benchmarks/README.md,
"Design measurements").

``m`` and ``U`` are constants, not parameters. The prior's CasADi energy embeds the fold's
variances as constants, so a new fold needs a new NLP whatever else is a parameter, and the
solves were slower with ``m, U`` as parameters (benchmarks/README.md). The cache key
is the problem's shape, its constraints and a fingerprint of the fold (the prior, what
``prepare`` learnt, the observation model); :attr:`CasadiIpoptSolver.builds_` counts builds.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar, Optional

import numpy as np

from bayesmotion.config.checks import items, number
from bayesmotion.errors import CapabilityError, ConfigError
from bayesmotion.inference.forms import (
    has_heavy_tails,
    observation_casadi_predict,
    prior_casadi_energy,
)
from bayesmotion.inference.gauss_newton import Options
from bayesmotion.inference.gauss_newton_starts import START_KINDS as GAUSS_NEWTON_STARTS
from bayesmotion.inference.gauss_newton_starts import make_plan, solve_from_starts
from bayesmotion.inference.kinematic_constraints import (
    PenaltyWeights,
    check_constraint_kinds,
    constraint_plan,
)
from bayesmotion.inference.mixture_components import MixtureStrategy, solve_with_mixture, strategy
from bayesmotion.inference.segment_prior import Formulation, residual_std_for
from bayesmotion.inference.solver_starts import checked_initial
from bayesmotion.interfaces import (
    Observation,
    ObservationBatch,
    PluginConfig,
    Prior,
    Solution,
    Solver,
)
from bayesmotion.plugins.casadi_ipopt.constraints import (
    CONSTRAINT_KINDS,
    CONTACT,
    LearntConstraints,
    bone_length_rows,
    foot_height_indices,
    hinge_rows,
    learn_constraints,
)
from bayesmotion.plugins.casadi_ipopt.ipopt_starts import START_KINDS, starting_segments
from bayesmotion.progress import progress
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

#: IPOPT return statuses that count as converged.
CONVERGED_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
#: How many built NLPs the solver keeps (one per fold and constraint set in use).
CACHE_SIZE = 4
#: The Gauss-Newton pre-solve of the ``gauss_newton`` start: a looser tolerance than a final
#: answer needs (IPOPT polishes it), pruning after 15 iterations. Looser still (25
#: iterations at 1e-4, pruning after 5) took 0.6 of the time on jump and spin but raised the
#: mixture prior's error on the default experiment from 193 to 202 mm.
GAUSS_NEWTON_OPTIONS = Options(max_iterations=200, tolerance=1e-6, prune_after=15)
#: The penalties of the Gauss-Newton starts: hinges ten times softer than gauss_newton's
#: default (IPOPT then holds every constraint exactly from the starts).
GAUSS_NEWTON_PENALTIES = PenaltyWeights(hinge=1e-2)


class BoneLengthSource(str, Enum):
    """``training``: every stick as long as in the fold's training frames (median);
    ``estimated``: one unknown length per stick, the same in every frame of a segment."""

    training = "training"
    estimated = "estimated"


@dataclass
class CasadiIpoptConfig(PluginConfig):
    # Constraints, any of bone_lengths, hinges, floor; [] gives the unconstrained Eq. 7.
    constraints: list[str] = items(lambda: list(CONSTRAINT_KINDS), max_items=8)
    # Where bone lengths come from: training (median per stick) or estimated per segment.
    bone_lengths: BoneLengthSource = BoneLengthSource.training
    # Decision variables: coefficients, segment, or auto (segment with bone lengths).
    formulation: Formulation = Formulation.auto
    # Per-dimension residual std (metres) of the segment formulation; None: from training.
    residual_std: Optional[float] = number(None, gt=0, le=1e3)
    # The floor: this percentile of the training foot heights, minus a margin (metres).
    floor_percentile: float = number(0.5, ge=0, le=100)
    floor_margin: float = number(0.0, ge=-10, le=10)
    # Starting points: prior_mean, closed_form, mirror_figure, mirror_limbs, gauss_newton
    # (the best gauss_newton_candidates results of the batched Gauss-Newton solver from its
    # own starts, with the constraints as penalties and bone lengths held by retraction:
    # IPOPT then only polishes them to the exact constraints).
    # The default, gauss_newton alone: on the default experiment with every constraint it
    # is 10 times faster than the four classic starts and finds lower energies
    # (benchmarks/constrained.py); where Gauss-Newton does not apply (an observation
    # without a Jacobian) the prior mean is the start.
    starts: list[str] = items(lambda: ["gauss_newton"], max_items=16)
    gauss_newton_candidates: int = number(1, ge=1, le=100)
    # IPOPT's tol; 1e-10 makes the unconstrained solve agree with closed_form to ~1e-9.
    tolerance: float = number(1e-10, gt=0, le=1)
    max_iterations: int = number(3000, ge=1, le=10_000_000)
    # A prior with several Gaussian components: components (one NLP per component,
    # Laplace-weighted; the closed form's estimator) or energy (the mixture's log-sum-exp
    # energy, whose minimum is the posterior mode). See bayesmotion.inference.mixture_components.
    mixture: MixtureStrategy = MixtureStrategy.components
    # IPOPT's Hessian: exact (CasADi's second derivatives), limited_memory (L-BFGS), far
    # cheaper where the observation's expression is large (edge sensors: an erf per
    # stick, sensor and frame), or auto: exact for a linear observation, limited_memory
    # otherwise (benchmarks/interactive.py measures both on edge sensors).
    hessian: str = "auto"
    # The time budget per segment (seconds): each IPOPT run stops after at most this long
    # (IPOPT's max_wall_time; the run then counts as not converged) and no further start
    # is tried once the segment's budget is spent. None: no budget.
    max_seconds: Optional[float] = number(None, gt=0, le=1e6)


#: Kept as a name for the solver's results; ``Solution`` itself carries ``segments``.
ConstrainedSolution = Solution


@dataclass
class _Problem:
    """One built NLP and how to fill its variables, parameters and bounds."""

    nlp: object
    formulation: str
    n_coeffs: int
    dim: int
    n_lengths: int
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_equalities: int
    residual_std: float | None
    symbolic: str
    mean: np.ndarray
    basis: np.ndarray
    fixed_params: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def initial(self, coeffs: np.ndarray, segment: np.ndarray,
                squared_lengths: np.ndarray | None) -> np.ndarray:
        """The decision vector of one start: alpha, x, the residual x - m - U alpha (segment
        formulation), then the squared bone lengths (when estimated)."""
        parts = [coeffs, segment]
        if self.formulation == Formulation.segment.value:
            parts.append(segment - self.mean - self.basis @ coeffs)
        if self.n_lengths:
            parts.append(squared_lengths)
        return np.concatenate(parts)


def _fingerprint(*arrays: np.ndarray, text: str = "") -> str:
    digest = hashlib.sha1(text.encode())
    for array in arrays:
        array = np.ascontiguousarray(array, dtype=np.float64)
        digest.update(str(array.shape).encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def prior_fingerprint(prior: Prior) -> str:
    """Identifies a fitted prior by its mean, basis and energy at fixed probe points: the
    energy's CasADi form embeds the fold's constants, so a changed prior needs a new NLP."""
    probes = 0.1 * np.random.default_rng(0).standard_normal((3, prior.n_components))
    return _fingerprint(prior.mean_, prior.basis_, prior.energy(probes),
                        text=f"{type(prior).__qualname__}:{prior.config!r}")


def _best_start(problem, i: int, params: np.ndarray, start_coeffs: list, q0,
                statuses: Counter, failures: list[dict], deadline: float | None = None
                ) -> tuple[tuple | None, int]:
    """IPOPT on segment ``i`` from every start; the best run as ``(not converged, energy,
    start, z, iterations)`` (a converged run beats one that is not, then the lower finite
    energy), or None where every start failed, and the iterations spent. Every run's
    status is counted in ``statuses``; failures are listed in ``failures``."""
    best = None
    spent = 0
    for name, alpha0, seg0 in start_coeffs:
        if not np.all(np.isfinite(seg0[i])):
            continue                 # a start this segment does not have
        if deadline is not None and best is not None and time.perf_counter() > deadline:
            statuses["skipped_out_of_time"] += 1
            break
        z0 = problem.initial(alpha0[i], seg0[i], q0)
        try:
            result = problem.nlp(x0=z0, p=params, lbx=problem.lbx, ubx=problem.ubx,
                                 lbg=problem.lbg, ubg=problem.ubg)
            stats = problem.nlp.stats()
        except RuntimeError as error:  # an evaluation error IPOPT could not handle
            failures.append({"segment": i, "start": name, "status": str(error)[:200]})
            statuses["exception"] += 1
            continue
        status = str(stats.get("return_status", "unknown"))
        statuses[status] += 1
        spent += int(stats.get("iter_count", 0))
        ok = status in CONVERGED_STATUSES
        if not ok:
            failures.append({"segment": i, "start": name, "status": status})
        z = np.asarray(result["x"]).ravel()
        f = float(result["f"])
        candidate = (not ok, f, name, z, int(stats.get("iter_count", 0)))
        if np.isfinite(f) and (best is None or candidate[:2] < best[:2]):
            best = candidate
    return best, spent


class CasadiIpoptSolver(Solver):
    """Multi-start IPOPT on paper Eq. 7 with bone-length, hinge and floor constraints."""

    name: ClassVar[str] = "casadi_ipopt"
    Config: ClassVar[type] = CasadiIpoptConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"iterative", "constraints", "multi_start", "warm_start"})
    requires: ClassVar[dict] = {
        "prior": frozenset({"casadi"}),
        "observation": frozenset({"casadi"}),
    }
    # The segments are built as mean_ + basis_ @ coeffs in the CasADi graph.
    refuses: ClassVar[dict] = {"prior": frozenset({"nonlinear_decode"})}

    def __init__(self, config: CasadiIpoptConfig | None = None) -> None:
        super().__init__(config)
        self.learnt_: LearntConstraints | None = None
        self.train_: np.ndarray | None = None
        self.builds_ = 0
        self._cache: OrderedDict[tuple, _Problem] = OrderedDict()

    # ---------------------------------------------------------------- config
    def check(self, observation: Observation) -> None:
        self._check_config()
        if has_heavy_tails(observation):
            # Measured: IPOPT stops with Error_In_Step_Computation on the Student-t energy
            # (indefinite beyond s = dof), even from Gauss-Newton's minimum.
            raise CapabilityError(f"casadi_ipopt minimises Gaussian observation energies; "
                                  f"observation '{observation.name}' has heavy-tailed noise "
                                  f"(Student-t): use solver=gauss_newton or solver=scipy")

    def _check_config(self) -> None:
        cfg = self.config
        check_constraint_kinds(list(cfg.constraints), why_not=(
            f"'{CONTACT}' follows whichever foot is lowest, which no smooth NLP row does "
            f"(solver=gauss_newton has it)"))
        unknown = [s for s in cfg.starts if s not in START_KINDS]
        if unknown:
            raise ConfigError("solver.starts", f"unknown start(s) {unknown}; choose from "
                                               f"{list(START_KINDS)}")
        if not cfg.starts:
            raise ConfigError("solver.starts", "needs at least one starting point")
        Formulation(cfg.formulation)
        BoneLengthSource(cfg.bone_lengths)
        strategy(cfg.mixture)
        if cfg.hessian not in ("auto", "exact", "limited_memory"):
            raise ConfigError("solver.hessian", f"must be auto, exact or limited_memory, got "
                                                f"'{cfg.hessian}'")

    def formulation(self) -> str:
        """The formulation in use: ``auto`` resolved."""
        return Formulation(self.config.formulation).resolve(list(self.config.constraints)).value

    # ---------------------------------------------------------------- learning
    def prepare(self, train: np.ndarray, layout: SegmentLayout) -> None:
        """Learn bone lengths, hinge signs and the floor from the fold's training segments
        (rows with missing markers are left out), and keep them for the residual std."""
        self._check_config()
        train = np.asarray(train, dtype=np.float64)
        train = train[np.all(np.isfinite(train), axis=1)]
        if len(train) < 2:
            raise ConfigError("solver", f"casadi_ipopt needs at least 2 complete training "
                                        f"segments, got {len(train)}")
        self.learnt_ = learn_constraints(train, layout, float(self.config.floor_percentile))
        self.train_ = train
        enabled = [h.name for h in self.learnt_.enabled_hinges]
        log.info("casadi_ipopt: hinges %s, floor %s", enabled or "none",
                 "skipped" if self.learnt_.floor is None else f"{self.learnt_.floor:.3f} m")

    def residual_std(self, prior: Prior) -> float:
        """``s`` of the segment formulation
        (:func:`bayesmotion.inference.segment_prior.residual_std_for`)."""
        return residual_std_for(self.config.residual_std, self.train_, prior)

    # ---------------------------------------------------------------- building
    def _constraint_plan(self, layout: SegmentLayout) -> tuple[list[str], dict[str, str]]:
        """The constraint kinds that will be used, and why the others are not."""
        return constraint_plan(list(self.config.constraints), self.learnt_, layout)

    def _check_degrees_of_freedom(self, prior: Prior, layout: SegmentLayout,
                                  used: list[str]) -> None:
        """Refuse bone lengths in the coefficient formulation when they cannot hold: one
        equality per stick and frame against K unknowns (plus one length per stick when
        the lengths are estimated)."""
        if self.formulation() != Formulation.coefficients.value or "bone_lengths" not in used:
            return
        equalities = layout.n_frames * len(layout.sticks)
        unknowns = prior.n_components + (
            len(layout.sticks) if BoneLengthSource(self.config.bone_lengths)
            is BoneLengthSource.estimated else 0)
        if equalities > unknowns:
            raise ConfigError(
                "solver.formulation",
                f"{equalities} bone-length equalities ({layout.n_frames} frames x "
                f"{len(layout.sticks)} sticks) but only {unknowns} unknowns in the "
                f"coefficient formulation: no segment in the span of the prior's basis "
                f"satisfies them; use formulation=segment (or auto)")

    def _problem(self, prior: Prior, observation: Observation, layout: SegmentLayout,
                 n_values: int, used: list[str]) -> _Problem:
        """The cached NLP for this fold and constraint set, built on first use."""
        formulation = self.formulation()
        estimated = (BoneLengthSource(self.config.bone_lengths) is BoneLengthSource.estimated
                     and "bone_lengths" in used)
        residual = (self.residual_std(prior) if formulation == Formulation.segment.value
                    else None)
        key = (prior.n_components, layout.dim, n_values, tuple(used), formulation, estimated,
               residual, float(self.config.floor_margin), float(self.config.tolerance),
               hessian_choice(self.config.hessian, observation), self.config.max_seconds,
               int(self.config.max_iterations), prior_fingerprint(prior),
               self.learnt_.fingerprint() if used else None,
               type(observation).__qualname__,
               repr(observation.config), layout)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        tick = time.perf_counter()
        problem = build_problem(prior, observation, layout, n_values, used, formulation,
                                estimated, residual, self.learnt_, self.config)
        self.builds_ += 1
        log.debug("casadi_ipopt: built the NLP in %.2f s", time.perf_counter() - tick)
        self._cache[key] = problem
        while len(self._cache) > CACHE_SIZE:
            self._cache.popitem(last=False)
        return problem

    def _gauss_newton_starts(self, prior: Prior, observation: Observation,
                             batch: ObservationBatch, layout: SegmentLayout, used: list[str],
                             residual_std: float | None) -> list[tuple[str, np.ndarray]]:
        """The best few Gauss-Newton results per segment as starts (NaN where a segment
        has fewer distinct ones): the batched solver finds the promising folds in a
        fraction of IPOPT's time, and IPOPT, started at each, converges in a few
        iterations to the exact constraints (and away from the saddles a positive definite
        Gauss-Newton model can stop at)."""
        segment_space = self.formulation() == Formulation.segment.value
        if segment_space and residual_std is None:
            residual_std = self.residual_std(prior)
        plan = make_plan(prior, observation, batch, layout, self.learnt_, used,
                         GAUSS_NEWTON_PENALTIES, float(self.config.floor_margin), segment_space,
                         residual_std)
        keep = int(self.config.gauss_newton_candidates)
        found = solve_from_starts(plan, prior, observation, batch, layout,
                                  list(GAUSS_NEWTON_STARTS), GAUSS_NEWTON_OPTIONS, keep=keep)
        out = []
        for c in range(keep):
            segments = plan.to_segments(prior, found.theta[:, c])
            segments[~np.isfinite(found.energy[:, c])] = np.nan
            out.append((f"gauss_newton_{c + 1}", segments))
        return out

    # ---------------------------------------------------------------- solving
    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout, initial: np.ndarray | None = None
              ) -> ConstrainedSolution:
        """Every segment from every start; per segment the lowest-energy converged run
        (per mixture component, then Laplace-weighted, for a mixture prior). With
        ``initial (N, K)``, the caller's start per segment (its last solution, or a blended
        track's: sequences.inference=blend_restart), IPOPT runs from that alone."""
        self.check(observation)
        batch.validate()
        if initial is not None:
            initial = checked_initial(initial, len(batch), prior.n_components)
        return solve_with_mixture(
            lambda p: self._solve(p, observation, batch, layout, initial),
            self.config.mixture, prior, observation, batch, layout)

    def _solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
               layout: SegmentLayout, initial: np.ndarray | None = None
               ) -> ConstrainedSolution:
        started = time.perf_counter()
        used, skipped = self._constraint_plan(layout)
        builds_before = self.builds_
        n_values = batch.values.shape[1]
        self._check_degrees_of_freedom(prior, layout, used)
        problem = self._problem(prior, observation, layout, n_values, used)
        starts = ([("initial", prior.decode(initial))] if initial is not None else
                  starting_segments(list(self.config.starts), prior, observation, batch,
                                    layout, skipped))
        gauss_newton_seconds = 0.0
        if "gauss_newton" in self.config.starts and initial is None:
            tick = time.perf_counter()
            try:
                starts += self._gauss_newton_starts(prior, observation, batch, layout, used,
                                                    problem.residual_std)
            except CapabilityError as error:
                skipped["start gauss_newton"] = str(error)
            gauss_newton_seconds = time.perf_counter() - tick
        if not starts:
            starts = starting_segments(["prior_mean"], prior, observation, batch, layout,
                                       skipped)
        sigma = observation.batch_noise_std(batch, layout)
        weights = np.where(batch.mask, 1.0 / sigma ** 2, 0.0)
        values = np.where(batch.mask, batch.values, 0.0)
        lengths_sq = (None if self.learnt_ is None or self.learnt_.bone_lengths is None
                      else self.learnt_.bone_lengths ** 2)
        n, k = len(batch), prior.n_components
        coeffs = np.zeros((n, k))
        segments = np.zeros((n, layout.dim))
        converged = np.zeros(n, dtype=bool)
        energy = np.full(n, np.inf)
        iterations = np.zeros(n, dtype=np.int64)
        won: list[str] = [""] * n
        estimated = [] if problem.n_lengths else None
        statuses: Counter[str] = Counter()
        failures: list[dict] = []
        total_iterations = 0
        start_coeffs = [(name, prior.encode(seg), seg) for name, seg in starts]
        q0 = None
        if problem.n_lengths:
            q0 = lengths_sq if lengths_sq is not None else np.ones(problem.n_lengths)
        seconds = np.zeros(n)
        spent_per_segment = np.zeros(n, dtype=np.int64)
        budget = self.config.max_seconds
        for i in progress(range(n), desc="casadi_ipopt", unit="segment"):
            tick = time.perf_counter()
            params = np.concatenate([values[i], weights[i], problem.fixed_params])
            best, spent = _best_start(problem, i, params, start_coeffs, q0, statuses, failures,
                                      None if budget is None else tick + float(budget))
            total_iterations += spent
            spent_per_segment[i] = spent
            seconds[i] = time.perf_counter() - tick
            if best is None:
                coeffs[i] = start_coeffs[0][1][i]
                segments[i] = start_coeffs[0][2][i]
                won[i] = "none"
                if estimated is not None:
                    estimated.append([None] * problem.n_lengths)
                continue
            not_ok, f, name, z, its = best
            x = z[k:k + layout.dim]
            segments[i] = x
            coeffs[i] = (prior.encode(x[None])[0]
                         if problem.formulation == Formulation.segment.value else z[:k])
            if estimated is not None:
                estimated.append(np.sqrt(np.maximum(z[-problem.n_lengths:], 0.0)).tolist())
            converged[i], energy[i], won[i], iterations[i] = not not_ok, f, name, its
        elapsed = time.perf_counter() - started
        info = {
            "formulation": problem.formulation,
            "symbolic": problem.symbolic,
            "constraints": used,
            "constraints_skipped": skipped,
            "learnt": None if self.learnt_ is None else self.learnt_.summary(),
            "hinges_enabled": ([] if self.learnt_ is None or "hinges" not in used
                               else [h.name for h in self.learnt_.enabled_hinges]),
            "hinge_consistency": ({} if self.learnt_ is None else
                                  {h.name: float(h.consistency) for h in self.learnt_.hinges}),
            "bone_lengths": (BoneLengthSource(self.config.bone_lengths).value
                             if "bone_lengths" in used else None),
            "residual_std_m": problem.residual_std,
            "starts": [name for name, _ in starts],
            "start_won": dict(Counter(won)),
            "winner_per_segment": won,
            "energy": [float(e) if np.isfinite(e) else None for e in energy],
            "iterations": iterations.tolist(),
            "iterations_total": total_iterations,
            "statuses": dict(statuses),
            "failures": failures,
            "converged": int(converged.sum()),
            "segments": n,
            "seconds": elapsed,
            "seconds_per_segment": elapsed / max(n, 1),
            "nlp_builds": self.builds_ - builds_before,
            "gauss_newton_seconds": gauss_newton_seconds,
            "per_segment": {"iterations": spent_per_segment.tolist(),
                            "seconds": [float(t) for t in seconds],
                            "converged": converged.tolist(), "start": won},
        }
        if estimated is not None:
            info["estimated_bone_lengths_m"] = estimated
        if not converged.all():
            log.warning("casadi_ipopt: %d of %d segment(s) did not converge",
                        n - int(converged.sum()), n)
        return ConstrainedSolution(coeffs, {}, converged, info, segments,
                                   self._log_evidence(prior, observation, batch, layout,
                                                      problem, segments),
                                   residual_std=problem.residual_std)

    def _log_evidence(self, prior: Prior, observation: Observation, batch: ObservationBatch,
                      layout: SegmentLayout, problem: _Problem,
                      segments: np.ndarray) -> np.ndarray | None:
        """The Laplace evidence of each answer under the whole-segment problem, where that
        was the problem (one Gaussian, frames seen one at a time), else None. Without
        penalties: IPOPT's answers satisfy the constraints, where they are zero."""
        if problem.formulation != Formulation.segment.value or \
                "gaussian" not in prior.capabilities:
            return None
        try:
            return make_plan(prior, observation, batch, layout, self.learnt_, [],
                             PenaltyWeights(), float(self.config.floor_margin), True,
                             problem.residual_std).log_evidence(segments)
        except CapabilityError:         # an observation that couples frames
            return None


def hessian_choice(setting: str, observation: Observation) -> str:
    """``exact`` or ``limited_memory``: the config's, ``auto`` resolved by the observation
    (exact second derivatives pay for a linear model's small expression, not for a
    rendering model's)."""
    if setting != "auto":
        return setting
    return "exact" if "linear" in observation.capabilities else "limited_memory"


def build_problem(prior: Prior, observation: Observation, layout: SegmentLayout,
                  n_values: int, used: list[str], formulation: str, estimated: bool,
                  residual_std: float | None, learnt: LearntConstraints | None,
                  config: CasadiIpoptConfig, prior_as_parameters: bool = False) -> _Problem:
    """Build the NLP: SX where the observation's CasADi form allows it (fast, constants
    folded into the derivatives), MX otherwise.

    ``prior_as_parameters`` passes ``m`` and ``U`` as NLP parameters instead of constants;
    kept for the measurement that chose constants (see the module docstring).
    """
    import casadi

    try:
        return _build(casadi.SX, prior, observation, layout, n_values, used, formulation,
                      estimated, residual_std, learnt, config, prior_as_parameters)
    except (TypeError, RuntimeError, NotImplementedError) as error:
        # An observation whose CasADi form needs MX (an interpolant, a call to a Function
        # with MX inside): slower to evaluate, but the same problem.
        log.debug("casadi_ipopt: SX build failed (%s), using MX", error)
    return _build(casadi.MX, prior, observation, layout, n_values, used, formulation,
                  estimated, residual_std, learnt, config, prior_as_parameters)


def _build(kind, prior: Prior, observation: Observation, layout: SegmentLayout,
           n_values: int, used: list[str], formulation: str, estimated: bool,
           residual_std: float | None, learnt: LearntConstraints | None,
           config: CasadiIpoptConfig, prior_as_parameters: bool) -> _Problem:
    import casadi

    k, dim = prior.n_components, layout.dim
    n_sticks = len(layout.sticks)
    alpha = kind.sym("alpha", k)
    y = kind.sym("y", n_values)
    w = kind.sym("w", n_values)
    params = [y, w]
    if prior_as_parameters:
        mean = kind.sym("m", dim)
        basis = kind.sym("U", dim, k)
        params += [mean, casadi.vec(basis)]
    else:
        mean, basis = casadi.DM(prior.mean_), casadi.DM(prior.basis_)
    # Lifted: x is a variable tied to alpha by D linear equalities (x = m + U alpha, plus the
    # residual r in the segment formulation), so that every Hessian is sparse (diagonal
    # blocks, 3x3 blocks per marker) and the dense basis appears only in the constant
    # Jacobian of the ties. Expanding x = m + U alpha into the objective instead makes the
    # Hessian's K x K block a symbolic sum over every observed value: slow to build and to
    # evaluate.
    segment = kind.sym("x", dim)
    variables = [alpha, segment]
    energy = prior_casadi_energy(prior, alpha)
    tie = segment - mean - casadi.mtimes(basis, alpha)
    if formulation == Formulation.segment.value:
        residual = kind.sym("r", dim)
        variables.append(residual)
        energy = energy + casadi.sumsqr(residual) / (2.0 * residual_std ** 2)
        tie = tie - residual
    squared = None
    if estimated:
        squared = kind.sym("l2", n_sticks)
        variables.append(squared)
    predicted = observation_casadi_predict(observation, segment, layout)
    if predicted.shape != (n_values, 1):
        raise ConfigError("observation", f"observation '{observation.name}' predicts "
                                         f"{predicted.shape} values, the batch has {n_values}")
    energy = energy + 0.5 * casadi.sum1(w * (predicted - y) ** 2)
    z = casadi.vertcat(*variables)
    n_z = z.shape[0]
    lbx = np.full(n_z, -np.inf)
    ubx = np.full(n_z, np.inf)
    if estimated:
        lbx[-n_sticks:] = 0.0
    rows, lbg, ubg = [], [], []
    n_equalities = 0
    if "bone_lengths" in used:
        lengths = squared if estimated else [float(v) for v in learnt.bone_lengths ** 2]
        bone = bone_length_rows(segment, layout, lengths)
        rows += bone
        lbg += [0.0] * len(bone)
        ubg += [0.0] * len(bone)
        n_equalities = len(bone)
    if "hinges" in used:
        hinge = hinge_rows(segment, layout, learnt.enabled_hinges)
        rows += hinge
        lbg += [0.0] * len(hinge)
        ubg += [np.inf] * len(hinge)
    if "floor" in used:
        heights = foot_height_indices(layout, learnt.feet)
        lbx[k + heights] = learnt.floor - float(config.floor_margin)   # bounds on x
    p = casadi.vertcat(*params)
    g = casadi.vertcat(tie, *rows)
    # The ties' Jacobian is the constant [-U, I, (-I)]: written out, because CasADi's AD
    # needs one sweep per tie row to find it (the dense U couples every row to every alpha),
    # which was two thirds of the build time.
    tie_jacobian = [-basis, casadi.DM.eye(dim)]
    if formulation == Formulation.segment.value:
        tie_jacobian.append(-casadi.DM.eye(dim))
    if estimated:
        tie_jacobian.append(casadi.DM(dim, n_sticks))
    jacobian = kind(casadi.horzcat(*tie_jacobian))
    if rows:
        jacobian = casadi.vertcat(jacobian, casadi.jacobian(casadi.vertcat(*rows), z))
    jac_g = casadi.Function("casadi_ipopt_jac_g", [z, p], [g, jacobian], ["x", "p"],
                            ["g", "jac_g_x"])
    nlp = {"x": z, "f": energy, "p": p, "g": g}
    options = {
        "jac_g": jac_g,
        "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
        "ipopt.tol": float(config.tolerance),
        "ipopt.max_iter": int(config.max_iterations),
        "ipopt.hessian_approximation": (
            "limited-memory" if hessian_choice(config.hessian, observation) == "limited_memory"
            else "exact"),
        "error_on_fail": False,
    }
    if config.max_seconds is not None:
        options["ipopt.max_wall_time"] = float(config.max_seconds)
    solver = casadi.nlpsol("casadi_ipopt", "ipopt", nlp, options)
    fixed = (np.concatenate([prior.mean_, prior.basis_.ravel(order="F")])
             if prior_as_parameters else np.zeros(0))
    lbg = np.concatenate([np.zeros(dim), np.asarray(lbg, dtype=np.float64)])
    ubg = np.concatenate([np.zeros(dim), np.asarray(ubg, dtype=np.float64)])
    return _Problem(solver, formulation, k, dim, n_sticks if estimated else 0, lbx, ubx,
                    lbg, ubg,
                    n_equalities, residual_std, "SX" if kind is casadi.SX else "MX",
                    prior.mean_, prior.basis_, fixed)
