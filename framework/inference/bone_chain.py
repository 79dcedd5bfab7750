"""A frame as its roots and its bones: the coordinates in which every bone has its length.

A figure whose sticks form a tree (a forest is allowed) is given, frame by frame, by the
positions of its roots (the markers no stick leads to) and one vector per bone. Scaling
each bone vector to the bone's fixed length ``L_b``,

    x_child = x_parent + L_b * z_child / |z_child|,

maps any vectors ``z`` to a figure whose bones all have their lengths, so a Gaussian over
``z`` is a prior over motion that cannot stretch a limb. ``z`` has the layout of the markers
themselves: a root's row holds its position, a child's row the vector of the bone that
leads to it (``L_b`` times its unit direction when read from a figure).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.data.bones import stick_tree

#: A bone vector shorter than this (metres) is taken as this long in the map and its
#: derivative: the direction of a vector of length zero is undefined.
SHORTEST_VECTOR = 1e-9


@dataclass(frozen=True)
class BoneChain:
    """The map between markers ``(..., M, 3)`` and chain coordinates ``(..., M, 3)``.

    ``order``: ``(parent, child, stick)`` with parents first (:func:`stick_tree`);
    ``roots``: the markers no stick leads to; ``lengths (B,)``: each stick's length.
    """

    order: tuple[tuple[int, int, int], ...]
    roots: np.ndarray
    lengths: np.ndarray

    @classmethod
    def from_sticks(cls, sticks: tuple[tuple[int, int], ...], n_markers: int,
                    lengths: np.ndarray) -> "BoneChain":
        """The chain of a figure's ``sticks``, each of ``lengths (B,)`` metres."""
        order = tuple(stick_tree(sticks, n_markers))
        children = {child for _, child, _ in order}
        roots = np.array([m for m in range(n_markers) if m not in children], dtype=np.int64)
        lengths = np.asarray(lengths, dtype=np.float64)
        if lengths.shape != (len(sticks),) or not np.all(np.isfinite(lengths)) \
                or np.any(lengths <= 0):
            raise ValueError(f"lengths must be {len(sticks)} positive numbers, got {lengths}")
        return cls(order, roots, lengths)

    def to_chain(self, frames: np.ndarray) -> np.ndarray:
        """Chain coordinates of markers ``(..., M, 3)``: each child's bone at its length."""
        frames = np.asarray(frames, dtype=np.float64)
        chain = np.array(frames, copy=True)
        for parent, child, stick in self.order:
            bone = frames[..., child, :] - frames[..., parent, :]
            size = np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), SHORTEST_VECTOR)
            chain[..., child, :] = self.lengths[stick] * bone / size
        return chain

    def from_chain(self, chain: np.ndarray) -> np.ndarray:
        """Markers ``(..., M, 3)`` from chain coordinates: every bone at its length."""
        chain = np.asarray(chain, dtype=np.float64)
        frames = np.array(chain, copy=True)
        for parent, child, stick in self.order:
            vector = chain[..., child, :]
            size = np.maximum(np.linalg.norm(vector, axis=-1, keepdims=True), SHORTEST_VECTOR)
            frames[..., child, :] = frames[..., parent, :] + self.lengths[stick] * vector / size
        return frames

    def jacobian(self, chain: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """``d from_chain / d chain`` applied to ``directions (..., M, 3, K)``: how the markers
        move, ``(..., M, 3, K)``, when the chain coordinates move along each of K directions.

        A root moves as its own row; a child as its parent plus ``L_b (I - n n^T) / |z|``
        times its own row (``n`` the unit bone direction)."""
        chain = np.asarray(chain, dtype=np.float64)
        moved = np.array(np.broadcast_to(directions, chain.shape + directions.shape[-1:]),
                         copy=True)
        for parent, child, stick in self.order:
            vector = chain[..., child, :]
            size = np.maximum(np.linalg.norm(vector, axis=-1), SHORTEST_VECTOR)
            unit = vector / size[..., None]
            own = moved[..., child, :, :]
            along = np.einsum("...i,...ik->...k", unit, own)
            tangent = (own - unit[..., :, None] * along[..., None, :]) \
                * (self.lengths[stick] / size)[..., None, None]
            moved[..., child, :, :] = moved[..., parent, :, :] + tangent
        return moved
