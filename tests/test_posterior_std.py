"""The posterior around an estimate (bayesmotion.inference.laplace) and the metrics of it
(plugins/posterior_metrics.py): for a linear Gaussian observation and a Gaussian prior the
Laplace covariance is paper Eq. 6 exactly; draws from a posterior are within one and two
of its standard deviations 68.3 % and 95.4 % of the time; per-joint metrics come out in
results.json."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bayesmotion.inference import linear_gaussian
from bayesmotion.inference.laplace import coefficient_covariance, coordinate_std
from bayesmotion.interfaces import MetricContext, ObservationBatch
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.posterior_metrics import PosteriorStd, WithinOneStd, WithinTwoStd
from bayesmotion.segments.cutting import SegmentLayout

LAYOUT = SegmentLayout(3, tuple(f"m{i}" for i in range(4)))


def _prior(rng) -> PcaGaussianPrior:
    train = rng.standard_normal((80, LAYOUT.dim)) @ rng.standard_normal((LAYOUT.dim,
                                                                          LAYOUT.dim)) * 0.1
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=6)
                            ).fit(train)


def test_the_laplace_covariance_of_a_linear_gaussian_model_is_eq_6():
    rng = np.random.default_rng(0)
    prior = _prior(rng)
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic",
                                                             azimuth_deg=30.0,
                                                             noise_std=0.02))
    values = rng.standard_normal((2, LAYOUT.n_frames * LAYOUT.n_markers * 2))
    mask = np.ones_like(values, dtype=bool)
    mask[1, :4] = False                          # a second missing-value pattern
    batch = ObservationBatch(np.where(mask, values, np.nan), mask)
    coeffs = rng.standard_normal((2, prior.n_components))   # anywhere: the model is linear
    laplace = coefficient_covariance(prior, observation, batch, LAYOUT, coeffs)
    design = observation.matrix(LAYOUT) @ prior.basis_
    for row in range(2):
        seen = mask[row]
        exact = linear_gaussian.posterior(design[seen], prior.variances_,
                                          np.full(seen.sum(), 0.02 ** 2)).covariance
        np.testing.assert_allclose(laplace[row], exact, rtol=1e-9, atol=1e-15)
    std = coordinate_std(prior, laplace)
    np.testing.assert_allclose(std[0] ** 2, np.diag(prior.basis_ @ laplace[0]
                                                    @ prior.basis_.T), rtol=1e-10)


def test_draws_from_the_posterior_are_calibrated():
    rng = np.random.default_rng(1)
    shape = (400, LAYOUT.n_frames, LAYOUT.n_markers, 3)
    std = rng.uniform(0.01, 0.05, shape)
    estimate = rng.standard_normal(shape)
    truth = estimate + std * rng.standard_normal(shape)
    context = MetricContext(LAYOUT, None, std)
    one = WithinOneStd().per_segment(estimate, truth, context).mean()
    two = WithinTwoStd().per_segment(estimate, truth, context).mean()
    # 400 x 36 coordinates: the fractions' standard errors are about 0.004 and 0.002.
    assert one == pytest.approx(0.6827, abs=0.02)
    assert two == pytest.approx(0.9545, abs=0.01)
    # Twice overconfident (the std reported half the true spread): far fewer inside.
    half = MetricContext(LAYOUT, None, std / 2)
    assert WithinOneStd().per_segment(estimate, truth, half).mean() < 0.45
    per_joint = PosteriorStd().per_joint(estimate, truth, context)
    assert per_joint.shape == (400, LAYOUT.n_markers)
    np.testing.assert_allclose(per_joint, np.sqrt((std ** 2).mean(-1)).mean(1) * 1000)


def test_results_report_the_posterior_and_per_joint_errors(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "experiment=quick",
                           "metrics=[mpjpe_depth_aligned,pa_mpjpe,posterior_std,within_1sd,"
                           "within_2sd]", f"hydra.run.dir={out}"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads((out / "results.json").read_text())
    bayes, likelihood = results["metrics"]["bayes"], results["metrics"]["likelihood_only"]
    assert 0.0 < bayes["within_1sd"] < bayes["within_2sd"] <= 1.0
    assert "within_1sd" not in likelihood             # only the primary estimate has one
    joints = bayes["per_joint"]["pa_mpjpe_mm"]
    assert list(joints) == results["data"]["markers"]
    assert np.mean(list(joints.values())) == pytest.approx(bayes["pa_mpjpe_mm"], rel=0.05)
    assert sorted(results["uncertainty"]) == sorted(results["data"]["test_sequences"])
    for entry in results["uncertainty"].values():
        # One orthographic view knows depth least: the depth axis (+y) has the largest std.
        assert np.argmax(entry["per_axis_mm"]) == 1
