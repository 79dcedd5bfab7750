"""Solver ``scipy``: minimise the general energy (paper Eq. 7) segment by segment.

For each segment the solver minimises, over the prior's coefficients ``alpha``,

    E(alpha) = prior.energy(alpha) + observation.energy(prior.decode(alpha), batch, layout)

with :func:`scipy.optimize.minimize` (L-BFGS-B by default). It needs nothing from the plugins
beyond that energy API, so it serves any prior and any observation model, nonlinear ones
included; on a Gaussian prior with a linear Gaussian observation it agrees with
``closed_form``. The gradient is analytic (``prior.energy_gradient(alpha) +
observation.energy_gradient(x) @ prior.basis_``, the prior's ``decode_jacobian`` in place of
``basis_`` where its decode is not linear) when both plugins declare ``"gradient"``,
central differences of E otherwise.

Why several starts: under orthography every bone's depth is ambiguous in sign (docs/math.md,
"The energy of the iterative solvers"), so E has a minimum for each way of folding the limbs, and a
local method finds the one whose basin it starts in. The solver runs from several starts and
keeps the lowest final energy:

``prior_mean``
    The prior's mean coefficients (zeros for PCA; a mixture's heaviest component's mean).
``closed_form``
    Where the prior has ``"gaussian_mixture"`` and the observation is ``"linear"`` with
    ``"gaussian_noise"``: the exact posterior mean under the moment-matched single Gaussian
    (:mod:`bayesmotion.inference.linear_gaussian`), one gain per mask and noise pattern.
``warm``
    The previous segment's solution. Segments arrive ordered by sequence, then start frame,
    so the previous row is the overlapping neighbour: its coefficients describe nearly the
    same motion (at a sequence boundary it is merely one more start).
``mirrored``
    Copies of an estimate with depth mirrored for the whole figure and for each limb
    (:func:`bayesmotion.inference.solver_starts.depth_mirrored_starts`), encoded back with
    ``prior.encode``. The estimate mirrored is the closed-form one where there is one, else the
    best result of the starts before it in that segment (so a nonlinear observation gets mirrored
    starts).

The caller's own start (``solve(..., initial=...)``: an interactive session's last
solution, or ``sequences.inference=blend_restart``'s blended track) replaces them all: the
minimum nearest to it is what the caller asks for.

Why a change of variables ``alpha = T z`` (the preconditioner): the prior's variances span
orders of magnitude and the image term is much stiffer than the prior, so in ``alpha`` the
Hessian's condition number is ~1e6 on the embedded data: L-BFGS then needs hundreds of
iterations and stops, by its relative-decrease test, far from the minimum along the soft
directions (the depth the camera does not see). ``T`` is the inverse Cholesky factor of the
Gauss-Newton Hessian ``H = S^-1 + (J U)^T W (J U)`` (``S`` the prior's moment-matched
covariance, ``J`` the observation's Jacobian, ``W`` the observed values' inverse noise
variances), so the Hessian in ``z`` is the identity for a linear Gaussian problem and close
to it otherwise. For a linear observation ``H`` depends only on the mask and noise pattern;
otherwise it is taken at the prior-mean start of each segment. Without a Jacobian only the
prior part is used (``T`` = the prior's standard deviations for a diagonal prior). The
minimiser is unchanged; only the path and what the tolerance means change: with ``H ~ I`` a
gradient below ``tolerance`` bounds the error in ``z`` by about ``tolerance``.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, ClassVar, Optional

import numpy as np
import scipy.linalg
import scipy.optimize

from bayesmotion.config.checks import items, number
from bayesmotion.errors import ConfigError
from bayesmotion.hookspecs import hookimpl
from bayesmotion.inference.forms import (
    has_linear_form,
    observation_energy_gradient,
    observation_jacobian,
    prior_decode_jacobian,
    prior_energy_gradient,
)
from bayesmotion.inference.mixture_components import MixtureStrategy, solve_with_mixture, strategy
from bayesmotion.inference.solver_starts import (
    checked_initial,
    closed_form_estimates,
    depth_mirrored_starts,
    moment_matched,
)
from bayesmotion.interfaces import (
    Observation,
    ObservationBatch,
    PluginConfig,
    Prior,
    Solution,
    Solver,
)
from bayesmotion.progress import progress
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

#: The scipy.optimize.minimize methods offered: those that use a gradient and need no
#: Hessian (on 50 coefficients the derivative-free ones are far too slow). The functional
#: form keeps scipy's own spelling as member names, so ``solver.method=L-BFGS-B`` works.
Method = Enum("Method", {name: name for name in ("L-BFGS-B", "BFGS", "CG", "TNC", "SLSQP")},
              type=str, module=__name__)
Method.__doc__ = "A scipy.optimize.minimize method, in scipy's spelling."

#: The methods whose callback cannot stop a run (scipy.optimize.minimize's documentation).
_NO_STOP_CALLBACK = frozenset({"TNC", "SLSQP"})

#: The option each method reads its iteration limit from (TNC counts function evaluations).
_ITERATION_OPTION = {"L-BFGS-B": "maxiter", "BFGS": "maxiter", "CG": "maxiter",
                     "TNC": "maxfun", "SLSQP": "maxiter"}


class StartName(str, Enum):
    """The kinds of starting point (see the module docstring)."""

    prior_mean = "prior_mean"
    closed_form = "closed_form"
    warm = "warm"
    mirrored = "mirrored"


class _CallerStart(str, Enum):
    """The caller's own start (``solve(..., initial=...)``), not a configurable kind."""

    initial = "initial"


_CALLER_START = _CallerStart.initial


class Preconditioner(str, Enum):
    """``gauss_newton``: the prior's and the observation's curvature (the observation's part
    only where it has a Jacobian: ``"linear"`` or ``"gradient"``); ``prior``: the prior's
    moment-matched covariance alone; ``none``: optimise the raw coefficients."""

    gauss_newton = "gauss_newton"
    prior = "prior"
    none = "none"


@dataclass
class ScipyConfig(PluginConfig):
    # The scipy.optimize.minimize method.
    method: Method = Method["L-BFGS-B"]
    # minimize(tol=...): for L-BFGS-B both gtol (largest gradient component, in the
    # preconditioned variables) and ftol (relative decrease of E per step). On linear
    # Gaussian problems the Gauss-Newton preconditioner is exact and any tolerance up to
    # 1e-6 gives ~1e-11 relative agreement with closed_form in the coefficients (~1e-8 with
    # finite-difference gradients), measured on the embedded data with K = 50; 1e-10 is for
    # the problems where the preconditioner is only approximate (nonlinear observations,
    # mixtures, preconditioner=prior: there 1e-10 still leaves ~1e-4). Below ~1e-12 the
    # gradient test meets E's rounding floor (see rounding_floor_stops in the results).
    tolerance: float = number(1e-10, gt=0, le=1)
    # Per start; TNC counts function evaluations instead of iterations.
    max_iterations: int = number(2000, ge=1, le=10_000_000)
    # Which starts to run, in this order. The lowest final energy wins; a later start must
    # beat an earlier one by more than tolerance * max(1, |E|), else the earlier one wins.
    starts: list[StartName] = items(lambda: list(StartName), max_items=16)
    # At most this many starts per segment, taken in order (each mirrored copy counts).
    max_starts: Optional[int] = number(None, ge=1, le=1000)
    # The time budget per segment (seconds): a run still going when the segment's budget is
    # spent stops there (scipy's callback), later starts are skipped, and the segment is
    # reported as not converged. None: no budget.
    max_seconds: Optional[float] = number(None, gt=0, le=1e6)
    # The change of variables the optimiser works in (module docstring).
    preconditioner: Preconditioner = Preconditioner.gauss_newton
    # A prior with several Gaussian components: components (one problem per component,
    # Laplace-weighted; the closed form's estimator) or energy (the mixture's own energy,
    # whose minimum is the posterior mode). See bayesmotion.inference.mixture_components.
    mixture: MixtureStrategy = MixtureStrategy.components


# -- the prior's Gaussian summary ------------------------------------------------------------

def _prior_mean_start(prior: Prior) -> np.ndarray:
    """The heaviest mixture component's mean; zeros for a prior without a mixture form."""
    if {"gaussian", "gaussian_mixture"} & prior.capabilities:
        try:
            mixture = prior.gaussian_mixture()
            return np.array(mixture.means[int(np.argmax(mixture.weights))], dtype=np.float64)
        except NotImplementedError:
            pass
    return np.zeros(prior.n_components)


def _is_diagonal(matrix: np.ndarray) -> bool:
    return not np.any(matrix - np.diag(np.diag(matrix)))


# -- the change of variables -----------------------------------------------------------------

@dataclass(frozen=True)
class _Transform:
    """``alpha = forward @ z`` and ``z = inverse @ alpha``."""

    forward: np.ndarray
    inverse: np.ndarray

    @classmethod
    def identity(cls, k: int) -> "_Transform":
        return cls(np.eye(k), np.eye(k))

    @classmethod
    def from_hessian(cls, hessian: np.ndarray) -> "_Transform":
        """``forward = R^-1`` with ``R^T R = hessian``: the Hessian in z is the identity."""
        if _is_diagonal(hessian):
            d = np.sqrt(np.diag(hessian))
            return cls(np.diag(1.0 / d), np.diag(d))
        upper = scipy.linalg.cholesky(0.5 * (hessian + hessian.T), lower=False)
        return cls(scipy.linalg.solve_triangular(upper, np.eye(len(upper))), upper)


class _Metric:
    """The preconditioner of each segment (module docstring), cached per mask and noise
    pattern where the observation is linear."""

    def __init__(self, mode: Preconditioner, prior: Prior, observation: Observation,
                 batch: ObservationBatch, layout: SegmentLayout) -> None:
        self.prior, self.observation, self.batch, self.layout = prior, observation, batch, layout
        k = prior.n_components
        moments = moment_matched(prior) if mode is not Preconditioner.none else None
        self.precision: np.ndarray | None = None
        if moments is not None:
            covariance = moments[1]
            self.precision = (np.diag(1.0 / np.diag(covariance)) if _is_diagonal(covariance)
                              else np.linalg.inv(covariance))
        self.kind = "none" if self.precision is None else "prior"
        self.design: np.ndarray | None = None
        if self.precision is not None and mode is Preconditioner.gauss_newton:
            if "linear" in observation.capabilities:
                self.kind = "gauss_newton_linear"
                self.design = observation.matrix(layout) @ prior.basis_
            elif "gradient" in observation.capabilities:
                self.kind = "gauss_newton"
        self.noise = (observation.batch_noise_std(batch, layout)
                      if self.kind.startswith("gauss_newton") else None)
        self._fixed = (_Transform.identity(k) if self.precision is None
                       else _Transform.from_hessian(self.precision))
        self._cache: dict[bytes, _Transform] = {}

    def _with_data(self, row: int, design: np.ndarray) -> _Transform:
        seen = self.batch.mask[row]
        weights = np.zeros(len(seen))
        weights[seen] = self.noise[row, seen] ** -2.0
        return _Transform.from_hessian(self.precision + design.T @ (design * weights[:, None]))

    def transform(self, row: int, reference: np.ndarray) -> _Transform:
        """The transform for segment ``row``; ``reference`` is where a nonlinear
        observation's Jacobian is taken."""
        if self.kind == "gauss_newton_linear":
            mask = self.batch.mask[row]
            key = np.packbits(mask).tobytes() + np.where(mask, self.noise[row], 0).tobytes()
            if key not in self._cache:
                self._cache[key] = self._with_data(row, self.design)
            return self._cache[key]
        if self.kind == "gauss_newton":
            jacobian = observation_jacobian(self.observation,
                                            self.prior.decode(reference[None]), self.layout)
            jacobian = jacobian if jacobian.ndim == 2 else jacobian[0]
            try:
                return self._with_data(row, jacobian @ self.prior.basis_)
            except (np.linalg.LinAlgError, ValueError):
                log.debug("scipy: segment %d: Gauss-Newton preconditioner failed; using the "
                          "prior's", row)
        return self._fixed


# -- the energy of one segment ---------------------------------------------------------------

class _SegmentEnergy:
    """E of one segment as a function of the preconditioned variables ``z``.

    ``batched(Z)`` evaluates many points in one call of the plugins' row-wise energy API,
    which makes the finite-difference gradient affordable: its 2K points cost one call.
    """

    def __init__(self, prior: Prior, observation: Observation, row: ObservationBatch,
                 layout: SegmentLayout, transform: _Transform, analytic: bool) -> None:
        self.prior, self.observation, self.row, self.layout = prior, observation, row, layout
        self.transform = transform
        self.analytic = analytic
        self._repeated: dict[int, ObservationBatch] = {}
        self.evaluations = 0

    def to_z(self, alpha: np.ndarray) -> np.ndarray:
        return self.transform.inverse @ alpha

    def to_alpha(self, z: np.ndarray) -> np.ndarray:
        return self.transform.forward @ z

    def _rows(self, n: int) -> ObservationBatch:
        if n == 1:
            return self.row
        if n not in self._repeated:
            noise = None if self.row.noise_std is None else np.repeat(self.row.noise_std, n, 0)
            self._repeated[n] = ObservationBatch(np.repeat(self.row.values, n, 0),
                                                 np.repeat(self.row.mask, n, 0), noise)
        return self._repeated[n]

    def batched(self, z: np.ndarray) -> np.ndarray:
        """E at every row of ``z (n, K)``, ``(n,)``."""
        alpha = np.atleast_2d(z) @ self.transform.forward.T
        self.evaluations += len(alpha)
        return (self.prior.energy(alpha)
                + self.observation.energy(self.prior.decode(alpha), self._rows(len(alpha)),
                                          self.layout))

    def __call__(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        """E and dE/dz at ``z (K,)``: what minimize(jac=True) calls."""
        if not self.analytic:
            return float(self.batched(z[None])[0]), self._numerical_gradient(z)
        alpha = self.to_alpha(z)[None]
        self.evaluations += 1
        segments = self.prior.decode(alpha)
        # The gradient first: a model that renders (edge sensors) then computes its
        # predictions and their Jacobian in one pass and the energy reuses the predictions.
        data = observation_energy_gradient(self.observation, segments, self.row, self.layout)
        jacobian = prior_decode_jacobian(self.prior, alpha)
        gradient = (prior_energy_gradient(self.prior, alpha)
                    + (data @ jacobian if jacobian.ndim == 2
                       else np.einsum("nd,ndk->nk", data, jacobian)))[0]
        energy = (self.prior.energy(alpha)
                  + self.observation.energy(segments, self.row, self.layout))[0]
        return float(energy), gradient @ self.transform.forward     # chain rule

    def _numerical_gradient(self, z: np.ndarray) -> np.ndarray:
        # Central differences with bayesmotion.inference.numerics' step rule (h ~ eps^(1/3)
        # scale: the truncation and rounding errors balance), all 2K points in one batched call.
        steps = np.cbrt(np.finfo(np.float64).eps) * np.maximum(1.0, np.abs(z))
        offsets = np.diag(steps)
        values = self.batched(np.vstack([z + offsets, z - offsets]))
        k = len(z)
        return (values[:k] - values[k:]) / (2.0 * steps)


# -- the solver ------------------------------------------------------------------------------

#: Methods whose status 2 means "the line search found no decrease" (L-BFGS-B "ABNORMAL",
#: BFGS and CG "precision loss"): at a minimum whose gradient is at E's rounding floor.
_PRECISION_LOSS_STATUS = {"L-BFGS-B": 2, "BFGS": 2, "CG": 2}


@dataclass
class _Run:
    """One start's local minimisation."""

    start: str
    energy: float
    z: np.ndarray
    converged: bool
    message: str


@dataclass
class _Tally:
    """What ``Solution.info`` reports."""

    tried: int = 0
    iterations: int = 0
    evaluations: int = 0
    start_failures: int = 0
    rounding_floor_stops: int = 0
    out_of_time: int = 0
    wins: Counter = field(default_factory=Counter)


def _better(candidate: _Run, best: _Run | None, tolerance: float) -> bool:
    """Whether ``candidate`` replaces ``best``: lower by more than ``tolerance * max(1, |E|)``
    (the accuracy to which the relative-decrease test places a minimum's energy), or as low
    within that and converged where ``best`` is not. Equal minima reached from several starts
    thus stay with the first, and "wins" counts the starts that found a better minimum."""
    if not np.isfinite(candidate.energy):
        return False
    if best is None:
        return True
    margin = tolerance * max(1.0, abs(best.energy))
    if candidate.energy < best.energy - margin:
        return True
    return (candidate.energy <= best.energy + margin and candidate.converged
            and not best.converged)


class ScipySolver(Solver):
    """Multi-start local minimisation of paper Eq. 7 for any prior and observation."""

    name: ClassVar[str] = "scipy"
    Config: ClassVar[type] = ScipyConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"iterative", "multi_start",
                                                        "warm_start"})
    requires: ClassVar[dict] = {}

    def _checked_options(self) -> tuple[str, float, dict, list[StartName], Preconditioner]:
        cfg = self.config
        try:
            method = Method(cfg.method).value
        except ValueError:
            raise ConfigError("solver.method", f"unknown method '{cfg.method}'; the methods "
                                               f"are {', '.join(m.value for m in Method)}"
                              ) from None
        try:
            starts = [StartName(s) for s in cfg.starts]
            mode = Preconditioner(cfg.preconditioner)
        except ValueError as exc:
            raise ConfigError("solver", str(exc)) from None
        strategy(cfg.mixture)
        if not starts:
            raise ConfigError("solver.starts", "needs at least one start; the starts are "
                                               f"{', '.join(s.value for s in StartName)}")
        options = {_ITERATION_OPTION[method]: int(cfg.max_iterations)}
        return method, float(cfg.tolerance), options, list(dict.fromkeys(starts)), mode

    def solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
              layout: SegmentLayout, initial: np.ndarray | None = None) -> Solution:
        """Every segment from every start; ``initial (N, K)``: the caller's start per
        segment, which then is the only one."""
        batch.validate()
        self._checked_options()
        if initial is not None:
            initial = checked_initial(initial, len(batch), prior.n_components)
        return solve_with_mixture(
            lambda p: self._solve(p, observation, batch, layout, initial),
            self.config.mixture, prior, observation, batch, layout)

    def _solve(self, prior: Prior, observation: Observation, batch: ObservationBatch,
               layout: SegmentLayout, initial: np.ndarray | None = None) -> Solution:
        started = time.perf_counter()
        method, tolerance, options, start_names, mode = self._checked_options()
        if initial is not None:
            start_names = [_CALLER_START]
        n = len(batch)
        analytic = ("gradient" in prior.capabilities
                    and "gradient" in observation.capabilities)
        prior_mean = _prior_mean_start(prior)
        metric = _Metric(mode, prior, observation, batch, layout)

        closed, gains = None, 0
        exact = ({"gaussian_mixture"} <= prior.capabilities
                 and has_linear_form(observation))
        if exact and n and {StartName.closed_form, StartName.mirrored} & set(start_names):
            closed, gains = closed_form_estimates(prior, observation, batch, layout)
        view = observation.view_direction()
        mirrored_closed = None
        if closed is not None and StartName.mirrored in start_names:
            mirrored_closed = [prior.encode(m) for m in
                               depth_mirrored_starts(prior.decode(closed), layout, view)]

        coeffs = np.tile(prior_mean, (n, 1))
        converged = np.zeros(n, dtype=bool)
        iterations = np.zeros(n, dtype=np.int64)
        seconds = np.zeros(n)
        won = ["none"] * n
        tally = _Tally()
        for i in progress(range(n), desc="scipy", unit="segment"):
            segment_started = time.perf_counter()
            iterations_before = tally.iterations
            energy = _SegmentEnergy(prior, observation, batch.select(slice(i, i + 1)), layout,
                                    metric.transform(i, prior_mean), analytic)

            def starts_of(name: StartName, best: _Run | None) -> list[np.ndarray]:
                if name is _CALLER_START:
                    return [initial[i]]
                if name is StartName.prior_mean:
                    return [prior_mean]
                if name is StartName.closed_form:
                    return [] if closed is None else [closed[i]]
                if name is StartName.warm:
                    return [] if i == 0 else [coeffs[i - 1]]
                if mirrored_closed is not None:
                    return [m[i] for m in mirrored_closed]
                if best is not None:         # mirror the best result so far
                    source = prior.decode(energy.to_alpha(best.z)[None])
                    return [prior.encode(m)[0]
                            for m in depth_mirrored_starts(source, layout, view)]
                return []

            deadline = (None if self.config.max_seconds is None
                        else segment_started + float(self.config.max_seconds))
            best = self._best_run(energy, start_names, starts_of, prior_mean, method,
                                  tolerance, options, tally, deadline)
            tally.evaluations += energy.evaluations
            iterations[i] = tally.iterations - iterations_before
            seconds[i] = time.perf_counter() - segment_started
            if best is None:
                log.warning("scipy: segment %d: every start ended at a non-finite energy; "
                            "the prior mean is returned", i)
                tally.wins["none"] += 1
                continue
            coeffs[i] = energy.to_alpha(best.z)
            converged[i] = best.converged
            won[i] = best.start
            tally.wins[best.start] += 1
            if not best.converged:
                log.debug("scipy: segment %d: the best start (%s) did not converge: %s",
                          i, best.start, best.message)

        failures = int(n - converged.sum())
        if failures:
            log.warning("scipy: %d of %d segment(s) did not converge (%s, tolerance %g, "
                        "max_iterations %d)", failures, n, method, tolerance,
                        self.config.max_iterations)
        elapsed = time.perf_counter() - started
        info = {
            "method": method,
            "gradient": "analytic" if analytic else "finite_differences",
            "preconditioner": metric.kind,
            "segments": n,
            "starts_tried": tally.tried,
            "starts_per_segment": tally.tried / n if n else 0.0,
            "iterations": tally.iterations,
            "energy_evaluations": tally.evaluations,
            "failures": failures,
            "start_failures": tally.start_failures,
            "rounding_floor_stops": tally.rounding_floor_stops,
            "wins": dict(sorted(tally.wins.items())),
            "closed_form_gains": gains,
            "out_of_time": tally.out_of_time,
            "seconds": elapsed,
            "seconds_per_segment": elapsed / n if n else 0.0,
            "per_segment": {"iterations": iterations.tolist(),
                            "seconds": [float(t) for t in seconds],
                            "converged": converged.tolist(), "start": won},
        }
        log.info("scipy: %d segment(s), %.1f starts each, %d iterations, %d not converged, "
                 "%.3g s", n, info["starts_per_segment"], tally.iterations, failures, elapsed)
        return Solution(coeffs, {}, converged, info)

    def _best_run(self, energy: _SegmentEnergy, start_names: list[StartName],
                  starts_of: Callable[[StartName, "_Run | None"], list[np.ndarray]],
                  prior_mean: np.ndarray, method: str, tolerance: float, options: dict,
                  tally: _Tally, deadline: float | None = None) -> "_Run | None":
        """One segment: minimise from each start of each kind in order (at most
        ``max_starts``, none twice, none after ``deadline``) and keep the lowest finite
        energy; from the prior mean when no requested start exists for it. None when every
        run ended non-finite."""
        cap = self.config.max_starts
        best: _Run | None = None
        done: list[np.ndarray] = []
        for name in start_names:
            for start in starts_of(name, best):
                if cap is not None and len(done) >= cap:
                    break
                if deadline is not None and done and time.perf_counter() > deadline:
                    break
                if any(np.array_equal(start, d) for d in done):
                    continue        # e.g. warm == closed form: the same path again
                done.append(start)
                run = self._minimise(energy, name.value, start, method, tolerance, options,
                                     tally, deadline)
                if _better(run, best, tolerance):
                    best = run
        if not done:      # no requested start exists for this segment
            run = self._minimise(energy, StartName.prior_mean.value, prior_mean, method,
                                 tolerance, options, tally)
            best = run if _better(run, None, tolerance) else None
        return best

    @staticmethod
    def _minimise(energy: _SegmentEnergy, name: str, start: np.ndarray, method: str,
                  tolerance: float, options: dict, tally: _Tally,
                  deadline: float | None = None) -> _Run:
        """Minimise from ``start``; a stop at E's rounding floor counts as converged.

        With an absolute gradient tolerance, a segment of large energy (a motion the prior
        fits badly, E ~ 1e4) can end with its gradient a little above ``tolerance`` because
        E itself no longer decreases in floating point: the line search fails (L-BFGS-B's
        "ABNORMAL"). That is the relative-decrease test met, not a failure, where the
        gradient is already below ``sqrt(tolerance)`` (then no step changes E beyond
        rounding); it is counted apart, as ``rounding_floor_stops``.
        """
        stopped = []

        def out_of_time(intermediate_result=None) -> None:
            if deadline is not None and time.perf_counter() > deadline:
                stopped.append(True)
                raise StopIteration

        # scipy stops a run whose callback raises StopIteration, except for TNC and SLSQP:
        # for those the budget is checked between starts only.
        callback = (out_of_time if deadline is not None and method not in _NO_STOP_CALLBACK
                    else None)
        result = scipy.optimize.minimize(energy, energy.to_z(np.asarray(start, np.float64)),
                                         jac=True, method=method, tol=tolerance,
                                         options=options, callback=callback)
        success = bool(result.success) and not stopped
        tally.out_of_time += int(bool(stopped))
        if (not success and not stopped
                and result.status == _PRECISION_LOSS_STATUS.get(method)
                and np.isfinite(result.fun) and getattr(result, "jac", None) is not None
                and np.max(np.abs(result.jac)) <= np.sqrt(tolerance)):
            success = True
            tally.rounding_floor_stops += 1
        tally.tried += 1
        tally.iterations += int(getattr(result, "nit", 0) or 0)
        tally.start_failures += int(not success)
        return _Run(name, float(result.fun), np.asarray(result.x), success, str(result.message))


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [ScipySolver]
