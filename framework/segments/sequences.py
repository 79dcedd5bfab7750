"""Whole sequences from overlapped segment estimates (docs/math.md, "Whole sequences").

Every test segment is estimated on its own, so each comes with its own rigid offset along
the camera's line of sight: an orthographic camera cannot see depth, and the posterior
leaves that rigid mode at whatever the prior prefers. Blending such segments directly would
make the figure jump in depth at every segment boundary. :func:`assemble_sequence` first
moves each segment along the line of sight so that it continues the segment before it, then
blends the overlapping frames linearly (:func:`bayesmotion.segments.cutting.blend_segments`).
"""

from __future__ import annotations

import logging
from typing import Mapping, Sequence

import numpy as np

from bayesmotion.segments.cutting import SegmentLayout, blend_segments

logger = logging.getLogger(__name__)


def _unit_direction(view_direction: np.ndarray) -> np.ndarray:
    direction = np.asarray(view_direction, dtype=np.float64)
    if direction.shape != (3,):
        raise ValueError(f"view_direction must be a 3-vector, got shape {direction.shape}")
    norm = float(np.linalg.norm(direction))
    if not (np.isfinite(norm) and norm > 0):
        raise ValueError(f"view_direction must be a finite, non-zero 3-vector, got "
                         f"{direction.tolist()}")
    return direction / norm


def _checked_starts(starts: np.ndarray, n_segments: int, length: int, n_frames: int
                    ) -> np.ndarray:
    starts = np.asarray(starts)
    if starts.shape != (n_segments,):
        raise ValueError(f"starts must be ({n_segments},), one first frame per segment, got "
                         f"shape {starts.shape}")
    if n_segments and not np.all(np.isfinite(starts.astype(np.float64))):
        raise ValueError("starts must be whole frame numbers, got a non-finite value")
    as_int = starts.astype(np.int64)
    if not np.array_equal(as_int, starts):
        raise ValueError(f"starts must be whole frame numbers, got {starts.tolist()[:10]}")
    bad = np.flatnonzero((as_int < 0) | (as_int + length > n_frames))
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"segment {i} covers frames {as_int[i]}..{as_int[i] + length - 1}, "
                         f"outside the sequence's {n_frames} frames")
    return as_int


def depth_offset(placed: np.ndarray, segment: np.ndarray, direction: np.ndarray) -> float:
    """The shift along ``direction`` that best fits ``segment`` to ``placed`` (same shape).

    The least-squares rigid offset along one direction is the mean of the depth differences;
    coordinates NaN in either are left out. NaN when nothing is seen in both.
    """
    difference = (placed - segment) @ direction
    finite = np.isfinite(difference)
    if not finite.any():
        return float("nan")
    return float(difference[finite].mean())


def assemble_sequence(segment_frames: np.ndarray, starts: np.ndarray, n_frames: int,
                      view_direction: np.ndarray | None) -> np.ndarray:
    """One sequence ``(n_frames, M, 3)`` from overlapping segment estimates ``(S, L, M, 3)``.

    Segments are placed in order of their first frame (``starts``). The first keeps its own
    depth: nothing in a monocular estimate fixes the sequence's absolute distance, so the
    whole result is known only up to one rigid offset along ``view_direction`` (the line of
    sight, normalised here). Each later segment is shifted along ``view_direction`` by the
    mean depth difference to the previous segment, as already placed, over the frames they
    share (the least-squares offset; NaN coordinates are left out). A segment that does not
    overlap the previous one, or shares no seen marker with it, keeps its own depth: there is
    nothing to be continuous with.

    The shifted segments are then blended with the triangular window of
    :func:`bayesmotion.segments.cutting.blend_segments`, NaN-aware: a coordinate NaN in one
    segment is taken from the others covering that frame, and frames no segment covers (or a marker
    no covering segment sees) are NaN.
    """
    frames = np.asarray(segment_frames, dtype=np.float64)
    if frames.ndim != 4 or frames.shape[3] != 3:
        raise ValueError(f"segment_frames must be (S, L, M, 3), got shape {frames.shape}")
    if int(n_frames) != n_frames or n_frames < 0:
        raise ValueError(f"n_frames must be a whole number >= 0, got {n_frames}")
    n_frames = int(n_frames)
    if np.isinf(frames).any():
        raise ValueError("segment_frames hold an infinite value; only NaN may be missing")
    first = _checked_starts(starts, frames.shape[0], frames.shape[1], n_frames)
    placed = align_depths(frames, first, view_direction)
    seen = np.isfinite(placed)
    total = blend_segments(np.where(seen, placed, 0.0), first, n_frames)
    weight = blend_segments(seen.astype(np.float64), first, n_frames)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / weight
    out[~(weight > 0)] = np.nan
    return out


def align_depths(segment_frames: np.ndarray, starts: np.ndarray,
                 view_direction: np.ndarray | None) -> np.ndarray:
    """The segments ``(S, L, M, 3)`` as :func:`assemble_sequence` places them before the
    blend: each later one shifted along ``view_direction`` by the least-squares depth offset
    to the previous one over the frames they share (``starts`` already checked)."""
    frames = np.asarray(segment_frames, dtype=np.float64)
    length = frames.shape[1]
    first = np.asarray(starts)
    # None: the observations fix every offset (a perspective camera), nothing to align.
    direction = None if view_direction is None else _unit_direction(view_direction)
    placed = frames.copy()
    order = np.argsort(first, kind="stable")
    for previous, current in zip(order[:-1], order[1:] if direction is not None else []):
        overlap = first[previous] + length - first[current]
        if overlap <= 0:
            logger.debug("segment at frame %d does not overlap the one at %d: its depth is "
                         "kept", first[current], first[previous])
            continue
        shift = depth_offset(placed[previous, length - overlap:], placed[current, :overlap],
                             direction)
        if np.isnan(shift):
            logger.debug("segment at frame %d shares no seen marker with the one at %d: its "
                         "depth is kept", first[current], first[previous])
            continue
        placed[current] += shift * direction
    return placed


def assemble_all(estimates: np.ndarray, sequences: Sequence[str], starts: np.ndarray,
                 layout: SegmentLayout, frames: Mapping[str, int],
                 view_direction: np.ndarray | None) -> dict[str, np.ndarray]:
    """Every sequence of a batch of segment estimates ``(N, D)``, by :func:`assemble_sequence`.

    ``sequences[i]`` and ``starts[i]`` say where segment i came from (a
    :class:`~bayesmotion.segments.cutting.SegmentSet`'s ``sequence`` and ``start``), ``frames`` the
    length of each sequence. The result has one ``(frames[name], M, 3)`` array per name in
    ``sequences``, in order of first appearance; names in ``frames`` without segments are
    left out.
    """
    estimates = np.asarray(estimates, dtype=np.float64)
    if estimates.ndim != 2 or estimates.shape[1] != layout.dim:
        raise ValueError(f"estimates must be (N, {layout.dim}) for segments of "
                         f"{layout.n_frames} frames of {layout.n_markers} markers, got shape "
                         f"{estimates.shape}")
    names = np.asarray(sequences, dtype=object)
    if names.shape != (estimates.shape[0],):
        raise ValueError(f"sequences must name each of the {estimates.shape[0]} segments, got "
                         f"shape {names.shape}")
    starts = np.asarray(starts)
    if starts.shape != (estimates.shape[0],):
        raise ValueError(f"starts must give each of the {estimates.shape[0]} segments its "
                         f"first frame, got shape {starts.shape}")
    segment_frames = layout.unflatten(estimates)
    out: dict[str, np.ndarray] = {}
    for name in dict.fromkeys(names.tolist()):
        if name not in frames:
            raise ValueError(f"frames does not say how long sequence '{name}' is")
        keep = names == name
        out[name] = assemble_sequence(segment_frames[keep], starts[keep], frames[name],
                                      view_direction)
    return out
