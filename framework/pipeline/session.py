"""An interactive estimate of one clip: the user's springs change, only what they touch is
solved again.

The paper's tool re-solves after every click. A spring on frame t enters only the
observations of the segments that contain t (two, with segments of 10 frames 5 apart), so
after a change only those are solved again, starting from their last solution (a solver
that declares ``"warm_start"`` takes it as ``initial``), and the track is blended anew
(:func:`bayesmotion.segments.sequences.assemble_sequence`). :meth:`Session.update_springs`
returns which segments were solved and which frames of the track moved.

The session holds the image observation's values for every segment (computed once: the
video does not change) and asks the springs model for the spring values of the segments it
re-solves. The springs model is any observation model with ``set_springs(list)``; the
records are whatever it reads (the built-in ``springs`` plugin's ``Spring``), each with
``sequence``, ``frame`` and ``marker``, which is what makes two springs the same one.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any, Iterable, Protocol, runtime_checkable

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ObservationError
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import (
    Observation,
    ObservationBatch,
    ObservationContext,
    Prior,
    Solution,
    Solver,
)
from bayesmotion.segments.cutting import SegmentSet, cut_segments
from bayesmotion.segments.sequences import assemble_sequence

log = logging.getLogger(__name__)

#: A frame of the track counts as moved when a coordinate changed by more than this (m).
MOVED = 1e-9


@runtime_checkable
class SpringModel(Protocol):
    """An observation model whose springs can be replaced (the ``springs`` plugin)."""

    def set_springs(self, springs: list) -> None:
        """Use these springs from now on."""


@dataclass(frozen=True)
class SessionUpdate:
    """What one change did: ``segments`` re-solved (indices into :attr:`Session.segments`),
    ``frames`` of the track that moved, and the ``seconds`` it took."""

    segments: np.ndarray
    frames: np.ndarray
    seconds: float


def moved_frames(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Per frame of two tracks ``(T, M, 3)``, whether it moved: a coordinate changed by more
    than :data:`MOVED`, or became known or unknown (a frame no segment covers is NaN in
    both, and has not moved)."""
    known_before, known_after = np.isfinite(before), np.isfinite(after)
    changed = known_before != known_after
    both = known_before & known_after
    changed |= both & (np.abs(np.where(both, after - before, 0.0)) > MOVED)
    return changed.any(axis=(1, 2))


def _key(spring: Any) -> tuple[str, int, str]:
    return str(spring.sequence), int(spring.frame), str(spring.marker)


class Session:
    """One clip, its image observation, the user's springs, and the current estimate.

    ``clip`` gives the frames, markers and sticks (its markers are the truth where known,
    NaN otherwise: they are not observed). ``observation`` is the image model and
    ``springs`` the springs model, both bound to ``context`` when it is given (the video's
    frames, renderer and camera: springs in pixels need the camera), else already bound;
    ``solver`` a solver whose ``prepare`` has been called where it needs one.
    """

    def __init__(self, prior: Prior, observation: Observation, springs: Observation,
                 solver: Solver, clip: Clip, initial_springs: Iterable = (),
                 segment_length: int = 10, step: int = 5, seed: int = 0,
                 context: ObservationContext | None = None, cover_end: bool = False) -> None:
        if not isinstance(springs, SpringModel):
            raise TypeError(f"observation '{springs.name}' has no set_springs(): the session "
                            f"cannot change its point constraints")
        self.prior, self.observation, self.springs_model = prior, observation, springs
        self.solver, self.clip = solver, clip
        if context is not None:     # the video's frames and camera (springs in pixels)
            observation.bind(context)
            springs.bind(context)
        # cover_end: one more segment on the clip's last frames where ``step`` misses them.
        self.segments: SegmentSet = cut_segments([clip], segment_length, step, cover_end)
        if not len(self.segments):
            raise ObservationError(f"clip '{clip.name}' has {clip.n_frames} frames, fewer "
                                   f"than one segment of {segment_length}")
        self.layout = self.segments.layout
        self.frames = {clip.name: clip.n_frames}
        self._rng = np.random.default_rng(seed)
        self.model = CompositeObservation([observation, springs])
        self.image_batch = observation.observe(self.segments, self._rng, self.frames)
        self._springs: dict[tuple[str, int, str], Any] = {}
        for spring in initial_springs:
            self._springs[_key(spring)] = spring
        self.coeffs: np.ndarray | None = None
        self.estimates: np.ndarray | None = None     # (S, D)
        self.track: np.ndarray | None = None         # (T, M, 3)
        self.last_solution: Solution | None = None

    # ---------------------------------------------------------------- observations
    @property
    def springs(self) -> list:
        """The current springs, in the order they were placed."""
        return list(self._springs.values())

    def _batch(self, rows: np.ndarray) -> ObservationBatch:
        """The image and spring observations of segments ``rows``."""
        self.springs_model.set_springs(self.springs)
        part = self.segments.select(rows)
        spring_batch = self.springs_model.observe(part, self._rng, self.frames)
        return self.model.join([self.image_batch.select(rows), spring_batch],
                                self.model.parts, self.layout)

    def _solve(self, rows: np.ndarray, initial: np.ndarray | None) -> Solution:
        batch = self._batch(rows)
        if initial is not None and "warm_start" in self.solver.capabilities:
            solution = self.solver.solve(self.prior, self.model, batch, self.layout,
                                         initial=initial)
        else:
            solution = self.solver.solve(self.prior, self.model, batch, self.layout)
        self.last_solution = solution
        return solution

    def _take(self, rows: np.ndarray, solution: Solution) -> None:
        self.coeffs[rows] = solution.coeffs
        self.estimates[rows] = solution.estimated_segments(self.prior)

    def _assemble(self) -> np.ndarray:
        view = self.model.view_direction()
        if view is None:
            view = np.array([0.0, 1.0, 0.0])
        return assemble_sequence(self.layout.unflatten(self.estimates), self.segments.start,
                                 self.clip.n_frames, view)

    # ---------------------------------------------------------------- solving
    def solve_all(self) -> np.ndarray:
        """Solve every segment and blend the track ``(T, M, 3)``."""
        rows = np.arange(len(self.segments))
        solution = self._solve(rows, None)
        self.coeffs = np.zeros((len(rows), self.prior.n_components))
        self.estimates = np.zeros((len(rows), self.layout.dim))
        self._take(rows, solution)
        self.track = self._assemble()
        return self.track

    def segments_containing(self, frames: Iterable[int]) -> np.ndarray:
        """Indices of the segments that contain any of ``frames``."""
        frames = np.asarray(sorted(set(int(f) for f in frames)), dtype=np.int64)
        starts = self.segments.start
        if not len(frames):
            return np.zeros(0, dtype=np.int64)
        inside = (frames[None, :] >= starts[:, None]) & \
            (frames[None, :] < starts[:, None] + self.layout.n_frames)
        return np.flatnonzero(inside.any(axis=1))

    def update_springs(self, changed: Iterable = (), removed: Iterable = ()) -> SessionUpdate:
        """Add or move springs (``changed``: a spring replaces any on the same sequence,
        frame and marker) and remove others (``removed``: springs, or ``(frame, marker)``
        pairs); re-solve the segments containing their frames, from their last solution,
        and blend the track again."""
        started = time.perf_counter()
        if self.track is None:
            self.solve_all()
        changed, touched = list(changed), set()
        for spring in changed:
            self._check(spring)
        drop = []
        for item in removed:
            key = (_key(item) if hasattr(item, "marker")
                   else (self.clip.name, int(item[0]), str(item[1])))
            if key not in self._springs:
                raise KeyError(f"no spring on frame {key[1]} for marker '{key[2]}'")
            drop.append(key)
        for key in drop:
            del self._springs[key]
            touched.add(key[1])
        for spring in changed:
            self._springs[_key(spring)] = spring
            touched.add(int(spring.frame))
        rows = self.segments_containing(touched)
        if len(rows):
            solution = self._solve(rows, self.coeffs[rows])
            self._take(rows, solution)
        previous, self.track = self.track, self._assemble()
        moved = np.flatnonzero(moved_frames(previous, self.track))
        seconds = time.perf_counter() - started
        log.debug("session: %d spring change(s), %d segment(s) re-solved, %d frame(s) "
                  "moved, %.3f s", len(changed) + len(drop), len(rows), len(moved), seconds)
        return SessionUpdate(rows, moved, seconds)

    def _check(self, spring: Any) -> None:
        """Refuse a spring this clip cannot hold, before anything changes."""
        if str(spring.sequence) != self.clip.name:
            raise ObservationError(f"spring for sequence '{spring.sequence}', the session "
                                   f"holds '{self.clip.name}'")
        if not 0 <= int(spring.frame) < self.clip.n_frames:
            raise ObservationError(f"spring on frame {spring.frame}: '{self.clip.name}' has "
                                   f"frames 0 to {self.clip.n_frames - 1}")
        if spring.marker not in self.clip.marker_names:
            raise ObservationError(f"spring for unknown marker '{spring.marker}'; the "
                                   f"markers are {', '.join(self.clip.marker_names)}")
        values = (float(spring.x), float(spring.z), float(spring.std))
        if not all(np.isfinite(values)) or not values[2] > 0:
            raise ObservationError(f"spring on frame {spring.frame} for '{spring.marker}': "
                                   f"x, z must be finite and std positive, got {values}")
