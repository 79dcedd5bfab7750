"""Solver ``closed_form``: the batched posterior mean (paper Eq. 5) against an independent
dense computation per segment, with equal and per-marker noise and with missing markers
that differ from segment to segment; the likelihood-only alternative; both gain forms."""

from __future__ import annotations

import numpy as np
import pytest

from framework.errors import ObservationError
from framework.interfaces import ObservationBatch
from framework.segments import SegmentLayout, augment_by_rotation, cut_segments
from plugins.closed_form import ClosedFormConfig, ClosedFormSolver, GainForm
from plugins.orthographic import OrthographicConfig, OrthographicObservation
from plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior

LAYOUT = SegmentLayout(4, ("pelvis", "knee", "ankle"))
# Two exact formulas evaluated in float64 on problems of size <= 100 with condition numbers
# below ~1e4: their difference is rounding, ~1e-12 relative at worst. 1e-9 leaves room and
# still catches any real error (a wrong noise weight or a dropped row changes the estimate at
# the 1e-2 level or more).
RTOL = 1e-9


def solver(**options) -> ClosedFormSolver:
    return ClosedFormSolver(ClosedFormConfig(plugin="closed_form", **options))


def ortho(**options) -> OrthographicObservation:
    return OrthographicObservation(OrthographicConfig(plugin="orthographic", **options))


def fitted_prior(k=6, seed=0, layout=LAYOUT, n=80):
    rng = np.random.default_rng(seed)
    x = (rng.normal(size=(n, layout.dim)) * np.linspace(2.0, 0.1, layout.dim)
         + rng.normal(size=layout.dim))
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=k)).fit(x), x


def dense_reference(prior, observation, layout, values, mask):
    """Per segment, in a plain loop: (a) the conditional mean of alpha given the observed
    values from the joint Gaussian with np.linalg.inv, (b) the MAP as stacked least squares,
    (c) the likelihood-only estimate by lstsq. Rows not in the mask are removed."""
    p_full = observation.matrix(layout)
    std_full = observation.noise_std(layout)
    lam = prior.variances_
    k = len(lam)
    out_a, out_b, out_ml = [], [], []
    for y, seen in zip(values, mask):
        p = p_full[seen]
        std = std_full[seen]
        a = p @ prior.basis_
        r = y[seen] - p @ prior.mean_
        cross = np.diag(lam) @ a.T                                    # Cov(alpha, y)
        cov_y = a @ np.diag(lam) @ a.T + np.diag(std**2)              # Cov(y)
        out_a.append(cross @ np.linalg.inv(cov_y) @ r)
        lhs = np.vstack([a / std[:, None], np.diag(lam ** -0.5)])
        rhs = np.concatenate([r / std, np.zeros(k)])
        out_b.append(np.linalg.lstsq(lhs, rhs, rcond=None)[0])
        out_ml.append(np.linalg.lstsq(a / std[:, None], r / std, rcond=None)[0])
    return np.array(out_a), np.array(out_b), np.array(out_ml)


def check_against_dense(prior, observation, layout, batch, form="auto"):
    solution = solver(form=GainForm(form)).solve(prior, observation, batch, layout)
    a, b, ml = dense_reference(prior, observation, layout, batch.values, batch.mask)
    scale = np.abs(a).max()
    np.testing.assert_allclose(solution.coeffs, a, rtol=RTOL, atol=RTOL * scale)
    np.testing.assert_allclose(solution.coeffs, b, rtol=RTOL, atol=RTOL * scale)
    np.testing.assert_allclose(solution.alternatives["likelihood_only"], ml, rtol=RTOL,
                               atol=RTOL * np.abs(ml).max())
    return solution


@pytest.mark.parametrize("form", ["auto", "covariance", "information"])
def test_equal_noise_matches_dense_per_segment(form):
    prior, x = fitted_prior()
    obs = ortho(noise_std=0.05, azimuth_deg=20.0)
    batch = obs.simulate(x[:12], LAYOUT, np.random.default_rng(1))
    solution = check_against_dense(prior, obs, LAYOUT, batch, form)
    expected_form = "information" if form == "auto" else form     # K = 6 < R = 24
    assert solution.info["forms"] == [expected_form]
    assert solution.info["missing_patterns"] == 1
    assert solution.coeffs.shape == (12, 6) and solution.converged.all()


def test_per_marker_noise_matches_dense_per_segment():
    prior, x = fitted_prior(seed=2)
    obs = ortho(noise_std=0.02, marker_noise_std={"knee": 0.3, "ankle": 0.005})
    batch = obs.simulate(x[:10], LAYOUT, np.random.default_rng(2))
    for form in ("covariance", "information"):
        check_against_dense(prior, obs, LAYOUT, batch, form)
    # The weights matter: the same data with equal noise gives a different estimate.
    equal = solver().solve(prior, ortho(noise_std=0.02), batch, LAYOUT).coeffs
    weighted = solver().solve(prior, obs, batch, LAYOUT).coeffs
    assert np.abs(equal - weighted).max() > 1e-3 * np.abs(weighted).max()


def test_different_missing_markers_per_segment_match_dense_with_rows_removed():
    prior, x = fitted_prior(seed=3)
    obs = ortho(noise_std=0.04, marker_noise_std={"pelvis": 0.1}, missing_fraction=0.3)
    batch = obs.simulate(x[:30], LAYOUT, np.random.default_rng(4))
    n_patterns = len(np.unique(batch.mask, axis=0))
    assert n_patterns > 10                  # really different masks per segment
    for form in ("covariance", "information"):
        solution = check_against_dense(prior, obs, LAYOUT, batch, form)
        assert solution.info["missing_patterns"] == n_patterns


def test_handmade_masks_with_repeats_and_few_observations():
    prior, x = fitted_prior(seed=4)
    obs = ortho(noise_std=0.03)
    values = obs.predict(x[:6], LAYOUT) + np.random.default_rng(5).normal(size=(6, 24)) * 0.03
    mask = np.ones((6, 24), dtype=bool)
    mask[1, :6] = False          # first marker-frames gone
    mask[3, :6] = False          # the same pattern again: shares a gain with segment 1
    mask[4, 4:] = False          # only 4 values left, fewer than K = 6: the prior decides
    values[~mask] = np.nan
    batch = ObservationBatch(values, mask)
    solution = solver(likelihood_only=False).solve(prior, obs, batch, LAYOUT)
    a, b, _ = dense_reference(prior, obs, LAYOUT, values, mask)
    np.testing.assert_allclose(solution.coeffs, a, rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(solution.coeffs, b, rtol=RTOL, atol=1e-12)
    assert solution.info["missing_patterns"] == 3
    assert solution.alternatives == {}


def test_a_segment_with_nothing_observed_gets_the_prior_mean():
    prior, x = fitted_prior(seed=5)
    obs = ortho()
    values = obs.predict(x[:2], LAYOUT)
    mask = np.ones_like(values, dtype=bool)
    mask[1] = False
    values[1] = np.nan
    solution = solver(likelihood_only=False).solve(prior, obs, ObservationBatch(values, mask),
                                                   LAYOUT)
    np.testing.assert_array_equal(solution.coeffs[1], 0.0)
    assert np.abs(solution.coeffs[0]).max() > 0


def test_values_outside_the_mask_are_ignored_and_nan_inside_is_refused():
    prior, x = fitted_prior(seed=6)
    obs = ortho(missing_markers=["knee"])
    batch = obs.simulate(x[:4], LAYOUT, np.random.default_rng(7))
    garbage = batch.values.copy()
    garbage[~batch.mask] = 1e6
    a = solver().solve(prior, obs, batch, LAYOUT)
    b = solver().solve(prior, obs, ObservationBatch(garbage, batch.mask), LAYOUT)
    np.testing.assert_array_equal(a.coeffs, b.coeffs)
    bad = batch.values.copy()
    bad[2, 0] = np.nan                        # pelvis of frame 0 is claimed observed
    with pytest.raises(ObservationError, match="segment 2, row 0"):
        solver().solve(prior, obs, ObservationBatch(bad, batch.mask), LAYOUT)


def test_posterior_mean_beats_likelihood_only_when_k_exceeds_what_one_view_sees():
    # K = 30 > R = 24: the likelihood alone is underdetermined (minimum-norm pinv), the
    # posterior is not; on prior draws the posterior mean has the smaller error on average.
    prior, _ = fitted_prior(k=30, seed=8, n=200)
    rng = np.random.default_rng(9)
    truth = prior.sample(300, rng)
    obs = ortho(noise_std=0.05)
    batch = obs.simulate(prior.decode(truth), LAYOUT, rng)
    solution = check_against_dense(prior, obs, LAYOUT, batch, "covariance")
    err_map = np.mean((solution.coeffs - truth) ** 2)
    err_ml = np.mean((solution.alternatives["likelihood_only"] - truth) ** 2)
    assert err_map < err_ml
    assert solution.info["forms"] == ["covariance"]        # auto: R = 24 < K = 30


def test_deepmimic_segments_match_dense():
    from plugins.deepmimic import DeepMimicConfig, DeepMimicSource
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic",
                                            clips=["walk", "run", "jump"])).load(20.0)
    cut = cut_segments(augment_by_rotation(clips, [0.0, 90.0]), 10, 5)
    train = cut.select(np.array([not s.startswith("walk") for s in cut.sequence]))
    test = cut.select(np.array([s.startswith("walk") for s in cut.sequence]))
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=10)).fit(
        train.segments)
    obs = ortho(noise_std=0.01, azimuth_deg=30.0, missing_fraction=0.1)
    batch = obs.simulate(test.segments, test.layout, np.random.default_rng(10))
    check_against_dense(prior, obs, test.layout, batch, "information")
    check_against_dense(prior, obs, test.layout, batch, "covariance")
