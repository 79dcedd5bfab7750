"""Read DeepMimic humanoid motion files (``humanoid3d_*.txt``).

A file is JSON, ``{"Loop": "wrap" | "none", "Frames": [[44 numbers], ...]}``. Each frame is
its duration in seconds (the time to the next frame; the last is usually 0), then the root
position (metres, y up), then per joint either a quaternion ``w, x, y, z`` (spherical joints,
relative to the parent link) or one angle in radians (knees and elbows, about the joint's
axis), in the order of :data:`FRAME_LAYOUT`. Everything wrong with a file becomes a
:class:`DataError` naming the file and, where there is one, the frame (counted from 0).
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bayesmotion.data import input_files
from bayesmotion.errors import DataError

logger = logging.getLogger(__name__)

#: The channels of one frame after its duration: (name, number of values). "root_position"
#: is the root's translation, "root" its orientation; the others are URDF joint names.
FRAME_LAYOUT: tuple[tuple[str, int], ...] = (
    ("root_position", 3),
    ("root", 4),
    ("chest", 4),
    ("neck", 4),
    ("right_hip", 4),
    ("right_knee", 1),
    ("right_ankle", 4),
    ("right_shoulder", 4),
    ("right_elbow", 1),
    ("left_hip", 4),
    ("left_knee", 1),
    ("left_ankle", 4),
    ("left_shoulder", 4),
    ("left_elbow", 1),
)

#: Numbers per frame: the duration plus every channel (44 for the DeepMimic humanoid).
FRAME_SIZE: int = 1 + sum(n for _, n in FRAME_LAYOUT)


@dataclass(frozen=True)
class Motion:
    """A motion as joint angles over time, in DeepMimic's axes (X forward, Y up, Z right).

    Attributes:
        path: the file it came from (for messages and ``Clip.origin``).
        loop: the file's ``Loop`` flag ("wrap" or "none"), kept as metadata.
        times: ``(T,)`` strictly increasing seconds, starting at 0.
        root_position: ``(T, 3)`` metres.
        rotations: per joint with 4 values (the root included), ``(T, 4)`` unit
            quaternions ``w, x, y, z``.
        angles: per joint with 1 value, ``(T,)`` radians.
    """

    path: str
    loop: str
    times: np.ndarray
    root_position: np.ndarray
    rotations: dict[str, np.ndarray] = field(default_factory=dict)
    angles: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.times[-1])

    @property
    def mean_fps(self) -> float:
        """Frames per second of the file, averaged (files may mix frame durations)."""
        return (self.n_frames - 1) / self.duration if self.duration > 0 else 0.0

    @property
    def nominal_fps(self) -> float:
        """The rate of the file's typical frame: one over its median frame duration."""
        steps = np.diff(self.times)
        return float(1.0 / np.median(steps)) if steps.size else 1.0


def _frame_array(path: str, frames: object) -> np.ndarray:
    """Check every frame's length and numbers; return the ``(T, FRAME_SIZE)`` array."""
    if not isinstance(frames, list):
        raise DataError(path, f"'Frames' is a {type(frames).__name__}, not a list of frames")
    if not frames:
        raise DataError(path, "'Frames' is empty: the motion has no frames")
    rows = np.empty((len(frames), FRAME_SIZE), dtype=np.float64)
    for i, frame in enumerate(frames):
        if not isinstance(frame, list):
            raise DataError(path, f"a frame is a {type(frame).__name__}, not a list of "
                                  "numbers", frame=i)
        if len(frame) != FRAME_SIZE:
            raise DataError(path, f"{len(frame)} values, expected {FRAME_SIZE} (duration, "
                                  "root position, root rotation, 8 joint quaternions, "
                                  "4 hinge angles)", frame=i)
        for k, value in enumerate(frame):
            # bool is an int subclass; JSON true/false in a frame is as wrong as a string.
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise DataError(path, f"value {k} is {value!r}, not a finite number", frame=i)
        rows[i] = frame
    return rows


def parse_motion(text: str, path: str = "<string>") -> Motion:
    """Parse the JSON text of a DeepMimic motion; ``path`` only names it in errors."""
    try:
        # Python's json accepts NaN and Infinity; reject them here so that the per-frame
        # check reports them with their frame.
        data = json.loads(text, parse_constant=lambda name: name)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not valid JSON: {exc.msg} (column {exc.colno})",
                        line=exc.lineno) from None
    if not isinstance(data, dict) or "Frames" not in data:
        raise DataError(path, "expected a JSON object with a 'Frames' list")
    rows = _frame_array(path, data["Frames"])

    durations = rows[:, 0]
    bad = np.flatnonzero(durations[:-1] < 0)
    if bad.size:
        raise DataError(path, f"negative frame duration {durations[bad[0]]}", frame=int(bad[0]))
    times = np.concatenate([[0.0], np.cumsum(durations[:-1])])
    # A zero duration puts two frames at one time; keep the later one so times increase.
    keep = np.ones(len(rows), dtype=bool)
    keep[:-1] = durations[:-1] > 0
    if not keep.all():
        logger.warning("%s: %d frames of zero duration dropped (frames %s)", path,
                       int((~keep).sum()), np.flatnonzero(~keep)[:5].tolist())
    rows, times = rows[keep], times[keep]

    rotations: dict[str, np.ndarray] = {}
    angles: dict[str, np.ndarray] = {}
    root_position = np.zeros((len(rows), 3))
    col = 1
    for name, size in FRAME_LAYOUT:
        values = rows[:, col:col + size]
        if name == "root_position":
            root_position = values.copy()
        elif size == 4:
            norm = np.linalg.norm(values, axis=1)
            zero = np.flatnonzero(norm < 1e-12)
            if zero.size:
                frame = int(np.flatnonzero(keep)[zero[0]])
                raise DataError(path, f"the '{name}' quaternion is zero", frame=frame)
            # Some shipped clips store quaternions with norms far from 1; they mean the
            # rotation of the normalised quaternion (as DeepMimic and pybullet read them).
            rotations[name] = values / norm[:, None]
        else:
            angles[name] = values[:, 0].copy()
        col += size
    loop = data.get("Loop", "none")
    return Motion(path=path, loop=str(loop), times=times, root_position=root_position,
                  rotations=rotations, angles=angles)


def read_motion_file(path: str | Path) -> Motion:
    """Read and check one DeepMimic motion file (see the module docstring for the format)."""
    path = str(path)
    text = input_files.read_bytes(path, "motion file").decode("utf-8", errors="replace")
    motion = parse_motion(text, path)
    logger.debug("%s: %d frames, %.3f s", path, motion.n_frames, motion.duration)
    return motion
