"""Observation ``orthographic``: the projection matrix for a camera azimuth, the simulated
noise, per-marker noise, missing markers, and config errors that name their key."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.errors import ConfigError, ObservationError
from bayesmotion.imaging.camera import camera_axes
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.segments.cutting import SegmentLayout

LAYOUT = SegmentLayout(4, ("pelvis", "knee", "ankle"))


def ortho(**options) -> OrthographicObservation:
    return OrthographicObservation(OrthographicConfig(plugin="orthographic", **options))


def segments(n, seed=0):
    return np.random.default_rng(seed).normal(size=(n, LAYOUT.dim))


def test_azimuth_0_keeps_x_and_z_and_drops_depth_y():
    obs = ortho(azimuth_deg=0.0)
    p = obs.matrix(LAYOUT)
    assert p.shape == (4 * 3 * 2, LAYOUT.dim)
    x = segments(3)
    image = obs.predict(x, LAYOUT).reshape(3, 4, 3, 2)
    frames = LAYOUT.unflatten(x)
    np.testing.assert_allclose(image[..., 0], frames[..., 0], atol=1e-15)
    np.testing.assert_allclose(image[..., 1], frames[..., 2], atol=1e-15)
    np.testing.assert_allclose(x @ p.T, obs.predict(x, LAYOUT), atol=1e-14)
    # Moving every marker along y (the depth) changes nothing.
    moved = LAYOUT.flatten(frames + [0.0, 3.0, 0.0])
    np.testing.assert_allclose(obs.predict(moved, LAYOUT), obs.predict(x, LAYOUT), atol=1e-14)
    np.testing.assert_allclose(obs.view_direction(), [0.0, 1.0, 0.0], atol=1e-15)


def test_azimuth_90_keeps_y_and_z_and_drops_x():
    obs = ortho(azimuth_deg=90.0)
    right, depth, up = camera_axes(90.0)
    # camera_axes: right = (cos a, sin a, 0) -> +y at 90 degrees; depth -> -x.
    np.testing.assert_allclose(right, [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(depth, [-1.0, 0.0, 0.0], atol=1e-15)
    x = segments(2, seed=1)
    frames = LAYOUT.unflatten(x)
    image = obs.predict(x, LAYOUT).reshape(2, 4, 3, 2)
    np.testing.assert_allclose(image[..., 0], frames[..., 1], atol=1e-15)
    np.testing.assert_allclose(image[..., 1], frames[..., 2], atol=1e-15)
    moved = LAYOUT.flatten(frames + [2.5, 0.0, 0.0])
    np.testing.assert_allclose(obs.predict(moved, LAYOUT), obs.predict(x, LAYOUT), atol=1e-14)
    np.testing.assert_allclose(obs.matrix(LAYOUT) @ x[0], obs.predict(x, LAYOUT)[0], atol=1e-14)


@pytest.mark.parametrize("azimuth", [0.0, 30.0, 90.0, 200.0])
def test_camera_axes_are_a_right_handed_frame(azimuth):
    right, depth, up = camera_axes(azimuth)
    np.testing.assert_allclose(np.stack([right, depth, up]) @ np.stack([right, depth, up]).T,
                               np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.cross(right, depth), up, atol=1e-15)


@pytest.mark.parametrize("azimuth", [0.0, 37.0, 90.0])
def test_p_has_two_unit_rows_per_marker_touching_only_that_marker(azimuth):
    p = ortho(azimuth_deg=azimuth).matrix(LAYOUT)
    n_points = LAYOUT.n_frames * LAYOUT.n_markers
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-15)
    blocks = p.reshape(n_points, 2, n_points, 3)
    for i in range(n_points):
        others = np.delete(blocks[i], i, axis=1)
        assert np.all(others == 0)
        block = blocks[i, :, i]                     # (2, 3) for point i
        np.testing.assert_allclose(block @ block.T, np.eye(2), atol=1e-15)
        # Neither image row sees the depth direction.
        np.testing.assert_allclose(block @ camera_axes(azimuth)[1], 0.0, atol=1e-15)
    assert np.linalg.matrix_rank(p) == 2 * n_points


def test_simulated_noise_has_the_configured_std():
    obs = ortho(noise_std=0.02)
    x = segments(2000, seed=2)
    batch = obs.simulate(x, LAYOUT, np.random.default_rng(3))
    assert batch.mask.all()
    error = batch.values - obs.predict(x, LAYOUT)
    n = error.size                                  # 48000 values
    # Sample std of n Gaussian values: relative standard error 1 / sqrt(2 n) (0.3%); 5 of
    # them. The mean is zero within 5 standard errors sigma / sqrt(n).
    assert error.std() == pytest.approx(0.02, rel=5 / np.sqrt(2 * n))
    assert abs(error.mean()) < 5 * 0.02 / np.sqrt(n)
    np.testing.assert_array_equal(obs.noise_std(LAYOUT), np.full(24, 0.02))


def test_same_seed_same_observations():
    obs = ortho(noise_std=0.01, missing_fraction=0.3)
    x = segments(5, seed=4)
    a = obs.simulate(x, LAYOUT, np.random.default_rng(9))
    b = obs.simulate(x, LAYOUT, np.random.default_rng(9))
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.mask, b.mask)


def test_per_marker_noise_applies_to_both_coordinates_of_that_marker():
    obs = ortho(noise_std=0.01, marker_noise_std={"knee": 0.05})
    std = obs.noise_std(LAYOUT).reshape(4, 3, 2)
    np.testing.assert_array_equal(std[:, 1, :], 0.05)
    np.testing.assert_array_equal(std[:, [0, 2], :], 0.01)
    x = segments(3000, seed=5)
    error = (obs.simulate(x, LAYOUT, np.random.default_rng(6)).values
             - obs.predict(x, LAYOUT)).reshape(-1, 4, 3, 2)
    for marker, expected in ((0, 0.01), (1, 0.05), (2, 0.01)):
        for coord in (0, 1):
            e = error[:, :, marker, coord]
            assert e.std() == pytest.approx(expected, rel=5 / np.sqrt(2 * e.size))


def test_missing_markers_are_nan_and_masked_out():
    obs = ortho(missing_markers=["ankle"])
    x = segments(4, seed=7)
    batch = obs.simulate(x, LAYOUT, np.random.default_rng(0))
    mask = batch.mask.reshape(4, 4, 3, 2)
    values = batch.values.reshape(4, 4, 3, 2)
    assert not mask[:, :, 2].any() and mask[:, :, :2].all()
    assert np.isnan(values[:, :, 2]).all() and np.isfinite(values[:, :, :2]).all()
    batch.validate()    # NaN only where the mask says missing: valid


def test_missing_fraction_hides_whole_markers_at_the_configured_rate():
    obs = ortho(missing_fraction=0.25)
    batch = obs.simulate(segments(2000, seed=8), LAYOUT, np.random.default_rng(1))
    mask = batch.mask.reshape(2000, 4, 3, 2)
    # Both coordinates of a marker in a frame are seen or missing together.
    np.testing.assert_array_equal(mask[..., 0], mask[..., 1])
    seen = mask[..., 0]
    # A binomial proportion over n = 24000 marker-frames: standard error sqrt(p(1-p)/n).
    n = seen.size
    assert 1 - seen.mean() == pytest.approx(0.25, abs=5 * np.sqrt(0.25 * 0.75 / n))
    assert np.isnan(batch.values[~batch.mask]).all()
    assert np.isfinite(batch.values[batch.mask]).all()
    # Different segments get different patterns.
    assert len(np.unique(batch.mask, axis=0)) > 100


def test_nan_in_the_truth_is_missing_in_the_observation():
    x = segments(2, seed=9)
    x[0, 3:6] = np.nan      # frame 0, marker 1
    batch = ortho().simulate(x, LAYOUT, np.random.default_rng(0))
    assert not batch.mask[0, 2:4].any() and batch.mask[0, :2].all() and batch.mask[1].all()


@pytest.mark.parametrize("options, key", [
    ({"noise_std": 0.0}, "observation.noise_std"),
    ({"noise_std": -0.01}, "observation.noise_std"),
    ({"noise_std": float("nan")}, "observation.noise_std"),
    ({"noise_std": float("inf")}, "observation.noise_std"),
    ({"missing_fraction": 1.0}, "observation.missing_fraction"),
    ({"missing_fraction": -0.1}, "observation.missing_fraction"),
    ({"missing_fraction": float("nan")}, "observation.missing_fraction"),
    ({"missing_markers": ["elbow"]}, "observation.missing_markers"),
    ({"marker_noise_std": {"elbow": 0.01}}, "observation.marker_noise_std"),
    ({"marker_noise_std": {"knee": 0.0}}, "observation.marker_noise_std.knee"),
    ({"marker_noise_std": {"knee": float("nan")}}, "observation.marker_noise_std.knee"),
])
def test_bad_options_raise_config_error_naming_the_key(options, key):
    """Numbers out of their declared range are refused when the model is made, names of
    markers when it first meets the layout; either way the error names the key."""
    with pytest.raises(ConfigError) as info:
        ortho(**options).simulate(segments(2), LAYOUT, np.random.default_rng(0))
    assert info.value.key == key and key in str(info.value)


def test_unknown_marker_message_lists_the_markers():
    with pytest.raises(ConfigError, match="pelvis, knee, ankle"):
        ortho(missing_markers=["elbow"]).noise_std(LAYOUT)


def test_observation_batch_validate_refuses_nan_where_the_mask_claims_a_value():
    values = np.ones((3, 4))
    mask = np.ones((3, 4), dtype=bool)
    values[1, 2] = np.nan
    with pytest.raises(ObservationError, match="segment 1, row 2"):
        ObservationBatch(values, mask).validate()
    values[1, 2] = np.inf
    with pytest.raises(ObservationError):
        ObservationBatch(values, mask).validate()
    mask[1, 2] = False
    ObservationBatch(values, mask).validate()
    with pytest.raises(ObservationError, match="same shape"):
        ObservationBatch(np.ones((3, 4)), np.ones((3, 5), dtype=bool))
    with pytest.raises(ObservationError):
        ObservationBatch(np.ones(4), np.ones(4, dtype=bool))
