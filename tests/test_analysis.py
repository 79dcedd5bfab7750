"""The single-view analysis (paper section 3): the share of a mode that is a rigid
translation along the line of sight, prior against posterior variances, the summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.inference import linear_gaussian
from bayesmotion.pipeline.posterior_analysis import analyse_posterior, rigid_depth_share
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import SegmentLayout

LAYOUT = SegmentLayout(3, ("a", "b"))


def translation(direction) -> np.ndarray:
    """Every marker of every frame moved by ``direction``, flattened: (D,)."""
    return np.tile(np.asarray(direction, dtype=np.float64), LAYOUT.n_frames * LAYOUT.n_markers)


@pytest.mark.parametrize("view", [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.6, 0.8, 0.0]])
def test_rigid_depth_share_of_pure_translations(view):
    view = np.asarray(view)
    across = np.cross(view, [0.0, 0.0, 1.0])
    columns = np.stack([
        translation(view),                      # along the line of sight
        -2.5 * translation(view),               # the same, any sign and scale
        translation(across),                    # across it, horizontally
        translation([0.0, 0.0, 1.0]),           # up
        translation(view + across),             # 45 degrees: half the energy each way
        7.0 * translation(view + across),
    ], axis=1)
    share = rigid_depth_share(columns, LAYOUT, view)
    np.testing.assert_allclose(share, [1.0, 1.0, 0.0, 0.0, 0.5, 0.5], atol=1e-14)
    # The view direction need not be a unit vector.
    np.testing.assert_allclose(rigid_depth_share(columns, LAYOUT, 3.0 * view), share,
                               atol=1e-14)


def test_rigid_depth_share_of_a_non_rigid_depth_motion_is_its_mean_part():
    # Only marker a of frame 0 moves in depth: the rigid part is 1/(L*M) of its energy.
    column = np.zeros(LAYOUT.dim)
    column[1] = 1.0
    share = rigid_depth_share(column[:, None], LAYOUT, [0.0, 1.0, 0.0])
    assert share[0] == pytest.approx(1.0 / 6.0, rel=1e-12)
    # Opposite depth motions of the two markers: no rigid part at all.
    column = translation([0.0, 1.0, 0.0]).reshape(3, 2, 3)
    column[:, 1] *= -1
    assert rigid_depth_share(column.reshape(-1, 1), LAYOUT, [0, 1, 0])[0] == pytest.approx(
        0.0, abs=1e-15)


def analysed(seed=0, k=5):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(40, LAYOUT.dim)) * np.linspace(1.0, 0.2, LAYOUT.dim)
    # Give the training set a large, exactly rigid depth wobble, uncorrelated with the rest
    # (the rest is projected off that direction): the mode no single view can see.
    t = translation([0.0, 1.0, 0.0]) / np.sqrt(LAYOUT.n_frames * LAYOUT.n_markers)
    x -= np.outer(x @ t, t)
    centred = x - x.mean(axis=0)
    wobble = rng.normal(size=40)
    wobble -= wobble.mean()
    wobble -= centred @ np.linalg.lstsq(centred, wobble, rcond=None)[0]   # zero covariance
    x += np.outer(10.0 * wobble / wobble.std(), t)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=k)).fit(x)
    obs = OrthographicObservation(OrthographicConfig(plugin="orthographic", noise_std=0.05))
    design = obs.matrix(LAYOUT) @ prior.basis_
    noise_var = obs.noise_std(LAYOUT) ** 2
    analysis = analyse_posterior(prior.variances_, design, noise_var, prior.basis_, LAYOUT,
                                 obs.view_direction())
    return prior, design, noise_var, obs, analysis


def test_analyse_posterior_matches_the_linear_gaussian_posterior():
    prior, design, noise_var, _, analysis = analysed()
    post = linear_gaussian.posterior(design, prior.variances_, noise_var, "covariance")
    np.testing.assert_allclose(analysis.prior_variances, prior.variances_, rtol=1e-14)
    np.testing.assert_allclose(analysis.posterior_covariance, post.covariance, rtol=1e-9,
                               atol=1e-14)
    np.testing.assert_allclose(analysis.posterior_variances, np.diag(post.covariance),
                               rtol=1e-9)
    np.testing.assert_allclose(analysis.reduction,
                               np.diag(post.covariance) / prior.variances_, rtol=1e-9)
    expected = 0.5 * np.log10(np.linalg.det(post.covariance) / np.prod(prior.variances_))
    assert analysis.log10_volume_ratio == pytest.approx(expected, rel=1e-9)
    # A full prior covariance matrix gives the same analysis.
    again = analyse_posterior(np.diag(prior.variances_), design, noise_var, prior.basis_,
                              LAYOUT, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(again.posterior_variances, analysis.posterior_variances,
                               rtol=1e-12)


def test_the_rigid_depth_mode_is_reduced_least_and_reported_as_such():
    prior, _, _, obs, analysis = analysed()
    # The first basis motion is the depth wobble: all rigid depth, so P u_0 = 0 and the
    # observation leaves its variance exactly as it was (up to rounding, ~1e-15).
    assert analysis.rigid_depth_share[0] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(analysis.rigid_depth_share[1:], 0.0, atol=1e-12)
    assert analysis.least_reduced(1)[0] == 0
    assert analysis.reduction[0] == pytest.approx(1.0, abs=1e-10)
    assert np.all(analysis.reduction[1:] < 0.5)
    summary = analysis.summary(2, prior.basis_, LAYOUT, obs.view_direction())
    json.dumps(summary, allow_nan=False)          # JSON-ready
    first = summary["least_reduced_modes"][0]
    assert first["mode"] == 1 and first["rigid_depth_share"] == pytest.approx(1.0)  # from 1
    assert first["reduction"] == pytest.approx(analysis.reduction[0])
    assert summary["log10_volume_ratio"] == analysis.log10_volume_ratio
    assert summary["fraction_reduced_below_half"] == pytest.approx(4 / 5)
    assert summary["median_reduction"] == pytest.approx(np.median(analysis.reduction))
    axes = summary["posterior_principal_axes"]
    assert len(axes) == 2
    eig = np.sort(np.linalg.eigvalsh(analysis.posterior_covariance))[::-1]
    np.testing.assert_allclose([a["posterior_variance"] for a in axes], eig[:2], rtol=1e-10)
    assert axes[0]["rigid_depth_share"] == pytest.approx(1.0, abs=1e-10)
    assert axes[0]["posterior_variance"] == pytest.approx(prior.variances_[0], rel=1e-10)


def test_the_summary_states_the_findings_from_the_variances():
    """Fractions reduced below a half and a tenth, modes numbered from 1, and the axes
    the view leaves most uncertain, from variances and a covariance chosen by hand."""
    from bayesmotion.pipeline.posterior_analysis import PosteriorAnalysis

    layout = SegmentLayout(2, ("a", "b"))
    prior = np.array([1.0, 1.0, 1.0, 1.0])
    posterior = np.array([0.05, 0.1, 0.3, 0.9])        # reductions, in order
    basis = np.zeros((layout.dim, 4))
    basis[1::3, 0] = 0.5                                # all markers along y: rigid depth
    basis[0, 1] = basis[2, 2] = basis[5, 3] = 1.0
    covariance = np.diag(posterior)
    analysis = PosteriorAnalysis(prior, posterior, covariance, -1.0,
                                 np.array([1.0, 0.0, 0.0, 0.0]))
    summary = analysis.summary(2, basis, layout, np.array([0.0, 1.0, 0.0]))
    assert summary["fraction_reduced_below_half"] == 0.75      # 0.05, 0.1, 0.3
    assert summary["fraction_reduced_below_tenth"] == 0.25     # 0.05 only: 0.1 is not below
    assert [m["mode"] for m in summary["least_reduced_modes"]] == [4, 3]
    axes = summary["posterior_principal_axes"]
    assert [a["posterior_variance"] for a in axes] == [0.9, 0.3]
    assert [a["rigid_depth_share"] for a in axes] == [0.0, 0.0]
    # With the depth mode the most uncertain, the first axis is all rigid depth.
    flipped = PosteriorAnalysis(prior, posterior, np.diag([0.95, 0.1, 0.3, 0.9]), -1.0,
                                np.array([1.0, 0.0, 0.0, 0.0]))
    axis = flipped.summary(1, basis, layout, np.array([0.0, 1.0, 0.0]))
    assert axis["posterior_principal_axes"][0]["rigid_depth_share"] == pytest.approx(1.0)
