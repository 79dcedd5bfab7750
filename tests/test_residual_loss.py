"""Heavy-tailed observation noise (framework/interfaces/residual_loss.py) and keypoints with
``noise=student_t``: the energy is the Student-t density, its Gauss-Newton terms are its
gradient and reweighted curvature, every iterative solver minimises the same energy, and a
keypoint far off pulls the Gaussian fit but not the Student-t one."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from bayesmotion import ConfigError, ObservationContext, StudentT
from bayesmotion.inference.least_squares_terms import ObservationTerms
from bayesmotion.inference.numerics import numerical_gradient
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.keypoints.layouts import BODY_25B
from bayesmotion.keypoints.tracking import KeypointTrack
from bayesmotion.pipeline.keypoint_input import reference_markers
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.cameras import OrthographicCamera, OrthographicCameraConfig
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.gauss_newton import GaussNewtonConfig, GaussNewtonSolver
from bayesmotion.plugins.keypoint_observation import (
    AffineKeypointsObservation,
    KeypointsConfig,
    KeypointsObservation,
)
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

DOF = 3.0


def test_the_energy_is_the_multivariate_t_density_up_to_its_constant():
    rng = np.random.default_rng(0)
    residuals = rng.normal(0, 3.0, (4, 10))
    loss = StudentT(DOF, group=2)
    t = scipy.stats.multivariate_t(np.zeros(2), np.eye(2), df=DOF)
    expected = -np.sum(t.logpdf(residuals.reshape(-1, 2)).reshape(4, 5), axis=1)
    constant = -5 * t.logpdf(np.zeros(2))
    np.testing.assert_allclose(loss.energy(residuals), expected - constant, rtol=1e-12)
    # Far from the noise the cost grows as a logarithm, not as the square.
    assert loss.energy(np.array([[100.0, 0.0]]))[0] < 0.01 * 0.5 * 100.0 ** 2


def test_the_weights_make_the_gaussian_gradient_the_energys():
    rng = np.random.default_rng(1)
    residuals = rng.normal(0, 2.0, (1, 6))
    loss = StudentT(DOF, group=2)
    numeric = numerical_gradient(loss.energy, residuals)
    np.testing.assert_allclose(loss.weights(residuals) * residuals, numeric, atol=1e-7)
    # The Gaussian limit: weights tend to 1.
    np.testing.assert_allclose(StudentT(1e9, 2).weights(residuals), 1.0, atol=1e-6)


@pytest.mark.parametrize("dof, group", [(0.0, 1), (-1.0, 2), (np.inf, 2), (np.nan, 2),
                                        (3.0, 0)])
def test_bad_parameters_are_refused(dof, group):
    with pytest.raises(ValueError):
        StudentT(dof, group)


@pytest.fixture(scope="module")
def walk():
    """The walk held out, seen by an orthographic camera at 300 px/m, BODY_25B keypoints;
    the prior fitted on the other clips."""
    common = discover().marker_set("common")
    clips = [common.apply(c) for c in
             DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)]
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != "walk"],
                                             [0, 90, 180, 270]), 10, 5)
    test = cut_segments([c for c in clips if c.name == "walk"], 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=30)).fit(
        train.segments, np.random.default_rng(0))
    return train, test, prior, reference_markers([c for c in clips if c.name != "walk"])


def _keypoints(walk, **options) -> KeypointsObservation:
    test = walk[1]
    model = KeypointsObservation(KeypointsConfig(plugin="keypoints_2d", std_px=2.0, **options))
    camera = OrthographicCamera(OrthographicCameraConfig(plugin="orthographic",
                                                         pixels_per_metre=300.0))
    frames = test.layout.n_frames
    track = KeypointTrack("walk", BODY_25B, np.zeros((frames, 25, 2)),
                          np.ones((frames, 25)), np.zeros(frames, dtype=np.int64), 20.0, "-")
    model.bind(ObservationContext(camera_model=camera, keypoints={"walk": track},
                                  marker_names=tuple(test.layout.marker_names),
                                  reference_markers=walk[3]))
    return model


def _observed(walk, model, outlier_px: float) -> tuple[ObservationBatch, int]:
    """The walk's keypoints with 2 px noise, one keypoint (the left knee) thrown
    ``outlier_px`` sideways on every frame; the column of that keypoint's x."""
    _, test, _, _ = walk
    clean = model.predict(test.segments, test.layout)
    values = clean + np.random.default_rng(2).normal(0, 2.0, clean.shape)
    _, names = model._map(test.layout)
    column = 2 * names.index("left_knee")
    per_frame = values.shape[1] // test.layout.n_frames
    values[:, column::per_frame] += outlier_px
    return ObservationBatch(values, np.ones_like(values, dtype=bool)), column


def test_the_gauss_newton_terms_are_the_energy_and_its_gradient(walk):
    _, test, _, _ = walk
    model = _keypoints(walk, noise="student_t", noise_dof=DOF)
    batch, _ = _observed(walk, model, 60.0)
    rows = batch.select(slice(0, 1))
    segments = test.segments[:1] + np.random.default_rng(3).normal(0, 0.02, (1, test.layout.dim))
    terms = ObservationTerms(model, test.layout)(segments, rows)
    np.testing.assert_allclose(terms.energy, model.energy(segments, rows, test.layout),
                               rtol=1e-12)
    numeric = numerical_gradient(lambda x: model.energy(x, rows, test.layout), segments)
    np.testing.assert_allclose(terms.gradient, numeric, rtol=1e-5, atol=1e-4)
    # The curvature: J^T (w / sigma^2) J, w each keypoint's weight.
    whitened = model.weighted_residuals(segments, rows, test.layout)
    weights = StudentT(DOF, 2).weights(whitened)[0] / 2.0 ** 2
    jacobian = model.jacobian(segments, test.layout)[0]
    dense = jacobian.T @ (weights[:, None] * jacobian)
    width = test.layout.n_markers * 3
    np.testing.assert_allclose(terms.blocks[0, 4], dense[4 * width:5 * width,
                                                         4 * width:5 * width], atol=1e-9)


def _solve(walk, model, batch, **options):
    train, test, prior, _ = walk
    solver = GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton", **options))
    solver.prepare(train.segments, test.layout)
    return solver.solve(prior, model, batch, test.layout)


def test_a_keypoint_far_off_pulls_the_gaussian_fit_and_not_the_student_t(walk):
    """With the left knee's keypoint thrown 200 px (100 sigma) sideways on every frame, the
    Gaussian fit moves the knee two thirds of the way to it (measured 134 px); the Student-t
    fit leaves the keypoint's residual near the whole 200 px and the knee where the other
    keypoints put it (14 px; 3 px without the outlier)."""
    _, test, prior, _ = walk
    found = {}
    for noise in ("gaussian", "student_t"):
        model = _keypoints(walk, noise=noise, noise_dof=DOF)
        batch, column = _observed(walk, model, 200.0)
        solution = _solve(walk, model, batch)
        predicted = model.predict(prior.decode(solution.coeffs), test.layout)
        clean = model.predict(test.segments, test.layout)
        per_frame = predicted.shape[1] // test.layout.n_frames
        found[noise] = (np.abs(predicted - clean)[:, column::per_frame].mean(),
                        np.abs(batch.values - predicted)[:, column::per_frame].mean())
    knee_shift_gauss, _ = found["gaussian"]
    knee_shift_t, outlier_residual_t = found["student_t"]
    assert knee_shift_gauss > 0.5 * 200.0
    assert knee_shift_t < 0.15 * knee_shift_gauss
    assert outlier_residual_t > 0.9 * 200.0


def test_scipy_minimises_the_same_heavy_tailed_energy_and_ipopt_refuses_it(walk):
    from bayesmotion.errors import CapabilityError
    from bayesmotion.plugins.casadi_ipopt import CasadiIpoptConfig, CasadiIpoptSolver
    from bayesmotion.plugins.scipy_solver import ScipyConfig, ScipySolver

    train, test, prior, _ = walk
    model = _keypoints(walk, noise="student_t", noise_dof=DOF)
    batch, _ = _observed(walk, model, 200.0)
    batch = batch.select(slice(0, 2))
    newton = _solve(walk, model, batch, tolerance=1e-12)
    scipy_solver = ScipySolver(ScipyConfig(plugin="scipy"))
    scipy_solver.prepare(train.segments, test.layout)
    other = scipy_solver.solve(prior, model, batch, test.layout)

    def energy(coeffs):
        return prior.energy(coeffs) + model.energy(prior.decode(coeffs), batch, test.layout)

    # Both reach a minimum of the same energy (scipy through the reweighted gradient).
    np.testing.assert_allclose(energy(other.coeffs), energy(newton.coeffs), rtol=1e-6)
    ipopt = CasadiIpoptSolver(CasadiIpoptConfig(plugin="casadi_ipopt", constraints=[]))
    ipopt.prepare(train.segments, test.layout)
    with pytest.raises(CapabilityError, match="heavy-tailed.*solver=gauss_newton"):
        ipopt.solve(prior, model, batch, test.layout)


def test_the_linear_keypoint_model_refuses_heavy_tails():
    model = AffineKeypointsObservation(KeypointsConfig(plugin="keypoints_2d_affine",
                                                       noise="student_t"))
    with pytest.raises(ConfigError, match="observation.noise.*iterative solver"):
        model.bind(ObservationContext(camera_model=OrthographicCamera(
            OrthographicCameraConfig(plugin="orthographic"))))


def test_an_unknown_noise_is_refused_naming_the_key():
    model = KeypointsObservation(KeypointsConfig(plugin="keypoints_2d", noise="laplace"))
    with pytest.raises(ConfigError, match="observation.noise.*gaussian, student_t"):
        model.residual_loss()


def test_a_mixtures_laplace_weights_use_the_reweighted_curvature(walk):
    """The coefficients' Laplace evidence of a mixture component takes the same curvature
    as Gauss-Newton: ``(J U)^T (w / sigma^2) (J U)``."""
    from bayesmotion.inference.mixture_components import _data_hessians

    _, test, prior, _ = walk
    model = _keypoints(walk, noise="student_t", noise_dof=DOF)
    batch, _ = _observed(walk, model, 200.0)
    rows = batch.select(slice(0, 1))
    coeffs = prior.encode(test.segments[:1])
    hessian = _data_hessians(prior, model, rows, test.layout, coeffs)[0]
    whitened = model.weighted_residuals(prior.decode(coeffs), rows, test.layout)
    weights = StudentT(DOF, 2).weights(whitened)[0] / 2.0 ** 2
    design = model.jacobian(prior.decode(coeffs), test.layout)[0] @ prior.basis_
    np.testing.assert_allclose(hessian, design.T @ (weights[:, None] * design), rtol=1e-10)


def test_the_closed_form_refuses_a_linear_model_with_heavy_tails(walk):
    """A third party's linear observation with Student-t noise: the closed form, whose
    posterior is Gaussian noise's, says so instead of ignoring the tails."""
    from bayesmotion.errors import CapabilityError
    from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver
    from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation

    class HeavyTailedMarkers(OrthographicObservation):
        def residual_loss(self):
            return StudentT(DOF, group=2)

    _, test, prior, _ = walk
    model = HeavyTailedMarkers(OrthographicConfig(plugin="orthographic"))
    batch = model.simulate(test.segments, test.layout, np.random.default_rng(4))
    solver = ClosedFormSolver(ClosedFormConfig(plugin="closed_form"))
    with pytest.raises(CapabilityError, match="heavy-tailed.*solver=gauss_newton"):
        solver.check(model)                 # what a run asks before it loads any data
    with pytest.raises(CapabilityError, match="heavy-tailed.*solver=gauss_newton"):
        solver.solve(prior, model, batch, test.layout)
