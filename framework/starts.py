"""Starting points for the iterative solvers: several, because the energy has several minima.

Under orthography every bone's depth is ambiguous in sign, so Eq. 7 has a minimum for each
way of folding the limbs towards or away from the camera. The starts are the prior mean,
the closed-form (linear-Gaussian) estimate where there is one, and copies of that estimate
with depth mirrored for the whole figure and for each limb; a solver runs from each and
keeps the lowest energy.
"""

from __future__ import annotations

import numpy as np

from framework.segments import SegmentLayout


def limbs(sticks: tuple[tuple[int, int], ...], n_markers: int) -> list[tuple[int, list[int]]]:
    """The limbs of a stick figure: (attachment marker, markers of the limb).

    A limb is a branch that leaves a junction (a marker with three or more sticks, such as
    the pelvis or the chest) and ends in a leaf (a hand, a toe, the head top). Figures
    without junctions have no limbs.
    """
    neighbours: dict[int, list[int]] = {i: [] for i in range(n_markers)}
    for a, b in sticks:
        neighbours[a].append(b)
        neighbours[b].append(a)
    junctions = {m for m, n in neighbours.items() if len(n) >= 3}
    found = []
    for junction in sorted(junctions):
        for first in neighbours[junction]:
            if first in junctions:
                continue
            chain, previous, current = [], junction, first
            while True:
                chain.append(current)
                onward = [n for n in neighbours[current] if n != previous]
                if len(onward) != 1 or onward[0] in junctions:
                    break
                previous, current = current, onward[0]
            if len(neighbours[chain[-1]]) == 1:      # a branch that ends in a leaf
                found.append((junction, chain))
    return found


def mirror_depth(frames: np.ndarray, view_direction: np.ndarray,
                 markers: list[int] | None = None, about: int | None = None) -> np.ndarray:
    """``frames (..., L, M, 3)`` with the depth of ``markers`` reflected, frame by frame.

    The reflection is about the depth of marker ``about`` (for a limb, where it attaches),
    or about the figure's mean depth when mirroring the whole figure; what the camera sees
    does not change.
    """
    d = np.asarray(view_direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    out = np.array(frames, dtype=np.float64, copy=True)
    depth = out @ d                                          # (..., L, M)
    centre = depth.mean(axis=-1, keepdims=True) if about is None else depth[..., about:about + 1]
    chosen = slice(None) if markers is None else markers
    change = np.zeros_like(depth)
    change[..., chosen] = -2.0 * (depth[..., chosen] - centre)
    return out + change[..., None] * d


def depth_mirrored_starts(estimate: np.ndarray, layout: SegmentLayout,
                          view_direction: np.ndarray | None) -> list[np.ndarray]:
    """Segments ``(N, D)`` mirrored in depth: the whole figure, then each limb alone."""
    if view_direction is None:
        return []
    frames = layout.unflatten(estimate)
    mirrored = [mirror_depth(frames, view_direction)]
    for attachment, limb in limbs(layout.sticks, layout.n_markers):
        mirrored.append(mirror_depth(frames, view_direction, limb, attachment))
    return [layout.flatten(m) for m in mirrored]
