"""The track against its detections (bayesmotion.outputs.keypoint_fit): each detection's
distance to the track's keypoint seen through the camera, the summary, the figures."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.keypoints.layouts import BODY_25B
from bayesmotion.keypoints.marker_map import keypoint_positions
from bayesmotion.keypoints.tracking import KeypointTrack
from bayesmotion.outputs.keypoint_fit import keypoint_fit, write_keypoint_figures
from bayesmotion.plugins.marker_sets import COMMON_MARKERS, COMMON_STICKS

N_FRAMES = 8


class ScaledCamera:
    """An orthographic stand-in: pixel = 100 (x, -z) + (500, 800)."""

    def project(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        return np.stack([500 + 100 * points[..., 0], 800 - 100 * points[..., 2]], axis=-1)


def _track(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.3, size=(N_FRAMES, len(COMMON_MARKERS), 3)) + [0, 4, 1]


def _detections(track: np.ndarray, offsets: np.ndarray, confidence: np.ndarray
                ) -> KeypointTrack:
    """BODY_25B detections at the track's keypoints seen by the camera, moved by
    ``offsets (T, J, 2)`` px (the layout's order; keypoints without a marker stay NaN)."""
    points, names = keypoint_positions(track, COMMON_MARKERS, BODY_25B.names)
    pixels = np.full((len(track), len(BODY_25B.names), 2), np.nan)
    for j, name in enumerate(names):
        pixels[:, BODY_25B.names.index(name)] = ScaledCamera().project(points[:, j])
    pixels = pixels + offsets
    return KeypointTrack("view", BODY_25B, pixels, confidence, np.zeros(len(track), int), 20.0,
                         "test")


def test_each_detection_is_measured_against_its_keypoint_through_the_camera():
    """Offsets of known length on every detection: the errors are those lengths, where the
    detection was found (confidence above zero and a finite pixel), NaN elsewhere."""
    track = _track()
    rng = np.random.default_rng(1)
    angle = rng.uniform(0, 2 * np.pi, size=(N_FRAMES, len(BODY_25B.names)))
    length = rng.uniform(0.5, 20.0, size=angle.shape)
    offsets = np.stack([length * np.cos(angle), length * np.sin(angle)], axis=-1)
    confidence = rng.uniform(0.2, 1.0, size=angle.shape)
    confidence[2, BODY_25B.names.index("left_knee")] = 0.0          # not found
    offsets[5, BODY_25B.names.index("right_wrist")] = np.nan        # not found either
    fit = keypoint_fit(track, COMMON_MARKERS, _detections(track, offsets, confidence),
                       ScaledCamera())
    assert len(fit.names) == 16 and "nose" not in fit.names       # keypoints with a marker
    expected = np.stack([length[:, BODY_25B.names.index(n)] for n in fit.names], axis=1)
    missing = np.zeros_like(expected, dtype=bool)
    missing[2, fit.names.index("left_knee")] = missing[5, fit.names.index("right_wrist")] = True
    np.testing.assert_allclose(fit.errors_px[~missing], expected[~missing], rtol=1e-9)
    assert np.isnan(fit.errors_px[missing]).all()
    summary = fit.summary()
    values = expected[~missing]
    assert summary["keypoints_counted"] == values.size == 16 * N_FRAMES - 2
    assert summary["frames_counted"] == N_FRAMES
    assert summary["median_px"] == pytest.approx(np.median(values), rel=1e-9)
    assert summary["p90_px"] == pytest.approx(np.percentile(values, 90), rel=1e-9)
    assert summary["rms_px"] == pytest.approx(np.sqrt(np.mean(values ** 2)), rel=1e-9)
    knee = expected[:, fit.names.index("left_knee")]
    assert summary["per_keypoint_median_px"]["left_knee"] == pytest.approx(
        np.median(np.delete(knee, 2)), rel=1e-9)
    # The layout's limbs between keypoints with a marker, for the figure.
    assert (fit.names.index("left_hip"), fit.names.index("left_knee")) in fit.limbs


def test_the_upper_neck_is_measured_where_the_map_puts_it():
    """BODY_25B's upper neck is a quarter of the way from the neck marker to the head top:
    detections exactly there are 0 px off; at the neck marker itself, a quarter of the
    neck-to-head-top distance in pixels."""
    track = _track(2)
    zero = np.zeros((N_FRAMES, len(BODY_25B.names), 2))
    ones = np.ones((N_FRAMES, len(BODY_25B.names)))
    fit = keypoint_fit(track, COMMON_MARKERS, _detections(track, zero, ones), ScaledCamera())
    np.testing.assert_allclose(fit.errors_px, 0.0, atol=1e-9)
    at_neck = _detections(track, zero, ones)
    neck, head = (COMMON_MARKERS.index(n) for n in ("neck", "head_top"))
    at_neck.pixels[:, BODY_25B.names.index("upper_neck")] = ScaledCamera().project(
        track[:, neck])
    fit = keypoint_fit(track, COMMON_MARKERS, at_neck, ScaledCamera())
    pixels = ScaledCamera().project(track[:, [neck, head]])
    np.testing.assert_allclose(fit.errors_px[:, fit.names.index("upper_neck")],
                               0.25 * np.linalg.norm(pixels[:, 1] - pixels[:, 0], axis=-1),
                               rtol=1e-9)


def test_nothing_to_compare_gives_no_fit_and_no_figures(tmp_path):
    track = _track()
    nothing = np.zeros((N_FRAMES, len(BODY_25B.names)))
    assert keypoint_fit(track[:, :3], ("a", "b", "c"), _detections(
        track, np.zeros((N_FRAMES, len(BODY_25B.names), 2)), nothing), ScaledCamera()) is None
    unseen = keypoint_fit(track, COMMON_MARKERS, _detections(
        track, np.zeros((N_FRAMES, len(BODY_25B.names), 2)), nothing), ScaledCamera())
    assert unseen.summary() == {"keypoints_counted": 0, "frames_counted": 0,
                                "median_px": None, "p90_px": None, "rms_px": None,
                                "per_keypoint_median_px": {}}
    sticks = tuple((COMMON_MARKERS.index(a), COMMON_MARKERS.index(b)) for a, b in COMMON_STICKS)
    assert write_keypoint_figures(unseen, sticks, 20.0, tmp_path, "view") == []
    assert not list(tmp_path.iterdir())


def test_the_figures_are_written_for_the_frames_that_have_both(tmp_path):
    track = _track()
    track[:3] = np.nan                                  # frames no segment covers
    rng = np.random.default_rng(3)
    detections = _detections(track, rng.normal(size=(N_FRAMES, len(BODY_25B.names), 2)),
                             np.ones((N_FRAMES, len(BODY_25B.names))))
    fit = keypoint_fit(track, COMMON_MARKERS, detections, ScaledCamera())
    assert np.isnan(fit.errors_px[:3]).all() and fit.summary()["frames_counted"] == 5
    sticks = tuple((COMMON_MARKERS.index(a), COMMON_MARKERS.index(b)) for a, b in COMMON_STICKS)
    written = write_keypoint_figures(fit, sticks, 20.0, tmp_path, "view")
    assert [p.name for p in written] == ["view_keypoints.png", "view_reprojection.png"]
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_a_track_far_from_its_detections_is_told_about(caplog):
    """The check of a lift that needs no truth: a median past 50 px (the wrong camera or
    world, detections of another video) is a warning; a detector's few pixels are not."""
    from bayesmotion.outputs.sequence_files import warn_if_far

    with caplog.at_level("WARNING"):
        warn_if_far({"median_px": 12.0, "p90_px": 21.0}, "cam02", "cam02")
        assert not caplog.records
        warn_if_far({"median_px": 416.0, "p90_px": 965.0}, "walk", "cam01")
    assert "walk, seen through the camera of cam01, lands a median 416 px from its " \
           "detections (90% within 965 px): check the camera" in caplog.text
