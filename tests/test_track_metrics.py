"""The run's metrics over each exported track, every frame once
(bayesmotion.pipeline.evaluation.track_metric_summary; results.json
``sequences.NAME.metrics``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion import MetricContext, SegmentLayout
from bayesmotion.pipeline.evaluation import track_metric_overall, track_metric_summary
from bayesmotion.plugins.mpjpe import Mpjpe
from bayesmotion.plugins.pose_metrics import AccelerationError, Mpjve
from bayesmotion.plugins.posterior_metrics import PosteriorStd

from conftest import cmu_file

LAYOUT = SegmentLayout(10, ("a", "b"))
METRICS = [Mpjpe(), Mpjve(), AccelerationError(), PosteriorStd()]


def drifting_track(frames: int = 23):
    """A track off its truth by ``f`` mm along x on frame ``f``: frame f's MPJPE is f mm,
    every frame-to-frame velocity is 1 mm off, every acceleration exact."""
    truth = np.random.default_rng(0).normal(size=(frames, 2, 3))
    track = truth + np.arange(frames)[:, None, None] * np.array([1e-3, 0.0, 0.0])
    return track, truth


def test_every_estimated_frame_counts_once():
    """Frames 0 to 19 estimated but frames 7 and 9 (gaps) and the last three not: pieces of
    7, 1 and 10 frames, weighted by their frames, give the mean over the 18 frames
    themselves; the one-frame piece has no velocity, and is left out of the velocity's."""
    track, truth = drifting_track()
    track[[7, 9]] = np.nan
    track[20:] = np.nan
    std = np.full(track.shape, 0.01)
    scored = track_metric_summary(METRICS, track, truth, MetricContext(LAYOUT), std)
    frames = [f for f in range(20) if f not in (7, 9)]
    assert scored["frames"] == 18
    assert scored["mpjpe_mm"] == pytest.approx(np.mean(frames), rel=1e-12)
    assert scored["mpjve_mm"] == pytest.approx(1.0, rel=1e-9)
    assert scored["acceleration_error_mm"] == pytest.approx(0.0, abs=1e-9)
    assert scored["posterior_std_mm"] == pytest.approx(10.0, rel=1e-12)


def test_the_posterior_metrics_need_a_posterior_and_the_truth_is_needed():
    track, truth = drifting_track()
    scored = track_metric_summary(METRICS, track, truth, MetricContext(LAYOUT))
    assert "posterior_std_mm" not in scored and scored["frames"] == 23
    assert scored["mpjpe_mm"] == pytest.approx(11.0, rel=1e-12)
    assert track_metric_summary(METRICS, track, np.full_like(truth, np.nan),
                                MetricContext(LAYOUT)) == {}
    assert track_metric_summary(METRICS, np.full_like(track, np.nan), truth,
                                MetricContext(LAYOUT)) == {}


@pytest.mark.slow
@pytest.mark.needs_cmu
def test_a_run_scores_each_exported_track_frame_by_frame(cli):
    """The exported track against the truth the segments were scored with (here the walk
    rescaled to the bones of a training set with CMU's subject in it), frame by frame: the
    MPJPE over its frames, and the run's own MPJPE of the blended track (every marker seen,
    so the two means agree)."""
    done = cli(["experiment=quick", "analysis.figures=false", "markers.set=common",
                "+source@sources.cmu=bvh", f"sources.cmu.paths=[{cmu_file('131_02.bvh')}]",
                "markers.normalize_bones=true"])
    assert done.returncode == 0, done.output
    out = json.loads((done.run_dir / "results.json").read_text())
    walk = out["sequences"]["walk"]
    markers = np.load(done.run_dir / "sequences" / "walk.npz")["markers"]
    saved = np.load(done.run_dir / "estimates.npz")
    length, names = int(saved["frames_per_segment"]), saved["marker_names"]
    truth = np.full(markers.shape, np.nan)
    rows = saved["sequence"] == "walk"
    for segment, start in zip(saved["truth"][rows], saved["start"][rows]):
        truth[start:start + length] = segment.reshape(length, len(names), 3)
    covered = np.isfinite(markers).all(axis=(1, 2))
    assert walk["metrics"]["frames"] == int(covered.sum()) > 20
    per_frame = np.linalg.norm(markers - truth, axis=-1)[covered].mean(axis=1) * 1000.0
    assert walk["metrics"]["mpjpe_mm"] == pytest.approx(per_frame.mean(), rel=1e-9)
    assert walk["metrics"]["mpjpe_mm"] == pytest.approx(walk["track_mpjpe_mm"], rel=1e-9)
    assert set(walk["metrics"]) == {m["key"] for m in out["metric_definitions"]} | {"frames"}
    frames = {name: item["metrics"]["frames"] for name, item in out["sequences"].items()}
    assert len(frames) == 4 and out["track_metrics"]["frames"] == sum(frames.values())
    key = out["metric_definitions"][0]["key"]
    assert out["track_metrics"][key] == pytest.approx(sum(
        out["sequences"][name]["metrics"][key] * n for name, n in frames.items())
        / sum(frames.values()), rel=1e-12)
    assert f"| exported tracks, each of their {sum(frames.values())} frames once |" in \
        (done.run_dir / "report.md").read_text()
    headline = out["metrics"]["bayes"][key]
    assert done.stdout.strip().splitlines()[-1].startswith(
        f"bayesmotion: depth-aligned MPJPE {headline:.1f} mm "
        f"({out['track_metrics'][key]:.1f} per frame of the exported tracks); outputs in ")


def test_the_runs_tracks_weigh_each_sequence_by_its_frames():
    overall = track_metric_overall({
        "a": {"mpjpe_mm": 10.0, "posterior_std_mm": 5.0, "frames": 30},
        "b": {"mpjpe_mm": 20.0, "frames": 10},
        "video": {}})                                   # a sequence without a truth
    assert overall == {"mpjpe_mm": 12.5, "posterior_std_mm": 5.0, "frames": 40}
    assert track_metric_overall({"video": {}}) == {}


def test_tracks_no_format_wrote_are_not_called_exported():
    from bayesmotion.outputs.report import tracks_label

    assert tracks_label({"config": {"outputs": {"formats": ["npz", "bvh"]}}}) == \
        "exported tracks"
    assert tracks_label({"config": {"outputs": {"formats": []}}}) == \
        "blended tracks, not exported"


def test_velocity_and_acceleration_errors_of_a_track_count_every_difference_once():
    """Scored in pieces of the segments' length, a track still has each of its frame
    differences counted once (pieces overlap by the differences' order): the same as the
    field's whole-track MPJVE and acceleration error."""
    from bayesmotion import MetricContext, SegmentLayout
    from bayesmotion.pipeline.evaluation import track_metric_summary
    from bayesmotion.plugins.pose_metrics import AccelerationError, Mpjve

    rng = np.random.default_rng(3)
    truth = np.cumsum(rng.normal(0.0, 0.01, (37, 4, 3)), axis=0)
    track = truth + rng.normal(0.0, 0.005, truth.shape)
    context = MetricContext(SegmentLayout(10, ("a", "b", "c", "d")))
    scored = track_metric_summary([Mpjve(), AccelerationError()], track, truth, context)
    for key, order in (("mpjve_mm", 1), ("acceleration_error_mm", 2)):
        whole = np.linalg.norm(np.diff(track, n=order, axis=0) - np.diff(truth, n=order, axis=0),
                               axis=-1).mean() * 1000.0
        assert scored[key] == pytest.approx(whole, rel=1e-12)
    assert scored["frames"] == 37
