"""A studio session's state, with no user interface: springs, undo and redo, the tracked
range, the person tracked, and the estimate they give.

Everything the page does is a call here (:class:`StudioModel`), so it is tested without a
browser. The user speaks pixels of the video: a spring is placed by dragging a marker of
frame t to (u, v); the springs model turns it into a spring in its own units
(:class:`~bayesmotion.studio.loading.SpringEditor`). Frames are the video's (absolute); the
interactive session (:class:`~bayesmotion.pipeline.session.Session`) covers the tracked range
only, so springs are handed to it shifted to the range's first frame, and the springs outside
the range are kept (saved, drawn) but not used.

A change that cannot be made (a drag outside the image, a frame outside the tracked range, an
unknown marker, a range shorter than a segment) raises :class:`StudioError` before anything
changes; the springs file is rewritten whole after every change, so it always holds the
session's springs and a studio session replays as a batch run.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import BayesmotionError
from bayesmotion.interfaces import MetricContext
from bayesmotion.outputs.atomic import write_json
from bayesmotion.pipeline.session import Session
from bayesmotion.segments.cutting import SegmentLayout
from bayesmotion.studio.loading import (
    SESSION_FILE,
    SPRINGS_FILE,
    StudioSource,
    camera_on_person,
    session_record,
)

log = logging.getLogger(__name__)

Key = tuple[int, str]          # (frame, marker) of a spring: a marker has one per frame


class StudioError(ValueError):
    """A change the session refuses; the message is shown in the page as it is."""


@dataclass(frozen=True)
class Redraw:
    """What one change did: the ``frames`` of the video whose estimate moved, the number of
    ``segments`` solved again, the ``seconds`` from the change to the blended track, and the
    new ``score`` (None without truth)."""

    frames: tuple[int, ...]
    segments: int
    seconds: float
    score: float | None


class StudioModel:
    """The springs the user placed on one video and the 3-D estimate they give."""

    def __init__(self, source: StudioSource, start: int = 0, stop: int | None = None) -> None:
        self.source = source
        self.clip: Clip = source.clip
        self.camera = source.camera
        self.revision = 0
        self._lock = threading.RLock()
        self._undo: list[dict[Key, Any]] = []
        self._redo: list[dict[Key, Any]] = []
        self._springs: dict[Key, Any] = {(int(s.frame), str(s.marker)): s
                                         for s in source.initial_springs}
        self.range = (0, self.clip.n_frames)
        self.last = self._rebuild(start, self.clip.n_frames if stop is None else stop)
        self._recorded: dict | None = None      # session.json as last written
        self.save()

    # ------------------------------------------------------------------ reading
    @property
    def n_frames(self) -> int:
        return self.clip.n_frames

    @property
    def marker_names(self) -> tuple[str, ...]:
        return self.clip.marker_names

    @property
    def sticks(self) -> tuple[tuple[int, int], ...]:
        return self.clip.sticks

    @property
    def has_truth(self) -> bool:
        return bool(np.isfinite(self.clip.markers).any())

    @property
    def springs_path(self) -> Path:
        return self.source.output_dir / SPRINGS_FILE

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the video in pixels."""
        return int(self.camera.width), int(self.camera.height)

    def springs(self) -> list:
        """Every spring, ordered by frame and marker."""
        return [self._springs[k] for k in sorted(self._springs)]

    def springs_on(self, frame: int) -> dict[str, tuple[float, float]]:
        """The springs of one frame: marker -> (u, v) pixels."""
        return {marker: self.source.springs_model.pixels_of(s)
                for (f, marker), s in sorted(self._springs.items()) if f == frame}

    def track(self) -> np.ndarray:
        """The estimate ``(T, M, 3)`` over the whole video (NaN outside the tracked range and
        on the frames no segment covers)."""
        full = np.full(self.clip.markers.shape, np.nan)
        start, stop = self.range
        full[start:stop] = self.session.track
        return full

    def pixels(self, points: np.ndarray) -> np.ndarray:
        """Points ``(..., 3)`` in the video's pixels ``(..., 2)``."""
        return self.camera.to_pixels(points)

    def score(self) -> float | None:
        """The experiment's first metric (its headline, depth-aligned MPJPE by default) of the
        tracked range's estimate against the truth, as one sequence; None without truth."""
        metric = self.source.metric
        if metric is None or not self.has_truth:
            return None
        start, stop = self.range
        estimate, truth = self.session.track, self.clip.markers[start:stop]
        covered = np.all(np.isfinite(estimate), axis=(1, 2))
        if not covered.any():
            return None
        layout = SegmentLayout(int(covered.sum()), self.marker_names, self.sticks)
        view = self.camera.view_direction
        value = metric.per_segment(estimate[covered][None], truth[covered][None],
                                   MetricContext(layout, view))
        return float(value[0])

    # ------------------------------------------------------------------ changing
    def place(self, frame: int, marker: str, u: float, v: float) -> Redraw:
        """Place (or move) the spring of ``marker`` on ``frame`` at pixel (u, v)."""
        with self._lock:
            frame = self._check_frame(frame)
            self._check_marker(marker)
            self._check_pixel(u, v)
            spring = self.source.springs_model.spring_from_pixels(
                self.clip.name, frame, marker, float(u), float(v), self.source.spring_std_px)
            return self._change({(frame, marker): spring}, [])

    def remove(self, frame: int, marker: str) -> Redraw:
        """Delete the spring of ``marker`` on ``frame``."""
        with self._lock:
            frame = self._check_frame(frame)
            if (frame, marker) not in self._springs:
                raise StudioError(f"frame {frame} has no spring on '{marker}'")
            return self._change({}, [(frame, marker)])

    def undo(self) -> Redraw:
        """Go back to the springs before the last change."""
        with self._lock:
            if not self._undo:
                raise StudioError("nothing to undo")
            return self._restore(self._undo, self._redo)

    def redo(self) -> Redraw:
        """Make the last undone change again."""
        with self._lock:
            if not self._redo:
                raise StudioError("nothing to redo")
            return self._restore(self._redo, self._undo)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def set_range(self, start: int, stop: int) -> Redraw:
        """Track frames ``start`` to ``stop - 1`` only: the estimate is made again there."""
        with self._lock:
            start, stop = int(start), int(stop)
            length = self.source.segment_length
            if not (0 <= start < stop <= self.n_frames):
                raise StudioError(f"the tracked range must lie in frames 0 to "
                                  f"{self.n_frames - 1}, got {start} to {stop - 1}")
            if stop - start < length:
                raise StudioError(f"the tracked range needs at least one segment of {length} "
                                  f"frames, got {stop - start}")
            self.last = self._rebuild(start, stop)
            return self.last

    def pick_person(self, u: float, v: float) -> Redraw:
        """Track the person at pixel (u, v) of the tracked range's first frame: the camera
        moves so that the prior's figure starts there, and everything is solved again."""
        with self._lock:
            self._check_pixel(u, v)
            previous = self.camera
            self.camera = camera_on_person(self.camera, (float(u), float(v)),
                                           self.source.train_clips)
            try:
                self.last = self._rebuild(*self.range)
            except BaseException:
                self.camera = previous
                raise
            self.save()                          # the session's camera goes with it
            return self.last

    def replay_command(self) -> str:
        """The batch run that gives this session's track: its springs as saved, and for a
        user's video the camera the session sees it through now."""
        return self.source.replay_command(self.camera)

    # ------------------------------------------------------------------ inside
    def _check_frame(self, frame: Any) -> int:
        if isinstance(frame, bool) or not float(frame).is_integer():
            raise StudioError(f"frame must be a whole number, got {frame!r}")
        frame = int(frame)
        start, stop = self.range
        if not start <= frame < stop:
            raise StudioError(f"frame {frame} is outside the tracked range (frames {start} "
                              f"to {stop - 1}); widen the range to place springs there")
        return frame

    def _check_marker(self, marker: str) -> None:
        if marker not in self.marker_names:
            raise StudioError(f"unknown marker '{marker}'; the markers are "
                              f"{', '.join(self.marker_names)}")

    def _check_pixel(self, u: float, v: float) -> None:
        width, height = self.image_size
        if not (math.isfinite(u) and math.isfinite(v)):
            raise StudioError(f"the point ({u}, {v}) is not a finite pixel")
        if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
            raise StudioError(f"the point ({u:.1f}, {v:.1f}) lies outside the image "
                              f"({width} x {height} pixels): the spring was not placed")

    def _change(self, changed: dict[Key, Any], removed: list[Key]) -> Redraw:
        before = dict(self._springs)
        redraw = self._apply(changed, removed)
        self._undo.append(before)
        self._redo.clear()
        return redraw

    def _restore(self, source: list, target: list) -> Redraw:
        wanted = source[-1]
        changed = {k: s for k, s in wanted.items() if self._springs.get(k) is not s}
        removed = [k for k in self._springs if k not in wanted]
        before = dict(self._springs)
        redraw = self._apply(changed, removed)
        source.pop()
        target.append(before)
        return redraw

    def _apply(self, changed: dict[Key, Any], removed: list[Key]) -> Redraw:
        """Change the springs, re-solve what they touch, save; nothing changes on failure."""
        started = time.perf_counter()
        start, stop = self.range
        inside = lambda key: start <= key[0] < stop  # noqa: E731
        shifted = [self._shifted(s) for k, s in changed.items() if inside(k)]
        gone = [(k[0] - start, k[1]) for k in removed if inside(k)]
        try:
            update = self.session.update_springs(shifted, gone)
        except BayesmotionError as exc:
            raise StudioError(str(exc)) from exc
        for key in removed:
            self._springs.pop(key, None)
        self._springs.update(changed)
        self.save()
        self.revision += 1
        self.last = Redraw(tuple(int(f) + start for f in update.frames), len(update.segments),
                           time.perf_counter() - started, self.score())
        return self.last

    def _shifted(self, spring: Any) -> Any:
        """A spring with its frame counted from the tracked range's first frame."""
        return dataclasses.replace(spring, frame=int(spring.frame) - self.range[0])

    def _rebuild(self, start: int, stop: int) -> Redraw:
        """A new interactive session over frames ``start:stop``, solved whole."""
        started = time.perf_counter()
        source = self.source
        clip = Clip(self.clip.name, self.clip.markers[start:stop], self.clip.fps,
                    self.clip.marker_names, self.clip.sticks, self.clip.origin,
                    self.clip.metadata)
        inside = [s for (f, _), s in sorted(self._springs.items()) if start <= f < stop]
        try:
            session = Session(source.prior, source.image_model, source.springs_model,
                              source.solver, clip,
                              [dataclasses.replace(s, frame=int(s.frame) - start)
                               for s in inside],
                              source.segment_length, source.stride, source.seed,
                              context=source.context(self.camera, start, stop),
                              cover_end=source.cover_end)
            session.solve_all()
        except BayesmotionError as exc:
            raise StudioError(str(exc)) from exc
        self.session, self.range = session, (start, stop)
        self.revision += 1
        return Redraw(tuple(range(start, stop)), len(session.segments),
                      time.perf_counter() - started, self.score())

    def save(self) -> Path:
        """Write every spring to the session's springs file (whole, or not at all), and
        which video the session is of beside it, so that another video of the same name
        is not opened with this one's springs."""
        record = session_record(self.clip,
                                self.camera if self.source.camera_in_replay else None)
        if record != self._recorded:             # written when it changes, not every drag
            write_json(self.source.output_dir / SESSION_FILE, record)
            self._recorded = record
        return self.source.springs_model.save_springs(self.springs_path, self.springs())
