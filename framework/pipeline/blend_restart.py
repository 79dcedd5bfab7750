"""``sequences.inference=blend_restart``: every segment solved again from the blended track.

A segment solved alone ends in whichever minimum of its energy its best start reached,
and that energy's lowest minimum is not the truth either (on the keypoint walk the
truth's energy is higher than the estimate's): which basin a segment should be in is
what one view leaves open. The segments that share its frames hold evidence about that,
and the blended track carries it. Here every segment is solved again by the run's own
solver (one declaring ``warm_start``: ``solve(..., initial=...)``, with no other start
competing), starting from its piece of its sequence's blended track, so it descends to
the minimum of its own energy nearest to where its neighbours put the shared frames;
``rounds`` times, blending anew in between. The answer is kept whether its energy is
lower or higher than the independent one: choosing by energy would undo what the
neighbours decided (measured on the walk: keeping the lower of the two gives 49.2 mm,
keeping the restart 47.1, segments alone 51.0; docs/user-guide.md).

Every estimate is still the solver's answer for its own segment's energy, so the Laplace
posterior and each blended track's posterior hold as for independent segments (which
``bone_signs``, rebuilding the track, gives up). What it does not do is make overlapping
segments agree: each still follows its own observations. How far apart they are on the
frames they share (RMS over the shared coordinates, after the blend's alignment along the
unseen direction) and how far each round moved the segments are reported (results.json
``sequence_inference.blend_restart``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from bayesmotion.interfaces import Prior, Solution
from bayesmotion.segments.cutting import SegmentLayout, SegmentSet
from bayesmotion.segments.sequences import align_depths, assemble_all

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RestartReport:
    """``disagreement_mm``: the RMS difference of overlapping segments on their shared
    frames before the first round and after each (mm; None without overlaps);
    ``moved_mm``: per round, the RMS change of the segments' coordinates (mm)."""

    disagreement_mm: tuple[float | None, ...]
    moved_mm: tuple[float, ...]

    def summary(self) -> dict:
        return {"rounds": len(self.moved_mm), "disagreement_mm": list(self.disagreement_mm),
                "moved_mm": list(self.moved_mm)}


def overlap_disagreement(segments: np.ndarray, test: SegmentSet, layout: SegmentLayout,
                         view: np.ndarray | None) -> float | None:
    """The RMS difference (metres) between segments of one sequence on the frames they
    share, each later one first moved along ``view`` as the blend moves it
    (:func:`~bayesmotion.segments.sequences.align_depths`); None where none overlap."""
    frames = layout.unflatten(np.asarray(segments, dtype=np.float64))
    total, count = 0.0, 0
    for name in dict.fromkeys(test.sequence.tolist()):
        rows = np.flatnonzero(test.sequence == name)
        rows = rows[np.argsort(test.start[rows], kind="stable")]
        starts = test.start[rows]
        placed = align_depths(frames[rows], starts, view)
        for a in range(len(rows)):
            for b in range(a + 1, len(rows)):
                shared = int(starts[a]) + layout.n_frames - int(starts[b])
                if shared <= 0:
                    break
                offset = int(starts[b] - starts[a])
                difference = placed[a, offset:] - placed[b, :shared]
                seen = np.isfinite(difference)
                total += float(np.sum(difference[seen] ** 2))
                count += int(seen.sum())
    return float(np.sqrt(total / count)) if count else None


def blended_pieces(segments: np.ndarray, test: SegmentSet, layout: SegmentLayout,
                   frames: Mapping[str, int], view: np.ndarray | None) -> np.ndarray:
    """Every segment's frames ``(N, D)`` cut from its sequence's blended track (the track
    the run exports: :func:`~bayesmotion.segments.sequences.assemble_all`)."""
    tracks = assemble_all(segments, test.sequence, test.start, layout, frames, view)
    return np.stack([tracks[name][int(start):int(start) + layout.n_frames].ravel()
                     for name, start in zip(test.sequence, test.start)])


def restart_from_blend(solve_from: Callable[[np.ndarray], Solution], prior: Prior,
                       solution: Solution, test: SegmentSet, layout: SegmentLayout,
                       frames: Mapping[str, int], view: np.ndarray | None, rounds: int
                       ) -> tuple[Solution, RestartReport]:
    """``rounds`` times: every segment solved again by ``solve_from(initial (N, K))``, from
    the prior's coefficients of its piece of the blended tracks of ``solution``
    (``frames``: each sequence's length; ``view``: the direction the blend aligns along);
    the last solution and the report."""
    segments = solution.estimated_segments(prior)
    disagreement = [overlap_disagreement(segments, test, layout, view)]
    moved = []
    for round_index in range(int(rounds)):
        starts = blended_pieces(segments, test, layout, frames, view)
        solution = solve_from(prior.encode(starts))
        solved = solution.estimated_segments(prior)
        moved.append(float(np.sqrt(np.mean((solved - segments) ** 2))) * 1000.0)
        segments = solved
        disagreement.append(overlap_disagreement(segments, test, layout, view))
        log.info("blend restart %d/%d: the segments moved %.1f mm; overlapping ones %s mm "
                 "apart on their shared frames", round_index + 1, int(rounds), moved[-1],
                 _mm(disagreement[-1]))
    return solution, RestartReport(
        tuple(None if d is None else d * 1000.0 for d in disagreement), tuple(moved))


def _mm(metres: float | None) -> str:
    return "-" if metres is None else f"{metres * 1000.0:.1f}"
