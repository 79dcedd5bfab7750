"""The exact linear-Gaussian posterior (paper Eq. 5 and 6) against independent dense
computations: conditioning the joint Gaussian of (alpha, r) with explicit inverses, and the
MAP as a stacked least-squares problem."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.inference import linear_gaussian
from bayesmotion.inference.linear_gaussian import (
    choose_form,
    likelihood_only,
    log10_volume_ratio,
    posterior,
)

# Relative tolerance between two exact formulas in float64 on well-conditioned problems of
# size ~ 10-100: rounding is ~1e-16 times the condition number (< 1e4 here), so 1e-10 is far
# above rounding and far below any real difference.
RTOL = 1e-10


def problem(rng, n_obs=24, k=6, per_row_noise=False):
    design = rng.normal(size=(n_obs, k))
    lam = np.sort(rng.uniform(0.2, 3.0, size=k))[::-1]
    noise_std = rng.uniform(0.3, 1.5, size=n_obs) if per_row_noise else np.full(n_obs, 0.7)
    return design, lam, noise_std


def dense_conditioning(design, lam, noise_std, r):
    """Mean and covariance of alpha | r from the joint Gaussian of (alpha, r), explicit inv.

    (alpha, r) = B (alpha, e) with B = [[I, 0], [A, I]] and (alpha, e) ~ N(0, diag(Lam, S)).
    """
    k, n = design.shape[1], design.shape[0]
    b = np.block([[np.eye(k), np.zeros((k, n))], [design, np.eye(n)]])
    joint = b @ np.diag(np.concatenate([lam, noise_std**2])) @ b.T
    s_aa, s_ar, s_rr = joint[:k, :k], joint[:k, k:], joint[k:, k:]
    inv_rr = np.linalg.inv(s_rr)
    return s_ar @ inv_rr @ r, s_aa - s_ar @ inv_rr @ s_ar.T


def stacked_lstsq(design, lam, noise_std, r):
    """argmin |(r - A a) / sigma|^2 + a^T Lam^-1 a as one least-squares problem."""
    k = design.shape[1]
    lhs = np.vstack([design / noise_std[:, None], np.diag(1.0 / np.sqrt(lam))])
    rhs = np.concatenate([r / noise_std, np.zeros(k)])
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


@pytest.mark.parametrize("per_row_noise", [False, True])
@pytest.mark.parametrize("form", ["covariance", "information"])
def test_posterior_matches_dense_conditioning_and_lstsq(form, per_row_noise):
    rng = np.random.default_rng(11)
    design, lam, noise_std = problem(rng, per_row_noise=per_row_noise)
    post = posterior(design, lam, noise_std**2, form=form)
    assert post.form == form
    for _ in range(5):
        r = rng.normal(size=design.shape[0]) * 2.0
        mean_dense, cov_dense = dense_conditioning(design, lam, noise_std, r)
        np.testing.assert_allclose(post.gain @ r, mean_dense, rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(post.gain @ r, stacked_lstsq(design, lam, noise_std, r),
                                   rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(post.covariance, cov_dense, rtol=RTOL, atol=1e-13)
    # The posterior variance is smaller than the prior's in every mode, and symmetric.
    assert np.all(np.diag(post.covariance) < lam)
    np.testing.assert_array_equal(post.covariance, post.covariance.T)


def test_covariance_and_information_forms_agree_also_for_a_full_prior_covariance():
    rng = np.random.default_rng(2)
    design, _, noise_std = problem(rng, n_obs=15, k=8, per_row_noise=True)
    root = rng.normal(size=(8, 8))
    lam = root @ root.T + 0.5 * np.eye(8)
    cov = posterior(design, lam, noise_std**2, form="covariance")
    info = posterior(design, lam, noise_std**2, form="information")
    np.testing.assert_allclose(cov.gain, info.gain, rtol=RTOL, atol=1e-13)
    np.testing.assert_allclose(cov.covariance, info.covariance, rtol=RTOL, atol=1e-13)
    # Information form directly: Q = (Lam^-1 + A^T S^-1 A)^-1.
    q = np.linalg.inv(np.linalg.inv(lam) + design.T @ np.diag(noise_std**-2) @ design)
    np.testing.assert_allclose(info.covariance, q, rtol=RTOL, atol=1e-13)
    # A diagonal given as a vector or as a matrix is the same prior.
    d = np.diag(lam).copy()
    np.testing.assert_allclose(posterior(design, d, 0.3, "information").gain,
                               posterior(design, np.diag(d), 0.3, "information").gain,
                               rtol=RTOL)


def test_scalar_noise_broadcasts():
    rng = np.random.default_rng(3)
    design, lam, _ = problem(rng)
    a = posterior(design, lam, 0.25)
    b = posterior(design, lam, np.full(design.shape[0], 0.25))
    np.testing.assert_allclose(a.gain, b.gain, rtol=1e-14)


def test_choose_form_takes_the_smaller_system():
    assert choose_form(5, 20) == "information"
    assert choose_form(20, 5) == "covariance"
    assert choose_form(20, 5, "information") == "information"
    with pytest.raises(ValueError, match="unknown form"):
        choose_form(5, 5, "cholesky")
    with pytest.raises(ValueError, match="unknown form"):
        posterior(np.eye(3), np.ones(3), 1.0, form="dense")


def test_no_observations_leave_the_prior_unchanged():
    lam = np.array([2.0, 1.0, 0.5])
    for form in ("auto", "covariance", "information"):
        post = posterior(np.zeros((0, 3)), lam, np.zeros(0), form)
        assert post.gain.shape == (3, 0)
        np.testing.assert_allclose(post.covariance, np.diag(lam))


def test_log10_volume_ratio_against_determinants():
    rng = np.random.default_rng(4)
    design, lam, noise_std = problem(rng, n_obs=10, k=4, per_row_noise=True)
    q = posterior(design, lam, noise_std**2).covariance
    expected = 0.5 * np.log10(np.linalg.det(q) / np.prod(lam))
    assert log10_volume_ratio(lam, q) == pytest.approx(expected, rel=1e-10)
    assert log10_volume_ratio(np.diag(lam), q) == pytest.approx(expected, rel=1e-10)
    assert expected < 0      # observing shrinks the volume
    # Known value: Q = Lam / 100 in K = 4 dimensions -> sqrt(1e-8) -> -4.
    assert log10_volume_ratio(lam, np.diag(lam) / 100) == pytest.approx(-4.0, abs=1e-12)


def test_likelihood_only_is_least_squares():
    rng = np.random.default_rng(5)
    design = rng.normal(size=(20, 5))
    residuals = rng.normal(size=(7, 20))
    ml = likelihood_only(design, residuals)
    assert ml.shape == (7, 5)
    for r, estimate in zip(residuals, ml):
        np.testing.assert_allclose(estimate, np.linalg.lstsq(design, r, rcond=None)[0],
                                   rtol=1e-10, atol=1e-12)
    # Equal noise of any level gives the same estimate; unequal noise weights the rows.
    np.testing.assert_allclose(likelihood_only(design, residuals, 0.01), ml, rtol=1e-10)
    var = rng.uniform(0.1, 2.0, size=20)
    weighted = likelihood_only(design, residuals, var)
    w = 1.0 / np.sqrt(var)
    for r, estimate in zip(residuals, weighted):
        expected = np.linalg.lstsq(design * w[:, None], r * w, rcond=None)[0]
        np.testing.assert_allclose(estimate, expected, rtol=1e-10, atol=1e-12)
    assert not np.allclose(weighted, ml)


def test_likelihood_only_is_the_posterior_mean_as_the_prior_widens():
    rng = np.random.default_rng(6)
    design, _, noise_std = problem(rng, n_obs=12, k=3)
    r = rng.normal(size=12)
    # With Lam = 1e8 I the prior term is 1e-8 of the data term: the MAP moves by ~1e-8.
    wide = posterior(design, np.full(3, 1e8), noise_std**2).gain @ r
    np.testing.assert_allclose(wide, likelihood_only(design, r[None])[0], rtol=1e-6)
    assert linear_gaussian.FORMS == ("auto", "covariance", "information")


def test_information_form_accepts_a_list_of_prior_variances():
    design = np.eye(2)
    info = posterior(design, [1.0, 2.0], 0.1, "information")
    cov = posterior(design, [1.0, 2.0], 0.1, "covariance")
    np.testing.assert_allclose(info.gain, cov.gain, rtol=RTOL)


@pytest.mark.parametrize("diagonal", [True, False])
def test_log_evidence_is_the_gaussian_log_density_of_the_innovations(diagonal):
    """Against scipy's multivariate normal: the normalising constant counts too, since
    components with different numbers of observed values are compared by it."""
    from scipy.stats import multivariate_normal

    from bayesmotion.inference.linear_gaussian import log_evidence

    rng = np.random.default_rng(31)
    design = rng.normal(size=(7, 3))
    prior = (rng.uniform(0.5, 2.0, size=3) if diagonal
             else np.cov(rng.normal(size=(3, 20))) + 0.1 * np.eye(3))
    noise = rng.uniform(0.1, 0.4, size=7)
    innovations = rng.normal(size=(5, 7))
    covariance = design @ (np.diag(prior) if diagonal else prior) @ design.T + np.diag(noise)
    expected = multivariate_normal(np.zeros(7), covariance).logpdf(innovations)
    np.testing.assert_allclose(log_evidence(design, prior, noise, innovations), expected,
                               rtol=1e-12, atol=1e-12)
