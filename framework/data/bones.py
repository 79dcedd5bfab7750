"""Bone lengths: measuring them, and rescaling a figure to another figure's lengths.

People differ in size, so a prior trained on one person's motion capture meets other
proportions at test time. ``markers.normalize_bones`` rescales every clip of a fold to the
mean bone lengths of that fold's training clips, keeping every bone's direction.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.errors import ConfigError


def stick_tree(sticks: tuple[tuple[int, int], ...], n_markers: int
               ) -> list[tuple[int, int, int]]:
    """The sticks as (parent, child, stick index) in an order where parents come first.

    The sticks must form a tree (a forest is allowed); the first stick's first marker is the
    root of its component.
    """
    neighbours: dict[int, list[tuple[int, int]]] = {i: [] for i in range(n_markers)}
    for index, (a, b) in enumerate(sticks):
        neighbours[a].append((b, index))
        neighbours[b].append((a, index))
    order, seen = [], set()
    roots = [a for a, _ in sticks] + list(range(n_markers))
    for root in roots:
        if root in seen:
            continue
        seen.add(root)
        stack = [root]
        while stack:
            parent = stack.pop()
            for child, index in neighbours[parent]:
                if child in seen:
                    if not any(o[2] == index for o in order):
                        raise ConfigError("markers.normalize_bones",
                                          "the sticks form a loop, so bone lengths cannot be "
                                          "rescaled along them")
                    continue
                seen.add(child)
                order.append((parent, child, index))
                stack.append(child)
    return order


def bone_lengths(markers: np.ndarray, sticks: tuple[tuple[int, int], ...]) -> np.ndarray:
    """The median length of each stick over the frames of ``markers (T, M, 3)``."""
    a, b = np.array(sticks, dtype=np.int64).T
    return np.nanmedian(np.linalg.norm(markers[:, b] - markers[:, a], axis=-1), axis=0)


def rescale_bones(markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
                  target: np.ndarray) -> np.ndarray:
    """``markers`` with every stick scaled to ``target`` length, directions kept.

    Walks the stick tree from its root: each child moves with its parent, then along the
    stick's own direction to the target length. Roots stay where they are.
    """
    out = np.array(markers, dtype=np.float64, copy=True)
    for parent, child, index in stick_tree(sticks, markers.shape[1]):
        vector = markers[:, child] - markers[:, parent]
        length = np.linalg.norm(vector, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(length > 0, vector / length, 0.0)
        out[:, child] = out[:, parent] + unit * target[index]
    return out
