"""The field's metrics (plugins/pose_metrics.py) against independent computations and the
invariances that define them: PA-MPJPE ignores any similarity transform of the estimate,
root-aligned MPJPE any per-frame translation, N-MPJPE any per-frame scale about the root,
MPJVE any constant offset, the acceleration error any offset of constant velocity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from bayesmotion import ConfigError, MetricContext, SegmentLayout
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.pose_metrics import (
    AccelerationError,
    Mpjve,
    NMpjpe,
    PaMpjpe,
    RootAlignedMpjpe,
    RootConfig,
    similarity_align,
)

NAMES = ("pelvis", "chest", "head", "left_hand", "right_hand", "left_foot", "right_foot")
LAYOUT = SegmentLayout(10, NAMES)
CONTEXT = MetricContext(LAYOUT, np.array([0.0, 1.0, 0.0]))


def poses(seed=0, n=3):
    rng = np.random.default_rng(seed)
    truth = rng.normal(scale=0.4, size=(n, 10, len(NAMES), 3))
    estimate = truth + rng.normal(scale=0.05, size=truth.shape)
    return estimate, truth


def procrustes_by_scipy(estimate, truth):
    """PA-MPJPE of each segment, one frame at a time, through scipy's orthogonal Procrustes
    (rotation of the centred points) and the least-squares scale."""
    out = []
    for e_segment, t_segment in zip(estimate, truth):
        errors = []
        for e, t in zip(e_segment, t_segment):
            ec, tc = e - e.mean(axis=0), t - t.mean(axis=0)
            rotation, singular_sum = orthogonal_procrustes(ec, tc)
            scale = singular_sum / (ec ** 2).sum()
            aligned = scale * ec @ rotation + t.mean(axis=0)
            errors.append(np.linalg.norm(aligned - t, axis=-1).mean())
        out.append(np.mean(errors) * 1000.0)
    return np.array(out)


def test_pa_mpjpe_equals_scipys_procrustes():
    estimate, truth = poses()
    np.testing.assert_allclose(PaMpjpe().per_segment(estimate, truth, CONTEXT),
                               procrustes_by_scipy(estimate, truth), rtol=1e-10)


def test_pa_mpjpe_ignores_any_similarity_of_the_estimate():
    estimate, truth = poses(1)
    rotation = Rotation.random(random_state=3).as_matrix()
    moved = 2.7 * estimate @ rotation.T + np.array([5.0, -3.0, 1.0])
    metric = PaMpjpe()
    np.testing.assert_allclose(metric.per_segment(moved, truth, CONTEXT),
                               metric.per_segment(estimate, truth, CONTEXT), rtol=1e-9)
    # an exact similarity of the truth is no error at all
    assert metric.per_segment(0.5 * truth @ rotation.T + 3.0, truth, CONTEXT) == \
        pytest.approx(np.zeros(3), abs=1e-9)


def test_pa_never_reflects():
    """A mirrored figure is a different pose: Procrustes with a reflection would call it
    perfect."""
    _, truth = poses(2)
    mirrored = truth * np.array([-1.0, 1.0, 1.0])
    assert np.all(PaMpjpe().per_segment(mirrored, truth, CONTEXT) > 10.0)
    aligned = similarity_align(mirrored, truth)
    assert np.all(np.isfinite(aligned))


def test_root_alignment_ignores_per_frame_translation():
    estimate, truth = poses(4)
    drift = np.random.default_rng(5).normal(size=(3, 10, 1, 3))
    metric = RootAlignedMpjpe(RootConfig(plugin="mpjpe_root_aligned"))
    np.testing.assert_allclose(metric.per_segment(estimate + drift, truth, CONTEXT),
                               metric.per_segment(estimate, truth, CONTEXT), rtol=1e-12)
    # by hand: the pelvis onto the true pelvis, then the mean distance
    aligned = estimate - estimate[:, :, :1] + truth[:, :, :1]
    expected = np.linalg.norm(aligned - truth, axis=-1).mean(axis=(1, 2)) * 1000.0
    np.testing.assert_allclose(metric.per_segment(estimate, truth, CONTEXT), expected,
                               rtol=1e-12)


def test_n_mpjpe_ignores_the_figures_size_about_its_root():
    estimate, truth = poses(6)
    metric = NMpjpe(RootConfig(plugin="n_mpjpe"))
    root = estimate[:, :, :1]
    scaled = root + 1.8 * (estimate - root)
    np.testing.assert_allclose(metric.per_segment(scaled, truth, CONTEXT),
                               metric.per_segment(estimate, truth, CONTEXT), rtol=1e-9)
    root_aligned = RootAlignedMpjpe(RootConfig(plugin="mpjpe_root_aligned"))
    assert np.all(metric.per_segment(scaled, truth, CONTEXT) <
                  root_aligned.per_segment(scaled, truth, CONTEXT))


def test_velocity_and_acceleration_errors():
    _, truth = poses(7)
    offset = np.array([0.2, -0.1, 0.3])
    assert Mpjve().per_segment(truth + offset, truth, CONTEXT) == \
        pytest.approx(np.zeros(3), abs=1e-12)
    frames = np.arange(10)[None, :, None, None]
    drifting = truth + frames * np.array([0.01, 0.0, -0.02])      # constant velocity
    assert AccelerationError().per_segment(drifting, truth, CONTEXT) == \
        pytest.approx(np.zeros(3), abs=1e-12)
    # a constant velocity error of 0.01 m/frame on every marker: MPJVE 10 mm
    sliding = truth + frames * np.array([0.01, 0.0, 0.0])
    assert Mpjve().per_segment(sliding, truth, CONTEXT) == pytest.approx([10.0] * 3)
    # one marker jumping by 5 cm on one frame: second differences 5, -10, 5 cm there
    jumpy = truth.copy()
    jumpy[:, 4, 3] += [0.05, 0.0, 0.0]
    expected = (50 + 100 + 50) / (8 * len(NAMES))
    assert AccelerationError().per_segment(jumpy, truth, CONTEXT) == \
        pytest.approx([expected] * 3)


def test_missing_truth_is_left_out():
    estimate, truth = poses(8)
    truth[:, :, 3] = np.nan                         # the left hand never captured
    full = np.delete(truth, 3, axis=2), np.delete(estimate, 3, axis=2)
    layout = MetricContext(SegmentLayout(10, tuple(n for n in NAMES if n != "left_hand")))
    np.testing.assert_allclose(PaMpjpe().per_segment(estimate, truth, CONTEXT),
                               PaMpjpe().per_segment(full[1], full[0], layout), rtol=1e-10)
    assert np.all(np.isfinite(Mpjve().per_segment(estimate, truth, CONTEXT)))


def test_an_unknown_root_names_the_option():
    estimate, truth = poses()
    metric = RootAlignedMpjpe(RootConfig(plugin="mpjpe_root_aligned", root="hips"))
    with pytest.raises(ConfigError, match=r"metric_options.mpjpe_root_aligned.root.*'hips'"):
        metric.per_segment(estimate, truth, CONTEXT)


def test_the_metrics_are_installed_plugins():
    names = set(discover().names("metric"))
    assert {"mpjpe_root_aligned", "pa_mpjpe", "n_mpjpe", "mpjve",
            "acceleration_error"} <= names


def test_velocity_and_acceleration_errors_say_their_units_and_keep_their_keys():
    from bayesmotion.outputs.results import metric_definitions
    from bayesmotion.plugins.pose_metrics import AccelerationError, Mpjve

    shown = {d["key"]: d["unit"] for d in metric_definitions([Mpjve(), AccelerationError()])}
    assert shown == {"mpjve_mm": "mm/frame", "acceleration_error_mm": "mm/frame²"}
