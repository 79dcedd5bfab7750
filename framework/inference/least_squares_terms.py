"""The observations' energy in Gauss-Newton form: value, gradient and curvature by frame.

An observation's energy ``|(f(x) - y) / sigma|^2 / 2`` has the gradient ``J^T W r`` and the
Gauss-Newton curvature ``J^T W J`` (``J = df/dx``, ``W`` the observed values' inverse noise
variances, ``r = f(x) - y``); with heavy-tailed noise (``Observation.residual_loss``) the
energy is its ``rho`` and ``W`` carries each value's weight ``w`` as well. Every built-in
model sees each frame on its own (a marker coordinate, a spring, an edge sensor depends on
the markers of one frame), so ``J^T W J`` is block diagonal, one ``M * 3`` square block per
frame: a solver can then work on whole segments (``D`` unknowns) with block solves instead
of ``D x D`` ones, and on coefficients with ``U_f^T G_f U_f`` summed over frames instead of
forming the ``R x D`` Jacobian.

:class:`ObservationTerms` finds out once per model and layout how to get those blocks: the
matrix of a linear model split by frame, the model's own frame blocks
(:class:`bayesmotion.inference.forms.FrameJacobianObservation`), or the full Jacobian
checked to be frame-local; a model whose Jacobian couples frames keeps its full weighted
Jacobian instead, which serves the coefficient space but not whole segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.errors import CapabilityError
from bayesmotion.inference.forms import FrameJacobianObservation, observation_jacobian
from bayesmotion.interfaces import Observation, ObservationBatch
from bayesmotion.segments.cutting import SegmentLayout


@dataclass
class Terms:
    """Gauss-Newton terms of N segments: ``energy (N,)``, ``gradient (N, D)`` (dE/dx), and
    the curvature as frame blocks ``blocks (N, L, M * 3, M * 3)``, or, for a model that
    couples frames, as the weighted Jacobian ``jacobian (N, R, D)`` (``W^1/2 J``)."""

    energy: np.ndarray
    gradient: np.ndarray
    blocks: np.ndarray | None = None
    jacobian: np.ndarray | None = None

    def __add__(self, other: "Terms") -> "Terms":
        blocks = (None if self.blocks is None and other.blocks is None else
                  _sum(self.blocks, other.blocks))
        jacobian = (None if self.jacobian is None and other.jacobian is None else
                    np.concatenate([j for j in (self.jacobian, other.jacobian)
                                    if j is not None], axis=1))
        return Terms(self.energy + other.energy, self.gradient + other.gradient, blocks,
                     jacobian)

    def reduced_curvature(self, basis_by_frame: np.ndarray) -> np.ndarray:
        """``(N, K, K)``: ``U^T J^T W J U`` for the basis ``U`` as ``(L, M * 3, K)``, or one
        per segment as ``(N, L, M * 3, K)`` (a decode that is not linear)."""
        n = len(self.energy)
        k = basis_by_frame.shape[-1]
        out = np.zeros((n, k, k))
        if self.blocks is not None:
            inner = self.blocks @ basis_by_frame                           # (N, L, M3, K)
            out += np.sum(np.swapaxes(basis_by_frame, -1, -2) @ inner, axis=-3)
        if self.jacobian is not None:
            flat = basis_by_frame.reshape(basis_by_frame.shape[:-3] + (-1, k))
            reduced = self.jacobian @ flat
            out += np.swapaxes(reduced, 1, 2) @ reduced
        return out


def _sum(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return b
    if b is None:
        return a
    a += b          # in place: the blocks are large and freshly made by each model
    return a


def _loss_terms(observation: Observation, whitened: np.ndarray, batch: ObservationBatch,
                sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The energy ``(N,)``, the whitened residuals as the gradient uses them ``(N, R)`` and
    the curvature's weights ``(N, R)``: ``|r|^2 / 2``, ``r`` and ``1 / sigma^2`` for
    Gaussian noise; for a heavy-tailed :meth:`Observation.residual_loss`, its ``rho``,
    ``w r`` and ``w / sigma^2`` (iteratively reweighted least squares)."""
    loss = observation.residual_loss()
    weights = np.where(batch.mask, sigma ** -2.0, 0.0)
    if loss is None:
        return 0.5 * np.sum(whitened ** 2, axis=1), whitened, weights
    robust = loss.weights(whitened)
    return loss.energy(whitened), robust * whitened, robust * weights


def frame_of_rows(matrix: np.ndarray, layout: SegmentLayout) -> np.ndarray | None:
    """For a Jacobian ``(R, D)``: the frame each row depends on (-1 for a row of zeros), or
    None when some row depends on more than one frame."""
    width = layout.n_markers * 3
    touched = np.abs(matrix.reshape(matrix.shape[0], layout.n_frames, width)).sum(axis=2) > 0
    counts = touched.sum(axis=1)
    if np.any(counts > 1):
        return None
    return np.where(counts == 1, np.argmax(touched, axis=1), -1)


class ObservationTerms:
    """How to compute the Gauss-Newton terms of one observation model on one layout."""

    def __init__(self, observation: Observation, layout: SegmentLayout) -> None:
        from bayesmotion.inference.composite_observation import CompositeObservation

        self.observation, self.layout = observation, layout
        self.parts: list[ObservationTerms] | None = None
        self.linear_blocks: list[tuple[int, np.ndarray, np.ndarray]] | None = None
        self.matrix: np.ndarray | None = None
        if isinstance(observation, CompositeObservation):
            self.parts = [ObservationTerms(p, layout) for p in observation.parts]
            return
        capabilities = observation.capabilities
        if "linear" in capabilities:
            self.matrix = np.asarray(observation.matrix(layout), dtype=np.float64)
            frames = frame_of_rows(self.matrix, layout)
            if frames is not None:
                width = layout.n_markers * 3
                self.linear_blocks = [
                    (f, np.flatnonzero(frames == f),
                     self.matrix[frames == f][:, f * width:(f + 1) * width])
                    for f in range(layout.n_frames) if np.any(frames == f)]
        elif "gradient" not in capabilities:
            raise CapabilityError(f"observation '{observation.name}' has no Jacobian: a "
                                  f"Gauss-Newton solver needs one that is 'linear' or "
                                  f"declares 'gradient'")

    def __call__(self, segments: np.ndarray, batch: ObservationBatch) -> Terms:
        if self.parts is not None:
            pieces = [terms(segments, rows) for terms, (_, rows) in
                      zip(self.parts, self.observation.part_batches(batch, self.layout))]
            total = pieces[0]
            for piece in pieces[1:]:
                total = total + piece
            return total
        layout, observation = self.layout, self.observation
        n, m3 = len(segments), layout.n_markers * 3
        sigma = observation.batch_noise_std(batch, layout)
        if self.matrix is not None:
            predicted = segments @ self.matrix.T
            residual = np.where(batch.mask, (predicted - np.where(batch.mask, batch.values, 0))
                                / sigma, 0.0)
            energy, residual, weights = _loss_terms(observation, residual, batch, sigma)
            gradient = (residual / sigma) @ self.matrix
            if self.linear_blocks is None:
                jacobian = np.sqrt(weights)[:, :, None] * self.matrix[None]
                return Terms(energy, gradient, None, jacobian)
            blocks = np.zeros((n, layout.n_frames, m3, m3))
            for f, rows, block in self.linear_blocks:
                blocks[:, f] = (block.T[None] * weights[:, None, rows]) @ block
            return Terms(energy, gradient, blocks)
        # A nonlinear model: its frame blocks, else its Jacobian checked frame by frame.
        if isinstance(observation, FrameJacobianObservation):
            frame_jac = observation.frame_jacobians(segments, layout)     # (N, L, S, M3)
            residual = observation.weighted_residuals(segments, batch, layout)
            energy, residual, weights = _loss_terms(observation, residual, batch, sigma)
            per_row = (residual / sigma).reshape(n, layout.n_frames, -1)
            weights = weights.reshape(n, layout.n_frames, -1)
            gradient = np.einsum("nls,nlsd->nld", per_row, frame_jac).reshape(n, layout.dim)
            blocks = np.swapaxes(frame_jac * weights[..., None], 2, 3) @ frame_jac
            return Terms(energy, gradient, blocks)
        jacobian = np.asarray(observation_jacobian(observation, segments, layout))
        jacobian = np.broadcast_to(jacobian, (n,) + jacobian.shape[-2:])
        residual = observation.weighted_residuals(segments, batch, layout)
        energy, residual, weights = _loss_terms(observation, residual, batch, sigma)
        gradient = np.einsum("nr,nrd->nd", np.where(batch.mask, residual / sigma, 0.0),
                             jacobian)
        weighted = np.sqrt(weights)[:, :, None] * jacobian
        by_frame = weighted.reshape(n, -1, layout.n_frames, m3)
        if np.any((np.abs(by_frame).sum(axis=3) > 0).sum(axis=2) > 1):     # a row spans frames
            return Terms(energy, gradient, None, weighted)
        by_frame = np.moveaxis(by_frame, 2, 1)                              # (N, L, R, M3)
        blocks = np.swapaxes(by_frame, 2, 3) @ by_frame
        return Terms(energy, gradient, blocks)
