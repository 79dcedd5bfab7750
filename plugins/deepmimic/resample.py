"""Resample a motion to a uniform frame rate, in joint space.

The angles are resampled, not the marker positions: interpolating positions linearly would
shorten the bones between frames, while slerp on every joint rotation followed by forward
kinematics keeps each bone exactly its URDF length.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from bayesmotion.plugins.deepmimic.motion_file import Motion

logger = logging.getLogger(__name__)

# Cumulative frame durations carry rounding (0.016666 * 60 is not 1): a time stamp this close
# above the last one still counts as inside the clip.
_TIME_TOLERANCE = 1e-9


def sample_times(duration: float, fps: float) -> np.ndarray:
    """Times ``0, 1/fps, ...`` up to ``duration``: ``floor(duration * fps) + 1`` of them."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    n = int(math.floor(duration * fps + _TIME_TOLERANCE)) + 1
    return np.minimum(np.arange(n) / fps, duration)


def resample_motion(motion: Motion, fps: float) -> Motion:
    """The motion at ``fps`` frames per second, from time 0 to its last time stamp.

    Joint and root rotations are interpolated by slerp (the shorter arc), the root position
    and the hinge angles linearly. A one-frame motion gives one frame.
    """
    times = sample_times(motion.duration, fps)
    if motion.n_frames == 1:
        take = np.zeros(len(times), dtype=int)
        return Motion(motion.path, motion.loop, times, motion.root_position[take],
                      {k: v[take] for k, v in motion.rotations.items()},
                      {k: v[take] for k, v in motion.angles.items()})
    rotations = {}
    for name, quat_wxyz in motion.rotations.items():
        slerp = Slerp(motion.times, Rotation.from_quat(quat_wxyz[:, [1, 2, 3, 0]]))
        rotations[name] = slerp(times).as_quat()[:, [3, 0, 1, 2]]
    root_position = np.stack([np.interp(times, motion.times, motion.root_position[:, k])
                              for k in range(3)], axis=1)
    angles = {name: np.interp(times, motion.times, values)
              for name, values in motion.angles.items()}
    logger.debug("%s: %d frames over %.3f s resampled to %d at %g fps", motion.path,
                 motion.n_frames, motion.duration, len(times), fps)
    return Motion(motion.path, motion.loop, times, root_position, rotations, angles)
