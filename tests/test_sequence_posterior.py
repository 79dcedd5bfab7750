"""The whole-sequence posterior (bayesmotion.inference.sequence_posterior) and
``sequences.posterior`` in a run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.inference.sequence_posterior import (
    VARIANCE_FLOOR,
    FramePosterior,
    blend_posterior,
    coverage,
    frame_blocks,
    smooth,
    step_covariance,
)
from bayesmotion.interfaces import MarkerTrack
from bayesmotion.segments.cutting import rotation_about_vertical
from bayesmotion.segments.sequences import align_depths, assemble_sequence

VIEW = np.array([0.0, 1.0, 0.0])


def random_covariance(rng, n, scale):
    root = rng.normal(size=(n, n)) * scale
    return root @ root.T + scale ** 2 * np.eye(n)


def test_frame_blocks_are_the_blocks_of_the_segment_covariance():
    rng = np.random.default_rng(0)
    length, n_coords, k = 4, 6, 5
    basis = rng.normal(size=(length * n_coords, k))
    coefficient = np.stack([random_covariance(rng, k, 0.3) for _ in range(3)])
    own, lag = frame_blocks(basis, coefficient, length)
    for n in range(3):
        dense = basis @ coefficient[n] @ basis.T
        for t in range(length):
            block = dense[t * n_coords:(t + 1) * n_coords, t * n_coords:(t + 1) * n_coords]
            np.testing.assert_allclose(own[n, t], block, atol=1e-12)
        for t in range(length - 1):
            rows = slice((t + 1) * n_coords, (t + 2) * n_coords)
            np.testing.assert_allclose(lag[n, t], dense[rows, t * n_coords:(t + 1) * n_coords],
                                       atol=1e-12)


def test_the_blend_is_the_mixture_of_the_segments_on_each_frame():
    rng = np.random.default_rng(1)
    length, n_markers, starts, n_frames = 6, 2, np.array([0, 3, 6]), 14
    segments = rng.normal(size=(3, length, n_markers, 3))
    basis = rng.normal(size=(length * n_markers * 3, 4)) * 0.1
    coefficient = np.stack([random_covariance(rng, 4, 0.5) for _ in range(3)])
    own, lag = frame_blocks(basis, coefficient, length)
    placed = align_depths(segments, starts, VIEW)
    blended = blend_posterior(placed, own, lag, starts, n_frames)
    # The mean is the blended track itself.
    np.testing.assert_allclose(blended.mean, assemble_sequence(segments, starts, n_frames, VIEW),
                               atol=1e-12)
    # Frame 4 is held by segment 0 (its 5th frame, weight 2) and segment 1 (its 2nd, weight
    # 2): the moment-matched mixture of the two Gaussians with weights 1/2 each.
    first, second = placed[0, 4].ravel(), placed[1, 1].ravel()
    mixture_mean = 0.5 * (first + second)
    expected = 0.5 * (own[0, 4] + np.outer(first - mixture_mean, first - mixture_mean)) \
        + 0.5 * (own[1, 1] + np.outer(second - mixture_mean, second - mixture_mean))
    np.testing.assert_allclose(blended.covariance[4], expected, atol=1e-12)
    # A frame one segment holds alone is that segment's marginal.
    np.testing.assert_allclose(blended.covariance[0], own[0, 0], atol=1e-12)
    np.testing.assert_allclose(blended.lag_covariance[0], lag[0, 0], atol=1e-12)
    # The last two frames: no segment reaches them.
    assert np.isnan(blended.mean[12:]).all() and np.isnan(blended.covariance[12:]).all()
    assert np.isnan(blended.lag_covariance[11:]).all()


def coloured_chain(rng, n_frames, n, step_scale=0.02, error_scale=0.05, carry=0.8,
                   turning=True):
    """Covariances of a random walk seen through autoregressive errors, and the errors'
    joint covariance over all frames built directly (Cov(e_t, e_s) = A...A R_s). The
    carries ``A`` are ``carry`` times a random rotation (``turning``) or times the identity
    (errors that stay where they are, with the same covariance on every frame)."""
    step = random_covariance(rng, n, step_scale)
    carries = [carry * (np.linalg.qr(rng.normal(size=(n, n)))[0] if turning else np.eye(n))
               for _ in range(n_frames - 1)]
    error_cov = [random_covariance(rng, n, error_scale)]
    for a in carries:
        fresh = random_covariance(rng, n, error_scale * 0.5) if turning \
            else (1.0 - carry ** 2) * error_cov[0]
        error_cov.append(a @ error_cov[-1] @ a.T + fresh)
    error_cov = np.stack(error_cov)
    lag_cov = np.stack([a @ r for a, r in zip(carries, error_cov[:-1])])
    joint = np.zeros((n_frames * n, n_frames * n))
    for s in range(n_frames):
        block = error_cov[s]
        for t in range(s, n_frames):
            if t > s:
                block = carries[t - 1] @ block
            joint[t * n:(t + 1) * n, s * n:(s + 1) * n] = block
            joint[s * n:(s + 1) * n, t * n:(t + 1) * n] = block.T
    return step, carries, error_cov, lag_cov, joint


def test_the_smoother_is_the_exact_posterior_of_its_model():
    rng = np.random.default_rng(2)
    n_frames, n = 7, 3
    step, _, error_cov, lag_cov, joint = coloured_chain(rng, n_frames, n)
    measurements = rng.normal(size=(n_frames, n))
    blended = FramePosterior(measurements.reshape(n_frames, 1, 3), error_cov, lag_cov)
    smoothed = smooth(blended, step)
    # The same posterior by dense algebra: a random walk from a flat start (precision
    # D^T Q^-1 D over the frames' differences) times the likelihood N(m; x, joint).
    difference = np.zeros(((n_frames - 1) * n, n_frames * n))
    for t in range(n_frames - 1):
        difference[t * n:(t + 1) * n, t * n:(t + 1) * n] = -np.eye(n)
        difference[t * n:(t + 1) * n, (t + 1) * n:(t + 2) * n] = np.eye(n)
    walk = difference.T @ np.kron(np.eye(n_frames - 1), np.linalg.inv(step)) @ difference
    likelihood = np.linalg.inv(joint)
    covariance = np.linalg.inv(walk + likelihood)
    mean = covariance @ likelihood @ measurements.ravel()
    # The smoother floors every error variance by VARIANCE_FLOOR: relative changes of that
    # size over variances of about 0.05^2.
    tolerance = 50 * VARIANCE_FLOOR / 0.05 ** 2
    np.testing.assert_allclose(smoothed.mean.reshape(n_frames, n), mean.reshape(n_frames, n),
                               rtol=tolerance, atol=tolerance)
    for t in range(n_frames):
        block = covariance[t * n:(t + 1) * n, t * n:(t + 1) * n]
        np.testing.assert_allclose(smoothed.covariance[t], block, rtol=tolerance,
                                   atol=tolerance * 0.05 ** 2)


def test_smoothed_deviations_are_calibrated_where_the_model_holds():
    rng = np.random.default_rng(3)
    n_frames, n = 60, 3
    step, carries, error_cov, lag_cov, _ = coloured_chain(rng, n_frames, n, carry=0.95,
                                                          turning=False)
    inside, naive_inside = [], []
    for _ in range(40):
        truth = np.cumsum(rng.multivariate_normal(np.zeros(n), step, size=n_frames), axis=0)
        errors = [rng.multivariate_normal(np.zeros(n), error_cov[0])]
        for t, a in enumerate(carries):
            fresh = error_cov[t + 1] - a @ error_cov[t] @ a.T
            errors.append(a @ errors[-1] + rng.multivariate_normal(np.zeros(n), fresh))
        measured = truth + np.stack(errors)
        smoothed = smooth(FramePosterior(measured.reshape(n_frames, 1, 3), error_cov, lag_cov),
                          step)
        ratio = np.abs(smoothed.mean.reshape(n_frames, n) - truth) \
            / smoothed.std.reshape(n_frames, n)
        inside.append(ratio <= 1.0)
        # The same frames with the errors' persistence (A = 0.95) left out.
        naive = smooth(FramePosterior(measured.reshape(n_frames, 1, 3), error_cov,
                                      np.zeros_like(lag_cov)), step)
        naive_inside.append(np.abs(naive.mean.reshape(n_frames, n) - truth)
                            <= naive.std.reshape(n_frames, n))
    # 7200 coordinates, correlated along each run: taken as a few hundred independent
    # draws, three binomial standard errors are about 0.05.
    assert abs(np.mean(inside) - 0.683) < 0.05
    # Fresh errors every frame would average away what persists: overconfident.
    assert np.mean(naive_inside) < 0.5


def test_smoothing_keeps_uncovered_frames_missing():
    rng = np.random.default_rng(4)
    step, _, error_cov, lag_cov, _ = coloured_chain(rng, 8, 3)
    mean = rng.normal(size=(8, 1, 3))
    mean[5] = np.nan
    blended = FramePosterior(mean, error_cov, lag_cov)
    smoothed = smooth(blended, step)
    assert np.isnan(smoothed.mean[5]).all() and np.isfinite(smoothed.mean[[0, 4, 6, 7]]).all()
    with pytest.raises(ValueError, match="lag covariances"):
        smooth(FramePosterior(mean, error_cov), step)


def test_the_step_covariance_does_not_care_where_the_figure_faces():
    rng = np.random.default_rng(5)
    track = np.cumsum(rng.normal(size=(50, 2, 3)) * [0.05, 0.01, 0.02], axis=0)
    turned = track @ rotation_about_vertical(90.0).T
    np.testing.assert_allclose(step_covariance([track], 4), step_covariance([turned], 4),
                               atol=1e-12)
    with pytest.raises(ValueError, match="fewer than 2 steps"):
        step_covariance([track[:2]])


def test_coverage_removes_one_depth_offset():
    truth = np.zeros((4, 1, 3))
    mean = truth + np.array([0.01, 5.0, -0.03])
    std = np.full_like(truth, 0.02)
    assert coverage(mean, std, truth, VIEW) == {
        "fraction_within_1sd": 2 / 3, "fraction_within_2sd": 1.0,
        "fraction_within_1sd_by_axis": [1.0, 1.0, 0.0],
        "fraction_within_2sd_by_axis": [1.0, 1.0, 1.0], "coordinates_counted": 12}
    assert coverage(mean, std, np.full_like(truth, np.nan), VIEW)["fraction_within_1sd"] is None


def test_a_track_refuses_a_posterior_of_the_wrong_shape():
    markers = np.zeros((3, 2, 3))
    with pytest.raises(ValueError, match="posterior_sigma must be"):
        MarkerTrack(markers, ("a", "b"), 30.0, posterior_sigma=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="negative"):
        MarkerTrack(markers, ("a", "b"), 30.0, posterior_sigma=-np.ones((3, 2, 3)))
    with pytest.raises(ValueError, match="posterior_covariance must be"):
        MarkerTrack(markers, ("a", "b"), 30.0, posterior_covariance=np.zeros((3, 6, 5)))


def test_a_run_exports_each_sequence_with_its_posterior(cli):
    done = cli(["experiment=quick", "sequences.posterior=smoothed",
                "sequences.export_covariance=true"])
    assert done.returncode == 0, done.output
    out = json.loads((done.run_dir / "results.json").read_text())
    walk = out["sequences"]["walk"]["posterior"]
    assert walk["kind"] == "smoothed" and 0 < walk["mean_std_mm"] < walk["blended"]["mean_std_mm"]
    assert 0 <= walk["fraction_within_1sd"] <= walk["fraction_within_2sd"] <= 1
    saved = np.load(done.run_dir / "sequences" / "walk.npz")
    std, covariance = saved["posterior_sigma"], saved["posterior_covariance"]
    assert std.shape == saved["markers"].shape == saved["posterior_mean"].shape
    diagonal = np.diagonal(covariance, axis1=1, axis2=2).reshape(std.shape)
    np.testing.assert_allclose(np.sqrt(diagonal), std, atol=1e-12, equal_nan=True)
    # Depth, which one view leaves to the prior, is the least known coordinate.
    covered = np.isfinite(std).all(axis=(1, 2))
    assert covered.sum() > 10
    assert np.median(std[covered][..., 1]) > 3 * np.median(std[covered][..., [0, 2]])


def test_the_blended_posterior_is_the_default_and_none_exports_none(cli):
    done = cli(["experiment=quick"])
    assert done.returncode == 0, done.output
    saved = np.load(done.run_dir / "sequences" / "walk.npz")
    np.testing.assert_allclose(saved["posterior_mean"], saved["markers"], atol=1e-12,
                               equal_nan=True)
    assert "posterior_covariance" not in saved.files
    out = json.loads((done.run_dir / "results.json").read_text())
    assert out["sequences"]["walk"]["posterior"]["kind"] == "blended"
    done = cli(["experiment=quick", "sequences.posterior=none"])
    assert done.returncode == 0, done.output
    assert "posterior_sigma" not in np.load(done.run_dir / "sequences" / "walk.npz").files
