"""The 3-D pose field's metrics: root-aligned MPJPE, PA-MPJPE, N-MPJPE, MPJVE and the
acceleration error, in mm, each one value per segment (the framework averages them overall
and per sequence).

- ``mpjpe_root_aligned``: every frame's estimate moved so that its root marker (``root``,
  the pelvis by default) lies on the true root, then MPJPE (Human3.6M's protocol 1).
- ``pa_mpjpe``: every frame's estimate aligned to the truth by the similarity transform
  (rotation, uniform scale, translation) that minimises the squared error (Procrustes, as
  Umeyama solves it), then MPJPE: what is left is the pose alone (protocol 2).
- ``n_mpjpe``: root-aligned, then every frame's estimate scaled by the factor that minimises
  the squared error (Rhodin et al. 2018): the error without the figure's size.
- ``mpjve``: mean per-joint velocity error, the distance between estimated and true
  displacements from one frame to the next, in mm per frame.
- ``acceleration_error``: the same with second differences (mm per frame squared), how
  much an estimate jitters (Kanazawa et al. 2019).

Markers missing from the truth (NaN) are left out of each mean, as in ``mpjpe``; a frame
whose markers are all missing (or that misses its root) is left out too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion import (
    ConfigError,
    Metric,
    MetricContext,
    PluginConfig,
    hookimpl,
    joint_distance,
    segment_distance,
)


def similarity_align(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Each frame of ``estimate (..., M, 3)`` moved by the similarity transform that brings
    it closest to ``truth`` in the least-squares sense (Umeyama 1991: rotation from the SVD
    of the cross-covariance, with a reflection ruled out; then scale and translation), over
    the markers the truth has. Frames with fewer than 3 such markers are returned as NaN."""
    estimate = np.asarray(estimate, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    seen = np.all(np.isfinite(truth), axis=-1) & np.all(np.isfinite(estimate), axis=-1)
    weights = seen[..., None].astype(np.float64)                          # (..., M, 1)
    count = weights.sum(axis=-2, keepdims=True)                          # (..., 1, 1)
    safe = np.maximum(count, 1.0)
    e = np.where(seen[..., None], estimate, 0.0)
    t = np.where(seen[..., None], truth, 0.0)
    mean_e, mean_t = e.sum(axis=-2, keepdims=True) / safe, t.sum(axis=-2, keepdims=True) / safe
    ce, ct = (e - mean_e) * weights, (t - mean_t) * weights
    covariance = np.swapaxes(ct, -1, -2) @ ce / safe                     # (..., 3, 3)
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt))
    sign = np.where(sign == 0, 1.0, sign)
    d = np.ones(singular.shape)
    d[..., -1] = sign
    rotation = u @ (d[..., None] * vt)                                   # (..., 3, 3)
    variance = (ce ** 2).sum(axis=(-2, -1)) / safe[..., 0, 0]
    scale = (singular * d).sum(axis=-1) / np.where(variance > 0, variance, np.inf)
    aligned = scale[..., None, None] * (estimate - mean_e) @ np.swapaxes(rotation, -1, -2) \
        + mean_t
    return np.where((count >= 3), aligned, np.nan)


def root_aligned(estimate: np.ndarray, truth: np.ndarray, root: int) -> np.ndarray:
    """The estimate moved, frame by frame, so that its root marker lies on the true root."""
    return estimate - estimate[..., root:root + 1, :] + truth[..., root:root + 1, :]


class _DistanceMetric(Metric):
    """A mean per-joint distance (mm) between an estimate and the truth, each moved as the
    metric says first (:meth:`pair`): per segment, and per joint."""

    def pair(self, estimate: np.ndarray, truth: np.ndarray, context: MetricContext
             ) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        return segment_distance(*self.pair(estimate, truth, context)) * 1000.0

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray:
        return joint_distance(*self.pair(estimate, truth, context)) * 1000.0


@dataclass
class RootConfig(PluginConfig):
    # The marker each frame is aligned on (the pelvis of the built-in marker sets).
    root: str = "pelvis"


class _RootMetric(_DistanceMetric):
    """A metric that aligns every frame on its root marker (option ``root``)."""

    Config: ClassVar[type] = RootConfig

    def root_index(self, context: MetricContext) -> int:
        names = context.layout.marker_names
        if self.config.root not in names:
            raise ConfigError(f"metric_options.{self.name}.root",
                              f"no marker '{self.config.root}' to align on; the markers are "
                              f"{', '.join(names)}")
        return names.index(self.config.root)


class RootAlignedMpjpe(_RootMetric):
    """MPJPE after moving every frame's root onto the true root (mm)."""

    name: ClassVar[str] = "mpjpe_root_aligned"
    label: ClassVar[str] = "root-aligned MPJPE"

    def pair(self, estimate, truth, context):
        return root_aligned(estimate, truth, self.root_index(context)), truth


class PaMpjpe(_DistanceMetric):
    """MPJPE after the per-frame similarity (Procrustes) alignment (mm)."""

    name: ClassVar[str] = "pa_mpjpe"
    label: ClassVar[str] = "PA-MPJPE"

    def pair(self, estimate, truth, context):
        return similarity_align(estimate, truth), truth


class NMpjpe(_RootMetric):
    """MPJPE after root alignment and the per-frame scale that fits best (mm)."""

    name: ClassVar[str] = "n_mpjpe"
    label: ClassVar[str] = "N-MPJPE"

    def pair(self, estimate, truth, context):
        root = self.root_index(context)
        e = estimate - estimate[..., root:root + 1, :]
        t = truth - truth[..., root:root + 1, :]
        seen = np.all(np.isfinite(t), axis=-1, keepdims=True)
        ee, tt = np.where(seen, e, 0.0), np.where(seen, t, 0.0)
        numerator = (ee * tt).sum(axis=(-2, -1), keepdims=True)
        denominator = (ee * ee).sum(axis=(-2, -1), keepdims=True)
        scale = np.where(denominator > 0, numerator / np.where(denominator > 0, denominator,
                                                                1.0), 1.0)
        return scale * e, t


class Mpjve(_DistanceMetric):
    """Mean per-joint velocity error: estimated against true frame-to-frame displacement
    (mm per frame)."""

    name: ClassVar[str] = "mpjve"
    label: ClassVar[str] = "MPJVE"
    shown_unit: ClassVar[str] = "mm/frame"
    differences: ClassVar[int] = 1

    def pair(self, estimate, truth, context):
        return np.diff(estimate, axis=1), np.diff(truth, axis=1)


class AccelerationError(_DistanceMetric):
    """Mean per-joint acceleration error: second differences over frames (mm per frame
    squared); zero for an estimate off by any motion of constant velocity."""

    name: ClassVar[str] = "acceleration_error"
    label: ClassVar[str] = "acceleration error"
    shown_unit: ClassVar[str] = "mm/frame²"
    differences: ClassVar[int] = 2

    def pair(self, estimate, truth, context):
        return np.diff(estimate, n=2, axis=1), np.diff(truth, n=2, axis=1)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [RootAlignedMpjpe, PaMpjpe, NMpjpe, Mpjve, AccelerationError]
