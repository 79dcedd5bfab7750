"""A mixture's component for every segment of a sequence, chosen jointly along it.

Why: each segment's mixture component is weighed by its own evidence (Laplace, on the
segment's own observations), and two components often explain one segment's view almost
equally well: a figure and its depth fold. Overlapping segments see the same frames, so a
segment's neighbours say which of its answers is the one the sequence continues: the
estimates of a frame shared by two segments must agree. Under the probabilistic PCA prior
the segments were solved with, each segment's coordinates lie off the prior's subspace by
independent ``N(0, s^2)``, so two segments' estimates of the same frame differ by at least
``N(0, 2 s^2)`` per coordinate. The choice ``c_1..c_n`` along a sequence maximises

    sum_i log w_i(c_i) + sum_i log N(x_i(c_i)[shared] - x_i+1(c_i+1)[shared]; 0, 2 s^2 I)

(the per-segment posterior weights, and the agreement of every pair of consecutive
overlapping segments on their shared frames, less the offset along the line of sight that
one view cannot see). It is a chain, so Viterbi gives the exact maximum. Measured on the
default experiment with every constraint and the mixture (gauss_newton): 180.1 mm
depth-aligned against 190.2 segment by segment.
"""

from __future__ import annotations

import numpy as np

from bayesmotion.interfaces.solver import ComponentAnswers
from bayesmotion.segments.cutting import SegmentLayout


def _pair_costs(first: np.ndarray, second: np.ndarray, shift: int, n_frames: int,
                variance: float, offset_direction: np.ndarray | None) -> np.ndarray:
    """``(C, C)``: ``-log N`` (less its constant) of the shared frames' disagreement between
    ``first (C, L, M, 3)`` and ``second`` starting ``shift`` frames later."""
    if shift >= n_frames:
        return np.zeros((len(first), len(second)))
    difference = first[:, None, shift:] - second[None, :, :n_frames - shift]   # C C O M 3
    if offset_direction is not None:
        along = np.mean(difference @ offset_direction, axis=(2, 3))
        difference = difference - along[..., None, None, None] * offset_direction
    return 0.5 * np.sum(difference ** 2, axis=(2, 3, 4)) / variance


def choose_along_sequences(answers: ComponentAnswers, sequence: np.ndarray,
                           start: np.ndarray, layout: SegmentLayout,
                           offset_direction: np.ndarray | None) -> np.ndarray:
    """The component ``(N,)`` of every segment: the exact maximum of the chain above over
    each sequence's segments in order of their first frame. ``offset_direction``: the
    line of sight along which a view cannot place a segment (None: every offset shows)."""
    log_weights = np.asarray(answers.log_weights, dtype=np.float64)
    n_components, n = log_weights.shape
    if answers.segments.shape[:2] != (n_components, n):
        raise ValueError(f"component answers {answers.segments.shape[:2]} and log weights "
                         f"{log_weights.shape} disagree")
    if not (np.isfinite(answers.residual_std) and answers.residual_std > 0):
        raise ValueError(f"the residual std must be finite and > 0, got "
                         f"{answers.residual_std}")
    direction = None
    if offset_direction is not None:
        direction = np.asarray(offset_direction, dtype=np.float64)
        direction = direction / np.linalg.norm(direction)
    variance = 2.0 * float(answers.residual_std) ** 2
    sequence, start = np.asarray(sequence), np.asarray(start)
    # A component without a finite answer for a segment is never chosen there (its
    # agreement terms, on zeros, are then never paid).
    usable = np.isfinite(log_weights) & np.all(np.isfinite(answers.segments), axis=2)
    unary = np.where(usable, -log_weights, np.inf)
    choice = np.argmax(np.where(usable, log_weights, -np.inf), axis=0)
    frames = np.nan_to_num(answers.segments).reshape(n_components, n, layout.n_frames,
                                                     layout.n_markers, 3)
    for name in dict.fromkeys(sequence.tolist()):
        rows = np.flatnonzero(sequence == name)
        rows = rows[np.argsort(start[rows], kind="stable")]
        if not usable[:, rows].any(axis=0).all():
            continue                      # a segment with no answer: keep each one's own
        cost = unary[:, rows[0]].copy()
        back = []
        for previous, row in zip(rows[:-1], rows[1:]):
            total = cost[:, None] + _pair_costs(frames[:, previous], frames[:, row],
                                                int(start[row] - start[previous]),
                                                layout.n_frames, variance, direction)
            back.append(np.argmin(total, axis=0))
            cost = total.min(axis=0) + unary[:, row]
        path = [int(np.argmin(cost))]
        for pointers in reversed(back):
            path.append(int(pointers[path[-1]]))
        choice[rows] = path[::-1]
    return choice
