"""The run's state as it passes from the folds to the outputs: typed, in one place.

:class:`RunState` is what every output (results.json, arrays, figures, sequences) and the
``bayesmotion_run_complete`` hook are made from; :class:`FoldResult` is one fold's part of
it. Nothing here computes: the pipeline fills them (:mod:`bayesmotion.pipeline.runner`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bayesmotion.config.schema import ExperimentConfig
from bayesmotion.data.clip import Clip
from bayesmotion.interfaces import (
    Exporter,
    Metric,
    Observation,
    ObservationBatch,
    ObservationContext,
    Plugin,
    Prior,
    Solution,
)
from bayesmotion.pipeline.posterior_analysis import PosteriorAnalysis
from bayesmotion.segments.cutting import SegmentLayout, SegmentSet
from bayesmotion.segments.folds import Fold

#: The estimate every run reports first: the posterior's (paper Eq. 5 or 7).
PRIMARY_ESTIMATOR = "bayes"


@dataclass
class SelectedPlugin:
    """A plugin class chosen by the config, with its checked config dataclass."""

    cls: type[Plugin]
    config: Any

    def make(self) -> Any:
        return self.cls(self.config)


@dataclass
class FoldResult:
    """Everything one fold produced."""

    index: int
    fold: Fold
    prior: Prior
    n_train: int
    test: SegmentSet
    batch: ObservationBatch
    solution: Solution
    analysis: PosteriorAnalysis | None
    estimates: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (N, D)
    train_dropped: int = 0          # training segments left out for missing markers
    context: ObservationContext | None = None   # the renderer, camera and video it saw
    extra_solutions: dict[str, Solution] = field(default_factory=dict)   # compare_without
    # How well the primary observation model's prediction at the truth matches what was
    # observed (Pearson correlation and RMS of the residual over the observed values).
    agreement: dict | None = None
    # Each coordinate's posterior standard deviation of the primary estimate (N, D), from
    # the Laplace approximation at it (bayesmotion.inference.laplace), where it exists.
    posterior_std: np.ndarray | None = None
    # sequences.inference=bone_signs: what was chosen per test sequence.
    sequence_signs: dict[str, Any] = field(default_factory=dict)
    # Each test sequence's posterior (bayesmotion.pipeline.whole_sequence), by name, where
    # the per-segment solution has one and sequences.posterior asks for it.
    sequence_posteriors: dict[str, Any] = field(default_factory=dict)
    # Several views fused: the detections dropped as outvoted, per sequence and view
    # (bayesmotion.pipeline.keypoint_views), where keypoints.consensus judged any.
    view_consensus: dict[str, Any] | None = None
    # Each test sequence's true markers (T, M, 3) as this fold scored them: the test
    # source's clip, its bones rescaled to the training mean under markers.normalize_bones;
    # under segments.normalize=center its centred segments blended as the estimates are
    # (bayesmotion.pipeline.fold_step.track_truths).
    test_markers: dict[str, np.ndarray] = field(default_factory=dict)
    # sequences.inference=blend_restart: how far each round moved the segments and how far
    # apart overlapping ones were (bayesmotion.pipeline.blend_restart.RestartReport).
    blend_restart: Any = None
    # The same for each compare_without solve, by its label.
    extra_restarts: dict[str, Any] = field(default_factory=dict)
    # The keypoint views the fold read (bayesmotion.pipeline.keypoint_views.KeypointViews
    # .each): (label, camera, tracks by sequence), the experiment's own first.
    keypoint_views: list[tuple[str, Any, dict[str, Any]]] = field(default_factory=list)


@dataclass
class RunState:
    """What the outputs are made from."""

    cfg: ExperimentConfig           # the composed config, as the schema's typed objects
    plugins: dict[str, SelectedPlugin]
    observation: Observation
    clips: dict[str, Clip]          # the training source's clips
    test_clips: dict[str, Clip]     # the test source's (the same dict without one)
    layout: SegmentLayout
    folds: list[FoldResult]
    timings: dict[str, float]
    metrics: list[Metric] = field(default_factory=list)       # ``metrics``, headline first
    exporters: list[Exporter] = field(default_factory=list)   # ``outputs.formats``
