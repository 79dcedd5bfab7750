"""The figures of a track against its 2-D detections, in the image's pixels.

Drawn as a user checks a lift by eye: on a few frames, the detector's keypoints (dots,
paler for less confidence) over the estimate's stick figure as the camera sees it; and over
the whole sequence, how far apart the two are per frame. The image's row axis points down,
as in the video.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba

from bayesmotion.outputs.plotting import _new_figure, _save

ESTIMATE_COLOR = "tab:orange"
DETECTION_COLOR = "tab:blue"


def plot_keypoint_frames(projected: np.ndarray, detected: np.ndarray, confidence: np.ndarray,
                         errors_px: np.ndarray, frames: np.ndarray,
                         sticks: Sequence[tuple[int, int]], limbs: Sequence[tuple[int, int]],
                         path: str | os.PathLike) -> Path:
    """One panel per frame: ``projected (F, M, 2)`` markers joined by ``sticks``,
    ``detected (F, J, 2)`` keypoints joined by the layout's ``limbs``, with their
    ``confidence (F, J)`` and their distance ``errors_px (F, J)`` to the estimate's
    keypoints (NaN: not found); ``frames`` their indices in the sequence."""
    count = len(frames)
    fig = _new_figure(max(2.4 * count, 4.0), 4.2)
    axes = fig.subplots(1, count, squeeze=False)[0]
    for ax, points, seen, weight, error, frame in zip(axes, projected, detected, confidence,
                                                      errors_px, frames):
        ax.add_collection(LineCollection(points[np.asarray(sticks, dtype=int)],
                                         colors=ESTIMATE_COLOR, linewidths=2.0))
        found = np.isfinite(seen).all(axis=-1)
        drawn = [(a, b) for a, b in limbs if found[a] and found[b]]
        if drawn:
            ax.add_collection(LineCollection(seen[np.asarray(drawn, dtype=int)],
                                             colors=DETECTION_COLOR, linewidths=0.8,
                                             alpha=0.6))
        colours = np.tile(to_rgba(DETECTION_COLOR), (int(found.sum()), 1))
        colours[:, 3] = np.clip(0.25 + 0.75 * weight[found], 0.0, 1.0)
        ax.scatter(seen[found, 0], seen[found, 1], s=14, c=colours, zorder=3)
        middle = float(np.nanmedian(error)) if np.isfinite(error).any() else float("nan")
        ax.set_title(f"frame {int(frame)}: {middle:.1f} px", fontsize=9)
        both = np.concatenate([points, seen[found]])
        low, high = both.min(axis=0), both.max(axis=0)
        margin = 0.08 * float(np.max(high - low)) + 5.0
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(high[1] + margin, low[1] - margin)        # rows grow downwards
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    fig.suptitle("the detections (blue, paler where less confident) and the estimate as "
                 "the camera sees it (orange); the median distance per frame", fontsize=9)
    return _save(fig, path)


def plot_reprojection_error(errors_px: np.ndarray, fps: float,
                            path: str | os.PathLike) -> Path:
    """Per frame of ``errors_px (T, J)``: the median and the 90th percentile over the
    keypoints found, against time."""
    seen = np.isfinite(errors_px).any(axis=1)
    median = np.full(len(errors_px), np.nan)
    upper = np.full(len(errors_px), np.nan)
    median[seen] = np.nanmedian(errors_px[seen], axis=1)
    upper[seen] = np.nanpercentile(errors_px[seen], 90, axis=1)
    seconds = np.arange(len(errors_px)) / float(fps)
    fig = _new_figure(7.0, 3.2)
    ax = fig.add_subplot()
    ax.plot(seconds, median, color=ESTIMATE_COLOR, label="median over the keypoints")
    ax.plot(seconds, upper, color=ESTIMATE_COLOR, alpha=0.45, linestyle="--",
            label="90th percentile")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("reprojection error (px)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("How far the estimate, seen through the camera, is from the detections",
                 fontsize=9)
    return _save(fig, path)
