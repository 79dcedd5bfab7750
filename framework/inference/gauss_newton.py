"""Levenberg-Marquardt on the energy of paper Eq. 7, batched over many small problems.

Eq. 7 is a sum of squares plus the prior's energy: ``E = E_prior + |W^1/2 (f(x) - y)|^2 / 2``
(plus penalties, which are squares too). Its Gauss-Newton curvature ``H = d^2 E_prior +
J^T W J`` needs only first derivatives of the observation, is positive definite, and is
exact where the observation is linear: one undamped step from anywhere then lands on the
closed form's answer. Levenberg-Marquardt damps the step, ``(H + lambda diag(H)) step = -g``,
and adapts ``lambda`` by how well the quadratic model predicted the decrease (Nielsen's
rule), which makes it safe far from the minimum and Newton-fast near it.

Why batched: a run solves many segments, each from several starts, and each problem is small
(K = 20 to 50 coefficients, or a segment's D = 540 coordinates with block-diagonal
curvature). One vectorised step for every problem at once turns hundreds of tiny numpy
calls into a few large ones; each problem keeps its own damping, convergence test and
iteration count, and leaves the batch when it converges, is pruned or stalls.

A problem is a :class:`Problem`: the energy at many points, and its linearisation (energy,
gradient, curvature) with a way to solve a damped step. :class:`CoefficientProblem` works on
the prior's coefficients; :class:`SegmentProblem` on whole segments under the probabilistic
PCA prior of :mod:`bayesmotion.inference.segment_prior` (what penalised bone lengths need).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from bayesmotion.inference.forms import (
    prior_curvature,
    prior_decode_jacobian,
    prior_energy_gradient,
)
from bayesmotion.inference.kinematic_constraints import Penalties
from bayesmotion.inference.least_squares_terms import ObservationTerms, Terms
from bayesmotion.inference.segment_prior import SegmentGaussian
from bayesmotion.interfaces import ObservationBatch, Prior
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

#: A damping beyond this means no step decreases the energy: the problem has stalled.
MAX_DAMPING = 1e16


class Problem(Protocol):
    """A batch of least-squares problems over ``theta (n, P)``; ``rows (n,)`` says which
    segment of the batch each problem belongs to. :func:`minimise` linearises every trial
    point (the energy comes with the curvature), so a problem needs no energy alone."""

    def linearise(self, theta: np.ndarray, rows: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy ``(n,)``, gradient ``(n, P)`` and curvature (an array of ``n`` rows)."""

    def step(self, gradient: np.ndarray, curvature: np.ndarray, damping: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """The damped step ``(n, P)`` and ``step^T H step`` (undamped ``H``) ``(n,)``."""

    def retract(self, theta: np.ndarray) -> np.ndarray:
        """``theta`` moved back onto what must hold exactly (identity where nothing)."""


class CoefficientProblem:
    """Eq. 7 over the prior's coefficients ``alpha``, ``x = m + U alpha``.

    Curvature: the prior's (:func:`bayesmotion.inference.forms.prior_curvature`, exact for a
    Gaussian) plus ``U^T J^T W J U`` from the frame blocks, plus the penalties' ``U^T G U``.
    For a prior that declares ``nonlinear_decode``, ``U`` is its ``decode_jacobian`` at
    each row, taken afresh at every step.
    """

    def __init__(self, prior: Prior, observation: ObservationTerms, batch: ObservationBatch,
                 layout: SegmentLayout, penalties: Penalties | None = None) -> None:
        self.prior, self.observation, self.batch, self.layout = prior, observation, batch, layout
        self.penalties = penalties
        k = prior.n_components
        self.basis_by_frame = prior.basis_.reshape(layout.n_frames, layout.n_markers * 3, k)
        # A single Gaussian's curvature is its precision everywhere: found once, not at
        # every step.
        self.prior_precision = (prior_curvature(prior, np.zeros((1, k)))[0]
                                if "gaussian" in prior.capabilities else None)

    def retract(self, theta: np.ndarray) -> np.ndarray:
        return theta

    def _terms(self, segments: np.ndarray, rows: np.ndarray) -> Terms:
        terms = self.observation(segments, self.batch.select(rows))
        if self.penalties is not None:
            terms = terms + self.penalties.terms(segments, self.layout)
        return terms

    def linearise(self, theta, rows):
        terms = self._terms(self.prior.decode(theta), rows)
        energy = self.prior.energy(theta) + terms.energy
        prior_part = (self.prior_precision if self.prior_precision is not None
                      else prior_curvature(self.prior, theta))
        jacobian = prior_decode_jacobian(self.prior, theta)
        if jacobian.ndim == 3:
            # The decode's own Jacobian at every row (Gauss-Newton: its second derivative
            # is left out, as the observations' is).
            gradient = prior_energy_gradient(self.prior, theta) + np.einsum(
                "nd,ndk->nk", terms.gradient, jacobian)
            by_frame = jacobian.reshape(len(theta), self.layout.n_frames, -1,
                                        jacobian.shape[-1])
            return energy, gradient, prior_part + terms.reduced_curvature(by_frame)
        gradient = prior_energy_gradient(self.prior, theta) + terms.gradient @ self.prior.basis_
        curvature = prior_part + terms.reduced_curvature(self.basis_by_frame)
        return energy, gradient, curvature

    def step(self, gradient, curvature, damping):
        diagonal = np.diagonal(curvature, axis1=1, axis2=2)
        damped = curvature + (damping[:, None] * np.maximum(diagonal, 1e-300))[:, :, None] \
            * np.eye(curvature.shape[1])
        step = -np.linalg.solve(damped, gradient[..., None])[..., 0]
        return step, np.einsum("nk,nkl,nl->n", step, curvature, step)


class SegmentProblem:
    """Eq. 7 over whole segments ``x`` with the probabilistic PCA prior: the curvature is
    ``s^-2 I + G - Q C Q^T`` with ``G`` the data's and the penalties' frame blocks, solved by
    :meth:`bayesmotion.inference.segment_prior.SegmentGaussian.solve`."""

    def __init__(self, segment_prior: SegmentGaussian, observation: ObservationTerms,
                 batch: ObservationBatch, layout: SegmentLayout,
                 penalties: Penalties | None = None,
                 retraction: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.segment_prior, self.observation = segment_prior, observation
        self.batch, self.layout, self.penalties = batch, layout, penalties
        self.retraction = retraction

    def retract(self, theta: np.ndarray) -> np.ndarray:
        """Through ``retraction`` (bone lengths set exactly: a step along the constraints'
        tangent leaves them to second order, and a stiff penalty would then allow only
        short steps along the curved set of admissible poses)."""
        return theta if self.retraction is None else self.retraction(theta)

    def linearise(self, theta, rows):
        terms = self.observation(theta, self.batch.select(rows))
        if self.penalties is not None:
            terms = terms + self.penalties.terms(theta, self.layout)
        if terms.blocks is None:
            from bayesmotion.errors import CapabilityError

            raise CapabilityError(
                f"observation '{self.observation.observation.name}' couples frames: solving "
                f"whole segments needs observations that see each frame on its own; use the "
                f"coefficient formulation")
        return (self.segment_prior.energy(theta) + terms.energy,
                self.segment_prior.gradient(theta) + terms.gradient, terms.blocks)

    def log_evidence(self, theta: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The Laplace approximation of ``log int N(x; prior) exp(-E_data(x)) dx`` at each
        estimate ``theta``: ``log_normaliser - E(theta) - log det H / 2`` with ``H`` the
        Gauss-Newton curvature (the ``2 pi`` factors of the density and of the integral
        cancel). Exact for linear Gaussian observations without penalties; what compares
        a mixture's components when each was solved in this formulation
        (:mod:`bayesmotion.inference.mixture_components`). The integral is over all ``D``
        coordinates, not only the set of exact bone lengths the retraction keeps to
        (measured on the default experiment: restricted to that set's tangent space, the
        same component wins on every segment)."""
        energy, _, blocks = self.linearise(theta, rows)
        return (self.segment_prior.log_normaliser() - energy
                - 0.5 * self.segment_prior.log_det_curvature(blocks))

    def step(self, gradient, curvature, damping):
        inverse_variance = 1.0 / self.segment_prior.residual_std ** 2
        damped = curvature.copy()
        diagonal = np.einsum("nlii->nli", damped)            # a writable view of the diagonal
        diagonal += inverse_variance
        diagonal *= 1.0 + damping[:, None, None]
        step = self.segment_prior.solve_inplace(damped, -gradient)
        by_frame = step.reshape(curvature.shape[:3])
        quadratic = (np.sum(by_frame * (curvature @ by_frame[..., None])[..., 0], axis=(1, 2))
                     + inverse_variance * np.sum(step * step, axis=1)
                     - self.segment_prior.rank_k_quadratic(step))
        return step, quadratic


@dataclass(frozen=True)
class Options:
    """``tolerance``: a problem has converged when the step's predicted decrease is below
    ``tolerance * max(1, |E|)`` (the Newton decrement: near a minimum the energy is then
    within that of it); ``max_seconds``: the whole call's budget (None: none);
    ``prune_after`` / ``prune_margin``: after that many iterations a problem whose energy is
    more than the margin above the best of its segment (its other starts and ``known``) is
    dropped (``prune_after=0``: never)."""

    max_iterations: int = 100
    tolerance: float = 1e-10
    initial_damping: float = 1e-8
    max_seconds: float | None = None
    prune_after: int = 0
    prune_margin: float = 50.0


@dataclass
class Result:
    """Per problem: ``theta``, ``energy``, ``converged``, ``pruned``, ``iterations`` and
    ``seconds`` (each iteration's time shared among the problems it stepped)."""

    theta: np.ndarray
    energy: np.ndarray
    converged: np.ndarray
    pruned: np.ndarray
    iterations: np.ndarray
    seconds: np.ndarray
    out_of_time: bool = False


def minimise(problem: Problem, theta: np.ndarray, rows: np.ndarray, options: Options,
             known: np.ndarray | None = None) -> Result:
    """Levenberg-Marquardt from every row of ``theta (n, P)`` at once.

    ``rows (n,)``: the segment of each problem (problems of one segment are its starts, and
    are pruned against each other); ``known``: per segment, the best energy already found
    elsewhere (+inf where none), which pruning also compares with.
    """
    started = time.perf_counter()
    theta = np.array(theta, dtype=np.float64, copy=True)
    rows = np.asarray(rows, dtype=np.int64)
    n = len(theta)
    energy, gradient, curvature = problem.linearise(theta, rows)
    energy = np.array(energy, dtype=np.float64)
    gradient, curvature = np.array(gradient), np.array(curvature)
    damping = np.full(n, float(options.initial_damping))
    growth = np.full(n, 2.0)
    active = np.isfinite(energy)
    converged = np.zeros(n, dtype=bool)
    pruned = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=np.int64)
    seconds = np.zeros(n)
    seconds[:] = (time.perf_counter() - started) / max(n, 1)
    out_of_time = False
    for iteration in range(int(options.max_iterations)):
        index = np.flatnonzero(active)
        if not len(index):
            break
        if options.max_seconds is not None and time.perf_counter() - started > \
                options.max_seconds:
            out_of_time = True
            break
        tick = time.perf_counter()
        e = energy[index]
        step, quadratic = problem.step(gradient[index], curvature[index], damping[index])
        predicted = -(np.einsum("np,np->n", gradient[index], step) + 0.5 * quadratic)
        trial = problem.retract(theta[index] + step)
        # The trial points are linearised at once (energy, gradient and curvature in one
        # pass: a rendering model computes its predictions and Jacobian together), since
        # most damped steps are accepted; a rejected one wastes its curvature.
        trial_energy, trial_gradient, trial_curvature = problem.linearise(trial, rows[index])
        scale = np.maximum(1.0, np.abs(e))
        small = predicted <= options.tolerance * scale
        # At the rounding floor a converged step may not decrease E: accept it within that.
        allowance = np.where(small, 1e-13 * scale, 0.0)
        decreased = np.isfinite(trial_energy) & (trial_energy <= e + allowance)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (e - trial_energy) / np.maximum(predicted, np.finfo(float).tiny)
        accept = decreased & ((ratio > 0) | small)
        good, bad = index[accept], index[~accept]
        damping[good] *= np.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio[accept] - 1.0) ** 3)
        growth[good] = 2.0
        damping[bad] *= growth[bad]
        growth[bad] *= 2.0
        theta[good] = trial[accept]
        energy[good] = trial_energy[accept]
        gradient[good] = trial_gradient[accept]
        curvature[good] = trial_curvature[accept]
        done = index[small & (accept | (damping[index] <= 1.0))]
        converged[done] = True
        active[done] = False
        stalled = index[damping[index] > MAX_DAMPING]
        active[stalled] = False
        active &= np.isfinite(energy)
        iterations[index] += 1
        seconds[index] += (time.perf_counter() - tick) / len(index)
        if options.prune_after and iteration + 1 == options.prune_after:
            pruned = _prune(energy, rows, known, options.prune_margin)
            active &= ~pruned
    return Result(theta, energy, converged, pruned, iterations, seconds, out_of_time)


def _prune(energy: np.ndarray, rows: np.ndarray, known: np.ndarray | None,
           margin: float) -> np.ndarray:
    """Problems whose energy is more than ``margin`` above their segment's best."""
    best = np.full(int(rows.max()) + 1 if len(rows) else 0, np.inf)
    if known is not None:
        best[:len(known)] = np.minimum(best[:len(known)], known[:len(best)])
    np.minimum.at(best, rows, np.where(np.isfinite(energy), energy, np.inf))
    return ~(energy <= best[rows] + margin)
