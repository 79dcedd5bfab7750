"""Solver ``closed_form``: the batched posterior mean (paper Eq. 5) against an independent
dense computation per segment, with equal and per-marker noise and with missing markers
that differ from segment to segment; the likelihood-only alternative; both gain forms."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.errors import ConfigError, ObservationError
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver, GainForm
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import SegmentLayout, augment_by_rotation, cut_segments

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


def dense_reference(prior, observation, layout, values, mask, noise=None):
    """Per segment, in a plain loop: (a) the conditional mean of alpha given the observed
    values from the joint Gaussian with np.linalg.inv, (b) the MAP as stacked least squares,
    (c) the likelihood-only estimate by lstsq. Rows not in the mask are removed. ``noise
    (N, R)``: each segment's own standard deviations (else the model's)."""
    p_full = observation.matrix(layout)
    std_full = observation.noise_std(layout)
    lam = prior.variances_
    k = len(lam)
    out_a, out_b, out_ml = [], [], []
    for index, (y, seen) in enumerate(zip(values, mask)):
        p = p_full[seen]
        std = (std_full if noise is None else noise[index])[seen]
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
    from bayesmotion.plugins.deepmimic import DeepMimicConfig, DeepMimicSource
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


# --- the batched product: chunks, float32, the finite check, mixture weights ----------------

def mixed_problem(seed=11, n=40):
    """Per-segment missing values and noise levels: many patterns, several chunks."""
    prior, x = fitted_prior(seed=seed, n=120)
    obs = ortho(noise_std=0.04, missing_fraction=0.2)
    rng = np.random.default_rng(seed + 1)
    batch = obs.simulate(x[:n], LAYOUT, rng)
    noise = np.where(rng.random(batch.values.shape) < 0.5, 0.04, 0.08)
    return prior, obs, ObservationBatch(batch.values, batch.mask, noise)


@pytest.mark.parametrize("chunk", [1, 7, 10_000])
def test_chunks_give_the_unchunked_estimates(chunk):
    prior, obs, batch = mixed_problem()
    whole = solver(chunk_segments=10_000).solve(prior, obs, batch, LAYOUT)
    chunked = solver(chunk_segments=chunk).solve(prior, obs, batch, LAYOUT)
    # The same gains applied to the same rows: only the BLAS's summation order may differ.
    np.testing.assert_allclose(chunked.coeffs, whole.coeffs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(chunked.alternatives["likelihood_only"],
                               whole.alternatives["likelihood_only"], rtol=1e-12, atol=1e-12)


def test_float32_is_within_its_rounding_of_float64():
    prior, x = fitted_prior(seed=12, n=200)
    obs = ortho(noise_std=0.05)
    batch64 = obs.simulate(x, LAYOUT, np.random.default_rng(13))
    batch32 = ObservationBatch(batch64.values.astype(np.float32), batch64.mask)
    assert batch32.values.dtype == np.float32          # kept, not promoted
    exact = solver(likelihood_only=False).solve(prior, obs, batch64, LAYOUT)
    rounded = solver(likelihood_only=False, precision="float32").solve(prior, obs, batch32,
                                                                          LAYOUT)
    assert rounded.coeffs.dtype == np.float64 and rounded.info["precision"] == "float32"
    # Rounding the values and the gain to float32 and summing R products in float32 errs by
    # at most (R + 2) eps32 |y| @ |G^T| per coefficient (a standard dot-product bound).
    projection = obs.matrix(LAYOUT)
    design = projection @ prior.basis_
    gain = linear_gaussian_gain(design, prior.variances_, obs.noise_std(LAYOUT) ** 2)
    bound = (design.shape[0] + 2) * np.finfo(np.float32).eps * (np.abs(batch64.values)
                                                                @ np.abs(gain).T)
    error = np.abs(rounded.coeffs - exact.coeffs)
    assert (error <= bound).all()
    assert error.max() > 0                                  # it really ran in float32


def linear_gaussian_gain(design, variances, noise_var):
    from bayesmotion.inference.linear_gaussian import posterior
    return posterior(design, variances, noise_var).gain


@pytest.mark.parametrize("form", ["covariance", "information"])
@pytest.mark.parametrize("shared_masks", [True, False])
def test_segments_that_share_a_mask_but_not_their_noise_get_their_own_gain(form,
                                                                          shared_masks):
    """Springs each carry their own std, so two segments with the same missing values may
    still weigh them differently: the batched solve must group by mask and noise, and
    agree with the dense per-segment posterior. Sensitivity: using the first segment's
    noise for every segment of its mask moves the estimates by 10% of their scale or
    more, far beyond RTOL."""
    prior, x = fitted_prior()
    obs = ortho(noise_std=0.05, missing_fraction=0.0 if shared_masks else 0.3)
    simulated = obs.simulate(x[:40], LAYOUT, np.random.default_rng(21))
    noise = np.random.default_rng(22).uniform(0.01, 0.3, size=simulated.values.shape)
    batch = ObservationBatch(simulated.values, simulated.mask, noise)
    solution = solver(form=GainForm(form)).solve(prior, obs, batch, LAYOUT)
    dense, _, _ = dense_reference(prior, obs, LAYOUT, batch.values, batch.mask, noise)
    scale = np.abs(dense).max()
    np.testing.assert_allclose(solution.coeffs, dense, rtol=RTOL, atol=RTOL * scale)
    first_of_mask = {}
    for row, seen in enumerate(batch.mask):
        first_of_mask.setdefault(seen.tobytes(), row)
    shared = np.array([noise[first_of_mask[seen.tobytes()]] for seen in batch.mask])
    wrong, _, _ = dense_reference(prior, obs, LAYOUT, batch.values, batch.mask, shared)
    if shared_masks:
        assert np.abs(wrong - dense).max() > 0.1 * scale


def test_nan_in_a_late_chunk_is_refused_naming_the_segment():
    prior, obs, batch = mixed_problem()
    values = batch.values.copy()
    row, col = 33, int(np.flatnonzero(batch.mask[33])[2])
    values[row, col] = np.inf
    with pytest.raises(ObservationError, match=f"segment {row}, row {col}"):
        solver(chunk_segments=8).solve(prior, obs, ObservationBatch(values, batch.mask,
                                                                    batch.noise_std), LAYOUT)


@pytest.mark.parametrize("chunk", [0, -3])
def test_chunk_size_must_be_positive(chunk):
    with pytest.raises(ConfigError, match="solver.chunk_segments"):
        solver(chunk_segments=chunk)


def mixture_problem():
    from bayesmotion.plugins.gmm import GmmConfig, GmmPrior
    rng = np.random.default_rng(14)
    base = rng.normal(size=(300, LAYOUT.dim)) * np.linspace(1.0, 0.1, LAYOUT.dim)
    x = np.concatenate([base[:150] + 1.5, base[150:] - 1.5])   # two clusters
    prior = GmmPrior(GmmConfig(plugin="gmm", n_components=6, mixture_components=2)).fit(
        x, np.random.default_rng(0))
    return prior, x


def explicit_mixture_mean(prior, obs, batch):
    """Per segment: each component's posterior mean and marginal likelihood of the observed
    values (the R x R Gaussian written out), weighted."""
    mixture = prior.gaussian_mixture()
    projection = obs.matrix(LAYOUT)
    noise = obs.batch_noise_std(batch, LAYOUT)
    out = []
    for values, seen, std in zip(batch.values, batch.mask, noise):
        a = projection[seen] @ prior.basis_
        logs, means = [], []
        for w, mu, cov in zip(mixture.weights, mixture.means, mixture.covariances):
            predicted = projection[seen] @ (prior.mean_ + prior.basis_ @ mu)
            cov_y = a @ cov @ a.T + np.diag(std[seen] ** 2)
            r = values[seen] - predicted
            means.append(mu + cov @ a.T @ np.linalg.solve(cov_y, r))
            logs.append(np.log(w) - 0.5 * (r @ np.linalg.solve(cov_y, r)
                                           + np.linalg.slogdet(2 * np.pi * cov_y)[1]))
        weights = np.exp(np.array(logs) - np.max(logs))
        out.append((weights / weights.sum()) @ np.array(means))
    return np.array(out)


@pytest.mark.parametrize("chunk", [5, 1000])
def test_mixture_weights_from_the_information_equal_the_explicit_evidence(chunk):
    prior, x = mixture_problem()
    obs = ortho(noise_std=0.2, missing_fraction=0.2)
    batch = obs.simulate(x[::10], LAYOUT, np.random.default_rng(15))
    solution = solver(chunk_segments=chunk).solve(prior, obs, batch, LAYOUT)
    expected = explicit_mixture_mean(prior, obs, batch)
    np.testing.assert_allclose(solution.alternatives["mixture_mean"], expected, rtol=RTOL,
                               atol=RTOL * np.abs(expected).max())
    # Not a trivial mixture: some segment's weight is shared between the components.
    assert solution.info["posterior_weight_of_heaviest_component_mean"] < 0.9999


def test_mixture_with_a_noise_free_value_uses_the_explicit_evidence():
    prior, x = mixture_problem()
    obs = ortho(noise_std=0.2)
    batch = obs.simulate(x[::30], LAYOUT, np.random.default_rng(16))
    # Keep fewer values than K so that A Lam A^T + Sigma stays invertible without noise.
    mask = np.zeros_like(batch.mask)
    mask[:, :5] = True
    noise = np.full(batch.values.shape, 0.2)
    noise[:, 0] = 0.0
    exact = ObservationBatch(np.where(mask, batch.values, np.nan), mask, noise)
    solution = solver().solve(prior, obs, exact, LAYOUT)
    expected = explicit_mixture_mean(
        prior, type("Noise", (), {"matrix": obs.matrix,
                                  "batch_noise_std": lambda self, b, l: noise})(), exact)
    np.testing.assert_allclose(solution.alternatives["mixture_mean"], expected, rtol=1e-8,
                               atol=1e-8 * np.abs(expected).max())


def test_likelihood_only_with_noise_free_values_is_the_limit_of_tiny_noise():
    from bayesmotion.inference.linear_gaussian import likelihood_only_matrix
    rng = np.random.default_rng(17)
    design = rng.normal(size=(9, 4))
    noise = np.array([0.0, 0.0, 0.1, 0.2, 0.1, 0.3, 0.1, 0.1, 0.2]) ** 2
    limit = likelihood_only_matrix(design, noise)
    # The weighted estimate with the zero variances replaced by 1e-12 of the others is the
    # limit up to O(1e-12) relative; 1e-8 leaves room for rounding in the SVDs.
    nearly = likelihood_only_matrix(design, np.where(noise == 0, 1e-14, noise))
    np.testing.assert_allclose(limit, nearly, rtol=1e-8, atol=1e-8)
    residuals = rng.normal(size=(3, 9))
    estimate = residuals @ limit
    np.testing.assert_allclose(estimate @ design[:2].T, residuals[:, :2], atol=1e-12)
    # Without zeros it is the weighted pseudo-inverse, as before.
    scale = 1 / np.sqrt(noise[2:])
    np.testing.assert_allclose(likelihood_only_matrix(design[2:], noise[2:]),
                               (np.linalg.pinv(design[2:] * scale[:, None]) * scale).T,
                               rtol=1e-12, atol=1e-12)
