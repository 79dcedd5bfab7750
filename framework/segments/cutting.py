"""Motion segments: cutting clips into overlapping windows, flattening, augmenting, blending.

A segment is L consecutive frames of M markers, flattened frame-major, then marker, then
x, y, z (docs/math.md), so ``segments.reshape(N, L, M, 3)`` recovers the frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator, Optional

import numpy as np

from bayesmotion.data.clip import Clip

NORMALIZATIONS = ("none", "center")


@dataclass(frozen=True)
class SegmentLayout:
    """The shape of a segment vector: how many frames, which markers, which sticks."""

    n_frames: int
    marker_names: tuple[str, ...]
    sticks: tuple[tuple[int, int], ...] = ()

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)

    @property
    def dim(self) -> int:
        """D = L * M * 3."""
        return self.n_frames * self.n_markers * 3

    def unflatten(self, segments: np.ndarray) -> np.ndarray:
        """``(..., D)`` to ``(..., L, M, 3)``."""
        segments = np.asarray(segments)
        return segments.reshape(segments.shape[:-1] + (self.n_frames, self.n_markers, 3))

    def flatten(self, frames: np.ndarray) -> np.ndarray:
        """``(..., L, M, 3)`` to ``(..., D)``."""
        frames = np.asarray(frames)
        return frames.reshape(frames.shape[:-3] + (self.dim,))


@dataclass(frozen=True)
class SegmentSet:
    """Segments cut from clips, with where each came from.

    ``sequence[i]`` is the clip name and ``start[i]`` the first frame of segment i.
    """

    segments: np.ndarray
    sequence: np.ndarray
    start: np.ndarray
    layout: SegmentLayout

    def __len__(self) -> int:
        return int(self.segments.shape[0])

    def select(self, keep: np.ndarray) -> "SegmentSet":
        return SegmentSet(self.segments[keep], self.sequence[keep], self.start[keep],
                          self.layout)


def segment_starts(n_frames: int, length: int, stride: int, cover_end: bool = False
                   ) -> np.ndarray:
    """First frames of the full windows of ``length`` frames, ``stride`` apart; with
    ``cover_end``, one more window ending on the last frame where the stride does not land
    there (so that every frame is in some window)."""
    if n_frames < length:
        return np.zeros(0, dtype=np.int64)
    starts = np.arange(0, n_frames - length + 1, stride, dtype=np.int64)
    if cover_end and starts[-1] != n_frames - length:
        starts = np.append(starts, n_frames - length)
    return starts


def _common_layout(clips: list[Clip], length: int) -> SegmentLayout:
    """The segment layout of clips that must share their markers."""
    if not clips:
        raise ValueError("no clips to cut into segments")
    names = clips[0].marker_names
    for clip in clips[1:]:
        if clip.marker_names != names:
            raise ValueError(
                f"clip '{clip.name}' has markers {clip.marker_names}, but clip "
                f"'{clips[0].name}' has {names}: one experiment needs one marker set")
    return SegmentLayout(length, names, clips[0].sticks)


def cut_segments(clips: list[Clip], length: int, stride: int, cover_end: bool = False
                 ) -> SegmentSet:
    """Cut every clip into windows of ``length`` frames, ``stride`` apart, flattened
    (``cover_end``: :func:`segment_starts`).

    Clips shorter than ``length`` give no segments. All clips must share their markers.
    """
    layout = _common_layout(clips, length)
    rows, sequence, start = [], [], []
    for clip in clips:
        starts = segment_starts(clip.n_frames, length, stride, cover_end)
        if len(starts) == 0:
            continue
        windows = np.stack([clip.markers[s:s + length] for s in starts])
        rows.append(layout.flatten(windows))
        sequence.extend([clip.name] * len(starts))
        start.extend(starts.tolist())
    segments = np.concatenate(rows) if rows else np.zeros((0, layout.dim))
    return SegmentSet(segments, np.asarray(sequence, dtype=object),
                      np.asarray(start, dtype=np.int64), layout)


def rotation_about_vertical(angle_deg: float) -> np.ndarray:
    """The 3x3 rotation by ``angle_deg`` about +z (counter-clockwise seen from above)."""
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotate_clip(clip: Clip, angle_deg: float) -> Clip:
    """The clip turned by ``angle_deg`` about the world's vertical axis through the origin."""
    if angle_deg == 0:
        return clip
    rotated = clip.markers @ rotation_about_vertical(angle_deg).T
    return Clip(f"{clip.name}@{angle_deg:g}deg", rotated, clip.fps, clip.marker_names,
                clip.sticks, clip.origin, dict(clip.metadata, rotated_deg=angle_deg))


def augment_by_rotation(clips: list[Clip], angles_deg: list[float]) -> list[Clip]:
    """Every clip once per angle (the paper added one copy turned by 90 degrees)."""
    return [rotate_clip(clip, angle) for clip in clips for angle in angles_deg]


def concatenate_segment_sets(parts: list[SegmentSet], layout: SegmentLayout) -> SegmentSet:
    """The segments of ``parts`` one after the other (none: an empty set of ``layout``)."""
    if not parts:
        return SegmentSet(np.zeros((0, layout.dim)), np.zeros(0, dtype=object),
                          np.zeros(0, dtype=np.int64), layout)
    if len(parts) == 1:
        return parts[0]
    return SegmentSet(np.concatenate([p.segments for p in parts]),
                      np.concatenate([p.sequence for p in parts]),
                      np.concatenate([p.start for p in parts]), layout)


def iter_segment_chunks(clips: list[Clip], angles_deg: list[float], length: int,
                        stride: int, chunk_rows: int,
                        transform: Optional[Callable[[SegmentSet], SegmentSet]] = None
                        ) -> Iterator[SegmentSet]:
    """The segments of ``cut_segments(augment_by_rotation(clips, angles_deg), length,
    stride)``, in the same order, as chunks of ``chunk_rows`` segments (the last one
    shorter), without ever holding them all: for training sets too large to stack, fed to
    a prior's ``partial_fit``.

    At most about two chunks and one rotated clip are held at a time; a long clip is cut a
    chunk's worth of windows at a time. ``transform``, applied to every piece before it is
    chunked, may change or drop rows (the runner normalises and leaves out segments with
    missing markers), so chunks keep their size whatever it drops. Yields
    :class:`SegmentSet` chunks (segments, sequence and start, as the batch cut gives them).
    """
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be at least 1, got {chunk_rows}")
    if not angles_deg:
        raise ValueError("needs at least one angle (0 keeps the data as it is)")
    layout = _common_layout(clips, length)
    pending: list[SegmentSet] = []
    n_pending = 0
    for clip in clips:
        starts = segment_starts(clip.n_frames, length, stride)
        if len(starts) == 0:
            continue
        for angle in angles_deg:
            turned = rotate_clip(clip, angle)
            for first in range(0, len(starts), chunk_rows):
                piece_starts = starts[first:first + chunk_rows]
                windows = np.stack([turned.markers[s:s + length] for s in piece_starts])
                piece = SegmentSet(layout.flatten(windows),
                                   np.full(len(piece_starts), turned.name, dtype=object),
                                   piece_starts.copy(), layout)
                if transform is not None:
                    piece = transform(piece)
                if len(piece) == 0:
                    continue
                pending.append(piece)
                n_pending += len(piece)
                while n_pending >= chunk_rows:
                    merged = concatenate_segment_sets(pending, layout)
                    yield merged.select(slice(0, chunk_rows))
                    rest = merged.select(slice(chunk_rows, None))
                    pending, n_pending = ([rest], len(rest)) if len(rest) else ([], 0)
    if n_pending:
        yield concatenate_segment_sets(pending, layout)


def normalize_segments(segments: np.ndarray, layout: SegmentLayout, mode: str) -> np.ndarray:
    """Apply a segment normalisation.

    ``"none"`` keeps world coordinates (the paper's choice: the prior then contains the
    figure's translation, and its least observable mode is a rigid translation along the
    line of sight). ``"center"`` subtracts each segment's 3-D centroid over all frames and
    markers, which removes the rigid translation from the prior altogether.
    """
    if mode == "none":
        return segments
    if mode == "center":
        frames = layout.unflatten(segments)
        centroid = np.nanmean(frames, axis=(-3, -2), keepdims=True)
        return layout.flatten(frames - centroid)
    raise ValueError(f"unknown normalisation '{mode}', expected one of {NORMALIZATIONS}")


def blend_weights(length: int) -> np.ndarray:
    """``(length,)``: the triangular window a segment's frames are blended with, 1 at
    either end rising linearly to the centre."""
    return np.minimum(np.arange(1, length + 1), np.arange(length, 0, -1)).astype(np.float64)


def blend_segments(segment_frames: np.ndarray, starts: np.ndarray, n_frames: int) -> np.ndarray:
    """Blend overlapping segments ``(S, L, M, 3)`` starting at ``starts`` into ``(T, M, 3)``.

    Each segment is weighted by a triangular window (1 at its centre, falling linearly
    towards its ends), so overlapping frames blend linearly from one segment to the next;
    frames no segment covers are NaN.
    """
    segment_frames = np.asarray(segment_frames, dtype=np.float64)
    length = segment_frames.shape[1]
    ramp = blend_weights(length)
    total = np.zeros((n_frames,) + segment_frames.shape[2:])
    weight = np.zeros(n_frames)
    for frames, start in zip(segment_frames, starts):
        total[start:start + length] += ramp[:, None, None] * frames
        weight[start:start + length] += ramp
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / weight[:, None, None]
    out[weight == 0] = np.nan
    return out
