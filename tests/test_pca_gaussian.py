"""Prior ``pca_gaussian``: the SVD basis, variances s^2 / (N - 1), the choice of K, the
density, sampling, and the errors for a K the data cannot support."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from bayesmotion.errors import ConfigError
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def prior(**options) -> PcaGaussianPrior:
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", **options))


def training(seed=0, n=60, dim=30, rank=None):
    """Segments with distinct variances per direction (and an exact rank when asked)."""
    rng = np.random.default_rng(seed)
    if rank is None:
        x = rng.normal(size=(n, dim)) * np.linspace(3.0, 0.2, dim)
    else:
        x = rng.normal(size=(n, rank)) @ rng.normal(size=(rank, dim))
    return x + rng.normal(size=dim) * 5.0


@pytest.fixture(scope="module")
def deepmimic_segments():
    from bayesmotion.plugins.deepmimic import DeepMimicConfig, DeepMimicSource
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic",
                                            clips=["walk", "run", "jump"])).load(20.0)
    clips = augment_by_rotation(clips, [0.0, 90.0])
    return cut_segments(clips, 10, 5)


def test_fit_returns_self_with_orthonormal_basis_and_sample_variances():
    x = training()
    p = prior(n_components=8)
    assert p.fit(x) is p
    assert p.basis_.shape == (30, 8) and p.variances_.shape == (8,) and p.n_components == 8
    np.testing.assert_allclose(p.mean_, x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(p.basis_.T @ p.basis_, np.eye(8), atol=1e-12)
    s = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    np.testing.assert_allclose(p.variances_, s[:8] ** 2 / (60 - 1), rtol=1e-12)
    np.testing.assert_allclose(p.singular_values_, s, rtol=1e-12)
    # The variances are the (unbiased) sample variances of the training coefficients, the
    # coefficients are uncorrelated, and the variances are in decreasing order.
    coeffs = p.encode(x)
    np.testing.assert_allclose(np.var(coeffs, axis=0, ddof=1), p.variances_, rtol=1e-10)
    cov = np.cov(coeffs, rowvar=False)
    np.testing.assert_allclose(cov - np.diag(np.diag(cov)), 0.0, atol=1e-10 * cov.max())
    assert np.all(np.diff(p.variances_) <= 0)
    np.testing.assert_allclose(p.explained_variance_ratio_.sum(), 1.0, rtol=1e-12)


def test_reconstruction_with_k_equal_to_rank_is_exact():
    x = training(seed=1, n=25, dim=30, rank=5)
    p = prior(n_components=5).fit(x)
    np.testing.assert_allclose(p.decode(p.encode(x)), x, atol=1e-9)
    # One mode fewer loses the smallest mode's share exactly.
    q = prior(n_components=4).fit(x)
    lost = np.sum((q.decode(q.encode(x)) - x) ** 2)
    assert lost == pytest.approx(p.singular_values_[4] ** 2, rel=1e-8)


def test_k_more_than_the_rank_names_prior_n_components():
    x = training(seed=1, n=25, dim=30, rank=5)
    with pytest.raises(ConfigError, match="prior.n_components") as info:
        prior(n_components=6).fit(x)
    assert info.value.key == "prior.n_components"
    assert "rank 5" in str(info.value)
    # N segments centred on their mean have rank at most N - 1.
    few = training(seed=2, n=6, dim=30)
    prior(n_components=5).fit(few)
    with pytest.raises(ConfigError, match="prior.n_components"):
        prior(n_components=6).fit(few)


@pytest.mark.parametrize("options, key", [
    ({"n_components": 0}, "prior.n_components"),
    ({"n_components": None}, "prior.n_components"),
    ({"explained_variance": 0.0}, "prior.explained_variance"),
    ({"explained_variance": 1.5}, "prior.explained_variance"),
])
def test_bad_k_options_name_their_key(options, key):
    with pytest.raises(ConfigError) as info:
        prior(**options).fit(training())
    assert info.value.key == key and key in str(info.value)


def test_fewer_than_two_segments_is_refused():
    with pytest.raises(ConfigError, match="at least 2"):
        prior(n_components=1).fit(training()[:1])


def test_explained_variance_gives_the_smallest_k_reaching_the_fraction():
    x = training(seed=3)
    ratio = prior(n_components=1).fit(x).explained_variance_ratio_
    cumulative = np.cumsum(ratio)
    for k in (1, 2, 5, 13):
        # Just above the share of k - 1 modes needs k; exactly the share of k modes too.
        low = cumulative[k - 2] if k > 1 else 0.0
        for fraction in (low + 1e-9, 0.5 * (low + cumulative[k - 1]), cumulative[k - 1]):
            p = prior(n_components=None, explained_variance=float(fraction)).fit(x)
            assert p.n_components == k, (k, fraction)
            assert ratio[:p.n_components].sum() >= fraction - 1e-12
    assert prior(explained_variance=1.0).fit(x).n_components == 30
    # explained_variance, when set, wins over n_components.
    assert prior(n_components=3, explained_variance=float(cumulative[6])).fit(
        x).n_components == 7


def test_explained_variance_never_exceeds_the_rank():
    x = training(seed=4, n=20, dim=30, rank=3)
    assert prior(explained_variance=1.0).fit(x).n_components == 3


def test_log_density_is_the_multivariate_normal():
    p = prior(n_components=6).fit(training(seed=5))
    coeffs = np.random.default_rng(0).normal(size=(9, 6)) * 2.0
    expected = scipy.stats.multivariate_normal(np.zeros(6), np.diag(p.variances_)).logpdf(coeffs)
    np.testing.assert_allclose(p.log_density(coeffs), expected, rtol=1e-12)
    np.testing.assert_allclose(p.log_density(coeffs[0]), expected[:1], rtol=1e-12)


def test_samples_have_the_prior_moments_and_repeat_with_the_seed():
    p = prior(n_components=5).fit(training(seed=6))
    n = 20000
    draws = p.sample(n, np.random.default_rng(42))
    assert draws.shape == (n, 5)
    # The sample variance of n Gaussian draws has relative standard error sqrt(2 / n)
    # (0.01 here): 5 standard errors is a bound a correct sampler breaks ~1 in 10^6 times.
    np.testing.assert_allclose(draws.var(axis=0, ddof=1), p.variances_, rtol=5 * np.sqrt(2 / n))
    # Means: standard error sqrt(var / n); correlations: standard error 1 / sqrt(n).
    assert np.all(np.abs(draws.mean(axis=0)) < 5 * np.sqrt(p.variances_ / n))
    corr = np.corrcoef(draws, rowvar=False)
    assert np.max(np.abs(corr - np.eye(5))) < 5 / np.sqrt(n)
    np.testing.assert_array_equal(p.sample(50, np.random.default_rng(7)),
                                  p.sample(50, np.random.default_rng(7)))
    assert not np.array_equal(p.sample(50, np.random.default_rng(7)),
                              p.sample(50, np.random.default_rng(8)))


def test_gaussian_mixture_is_one_component_with_the_variances():
    p = prior(n_components=4).fit(training(seed=7))
    mix = p.gaussian_mixture()
    np.testing.assert_array_equal(mix.weights, [1.0])
    np.testing.assert_array_equal(mix.means, np.zeros((1, 4)))
    np.testing.assert_array_equal(mix.covariances, np.diag(p.variances_)[None])


def test_fit_on_deepmimic_segments(deepmimic_segments):
    x = deepmimic_segments.segments
    n, dim = x.shape
    assert dim == 10 * 18 * 3 and n >= 20
    rank = np.linalg.matrix_rank(x - x.mean(axis=0))
    p = prior(n_components=rank).fit(x)
    np.testing.assert_allclose(p.basis_.T @ p.basis_, np.eye(rank), atol=1e-10)
    np.testing.assert_allclose(np.var(p.encode(x), axis=0, ddof=1), p.variances_, rtol=1e-8)
    # Markers are within metres; an exact reconstruction leaves only rounding (~1e-13 m).
    np.testing.assert_allclose(p.decode(p.encode(x)), x, atol=1e-9)
    with pytest.raises(ConfigError, match="prior.n_components"):
        prior(n_components=rank + 1).fit(x)


def test_degenerate_training_data_with_explained_variance_is_refused():
    identical = np.ones((5, 6))
    with pytest.raises(ConfigError):
        prior(n_components=None, explained_variance=0.9).fit(identical)


# Probabilistic PCA (residual=true). Both sides are exact float64 formulas on 30-dimensional
# problems; 1e-9 relative is rounding with room, while a wrong sigma^2 (the mean over the
# kept directions, or over the data's rank only) moves the covariance by 1e-2 or more.
def test_residual_is_tipping_and_bishops_maximum_likelihood_covariance():
    x = training(n=60, dim=30)
    k = 5
    p = prior(n_components=k, residual=True).fit(x)
    assert p.basis_.shape == (30, 30)
    np.testing.assert_allclose(p.basis_.T @ p.basis_, np.eye(30), atol=1e-10)
    covariance = p.basis_ @ np.diag(p.variances_) @ p.basis_.T
    eigenvalues, vectors = np.linalg.eigh(np.cov(x, rowvar=False))
    eigenvalues, vectors = eigenvalues[::-1], vectors[:, ::-1]
    sigma2 = eigenvalues[k:].mean()
    w = vectors[:, :k] * np.sqrt(eigenvalues[:k] - sigma2)
    np.testing.assert_allclose(covariance, w @ w.T + sigma2 * np.eye(30), rtol=1e-9,
                               atol=1e-9 * eigenvalues[0])
    assert p.learnt_arrays()["residual_variance"][0] == pytest.approx(sigma2, rel=1e-9)
    # The density of the coefficients is the full Gaussian's of the segments.
    coeffs = p.encode(x[:5])
    reference = scipy.stats.multivariate_normal(p.mean_, w @ w.T + sigma2 * np.eye(30))
    np.testing.assert_allclose(p.log_density(coeffs), reference.logpdf(x[:5]), rtol=1e-9)


def test_residual_below_the_data_rank_averages_over_every_direction_left():
    x = training(n=12, dim=30)          # rank 11 < 30: the last 19 eigenvalues are zero
    p = prior(n_components=4, residual=True).fit(x)
    eigenvalues = np.sort(np.linalg.eigvalsh(np.cov(x, rowvar=False)))[::-1]
    assert p.residual_variance_ == pytest.approx(eigenvalues[4:].sum() / 26, rel=1e-9)


def test_the_closed_form_with_a_residual_is_the_full_gaussians_posterior_mean():
    from bayesmotion.interfaces import ObservationBatch
    from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver
    from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
    from bayesmotion.segments.cutting import SegmentLayout

    layout = SegmentLayout(2, ("a", "b", "c", "d", "e"))
    x = training(n=40, dim=layout.dim)
    p = prior(n_components=3, residual=True).fit(x)
    camera = OrthographicObservation(OrthographicConfig(plugin="orthographic",
                                                        noise_std=0.05))
    values = camera.predict(x[:4], layout) + 0.05
    batch = ObservationBatch(values, np.ones_like(values, dtype=bool))
    solution = ClosedFormSolver(ClosedFormConfig(plugin="closed_form")).solve(
        p, camera, batch, layout)
    a = camera.matrix(layout)
    covariance = p.basis_ @ np.diag(p.variances_) @ p.basis_.T
    gain = covariance @ a.T @ np.linalg.inv(a @ covariance @ a.T + 0.05 ** 2 * np.eye(len(a)))
    expected = p.mean_ + (values - p.mean_ @ a.T) @ gain.T
    np.testing.assert_allclose(p.decode(solution.coeffs), expected, rtol=1e-9, atol=1e-9)
    # Without the residual the unseen depth follows the K modes alone: a different answer.
    plain = prior(n_components=3).fit(x)
    alone = ClosedFormSolver(ClosedFormConfig(plugin="closed_form")).solve(
        plain, camera, batch, layout)
    assert np.abs(plain.decode(alone.coeffs) - expected).max() > 1e-3
