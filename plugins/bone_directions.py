"""Prior ``bone_directions``: a Gaussian over the figure's bone directions, lengths fixed.

The marker-position PCA (``pca_gaussian``) lets a solution stretch a limb: nothing in a
Gaussian over positions holds a bone at its length. Here each training frame is written in
chain coordinates (:mod:`bayesmotion.inference.bone_chain`: the roots' positions, and
every bone as its unit direction times the training figure's length), a segment's chain
coordinates get the PCA Gaussian of the paper (K modes, variances ``s_k^2 / (N - 1)``), and
a segment is decoded by putting every bone back at its length along the direction the
coefficients give. So whatever the coefficients, no bone stretches.

The decode is not linear (it normalises each bone vector), so the prior declares
``nonlinear_decode``: its ``decode_jacobian`` is exact, ``basis_`` is the decode's
linearisation at the mean coefficients, and the closed form (Eq. 5 needs a linear decode)
and IPOPT (built on ``mean_ + basis_ @ coeffs``) refuse it; Gauss-Newton and scipy take it
through its Jacobian. Needs the figure's sticks to form a tree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Optional

import numpy as np

from bayesmotion import PcaBasis, PluginConfig, Prior, hookimpl, number
from bayesmotion.errors import ConfigError
from bayesmotion.inference.bone_chain import BoneChain
from bayesmotion.inference.free_position import centred, translation_modes
from bayesmotion.inference.mode_gaussian import ModeGaussian


@dataclass
class BoneDirectionsConfig(PluginConfig):
    # K, the number of modes of the chain coordinates kept ...
    n_components: Optional[int] = number(50, ge=1, le=100_000)
    # ... or, when set, the smallest K that explains this fraction of their variance.
    explained_variance: Optional[float] = number(None, gt=0, le=1)
    # The figure may stand anywhere (as pca_gaussian's translation_std): the roots of each
    # training segment are centred on their mean, and the segment's position comes back as
    # three coefficients of this standard deviation (metres, per axis). null: the position
    # is learnt with the rest.
    translation_std: Optional[float] = number(None, gt=0, le=1e4)


class BoneDirectionsPrior(ModeGaussian, Prior):
    """Gaussian prior over the PCA coefficients of segments in chain coordinates.

    Learnt state: ``chain_`` (the :class:`~bayesmotion.inference.bone_chain.BoneChain`,
    with each bone's median training length), ``chain_mean_ (D,)`` and ``chain_basis_
    (D, K)`` (the PCA of the chain coordinates), ``variances_ (K,)``, ``singular_values_``,
    ``explained_variance_ratio_``; and, as every prior, ``mean_`` (the decoded mean) and
    ``basis_`` (the decode's Jacobian there).
    """

    name: ClassVar[str] = "bone_directions"
    Config: ClassVar[type] = BoneDirectionsConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian", "gaussian_mixture", "sampling", "density", "gradient",
         "nonlinear_decode"})

    def prepare(self, layout) -> None:
        """Keep the segments' layout: the chain needs the sticks, which must form a tree."""
        if not layout.sticks:
            raise ConfigError("prior", "bone_directions needs the figure's sticks (bones); "
                                       "the marker set has none")
        self.layout_ = layout

    def fit(self, segments: np.ndarray, rng: np.random.Generator | None = None
            ) -> "BoneDirectionsPrior":
        """Bone lengths (the median over the training frames), then the PCA of the
        training segments ``(N, D)`` in chain coordinates; returns ``self``."""
        layout = getattr(self, "layout_", None)
        if layout is None:
            raise ConfigError("prior", "bone_directions must be prepared with the segments' "
                                       "layout (Prior.prepare) before fit")
        frames = layout.unflatten(np.asarray(segments, dtype=np.float64))
        parent, child = np.array(layout.sticks, dtype=np.int64).T
        lengths = np.median(np.linalg.norm(frames[..., child, :] - frames[..., parent, :],
                                           axis=-1).reshape(-1, len(parent)), axis=0)
        if np.any(lengths <= 0):
            raise ConfigError("prior", "bone_directions: a bone has length zero in the "
                                       "training segments")
        try:
            self.chain_ = BoneChain.from_sticks(layout.sticks, layout.n_markers, lengths)
        except ConfigError as error:
            raise ConfigError("prior", f"bone_directions: {error.reason}") from None
        chain = layout.flatten(self.chain_.to_chain(frames))
        if self.config.translation_std is not None:
            # Free to stand anywhere (bayesmotion.inference.free_position), in chain
            # coordinates: the roots centred, three modes moving them (the bones follow).
            chain = centred(chain, self._root_points())
        pca = PcaBasis(self.config.n_components, self.config.explained_variance,
                       key="prior").fit(chain)
        self.chain_mean_, self.chain_basis_ = pca.mean_, pca.basis_
        self.variances_ = pca.variances_
        if self.config.translation_std is not None:
            moves, variances = translation_modes(layout.dim,
                                                 float(self.config.translation_std),
                                                 self._root_points())
            self.chain_basis_ = np.hstack([self.chain_basis_, moves])
            self.variances_ = np.concatenate([self.variances_, variances])
        self.singular_values_ = pca.singular_values_
        self.explained_variance_ratio_ = pca.explained_variance_ratio_
        zero = np.zeros((1, self.chain_basis_.shape[1]))
        self.mean_ = self.decode(zero)[0]
        self.basis_ = np.array(self.decode_jacobian(zero)[0])
        return self

    def _root_points(self) -> np.ndarray:
        """The indices, among a segment's L x M points, of every frame's roots: the only
        chain coordinates that are positions (the bones are differences)."""
        layout = self.layout_
        return (np.arange(layout.n_frames)[:, None] * layout.n_markers
                + self.chain_.roots[None, :]).ravel()

    @property
    def n_components(self) -> int:
        return int(self.chain_basis_.shape[1])

    def _chain(self, coeffs: np.ndarray) -> np.ndarray:
        coeffs = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
        return self.layout_.unflatten(self.chain_mean_ + coeffs @ self.chain_basis_.T)

    def encode(self, segments: np.ndarray) -> np.ndarray:
        """The coefficients of segments ``(N, D)``: their chain coordinates projected on
        the modes (a segment's bones at other lengths come back at the prior's)."""
        chain = self.chain_.to_chain(self.layout_.unflatten(np.asarray(segments)))
        return (self.layout_.flatten(chain) - self.chain_mean_) @ self.chain_basis_

    def decode(self, coeffs: np.ndarray) -> np.ndarray:
        return self.layout_.flatten(self.chain_.from_chain(self._chain(coeffs)))

    def decode_jacobian(self, coeffs: np.ndarray) -> np.ndarray:
        """``(N, D, K)``, exact: each mode moved through every bone's normalisation."""
        layout = self.layout_
        modes = self.chain_basis_.reshape(layout.n_frames, layout.n_markers, 3, -1)
        moved = self.chain_.jacobian(self._chain(coeffs), modes)      # (N, L, M, 3, K)
        return moved.reshape(len(moved), layout.dim, -1)

    def learnt_arrays(self) -> dict[str, np.ndarray]:
        return {"variances": self.variances_, "singular_values": self.singular_values_,
                "bone_lengths": self.chain_.lengths, "chain_mean": self.chain_mean_,
                "chain_basis": self.chain_basis_}


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [BoneDirectionsPrior]
