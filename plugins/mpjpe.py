"""Metrics ``mpjpe`` and ``mpjpe_depth_aligned``: mean per-joint position error, in mm.

MPJPE is the mean over a segment's frames and markers of the distance between estimated
and true marker positions (markers missing from the truth, NaN, left out). Under
orthography a rigid translation along the line of sight leaves every image unchanged, so
no estimator can recover it: ``mpjpe_depth_aligned`` first shifts each estimated segment
along the line of sight by its mean depth error, and so measures everything else.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from bayesmotion import Metric, MetricContext, hookimpl, joint_distance, segment_distance

#: The mean per-joint position error of each segment (the framework's segment distance).
per_segment_mpjpe = segment_distance


def remove_depth_offset(estimate: np.ndarray, truth: np.ndarray,
                        view_direction: np.ndarray) -> np.ndarray:
    """The estimate shifted along the line of sight by its mean depth error per segment."""
    view_direction = np.asarray(view_direction, dtype=np.float64)
    view_direction = view_direction / np.linalg.norm(view_direction)
    depth_error = (np.asarray(estimate) - np.asarray(truth)) @ view_direction   # (N, L, M)
    offset = np.nanmean(depth_error.reshape(depth_error.shape[0], -1), axis=1)
    return estimate - offset[:, None, None, None] * view_direction


class Mpjpe(Metric):
    """MPJPE in millimetres."""

    name: ClassVar[str] = "mpjpe"
    label: ClassVar[str] = "MPJPE"

    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        return per_segment_mpjpe(estimate, truth) * 1000.0

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray:
        return joint_distance(estimate, truth) * 1000.0


class DepthAlignedMpjpe(Metric):
    """MPJPE in millimetres after removing each segment's mean offset along the line of
    sight (plain MPJPE where the observation has no camera)."""

    name: ClassVar[str] = "mpjpe_depth_aligned"
    label: ClassVar[str] = "depth-aligned MPJPE"
    capabilities: ClassVar[frozenset[str]] = frozenset({"depth_aligned"})

    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        if context.view_direction is not None:
            estimate = remove_depth_offset(estimate, truth, context.view_direction)
        return per_segment_mpjpe(estimate, truth) * 1000.0

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray:
        if context.view_direction is not None:
            estimate = remove_depth_offset(estimate, truth, context.view_direction)
        return joint_distance(estimate, truth) * 1000.0


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [DepthAlignedMpjpe, Mpjpe]
