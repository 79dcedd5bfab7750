"""The forms of a model that only some solvers need: analytic derivatives, CasADi
expressions.

A model (prior, observation, renderer) gives its log density or its prediction, and that
is all its interface asks (numpyro's split: a model never names its solver's backend).
Where a model can do more it declares so by capability and implements the method of the
protocol below: ``"gradient"`` an analytic derivative, ``"casadi"`` a CasADi expression.
The solvers ask for these forms through the functions here, which use the model's own
where it declares one, fall back to what the framework can do itself (numerical
derivatives, the matrix of a linear model) and otherwise say which capability is missing.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from bayesmotion.errors import CapabilityError
from bayesmotion.interfaces import Observation, ObservationBatch, Prior, Renderer, StudentT
from bayesmotion.segments.cutting import SegmentLayout


@runtime_checkable
class GradientPrior(Protocol):
    """A prior declaring ``"gradient"``: the energy's analytic gradient."""

    def energy_gradient(self, coeffs: np.ndarray) -> np.ndarray:
        """``dE/dcoeffs (N, K)`` of ``energy`` at coefficients ``(N, K)``."""


@runtime_checkable
class CasadiPrior(Protocol):
    """A prior declaring ``"casadi"``: the energy as a CasADi expression."""

    def casadi_energy(self, coeffs: Any) -> Any:
        """The energy of one symbolic coefficient vector ``(K, 1)``."""


@runtime_checkable
class GradientObservation(Protocol):
    """An observation declaring ``"gradient"``: the prediction's analytic Jacobian."""

    def jacobian(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """``df/dx``: ``(R, D)`` when the same for every segment, else ``(N, R, D)``."""


@runtime_checkable
class EnergyGradientObservation(Protocol):
    """An observation declaring ``"gradient"`` that computes its energy's gradient itself
    (a rendering model: predictions and Jacobian in one pass, reused by the energy)."""

    def energy_gradient(self, segments: np.ndarray, batch: ObservationBatch,
                        layout: SegmentLayout) -> np.ndarray:
        """``dE/dx (N, D)`` of ``energy``."""


@runtime_checkable
class FrameJacobianObservation(Protocol):
    """An observation declaring ``"gradient"`` whose values are frame-major, the same number
    per frame, each depending on its own frame's markers only (edge sensors): its Jacobian
    as the diagonal blocks, without the zeros between them."""

    def frame_jacobians(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """``(N, L, R / L, M * 3)``: each frame's values by that frame's markers."""


@runtime_checkable
class LinearisedObservation(Protocol):
    """An observation declaring ``"linearised"``: a linear Gaussian stand-in for its values
    (a perspective camera's weak-perspective approximation), what starts an iterative
    solver near the answer and gives a closed-form posterior where the model has none."""

    def linearised(self, batch: ObservationBatch, layout: SegmentLayout
                   ) -> tuple[Observation, ObservationBatch]:
        """A model declaring ``"linear"`` and ``"gaussian_noise"``, and ``batch`` in its
        terms."""


@runtime_checkable
class CasadiObservation(Protocol):
    """An observation declaring ``"casadi"``: the prediction as a CasADi expression."""

    def casadi_predict(self, segment: Any, layout: SegmentLayout) -> Any:
        """``f(x)`` ``(R, 1)`` of one symbolic segment ``(D, 1)``."""


@runtime_checkable
class GradientRenderer(Protocol):
    """A renderer declaring ``"gradient"``: the sensor responses' analytic Jacobian, alone
    and together with the responses (what an iterative solver asks for at every step, in
    one pass over the geometry)."""

    def responses_jacobian(self, markers: np.ndarray, sticks: Any, camera: Any,
                           grid: Any) -> np.ndarray:
        """``d responses / d markers``: ``(T, grid.size, M * 3)``, frame by frame."""

    def responses_and_jacobian(self, markers: np.ndarray, sticks: Any, camera: Any,
                               grid: Any) -> tuple[np.ndarray, np.ndarray]:
        """The responses and their Jacobian at once."""


@runtime_checkable
class CasadiRenderer(Protocol):
    """A renderer declaring ``"casadi"``: the responses as a CasADi expression."""

    def casadi_responses(self, markers: Any, sticks: Any, camera: Any, grid: Any) -> Any:
        """The responses ``(grid.size, 1)`` of one frame's symbolic markers ``(M * 3, 1)``."""


def _declared(model: Any, capability: str, protocol: type) -> bool:
    """Whether ``model`` declares ``capability``; one that declares it without the
    protocol's method is a broken promise, named here."""
    if capability not in model.capabilities:
        return False
    if not isinstance(model, protocol):
        raise CapabilityError(f"{model.kind} '{model.name}' declares '{capability}' but has no "
                              f"{', '.join(_methods(protocol))}")
    return True


def _methods(protocol: type) -> list[str]:
    return [name for name in vars(protocol) if not name.startswith("_")]


def _require(model: Any, capability: str, protocol: type, what: str) -> None:
    """Refuse a model that does not declare ``capability``, naming ``what`` it lacks."""
    if not _declared(model, capability, protocol):
        raise CapabilityError(f"{model.kind} '{model.name}' has no {what}: it does not "
                              f"declare '{capability}'")


def prior_energy_gradient(prior: Prior, coeffs: np.ndarray) -> np.ndarray:
    """``dE/dcoeffs (N, K)``: the prior's own (``"gradient"``), else central differences."""
    coeffs = np.atleast_2d(coeffs)
    if _declared(prior, "gradient", GradientPrior):
        return prior.energy_gradient(coeffs)
    from bayesmotion.inference.numerics import numerical_gradient

    return numerical_gradient(prior.energy, coeffs)


def prior_decode_jacobian(prior: Prior, coeffs: np.ndarray) -> np.ndarray:
    """The decode's Jacobian at coefficients ``(N, K)``: ``basis_ (D, K)`` itself for a
    linear prior (the same for every row, never broadcast), ``(N, D, K)`` from the prior's
    ``decode_jacobian`` for one that declares ``"nonlinear_decode"``."""
    if "nonlinear_decode" in prior.capabilities:
        return np.asarray(prior.decode_jacobian(np.atleast_2d(coeffs)))
    return prior.basis_


def prior_curvature(prior: Prior, coeffs: np.ndarray) -> np.ndarray:
    """``(N, K, K)``: the Hessian of the prior's energy at coefficients ``(N, K)``, or a
    positive definite stand-in where the exact one is not.

    A single Gaussian (``"gaussian"``): its precision, exact. A mixture
    (``"gaussian_mixture"``): the components' precisions weighted by their responsibilities
    at ``coeffs``, the Gauss-Newton part of the log-sum-exp's Hessian (the rest, the spread
    of the components' gradients, can make it indefinite). Otherwise central differences of
    the gradient, symmetrised, with negative eigenvalues clipped to zero.
    """
    coeffs = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
    n, k = coeffs.shape
    mixture = None
    if {"gaussian", "gaussian_mixture"} & prior.capabilities:
        try:
            mixture = prior.gaussian_mixture()
        except NotImplementedError:
            mixture = None
    if mixture is not None:
        precisions = np.linalg.inv(np.asarray(mixture.covariances, dtype=np.float64))
        if len(precisions) == 1 or "gaussian" in prior.capabilities:
            return np.broadcast_to(precisions[0], (n, k, k))
        log_weights = np.log(np.asarray(mixture.weights, dtype=np.float64))
        centred = coeffs[:, None, :] - np.asarray(mixture.means)[None]         # (N, C, K)
        maha = np.einsum("nci,cij,ncj->nc", centred, precisions, centred)
        _, logdet = np.linalg.slogdet(precisions)
        log_r = log_weights + 0.5 * logdet - 0.5 * maha
        log_r -= log_r.max(axis=1, keepdims=True)
        r = np.exp(log_r)
        r /= r.sum(axis=1, keepdims=True)
        return np.einsum("nc,cij->nij", r, precisions)
    from bayesmotion.inference.numerics import numerical_jacobian

    hessian = numerical_jacobian(lambda a: prior_energy_gradient(prior, a), coeffs)
    hessian = 0.5 * (hessian + np.swapaxes(hessian, 1, 2))
    values, vectors = np.linalg.eigh(hessian)
    return np.einsum("nij,nj,nkj->nik", vectors, np.maximum(values, 0.0), vectors)


def prior_casadi_energy(prior: Prior, coeffs: Any) -> Any:
    """The prior's energy as a CasADi expression; it must declare ``"casadi"``."""
    _require(prior, "casadi", CasadiPrior, "CasADi form")
    return prior.casadi_energy(coeffs)


def observation_jacobian(observation: Observation, segments: np.ndarray,
                         layout: SegmentLayout) -> np.ndarray:
    """``df/dx``: the matrix of a linear model, the model's own (``"gradient"``), the parts'
    stacked for a sum of models, else numerical differences of ``predict``."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        blocks = [observation_jacobian(p, segments, layout) for p in observation.parts]
        if all(b.ndim == 2 for b in blocks):
            return np.vstack(blocks)
        n = len(segments)
        return np.concatenate([np.broadcast_to(b, (n,) + b.shape) if b.ndim == 2 else b
                               for b in blocks], axis=1)
    if "linear" in observation.capabilities:
        return observation.matrix(layout)
    if _declared(observation, "gradient", GradientObservation):
        return observation.jacobian(segments, layout)
    from bayesmotion.inference.numerics import numerical_jacobian

    return numerical_jacobian(lambda x: observation.predict(x, layout), segments)


def observation_energy_gradient(observation: Observation, segments: np.ndarray,
                                batch: ObservationBatch, layout: SegmentLayout) -> np.ndarray:
    """``dE/dx (N, D)`` of the observation's energy ``|(f(x) - y) / sigma|^2 / 2`` (or of
    its heavy-tailed ``residual_loss``); for a sum of models, the parts' gradients added
    (no stacked Jacobian of every part)."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        return sum(observation_energy_gradient(part, segments, rows, layout)
                   for part, rows in observation.part_batches(batch, layout))
    if "gradient" in observation.capabilities and "linear" not in observation.capabilities \
            and isinstance(observation, EnergyGradientObservation):
        return observation.energy_gradient(segments, batch, layout)
    scaled = observation.weighted_residuals(segments, batch, layout)
    loss = observation.residual_loss()
    if loss is not None:
        scaled = loss.weights(scaled) * scaled
    scaled = scaled / observation.batch_noise_std(batch, layout)
    jacobian = observation_jacobian(observation, segments, layout)
    if jacobian.ndim == 2:
        return scaled @ jacobian
    return np.einsum("nr,nrd->nd", scaled, jacobian)


def loss_columns(observation: Observation, layout: SegmentLayout
                 ) -> list[tuple[slice, StudentT | None]]:
    """Each stretch of the observed values with its model's likelihood tails
    (:meth:`Observation.residual_loss`; None: Gaussian): one stretch, or one per part of a
    sum of models. For code that builds the data's energy itself (a symbolic solver)."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        return [(columns, part.residual_loss())
                for part, columns in zip(observation.parts, observation.columns(layout))]
    return [(slice(0, len(observation.noise_std(layout))), observation.residual_loss())]


def has_heavy_tails(observation: Observation) -> bool:
    """Whether any of the observation's values (any part's, for a sum) has a heavy-tailed
    likelihood: what a solver of Gaussian energies only refuses."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    parts = (observation.parts if isinstance(observation, CompositeObservation)
             else [observation])
    return any(part.residual_loss() is not None for part in parts)


def has_linear_form(observation: Observation) -> bool:
    """Whether :func:`linear_form` gives a linear Gaussian model (every part's, for a sum)."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        return all(has_linear_form(part) for part in observation.parts)
    return {"linear", "gaussian_noise"} <= observation.capabilities or _declared(
        observation, "linearised", LinearisedObservation)


def linear_form(observation: Observation, batch: ObservationBatch, layout: SegmentLayout
                ) -> tuple[Observation, ObservationBatch]:
    """The observation itself where it is linear and Gaussian, else its stand-in
    (``"linearised"``); for a sum of models, the sum of the parts' forms."""
    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        forms = [linear_form(part, rows, layout)
                 for part, rows in observation.part_batches(batch, layout)]
        parts = [model for model, _ in forms]
        return CompositeObservation(parts), CompositeObservation.join(
            [rows for _, rows in forms], parts, layout)
    if {"linear", "gaussian_noise"} <= observation.capabilities:
        return observation, batch
    _require(observation, "linearised", LinearisedObservation, "linear Gaussian form")
    return observation.linearised(batch, layout)


def observation_casadi_predict(observation: Observation, segment: Any,
                               layout: SegmentLayout) -> Any:
    """``f(x)`` of a symbolic segment as a CasADi expression: the matrix of a linear model
    times the segment, the model's own (``"casadi"``), the parts' stacked for a sum of
    models; otherwise the missing capability is named."""
    import casadi

    from bayesmotion.inference.composite_observation import CompositeObservation

    if isinstance(observation, CompositeObservation):
        return casadi.vertcat(*(observation_casadi_predict(p, segment, layout)
                                for p in observation.parts))
    if "linear" in observation.capabilities:
        return casadi.DM(observation.matrix(layout)) @ segment
    if _declared(observation, "casadi", CasadiObservation):
        return observation.casadi_predict(segment, layout)
    raise CapabilityError(f"observation '{observation.name}' has no CasADi form: it declares "
                          f"neither 'casadi' nor 'linear'")


def renderer_responses_and_jacobian(renderer: Renderer, markers: np.ndarray, sticks: Any,
                                    camera: Any, grid: Any) -> tuple[np.ndarray, np.ndarray]:
    """The sensor responses and their Jacobian; the renderer must declare ``"gradient"``."""
    _require(renderer, "gradient", GradientRenderer, "Jacobian")
    return renderer.responses_and_jacobian(markers, sticks, camera, grid)


def renderer_responses_jacobian(renderer: Renderer, markers: np.ndarray, sticks: Any,
                                camera: Any, grid: Any) -> np.ndarray:
    """The Jacobian of the sensor responses; the renderer must declare ``"gradient"``."""
    _require(renderer, "gradient", GradientRenderer, "Jacobian")
    return renderer.responses_jacobian(markers, sticks, camera, grid)


def renderer_casadi_responses(renderer: Renderer, markers: Any, sticks: Any, camera: Any,
                              grid: Any) -> Any:
    """The sensor responses as a CasADi expression; the renderer must declare
    ``"casadi"``."""
    _require(renderer, "casadi", CasadiRenderer, "CasADi form")
    return renderer.casadi_responses(markers, sticks, camera, grid)
