"""Resampling marker trajectories to the experiment's frame rate, and trimming them."""

from __future__ import annotations

import numpy as np

#: The most frames a resampled clip may have (about 14 hours at 20 fps): a file whose
#: frame time is far longer than the experiment's would otherwise ask for any number.
MAX_FRAMES = 1_000_000


def resampled_count(n_frames: int, fps_in: float, fps_out: float) -> float:
    """How many frames resampling ``n_frames`` from ``fps_in`` to ``fps_out`` gives (a
    float, so that an absurd count is seen before anything is allocated)."""
    if n_frames <= 0:
        return 0.0
    return float(np.floor((n_frames - 1) / fps_in * fps_out + 1e-9)) + 1.0


def sample_times(n_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Times (s) of the output frames: 0, 1/fps_out, ... up to the last input frame."""
    count = resampled_count(n_frames, fps_in, fps_out)
    if not count <= MAX_FRAMES:
        raise ValueError(f"resampling {n_frames} frames from {fps_in:g} to {fps_out:g} fps "
                         f"gives {count:.3g} frames, more than {MAX_FRAMES}")
    return np.arange(int(count)) / fps_out


def resample_positions(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear interpolation of ``(T, M, 3)`` positions from ``fps_in`` to ``fps_out``.

    Output frames that fall on input frames (120 Hz to 20 Hz: every 6th) are copied exactly.
    A marker missing (NaN) in either neighbouring input frame is missing in the output: a
    gap is never filled by interpolating across it.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[0] == 0 or fps_in == fps_out:
        return positions.copy()
    where = sample_times(positions.shape[0], fps_in, fps_out) * fps_in
    lower = np.clip(np.floor(where + 1e-9).astype(np.int64), 0, positions.shape[0] - 1)
    upper = np.minimum(lower + 1, positions.shape[0] - 1)
    weight = np.clip(where - lower, 0.0, 1.0)
    weight[weight < 1e-9] = 0.0
    low, high = positions[lower], positions[upper]
    out = low + weight[:, None, None] * (high - low)
    exact = weight == 0.0
    out[exact] = low[exact]           # no NaN from 0 * (NaN - x) on exact frames
    return out


def trim(positions: np.ndarray, fps: float, start_s: float = 0.0,
         end_s: float | None = None) -> np.ndarray:
    """Frames from ``start_s`` to ``end_s`` seconds (inclusive; None: to the end)."""
    first = int(np.ceil(start_s * fps - 1e-9))
    last = positions.shape[0] if end_s is None else int(np.floor(end_s * fps + 1e-9)) + 1
    return positions[max(first, 0):max(last, 0)]
