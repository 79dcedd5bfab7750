"""MPJPE, raw and with the unobservable per-segment depth offset removed (the metric
plugins), and the framework's summary of metrics overall and per sequence."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion import MetricContext, SegmentLayout
from bayesmotion.errors import PluginError
from bayesmotion.pipeline.evaluation import metric_summary
from bayesmotion.plugins.mpjpe import (
    DepthAlignedMpjpe,
    Mpjpe,
    per_segment_mpjpe,
    remove_depth_offset,
)


def mpjpe_summary(estimate, truth, sequence, view):
    """Both built-in MPJPE metrics, summarised as a run does."""
    layout = SegmentLayout(truth.shape[1], tuple(f"m{i}" for i in range(truth.shape[2])))
    return metric_summary([Mpjpe(), DepthAlignedMpjpe()], estimate, truth, sequence,
                          MetricContext(layout, view))

VIEW = np.array([0.0, 1.0, 0.0])


def truth(seed=0, n=4, frames=3, markers=5):
    return np.random.default_rng(seed).normal(size=(n, frames, markers, 3))


def test_mpjpe_known_numbers():
    t = np.zeros((2, 1, 2, 3))
    e = t.copy()
    e[0, 0, 0] = [3.0, 4.0, 0.0]      # 5 m off
    e[0, 0, 1] = [0.0, 0.0, 1.0]      # 1 m off -> mean 3
    e[1, 0, 0] = [1.0, 1.0, 1.0]      # sqrt(3)
    e[1, 0, 1] = [0.0, 0.0, 0.0]      # 0 -> mean sqrt(3) / 2
    np.testing.assert_allclose(per_segment_mpjpe(e, t), [3.0, np.sqrt(3) / 2], rtol=1e-15)
    summary = mpjpe_summary(e, t, np.array(["walk", "run"], dtype=object), None)
    assert summary["mpjpe_mm"] == pytest.approx(1000 * (3 + np.sqrt(3) / 2) / 2)
    assert summary["per_sequence"]["walk"] == {"mpjpe_mm": pytest.approx(3000.0),
                                               "mpjpe_depth_aligned_mm": pytest.approx(3000.0),
                                               "segments": 1}
    assert list(summary["per_sequence"]) == ["walk", "run"]


def test_missing_truth_markers_are_left_out_of_the_mean():
    t = np.zeros((1, 1, 3, 3))
    e = np.ones((1, 1, 3, 3))           # every marker sqrt(3) off
    e[0, 0, 2] = 10.0
    t[0, 0, 2] = np.nan
    np.testing.assert_allclose(per_segment_mpjpe(e, t), [np.sqrt(3)], rtol=1e-15)


def test_depth_offset_removal_removes_exactly_a_constant_depth_shift():
    t = truth()
    shift = np.array([0.3, -1.2, 0.0, 2.0])           # one depth offset per segment
    e = t + shift[:, None, None, None] * VIEW
    assert per_segment_mpjpe(e, t) == pytest.approx(np.abs(shift))
    np.testing.assert_allclose(remove_depth_offset(e, t, VIEW), t, atol=1e-14)
    np.testing.assert_allclose(per_segment_mpjpe(remove_depth_offset(e, t, VIEW), t), 0.0,
                               atol=1e-14)
    # Any length of the view vector and any view direction.
    view = np.array([-0.6, 0.8, 0.0])
    e = t + shift[:, None, None, None] * view
    np.testing.assert_allclose(remove_depth_offset(e, t, 5.0 * view), t, atol=1e-14)


def test_depth_offset_removal_keeps_lateral_and_vertical_shifts_and_non_rigid_depth():
    t = truth(seed=1)
    lateral = t + np.array([0.1, 0.0, -0.2])
    np.testing.assert_allclose(remove_depth_offset(lateral, t, VIEW), lateral, atol=1e-15)
    np.testing.assert_allclose(per_segment_mpjpe(remove_depth_offset(lateral, t, VIEW), t),
                               np.hypot(0.1, 0.2), rtol=1e-12)
    # Depth errors of +d and -d on two markers average to zero offset: nothing moves.
    d = np.zeros_like(t)
    d[:, :, 0, 1] = 0.5
    d[:, :, 1, 1] = -0.5
    assert np.allclose(d[..., 1].sum(axis=(1, 2)), 0.0)
    np.testing.assert_allclose(remove_depth_offset(t + d, t, VIEW), t + d, atol=1e-15)
    # A mix: the constant part goes, the rest stays.
    both = t + d + 0.7 * VIEW + np.array([0.2, 0.0, 0.0])
    np.testing.assert_allclose(remove_depth_offset(both, t, VIEW),
                               t + d + np.array([0.2, 0.0, 0.0]), atol=1e-14)


def test_summary_reports_raw_and_aligned_per_sequence():
    t = truth(seed=2, n=3)
    e = t + np.array([0.0, 0.01, 0.0]) + np.array([0.002, 0.0, 0.0])
    sequence = np.array(["walk", "walk", "run"], dtype=object)
    summary = mpjpe_summary(e, t, sequence, VIEW)
    assert summary["mpjpe_mm"] == pytest.approx(1000 * np.hypot(0.01, 0.002))
    assert summary["mpjpe_depth_aligned_mm"] == pytest.approx(2.0)
    assert summary["per_sequence"]["walk"]["segments"] == 2
    assert summary["per_sequence"]["run"]["mpjpe_depth_aligned_mm"] == pytest.approx(2.0)


def test_keys_follow_name_and_unit_and_a_wrong_shape_is_refused():
    from typing import ClassVar

    from bayesmotion import Metric, PluginConfig

    class Ratio(Metric):
        name: ClassVar[str] = "ratio"
        unit: ClassVar[str] = ""
        Config: ClassVar[type] = PluginConfig

        def per_segment(self, estimate, truth, context):
            return np.ones(len(estimate) + 1)

    assert Mpjpe.key() == "mpjpe_mm" and Ratio.key() == "ratio"
    t = truth()
    layout = SegmentLayout(t.shape[1], tuple(f"m{i}" for i in range(t.shape[2])))
    with pytest.raises(PluginError, match="metric 'ratio' returned shape \\(5,\\) for 4"):
        metric_summary([Ratio()], t, t, np.array(["a"] * 4), MetricContext(layout, VIEW))


def test_a_segment_a_metric_cannot_score_is_left_out_of_its_means(caplog):
    """A segment whose truth misses the root (a marker gap) has no root-aligned MPJPE: the
    means are over the segments scored, not NaN; a metric that scores none is left out."""
    from bayesmotion.plugins.pose_metrics import RootAlignedMpjpe

    rng = np.random.default_rng(0)
    layout = SegmentLayout(10, ("pelvis", "chest", "neck", "head_top"))
    truth = rng.normal(size=(3, 10, 4, 3))
    estimate = truth + 0.01 * rng.normal(size=truth.shape)
    truth[1, :, 0] = np.nan                           # segment 1: no pelvis
    metric = RootAlignedMpjpe()
    each = metric.per_segment(estimate, truth, MetricContext(layout))
    assert np.isnan(each[1]) and np.isfinite(each[[0, 2]]).all()
    summary = metric_summary([metric], estimate, truth, np.array(["a", "a", "b"]),
                             MetricContext(layout))
    key = metric.key()
    assert summary[key] == pytest.approx(each[[0, 2]].mean(), rel=1e-12)
    assert summary["per_sequence"]["a"][key] == pytest.approx(each[0], rel=1e-12)
    assert summary["per_sequence"]["a"]["segments"] == 2
    truth[:, :, 0] = np.nan                           # no pelvis anywhere: nothing scored
    with caplog.at_level("WARNING"):
        none = metric_summary([metric], estimate, truth, np.array(["a", "a", "b"]),
                              MetricContext(layout))
    assert key not in none and "could score no segment" in caplog.text
