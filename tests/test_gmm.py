"""Prior ``gmm``: the mixture density against scikit-learn and scipy, the analytic and CasADi
gradients, recovery of known clusters, sampling moments, the one-component limit, BIC
selection, determinism and config errors."""

from __future__ import annotations

import casadi
import numpy as np
import pytest
import scipy.stats
import threadpoolctl
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError
from scipy.special import logsumexp
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from bayesmotion.errors import ConfigError
from bayesmotion.interfaces import GaussianMixture
from bayesmotion.plugins.gmm import (
    CovarianceType,
    GmmConfig,
    GmmPrior,
    MixtureEstimate,
    bayesmotion_plugins,
)
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior

DIM = 6


@pytest.fixture(autouse=True, scope="module")
def single_blas_thread():
    """These matrices are tiny: multi-threaded BLAS only adds overhead, and on a loaded
    machine it made this module several times slower."""
    with threadpoolctl.threadpool_limits(limits=1):
        yield


def prior(**options) -> GmmPrior:
    return GmmPrior(GmmConfig(plugin="gmm", **options))


def anisotropic(seed=0, n=300, dim=DIM):
    """Segments whose PCA modes have very different scales (a motion basis's spectrum)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, dim)) * np.geomspace(5.0, 0.01, dim)
    # A curved (non-Gaussian) structure, so several components are meaningfully different.
    x[:, 1] += 0.3 * x[:, 0] ** 2 / 5.0
    return x + rng.normal(size=dim)


CLUSTER_WEIGHT = 0.3
CLUSTER_MEANS = np.array([[-10.0, 4.0, 0.0, 1.0, 0.0, -2.0],
                          [10.0, -4.0, 2.0, 0.0, 1.0, 2.0]])
CLUSTER_STD = np.array([[1.0, 0.5, 0.3, 0.2, 0.1, 0.05],
                        [0.6, 0.8, 0.2, 0.3, 0.05, 0.1]])


def two_clusters(seed=1, n=600):
    """Two well-separated axis-aligned Gaussian clusters in data space, and the labels."""
    rng = np.random.default_rng(seed)
    labels = (rng.random(n) >= CLUSTER_WEIGHT).astype(int)       # 0 with probability 0.3
    x = CLUSTER_MEANS[labels] + rng.standard_normal((n, DIM)) * CLUSTER_STD[labels]
    return x, labels


def sklearn_reference(p: GmmPrior, segments: np.ndarray, count: int, covariance_type: str):
    """scikit-learn fitted as the plugin documents: on the whitened PCA coefficients."""
    scale = np.sqrt(p.variances_)
    z = p.encode(segments) / scale
    model = SkGaussianMixture(n_components=count, covariance_type=covariance_type,
                              reg_covar=p.config.reg_covar, random_state=p.config.seed,
                              n_init=p.config.n_init, max_iter=p.config.max_iter).fit(z)
    return model, scale


def scipy_log_density(p: GmmPrior, coeffs: np.ndarray) -> np.ndarray:
    terms = [np.log(w) + scipy.stats.multivariate_normal(m, c).logpdf(coeffs)
             for w, m, c in zip(p.weights_, p.means_, p.covariances_)]
    return logsumexp(np.stack(terms, axis=1), axis=1)


def probe_points(p: GmmPrior, segments: np.ndarray, seed=3) -> np.ndarray:
    """Training coefficients, and points well outside the training cloud."""
    rng = np.random.default_rng(seed)
    far = rng.standard_normal((10, p.n_components)) * 3.0 * np.sqrt(p.variances_)
    return np.vstack([p.encode(segments[:20]), far])


@pytest.fixture(scope="module")
def deepmimic_segments():
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
    from bayesmotion.segments.cutting import cut_segments

    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    return cut_segments(clips, 10, 5).segments


@pytest.fixture(scope="module")
def clusters_prior():
    x, labels = two_clusters()
    return prior(n_components=DIM, mixture_components=2).fit(x), x, labels


# ------------------------------------------------------------------ plugin surface
def test_plugin_declaration_and_config_schema():
    assert bayesmotion_plugins() == [GmmPrior]
    assert GmmPrior.name == "gmm" and GmmPrior.kind == "prior"
    assert GmmPrior.capabilities == {"gaussian_mixture", "sampling", "density", "gradient",
                                     "casadi"}
    # Hydra's structured config validates the Enum fields and converts strings.
    node = OmegaConf.structured(GmmConfig(plugin="gmm"))
    merged = OmegaConf.merge(node, {"covariance_type": "diag", "estimate": "mmse"})
    assert merged.covariance_type is CovarianceType.diag
    assert merged.estimate is MixtureEstimate.mmse
    with pytest.raises(ValidationError):
        OmegaConf.merge(node, {"covariance_type": "banana"})
    with pytest.raises(ValidationError):
        OmegaConf.merge(node, {"estimate": "median"})


@pytest.mark.parametrize("covariance_type", [t.value for t in CovarianceType])
def test_state_shapes_and_covariance_structure(covariance_type):
    x = anisotropic()
    p = prior(n_components=DIM, mixture_components=3, covariance_type=covariance_type)
    assert p.fit(x, np.random.default_rng(0)) is p
    c, k = 3, DIM
    assert p.weights_.shape == (c,) and p.means_.shape == (c, k)
    assert p.covariances_.shape == (c, k, k) and p.mixture_components_ == c
    np.testing.assert_allclose(p.weights_.sum(), 1.0, rtol=1e-12)
    np.testing.assert_allclose(p.covariances_, np.swapaxes(p.covariances_, 1, 2), rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(p.covariances_) > 0)
    # The PCA state is the pca_gaussian prior's, so the spectrum figure still works.
    pca = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=k)).fit(x)
    for name in ["mean_", "basis_", "variances_", "singular_values_",
                 "explained_variance_ratio_"]:
        np.testing.assert_array_equal(getattr(p, name), getattr(pca, name))
    off = p.covariances_ * (1 - np.eye(k))
    lam = p.variances_
    if covariance_type == "diag":
        assert np.all(off == 0)
    if covariance_type == "tied":
        np.testing.assert_array_equal(p.covariances_, p.covariances_[[0, 0, 0]])
    if covariance_type == "spherical":
        # Spherical in the whitened space: each component a multiple of diag(lambda).
        assert np.all(off == 0)
        ratios = np.diagonal(p.covariances_, axis1=1, axis2=2) / lam
        np.testing.assert_allclose(ratios, ratios[:, :1] * np.ones(k), rtol=1e-12)
    mixture = p.gaussian_mixture()
    assert isinstance(mixture, GaussianMixture)
    assert mixture.weights is p.weights_ and mixture.means is p.means_
    assert mixture.covariances is p.covariances_


# ------------------------------------------------------------------ density and gradients
@pytest.mark.parametrize("covariance_type", [t.value for t in CovarianceType])
def test_log_density_equals_sklearn_and_scipy(covariance_type):
    x = anisotropic()
    p = prior(n_components=DIM, mixture_components=3, covariance_type=covariance_type).fit(x)
    model, scale = sklearn_reference(p, x, 3, covariance_type)
    coeffs = probe_points(p, x)
    ours = p.log_density(coeffs)
    # Change of variables alpha = sqrt(lambda) z: log p(alpha) = log p_z(z) - sum log sqrt(lam).
    np.testing.assert_allclose(ours, model.score_samples(coeffs / scale) - np.log(scale).sum(),
                               rtol=1e-8)
    np.testing.assert_allclose(ours, scipy_log_density(p, coeffs), rtol=1e-8)
    np.testing.assert_allclose(p.energy(coeffs), -ours, rtol=1e-15)
    # The reported BIC is sklearn's on the whitened data moved to coefficient space.
    np.testing.assert_allclose(p.bic_, [model.bic(p.encode(x) / scale)
                                        + 2 * len(x) * np.log(scale).sum()], rtol=1e-10)


def test_log_density_is_stable_far_from_the_data():
    x = anisotropic()
    p = prior(n_components=DIM, mixture_components=3).fit(x)
    far = np.sqrt(p.variances_) * np.array([[1e3] * DIM, [-1e4] * DIM])
    values = p.log_density(far)
    assert np.all(np.isfinite(values)) and np.all(values < -1e5)
    assert np.all(np.isfinite(p.energy_gradient(far)))


def numerical_gradient(p: GmmPrior, coeffs: np.ndarray) -> np.ndarray:
    steps = 1e-5 * np.sqrt(p.variances_)
    grad = np.empty_like(coeffs)
    for k, h in enumerate(steps):
        e = np.zeros(coeffs.shape[1])
        e[k] = h
        grad[:, k] = (p.energy(coeffs + e) - p.energy(coeffs - e)) / (2 * h)
    return grad


def check_gradients(p: GmmPrior, coeffs: np.ndarray) -> None:
    analytic = p.energy_gradient(coeffs)
    numeric = numerical_gradient(p, coeffs)
    scale = np.linalg.norm(analytic, axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(analytic - numeric),
                                  np.broadcast_to(1e-5 * scale, analytic.shape))

    sym = casadi.SX.sym("alpha", p.n_components, 1)
    energy = p.casadi_energy(sym)
    function = casadi.Function("energy", [sym], [energy, casadi.gradient(energy, sym)])
    for row, expected_energy, expected_grad in zip(coeffs, p.energy(coeffs), analytic):
        value, grad = function(row)
        np.testing.assert_allclose(float(value), expected_energy, rtol=1e-9)
        np.testing.assert_allclose(np.asarray(grad).ravel(), expected_grad, rtol=1e-9,
                                   atol=1e-9 * np.linalg.norm(expected_grad))


@pytest.mark.parametrize("count", [1, 3])
def test_gradient_matches_differences_and_casadi(count):
    x = anisotropic()
    p = prior(n_components=DIM, mixture_components=count).fit(x)
    check_gradients(p, probe_points(p, x))


def test_on_the_embedded_deepmimic_data(deepmimic_segments):
    segs = deepmimic_segments
    p = prior(n_components=8, mixture_components=3).fit(segs, np.random.default_rng(0))
    assert p.converged_
    model, scale = sklearn_reference(p, segs, 3, "full")
    coeffs = probe_points(p, segs)
    ours = p.log_density(coeffs)
    np.testing.assert_allclose(ours, model.score_samples(coeffs / scale) - np.log(scale).sum(),
                               rtol=1e-8)
    np.testing.assert_allclose(ours, scipy_log_density(p, coeffs), rtol=1e-8)
    check_gradients(p, coeffs)
    # Segments decode from the basis as with pca_gaussian; a draw is a plausible segment.
    draws = p.sample(5, np.random.default_rng(1))
    assert p.decode(draws).shape == (5, segs.shape[1])


# ------------------------------------------------------------------ recovery and sampling
def test_two_separated_clusters_are_recovered(clusters_prior):
    p, x, labels = clusters_prior
    n = len(x)
    # Match components to clusters by the first data coordinate of their decoded means.
    order = np.argsort(p.decode(p.means_)[:, 0])
    weights, means = p.weights_[order], p.decode(p.means_)[order]
    # Weight: binomial standard error of the true 0.3; means: standard error of the mean.
    se_weight = np.sqrt(CLUSTER_WEIGHT * (1 - CLUSTER_WEIGHT) / n)
    assert abs(weights[0] - CLUSTER_WEIGHT) < 5 * se_weight
    counts = np.bincount(labels, minlength=2)
    np.testing.assert_allclose(weights, counts / n, atol=1e-6)  # separated: hard assignment
    se_means = CLUSTER_STD / np.sqrt(counts)[:, None]
    np.testing.assert_array_less(np.abs(means - CLUSTER_MEANS), 5 * se_means)
    # Responsibilities are hard and follow the labels.
    resp = p.responsibilities(p.encode(x))[:, order]
    np.testing.assert_array_equal(resp.argmax(axis=1), labels)


def test_sampling_matches_mixture_moments(clusters_prior):
    p = clusters_prior[0]
    n = 20000
    draws = p.sample(n, np.random.default_rng(7))
    assert draws.shape == (n, DIM)
    mean = p.weights_ @ p.means_
    second = np.einsum("c,cij->ij", p.weights_,
                       p.covariances_ + np.einsum("ci,cj->cij", p.means_, p.means_))
    cov = second - np.outer(mean, mean)
    se_mean = np.sqrt(np.diag(cov) / n)
    np.testing.assert_array_less(np.abs(draws.mean(axis=0) - mean), 5 * se_mean)
    centred = draws - mean
    products = np.einsum("ni,nj->nij", centred, centred)
    se_cov = products.std(axis=0) / np.sqrt(n)
    np.testing.assert_array_less(np.abs(products.mean(axis=0) - cov), 5 * se_cov + 1e-300)
    # Component frequencies follow the weights.
    labels = p.responsibilities(draws).argmax(axis=1)
    se_weight = np.sqrt(p.weights_ * (1 - p.weights_) / n)
    np.testing.assert_array_less(np.abs(np.bincount(labels, minlength=2) / n - p.weights_),
                                 5 * se_weight)


def test_same_seed_same_fit_and_draws():
    x = anisotropic()
    a = prior(n_components=DIM, mixture_components=3, seed=4).fit(x, np.random.default_rng(0))
    b = prior(n_components=DIM, mixture_components=3, seed=4).fit(x, np.random.default_rng(9))
    for name in ["weights_", "means_", "covariances_"]:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.sample(50, np.random.default_rng(2)),
                                  b.sample(50, np.random.default_rng(2)))
    assert not np.array_equal(a.sample(50, np.random.default_rng(2)),
                              a.sample(50, np.random.default_rng(3)))


# ------------------------------------------------------------------ one component, BIC
@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_one_component_is_the_sample_gaussian_of_the_coefficients(covariance_type):
    x = anisotropic(n=200)
    reg = 1e-6
    p = prior(n_components=DIM, mixture_components=1, covariance_type=covariance_type,
              reg_covar=reg).fit(x)
    coeffs = p.encode(x)
    n, lam = len(x), p.variances_
    # EM's maximum-likelihood covariance (ddof=0) plus reg_covar relative to each variance.
    sample_cov = np.cov(coeffs, rowvar=False, ddof=0) + reg * np.diag(lam)
    np.testing.assert_allclose(p.weights_, [1.0])
    np.testing.assert_allclose(p.means_[0], 0.0, atol=1e-10 * np.sqrt(lam[0]))
    probe = probe_points(p, x)
    np.testing.assert_allclose(
        p.log_density(probe),
        scipy.stats.multivariate_normal(np.zeros(DIM), sample_cov).logpdf(probe), rtol=1e-8)
    # PCA coefficients are uncorrelated over the training set, so even the full fit is the
    # pca_gaussian prior's diagonal, rescaled to ddof=0 and raised by reg_covar.
    cov = p.covariances_[0]
    np.testing.assert_allclose(cov * (1 - np.eye(DIM)), 0.0,
                               atol=1e-10 * np.sqrt(np.outer(lam, lam)).max())
    np.testing.assert_allclose(np.diag(cov), lam * ((n - 1) / n + reg), rtol=1e-9)
    pca = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=DIM)).fit(x)
    np.testing.assert_allclose(np.diag(cov) / pca.variances_, (n - 1) / n + reg, rtol=1e-9)


def test_bic_selects_two_components_on_two_clusters():
    x, _ = two_clusters(n=400)
    p = prior(n_components=DIM, select_by_bic=True, max_mixture_components=4).fit(x)
    assert p.mixture_components_ == 2 and p.weights_.shape == (2,)
    assert p.bic_.shape == (4,) and np.all(np.isfinite(p.bic_))
    assert int(np.argmin(p.bic_)) == 1
    # A one-component Gaussian is much worse on two separated clusters.
    assert p.bic_[0] - p.bic_[1] > 100


# ------------------------------------------------------------------ config errors
@pytest.mark.parametrize("options, key", [
    ({"mixture_components": 0}, "prior.mixture_components"),
    ({"mixture_components": 31}, "prior.mixture_components"),
    ({"select_by_bic": True, "max_mixture_components": 0}, "prior.max_mixture_components"),
    ({"select_by_bic": True, "max_mixture_components": 31}, "prior.max_mixture_components"),
    ({"covariance_type": "banana"}, "prior.covariance_type"),
    ({"estimate": "median"}, "prior.estimate"),
    ({"reg_covar": -1e-3}, "prior.reg_covar"),
    ({"n_init": 0}, "prior.n_init"),
    ({"max_iter": 0}, "prior.max_iter"),
    ({"n_components": 40}, "prior.n_components"),
    ({"n_components": None}, "prior.n_components"),
    ({"explained_variance": 1.5}, "prior.explained_variance"),
])
def test_bad_configs_name_the_key(options, key):
    x = anisotropic(n=30)
    options = {"n_components": DIM, "mixture_components": 2, **options}
    with pytest.raises(ConfigError) as info:
        prior(**options).fit(x)
    assert info.value.key == key and key in str(info.value)


def test_a_singular_component_without_reg_covar_names_the_key():
    # reg_covar=0 is in range, yet a component on a few repeated segments is singular:
    # scikit-learn's error becomes one line naming what to change
    x = np.repeat(anisotropic(n=12), 4, axis=0)
    with pytest.raises(ConfigError) as info:
        prior(n_components=DIM, mixture_components=3, reg_covar=0.0).fit(x)
    assert info.value.key == "prior.reg_covar" and "some covariance is singular; raise " \
        "reg_covar" in str(info.value)


def test_string_options_from_python_are_accepted():
    x = anisotropic()
    p = prior(n_components=DIM, mixture_components=2, covariance_type="tied",
              estimate="mmse").fit(x)
    assert p.covariances_.shape == (2, DIM, DIM)


def test_the_learnt_arrays_and_the_requested_estimate_come_through_the_interface():
    """What the outputs and solvers read from a mixture prior is asked of it: the learnt
    arrays (checked finite, written to results.json) and the point estimate its config asks
    for, carried by its Gaussian mixture."""
    rng = np.random.default_rng(3)
    segments = rng.standard_normal((200, 12)) @ rng.standard_normal((12, 12))
    for estimate in ("map", "mmse"):
        p = GmmPrior(GmmConfig(plugin="gmm", n_components=4, mixture_components=2,
                               estimate=estimate)).fit(segments)
        assert p.gaussian_mixture().estimate == estimate
    learnt = p.learnt_arrays()
    assert set(learnt) == {"variances", "singular_values", "mixture_weights", "bic"}
    np.testing.assert_array_equal(learnt["variances"], p.variances_)
    np.testing.assert_allclose(learnt["mixture_weights"].sum(), 1.0)
    assert learnt["singular_values"].shape == (12,)
