"""Reconstruction error: MPJPE, raw and with the unobservable depth offset removed."""

from __future__ import annotations

import numpy as np


def per_segment_mpjpe(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean per-joint position error of each segment, in the input's units.

    ``estimate`` and ``truth`` are ``(N, L, M, 3)``; markers missing from the truth (NaN) are
    left out of the mean. Returns ``(N,)``.
    """
    distance = np.linalg.norm(np.asarray(estimate) - np.asarray(truth), axis=-1)
    return np.nanmean(distance.reshape(distance.shape[0], -1), axis=1)


def remove_depth_offset(estimate: np.ndarray, truth: np.ndarray,
                        view_direction: np.ndarray) -> np.ndarray:
    """The estimate shifted along the line of sight by its mean depth error per segment.

    Under orthography a rigid translation along the line of sight leaves every image
    unchanged, so no estimator can recover it; removing the per-segment mean offset along
    ``view_direction`` measures everything else.
    """
    view_direction = np.asarray(view_direction, dtype=np.float64)
    view_direction = view_direction / np.linalg.norm(view_direction)
    depth_error = (np.asarray(estimate) - np.asarray(truth)) @ view_direction   # (N, L, M)
    offset = np.nanmean(depth_error.reshape(depth_error.shape[0], -1), axis=1)
    return estimate - offset[:, None, None, None] * view_direction


def mpjpe_summary(estimate: np.ndarray, truth: np.ndarray, sequence: np.ndarray,
                  view_direction: np.ndarray | None) -> dict:
    """MPJPE in mm over all segments and per sequence, raw and depth-aligned."""
    raw = per_segment_mpjpe(estimate, truth) * 1000.0
    aligned = (per_segment_mpjpe(remove_depth_offset(estimate, truth, view_direction), truth)
               * 1000.0 if view_direction is not None else raw)
    per_sequence = {}
    for name in dict.fromkeys(sequence.tolist()):
        rows = sequence == name
        per_sequence[name] = {"mpjpe_mm": float(raw[rows].mean()),
                              "mpjpe_depth_aligned_mm": float(aligned[rows].mean()),
                              "segments": int(rows.sum())}
    return {"mpjpe_mm": float(raw.mean()), "mpjpe_depth_aligned_mm": float(aligned.mean()),
            "per_sequence": per_sequence}
