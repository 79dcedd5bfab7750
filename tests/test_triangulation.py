"""Several calibrated views of one keypoint (framework/imaging/triangulation.py): cameras'
rays, triangulation through the lens model, and which views agree (Pose2Sim's rule); the
fold's views (framework/pipeline/keypoint_views.py) agreed before any observation observes."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from bayesmotion.imaging.triangulation import agreeing_views, triangulate
from bayesmotion.keypoints.layouts import BODY_25B
from bayesmotion.keypoints.tracking import KeypointTrack
from bayesmotion.pipeline.keypoint_views import KeypointViews
from bayesmotion.plugins.cameras import (
    OrthographicCamera,
    OrthographicCameraConfig,
    PinholeCamera,
    PinholeConfig,
    azimuth_rotation,
)

#: A phone-like lens: strong enough that ignoring it moves an image edge by pixels.
LENS = [-0.12, 0.05, 0.001, -0.0015]


def pinhole(azimuth_deg: float, distance_m: float = 4.0) -> PinholeCamera:
    """A calibrated camera ``distance_m`` from the world's origin, 1 m up, looking at it."""
    rotation = azimuth_rotation(azimuth_deg)
    centre = -distance_m * rotation[2] + np.array([0.0, 0.0, 1.0])
    return PinholeCamera(PinholeConfig(
        plugin="pinhole", focal_px=[1400.0, 1420.0], principal_point=[950.0, 530.0],
        distortion=LENS, rotation=cv2.Rodrigues(rotation)[0].ravel().tolist(),
        translation=(-rotation @ centre).tolist()))


def figure_points(rng, count: int) -> np.ndarray:
    return rng.uniform([-0.4, -0.4, 0.0], [0.4, 0.4, 1.8], (count, 3))


def test_a_pixel_back_projected_lands_on_itself_at_every_depth():
    rng = np.random.default_rng(0)
    cameras = [pinhole(30.0), OrthographicCamera(OrthographicCameraConfig(
        plugin="orthographic", azimuth_deg=75.0, pixels_per_metre=320.0,
        principal_point=[400.0, 300.0]))]
    # A pinhole camera's rays start at its centre (only points in front of it are seen);
    # an affine camera's run both ways.
    for camera, depths in zip(cameras, [(0.5, 3.0, 8.0), (-1.0, 0.5, 3.0)]):
        pixels = camera.project(figure_points(rng, 50))
        origins, directions = camera.rays(pixels)
        np.testing.assert_allclose(np.linalg.norm(directions, axis=-1), 1.0, atol=1e-12)
        for depth in depths:
            np.testing.assert_allclose(camera.project(origins + depth * directions), pixels,
                                       atol=1e-3)   # OpenCV's undistortion: 5 iterations


def test_triangulation_through_the_lens_recovers_the_points():
    """Noise-free pixels of four views: the rays' nearest point is within the
    undistortion's error, and Gauss-Newton on the reprojection error removes it."""
    rng = np.random.default_rng(1)
    cameras = [pinhole(a, d) for a, d in ((0, 4.0), (80, 3.0), (170, 5.0), (260, 3.5))]
    points = figure_points(rng, 200)
    pixels = np.stack([c.project(points) for c in cameras])
    weights = rng.uniform(0.3, 1.0, pixels.shape[:2])
    np.testing.assert_allclose(triangulate(cameras, pixels, weights), points, atol=1e-9)


def test_noisy_views_meet_at_the_least_weighted_reprojection_error():
    """With noise the rays' nearest point is not the answer: the point minimises the
    confidence-weighted squared pixel error, where its gradient vanishes."""
    rng = np.random.default_rng(11)
    cameras = [pinhole(a, d) for a, d in ((0, 4.0), (80, 2.0), (170, 6.0))]
    points = figure_points(rng, 100)
    pixels = np.stack([c.project(points) for c in cameras]) + rng.normal(0, 3.0, (3, 100, 2))
    weights = rng.uniform(0.3, 1.0, pixels.shape[:2])
    out = triangulate(cameras, pixels, weights)
    residual = np.stack([c.project(out) for c in cameras]) - pixels
    jac = np.stack([c.project_jacobian(out) for c in cameras])
    gradient = np.einsum("vp,vpci,vpc->pi", weights, jac, residual)
    scale = np.einsum("vp,vpci,vpc->pi", weights, np.abs(jac), np.abs(residual))
    assert np.abs(gradient).max() < 1e-6 * scale.max()


def test_a_point_seen_by_fewer_than_two_views_or_parallel_ones_is_not_fixed():
    rng = np.random.default_rng(2)
    points = figure_points(rng, 3)
    cameras = [pinhole(0), pinhole(90)]
    pixels = np.stack([c.project(points) for c in cameras])
    pixels[1, 1] = np.nan                                   # one view only
    weights = np.ones((2, 3))
    weights[0, 2] = 0.0                                     # one view weighs nothing
    out = triangulate(cameras, pixels, weights)
    np.testing.assert_allclose(out[0], points[0], atol=1e-9)
    assert np.isnan(out[1:]).all()
    same = OrthographicCamera(OrthographicCameraConfig(plugin="orthographic"))
    parallel = np.stack([same.project(points)] * 2)
    assert np.isnan(triangulate([same, same], parallel, np.ones((2, 3)))).all()


def _views(rng, frames=6, joints=5, noise_px=0.5):
    cameras = [pinhole(a) for a in (0, 90, 180, 270)]
    points = figure_points(rng, frames * joints).reshape(frames, joints, 3)
    pixels = np.stack([c.project(points) for c in cameras])
    pixels = pixels + rng.normal(0.0, noise_px, pixels.shape)
    return cameras, pixels, np.full(pixels.shape[:-1], 0.9)


def test_agreeing_views_keep_every_detection_within_the_noise():
    cameras, pixels, confidence = _views(np.random.default_rng(3))
    agreement = agreeing_views(cameras, pixels, confidence, 15.0, 0.3)
    assert agreement.keep.all() and agreement.judged == 30 and agreement.unresolved == 0
    assert agreement.dropped.tolist() == [0, 0, 0, 0]


def test_a_view_the_others_outvote_is_dropped_and_only_it():
    cameras, pixels, confidence = _views(np.random.default_rng(4))
    wrong = [(1, 0, 2), (2, 3, 4), (0, 5, 0)]              # (view, frame, joint)
    for v, t, j in wrong:
        pixels[v, t, j] += [90.0, -60.0]                   # a detector's mistake
    agreement = agreeing_views(cameras, pixels, confidence, 15.0, 0.3)
    expected = np.ones_like(agreement.keep)
    for v, t, j in wrong:
        expected[v, t, j] = False
    np.testing.assert_array_equal(agreement.keep, expected)
    assert agreement.dropped.tolist() == [1, 1, 1, 0] and agreement.unresolved == 0


def test_two_views_in_disagreement_are_both_dropped_one_view_is_kept():
    cameras, pixels, confidence = _views(np.random.default_rng(5))
    confidence[2:, 0, 0] = 0.1                     # frame 0, joint 0: views 0 and 1 only
    # ... and they disagree across the epipolar line (two level cameras: up and down; a
    # shift along it is a point at another depth, which two views cannot tell)
    pixels[1, 0, 0] += [0.0, 120.0]
    confidence[1:, 1, 1] = 0.0                     # frame 1, joint 1: view 0 alone
    pixels[0, 1, 1] += [500.0, 500.0]
    agreement = agreeing_views(cameras, pixels, confidence, 15.0, 0.3)
    assert not agreement.keep[:2, 0, 0].any() and agreement.keep[2:, 0, 0].all()
    assert agreement.keep[:, 1, 1].all()           # nothing to judge it by
    assert agreement.unresolved == 1 and agreement.judged == 29
    assert agreement.keep.sum() == agreement.keep.size - 2


def test_the_gate_is_the_mean_reprojection_error_of_the_kept_views():
    """A 12 px mistake in one of four views: within a 15 px gate the four are kept; a
    2 px gate drops the wrong view."""
    cameras, pixels, confidence = _views(np.random.default_rng(6), noise_px=0.0)
    pixels[3, 2, 2] += [12.0, 0.0]
    assert agreeing_views(cameras, pixels, confidence, 15.0, 0.3).keep.all()
    tight = agreeing_views(cameras, pixels, confidence, 2.0, 0.3)
    assert not tight.keep[3, 2, 2] and tight.keep.sum() == tight.keep.size - 1


def test_a_long_recording_judged_in_blocks_is_judged_as_in_one(monkeypatch):
    """Outvoted and unresolved keypoints on both sides of block edges: blocks of 7 of the
    30 keypoints decide each one as a single pass does, and count the same."""
    import bayesmotion.imaging.triangulation as triangulation

    cameras, pixels, confidence = _views(np.random.default_rng(7))
    for v, t, j in [(1, 1, 1), (3, 1, 2), (0, 4, 4)]:      # keypoints 6, 7 and 24
        pixels[v, t, j] += [90.0, -60.0]
    confidence[2:, 2, 3] = 0.1                             # keypoint 13: views 0 and 1 ...
    pixels[1, 2, 3] += [0.0, 120.0]                        # ... which disagree
    whole = agreeing_views(cameras, pixels, confidence, 15.0, 0.3)
    monkeypatch.setattr(triangulation, "BLOCK", 7)
    blocks = agreeing_views(cameras, pixels, confidence, 15.0, 0.3)
    np.testing.assert_array_equal(blocks.keep, whole.keep)
    assert (blocks.judged, blocks.unresolved) == (whole.judged, whole.unresolved) == (30, 1)
    assert blocks.dropped.tolist() == whole.dropped.tolist() == [2, 2, 0, 1]


@pytest.mark.parametrize("call, message", [
    (lambda c, p, w: agreeing_views(c, p[:, :, :, :1], w, 15.0, 0.3), "pixels"),
    (lambda c, p, w: agreeing_views(c[:3], p, w, 15.0, 0.3), "pixels"),
    (lambda c, p, w: agreeing_views(c, p, w[..., :2], 15.0, 0.3), "confidence"),
    (lambda c, p, w: agreeing_views(c, p, w, 0.0, 0.3), "gate_px"),
    (lambda c, p, w: agreeing_views(c, p, w, float("nan"), 0.3), "gate_px"),
    (lambda c, p, w: agreeing_views(c * 4, np.concatenate([p] * 4), np.concatenate([w] * 4),
                                    15.0, 0.3), "at most"),
])
def test_bad_views_are_refused(call, message):
    cameras, pixels, confidence = _views(np.random.default_rng(7))
    with pytest.raises(ValueError, match=message):
        call(cameras, pixels, confidence)


def _track(pixels: np.ndarray, confidence: np.ndarray, source: str) -> KeypointTrack:
    frames = len(pixels)
    return KeypointTrack("clip", BODY_25B, pixels, confidence,
                         np.zeros(frames, dtype=np.int64), 20.0, source)


def _recording(rng, wrong=(1, 3, 7)):
    """Four cameras' tracks of one figure (25 BODY_25B points); view ``wrong[0]`` has its
    keypoint ``wrong[2]`` 80 px off on frame ``wrong[1]``."""
    cameras = [pinhole(a) for a in (0, 90, 180, 270)]
    points = figure_points(rng, 8 * 25).reshape(8, 25, 3)
    tracks = [_track(c.project(points) + rng.normal(0, 0.5, (8, 25, 2)),
                     np.full((8, 25), 0.8), f"cam{v}") for v, c in enumerate(cameras)]
    v, t, j = wrong
    tracks[v].pixels[t, j] += [80.0, 0.0]
    return cameras, tracks


def test_the_folds_views_are_agreed_in_their_own_copies():
    cameras, tracks = _recording(np.random.default_rng(8))
    before = [t.confidence.copy() for t in tracks]
    reads = []

    def read(path, person, point, camera=None, frame=None, *, key):
        reads.append(path)
        return {"clip": tracks[int(path[-1])]}

    views = KeypointViews({"clip": tracks[0]}, cameras[0], read)
    further = [views.read(f"cam{v}", "0", None, cameras[v], key=f"observations.cam{v}")
               for v in (1, 2, 3)]
    again = views.read("cam1", "0", None, cameras[1], key="observations.cam1")
    assert again is further[0]                                     # bound twice: one read
    assert reads == ["cam1", "cam2", "cam3"]
    report = views.agree(15.0, 0.3)
    assert report["views"] == ["cam0", "cam1", "cam2", "cam3"]
    assert report["sequences"]["clip"]["dropped"] == [0, 1, 0, 0]
    assert further[0]["clip"].confidence[3, 7] == 0.0
    assert (further[0]["clip"].confidence > 0).sum() == 8 * 25 - 1
    for track, confidence in zip(tracks, before):       # what the run read is unchanged
        np.testing.assert_array_equal(track.confidence, confidence)


def test_one_view_or_no_gate_judges_nothing_and_a_camera_without_rays_is_warned(caplog):
    cameras, tracks = _recording(np.random.default_rng(9))

    def read(path, person, point, camera=None, frame=None, *, key):
        return {"clip": tracks[1]}

    assert KeypointViews({"clip": tracks[0]}, cameras[0], read).agree(15.0, 0.3) is None
    views = KeypointViews({"clip": tracks[0]}, cameras[0], read)
    views.read("cam1", "0", None, cameras[1], key="observations.cam1")
    assert views.agree(None, 0.3) is None

    class NoRays:                 # rays() as the base Camera has it, undeclared
        name = "no_rays"
        capabilities = frozenset({"casadi"})

        def rays(self, pixels):
            raise AssertionError("an undeclared rays() is never called")

    views = KeypointViews({"clip": tracks[0]}, cameras[0], read)
    views.read("cam1", "0", None, NoRays(), key="observations.cam1")
    with caplog.at_level(logging.WARNING):
        assert views.agree(15.0, 0.3) is None
    assert "no_rays" in caplog.text and "does not declare 'rays'" in caplog.text
