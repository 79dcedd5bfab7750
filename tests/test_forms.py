"""The forms only some solvers need, asked for through bayesmotion.inference.forms: the
model's own where it declares one, the framework's fallback, else the missing capability."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from bayesmotion import CapabilityError, SegmentLayout
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.inference.forms import (
    observation_casadi_predict,
    observation_energy_gradient,
    observation_jacobian,
    prior_casadi_energy,
    prior_energy_gradient,
)
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.orthographic import OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior

LAYOUT = SegmentLayout(3, ("a", "b"))


def fitted_prior(cls=PcaGaussianPrior):
    rng = np.random.default_rng(0)
    return cls(PcaGaussianConfig(plugin="pca_gaussian", n_components=4)).fit(
        rng.standard_normal((40, LAYOUT.dim)))


class NoGradientPrior(PcaGaussianPrior):
    """The same energy, declaring neither 'gradient' nor 'casadi'."""

    name: ClassVar[str] = "no_gradient"
    capabilities: ClassVar[frozenset[str]] = frozenset({"gaussian", "gaussian_mixture"})


class BrokenPromisePrior(NoGradientPrior):
    """Declares 'gradient' and 'casadi' but implements neither."""

    capabilities: ClassVar[frozenset[str]] = frozenset({"gradient", "casadi"})
    energy_gradient = None          # type: ignore[assignment]
    casadi_energy = None            # type: ignore[assignment]


def test_a_prior_without_a_gradient_gets_central_differences_of_its_energy():
    coeffs = np.random.default_rng(1).standard_normal((3, 4))
    analytic = prior_energy_gradient(fitted_prior(), coeffs)
    numeric = prior_energy_gradient(fitted_prior(NoGradientPrior), coeffs)
    np.testing.assert_allclose(analytic, coeffs / fitted_prior().variances_, rtol=1e-12)
    np.testing.assert_allclose(numeric, analytic, rtol=1e-6, atol=1e-8)


def test_a_missing_form_names_the_model_and_the_capability():
    with pytest.raises(CapabilityError, match="prior 'no_gradient' has no CasADi form: it "
                                              "does not declare 'casadi'"):
        prior_casadi_energy(fitted_prior(NoGradientPrior), None)
    broken = fitted_prior(BrokenPromisePrior)
    with pytest.raises(CapabilityError, match="declares 'gradient' but has no energy_gradient"):
        prior_energy_gradient(broken, np.zeros((1, 4)))


def test_linear_observations_and_sums_of_them_use_their_matrices():
    import casadi

    camera = OrthographicObservation()
    side = OrthographicObservation(camera.Config(plugin="orthographic", azimuth_deg=90))
    both = CompositeObservation([camera, side])
    segments = np.random.default_rng(2).standard_normal((2, LAYOUT.dim))
    np.testing.assert_array_equal(observation_jacobian(both, segments, LAYOUT),
                                  np.vstack([camera.matrix(LAYOUT), side.matrix(LAYOUT)]))
    symbol = casadi.SX.sym("x", LAYOUT.dim)
    predict = casadi.Function("f", [symbol], [observation_casadi_predict(both, symbol, LAYOUT)])
    np.testing.assert_allclose(np.asarray(predict(segments[0])).ravel(),
                               both.predict(segments[:1], LAYOUT)[0], atol=1e-12)
    # The energy's gradient of a sum is the sum of the parts' gradients.
    values = both.predict(segments, LAYOUT) + 0.01
    batch = ObservationBatch(values, np.ones(values.shape, dtype=bool))
    gradient = observation_energy_gradient(both, segments, batch, LAYOUT)
    step, e = 1e-6, np.eye(LAYOUT.dim)[5]
    numeric = (both.energy(segments + step * e, batch, LAYOUT)
               - both.energy(segments - step * e, batch, LAYOUT)) / (2 * step)
    np.testing.assert_allclose(gradient[:, 5], numeric, rtol=1e-6)
