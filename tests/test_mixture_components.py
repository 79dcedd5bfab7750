"""Iterative solvers on a mixture prior, component by component
(:mod:`bayesmotion.inference.mixture_components`).

The component priors must add up to the mixture's density; on a linear Gaussian problem the
Laplace weights must be the exact posterior weights (computed here independently, from each
component's marginal likelihood of the observed values), and the combined estimate the
closed form's; bad strategy names are refused naming the key.
"""

from __future__ import annotations

import casadi
import numpy as np
import pytest
from scipy.special import logsumexp

from bayesmotion.errors import ConfigError
from bayesmotion.inference import linear_gaussian
from bayesmotion.inference.mixture_components import (
    ComponentPrior,
    laplace_log_weights,
    mixture_of,
    solve_by_component,
)
from bayesmotion.inference.numerics import numerical_gradient
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.gmm import GmmConfig, GmmPrior
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.scipy_solver import ScipyConfig, ScipySolver
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

HELD_OUT = "jump"


@pytest.fixture(scope="module")
def problem():
    """The GMM (K = 20, 3 components) fitted on every clip but one; that clip observed
    orthographically at 30 degrees with a quarter of the values missing."""
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != HELD_OUT],
                                             [0.0, 90.0]), 10, 5)
    test = cut_segments([c for c in clips if c.name == HELD_OUT], 10, 5)
    prior = GmmPrior(GmmConfig(plugin="gmm", mixture_components=3)).fit(
        train.segments, np.random.default_rng(0))
    observation = OrthographicObservation(OrthographicConfig(
        plugin="orthographic", azimuth_deg=30.0, missing_fraction=0.25))
    batch = observation.simulate(test.segments, test.layout, np.random.default_rng(1))
    return prior, observation, batch, test.layout


def components_of(prior):
    mixture = prior.gaussian_mixture()
    return [ComponentPrior(prior, mixture, c) for c in range(len(mixture.weights))]


def test_components_add_up_to_the_mixture_density(problem):
    prior = problem[0]
    coeffs = prior.sample(50, np.random.default_rng(2))
    parts = np.stack([-component.energy(coeffs) for component in components_of(prior)])
    np.testing.assert_allclose(logsumexp(parts, axis=0), prior.log_density(coeffs),
                               rtol=1e-10, atol=1e-8)


def test_component_gradient_and_casadi_form_are_its_energy(problem):
    component = components_of(problem[0])[1]
    coeffs = component.sample(3, np.random.default_rng(3))
    np.testing.assert_allclose(component.energy_gradient(coeffs),
                               numerical_gradient(component.energy, coeffs),
                               rtol=1e-5, atol=1e-6)
    symbol = casadi.SX.sym("a", component.n_components)
    energy = casadi.Function("e", [symbol], [component.casadi_energy(symbol)])
    for row in coeffs:
        assert float(energy(row)) == pytest.approx(component.energy(row[None])[0], rel=1e-12)


def test_laplace_weights_are_the_exact_posterior_weights(problem):
    prior, observation, batch, layout = problem
    components = components_of(prior)
    solutions = [ClosedFormSolver().solve(c, observation, batch, layout) for c in components]
    laplace = laplace_log_weights(components, solutions, observation, batch, layout)
    # Independently: log pi_c + log N(y_seen; P_seen (m + U mu_c), A Sig_c A^T + R) per row.
    mixture = prior.gaussian_mixture()
    projection = observation.matrix(layout)
    noise = observation.batch_noise_std(batch, layout)
    exact = np.empty_like(laplace)
    for n, (values, seen) in enumerate(zip(batch.values, batch.mask)):
        design = projection[seen] @ prior.basis_
        for c in range(len(mixture.weights)):
            innovation = values[seen] - projection[seen] @ (prior.mean_
                                                            + prior.basis_ @ mixture.means[c])
            exact[c, n] = np.log(mixture.weights[c]) + linear_gaussian.log_evidence(
                design, mixture.covariances[c], noise[n, seen] ** 2, innovation[None])[0]
    exact -= logsumexp(exact, axis=0)
    np.testing.assert_allclose(np.exp(laplace), np.exp(exact), atol=1e-9)
    # The problem is not trivial: somewhere the weight is shared between components.
    assert np.exp(exact).max(axis=0).min() < 0.999 or len(batch) < 3


@pytest.mark.parametrize("estimate", ["map", "mmse"])
def test_by_component_equals_the_closed_form(problem, estimate):
    prior, observation, batch, layout = problem
    prior.config.estimate = estimate
    try:
        exact = ClosedFormSolver().solve(prior, observation, batch, layout)
        combined = solve_by_component(
            lambda c: ClosedFormSolver().solve(c, observation, batch, layout), prior,
            prior.gaussian_mixture(), observation, batch, layout)
        scipy_combined = ScipySolver(ScipyConfig(plugin="scipy")).solve(
            prior, observation, batch, layout)
    finally:
        prior.config.estimate = "map"
    scale = np.abs(exact.coeffs).max()
    assert np.abs(combined.coeffs - exact.coeffs).max() < 1e-9 * scale
    assert np.abs(scipy_combined.coeffs - exact.coeffs).max() < 1e-6 * scale
    other = "heaviest_component" if estimate == "mmse" else "mixture_mean"
    assert np.abs(scipy_combined.alternatives[other]
                  - exact.alternatives[other]).max() < 1e-6 * scale
    info = scipy_combined.info
    assert info["mixture"] == "components" and len(info["components"]) == 3
    assert len(info["heaviest_component_per_segment"]) == len(batch)
    assert scipy_combined.converged.all() and info["failures"] == 0


def test_single_gaussian_priors_are_not_split(problem):
    component = components_of(problem[0])[0]
    assert mixture_of(component) is None
    assert mixture_of(problem[0]) is not None


def test_a_component_is_not_fitted(problem):
    with pytest.raises(TypeError, match="fitted prior"):
        components_of(problem[0])[0].fit(np.zeros((3, 540)), np.random.default_rng(0))


@pytest.mark.parametrize("single_gaussian", [False, True])
def test_an_unknown_strategy_names_the_key(problem, single_gaussian):
    prior, observation, batch, layout = problem
    if single_gaussian:     # refused even where it would not be used
        prior = components_of(prior)[0]
    solver = ScipySolver(ScipyConfig(plugin="scipy", mixture="modes"))
    with pytest.raises(ConfigError, match="solver.mixture"):
        solver.solve(prior, observation, batch, layout)
