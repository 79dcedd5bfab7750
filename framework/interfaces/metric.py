"""Metric plugins: how far an estimate is from the truth, per segment.

A run scores every estimator (the Bayesian estimate, the likelihood-only one, ...) with
every metric of ``metrics=[...]``: each metric gives one number per test segment, and the
framework averages them over all segments and per sequence (results.json ``metrics``). The
first metric of the list is the run's headline (the last line it prints, the findings, the
per-sequence figure).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion.interfaces.base import Plugin
from bayesmotion.segments.cutting import SegmentLayout


@dataclass(frozen=True)
class MetricContext:
    """What a metric may need besides the estimate and the truth.

    ``layout``: the segments' frames, markers and sticks. ``view_direction``: the unit
    vector along the camera's line of sight, None where the observation has no camera.
    ``posterior_std``: below.
    """

    layout: SegmentLayout
    view_direction: np.ndarray | None = None
    #: ``(N, L, M, 3)``: each coordinate's posterior standard deviation (metres) of the
    #: estimate scored, where the run has one (the primary estimate; metrics declaring
    #: ``"posterior"`` are computed only then).
    posterior_std: np.ndarray | None = None


def segment_distance(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Each segment's mean distance between estimated and true markers over its frames and
    markers, ``(N, L, M, 3)`` -> ``(N,)`` in the input's units; markers missing from either
    (NaN) are left out, and a segment with nothing to compare is NaN. What every MPJPE-like
    metric averages."""
    distance = np.linalg.norm(np.asarray(estimate) - np.asarray(truth), axis=-1)
    distance = distance.reshape(len(distance), -1)
    seen = np.isfinite(distance)
    counts = seen.sum(axis=1)
    return np.where(counts > 0, np.where(seen, distance, 0.0).sum(axis=1)
                    / np.maximum(counts, 1), np.nan)


def joint_distance(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Each marker's mean distance over a segment's frames, ``(N, L, M, 3)`` -> ``(N, M)``
    (NaN where a marker has nothing to compare): what a metric's :meth:`Metric.per_joint`
    gives."""
    distance = np.linalg.norm(np.asarray(estimate) - np.asarray(truth), axis=-1)   # N L M
    seen = np.isfinite(distance)
    counts = seen.sum(axis=1)
    return np.where(counts > 0, np.where(seen, distance, 0.0).sum(axis=1)
                    / np.maximum(counts, 1), np.nan)


class Metric(Plugin):
    """An error measure of estimated segments against true ones.

    Class attributes: ``label`` (how tables and figures name it, ``"MPJPE"``) and ``unit``
    (``"mm"``, ``""`` for a ratio); results.json keys the values ``NAME_UNIT``
    (``mpjpe_mm``), or ``NAME`` without a unit. ``shown_unit``: the unit tables, figures
    and results.json's ``metric_definitions`` state, where the key's is not all of it
    (``"mm/frame"`` for a velocity error keyed ``mpjve_mm``); None: ``unit``.
    """

    kind: ClassVar[str] = "metric"
    label: ClassVar[str] = ""
    unit: ClassVar[str] = "mm"
    shown_unit: ClassVar[str | None] = None
    #: The order of the frame differences the metric averages (a velocity error 1, an
    #: acceleration error 2; 0: per frame): a whole track is scored in pieces that overlap
    #: by this many frames, so that each difference counts once.
    differences: ClassVar[int] = 0

    @classmethod
    def key(cls) -> str:
        """The metric's key in results.json: ``NAME_UNIT``, or ``NAME`` without a unit."""
        return f"{cls.name}_{cls.unit}" if cls.unit else cls.name

    @abstractmethod
    def per_segment(self, estimate: np.ndarray, truth: np.ndarray,
                    context: MetricContext) -> np.ndarray:
        """One value per segment, ``(N,)``, of ``estimate`` and ``truth`` ``(N, L, M, 3)``
        in metres (NaN in the truth: a marker not captured, to be left out). Also called on
        consecutive pieces of each exported track (``context.layout.n_frames`` is their
        length, which may be shorter, down to one frame): NaN where a piece is too short."""

    def per_joint(self, estimate: np.ndarray, truth: np.ndarray,
                  context: MetricContext) -> np.ndarray | None:
        """One value per segment and marker, ``(N, M)`` (NaN where a marker has nothing to
        compare), for metrics that are means over joints; None (the default) where the
        metric is not."""
        return None
