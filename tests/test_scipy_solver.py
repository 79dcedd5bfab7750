"""Solver ``scipy``: multi-start minimisation of paper Eq. 7.

On linear Gaussian problems (the PCA prior fitted on the embedded DeepMimic clips, one clip
held out, orthographic observation) the minimum is the closed-form posterior mean, so the
solver must agree with ``closed_form``: from every start, with missing markers, with a
per-row noise batch, and on the finite-difference path. On a small nonlinear problem built
to have two minima, the prior-mean start must end in the worse one and a mirrored start
rescue it. Non-convergence is reported and counted; the same inputs give the same numbers.
"""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

from bayesmotion.errors import ConfigError
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.scipy_solver import (
    Method,
    ScipyConfig,
    ScipySolver,
    StartName,
    bayesmotion_plugins,
)
from bayesmotion.segments.cutting import SegmentLayout, augment_by_rotation, cut_segments

# The closed form and the minimiser agree to ~1e-11 relative with analytic gradients and
# ~1e-8 with finite differences (measured); the promise is 1e-6.
RTOL = 1e-6
HELD_OUT = "jump"          # 36 frames at 20 fps: 6 segments of 10 frames, stride 5


def scipy_solver(**options) -> ScipySolver:
    return ScipySolver(ScipyConfig(plugin="scipy", **options))


def ortho(**options) -> OrthographicObservation:
    return OrthographicObservation(OrthographicConfig(plugin="orthographic", **options))


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


class NoGradientPrior(PcaGaussianPrior):
    """The PCA prior without its analytic gradient: forces the finite-difference path."""

    name = "pca_gaussian_no_gradient"
    capabilities = PcaGaussianPrior.capabilities - {"gradient"}


@pytest.fixture(scope="module")
def embedded():
    """Train on every DeepMimic clip but one (and its 90-degree copy), test on that one."""
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != HELD_OUT],
                                             [0.0, 90.0]), 10, 5)
    test = cut_segments([c for c in clips if c.name == HELD_OUT], 10, 5)
    assert test.layout.dim == 540 and len(test) == 6
    return train, test


@pytest.fixture(scope="module")
def pca_prior(embedded):
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian")).fit(embedded[0].segments)


# -- agreement with the closed form ----------------------------------------------------------

@pytest.mark.parametrize("missing_fraction", [0.0, 0.25])
@pytest.mark.parametrize("starts", [None, ["prior_mean"], ["warm"]])
def test_agrees_with_closed_form(embedded, pca_prior, missing_fraction, starts):
    test = embedded[1]
    obs = ortho(azimuth_deg=30.0, missing_fraction=missing_fraction)
    batch = obs.simulate(test.segments, test.layout, np.random.default_rng(1))
    exact = ClosedFormSolver().solve(pca_prior, obs, batch, test.layout).coeffs
    solution = scipy_solver(**({} if starts is None else {"starts": starts})).solve(
        pca_prior, obs, batch, test.layout)
    assert relative_difference(solution.coeffs, exact) < RTOL
    assert solution.converged.all() and solution.info["failures"] == 0
    assert solution.info["gradient"] == "analytic"
    assert solution.info["preconditioner"] == "gauss_newton_linear"
    if missing_fraction:           # every segment its own mask: one gain each
        assert solution.info["closed_form_gains"] in (0, len(batch))
    if starts == ["warm"]:         # the first segment has no neighbour: prior mean instead
        assert solution.info["wins"] == {"prior_mean": 1, "warm": len(batch) - 1}
    if starts is None:
        # prior mean, closed form, warm (not for the first), 1 + 5 limb mirrors
        assert solution.info["starts_tried"] == 9 * len(batch) - 1


def dense_map(prior, observation, layout, batch):
    """Per segment, by stacked least squares: the MAP of the Gaussian prior given the
    observed values, weighted by the batch's own noise (independent of linear_gaussian)."""
    p_full = observation.matrix(layout)
    noise = observation.batch_noise_std(batch, layout)
    out = []
    for y, seen, std in zip(batch.values, batch.mask, noise):
        a = p_full[seen] @ prior.basis_
        r = y[seen] - p_full[seen] @ prior.mean_
        lhs = np.vstack([a / std[seen, None], np.diag(prior.variances_ ** -0.5)])
        rhs = np.concatenate([r / std[seen], np.zeros(prior.n_components)])
        out.append(np.linalg.lstsq(lhs, rhs, rcond=None)[0])
    return np.array(out)


def test_per_row_noise_batch_matches_the_exact_posterior(embedded, pca_prior):
    test = embedded[1]
    obs = ortho(missing_fraction=0.1)
    rng = np.random.default_rng(2)
    simulated = obs.simulate(test.segments, test.layout, rng)
    # Every segment, marker and frame its own noise level, 2 mm to 5 cm.
    noise = np.exp(rng.uniform(np.log(0.002), np.log(0.05), simulated.values.shape))
    batch = ObservationBatch(simulated.values, simulated.mask, noise)
    solution = scipy_solver().solve(pca_prior, obs, batch, test.layout)
    exact = dense_map(pca_prior, obs, test.layout, batch)
    assert relative_difference(solution.coeffs, exact) < RTOL
    assert solution.converged.all()
    # The noise matters: the model's noise for every value gives another estimate.
    plain = ClosedFormSolver().solve(pca_prior, obs, simulated, test.layout).coeffs
    assert relative_difference(plain, exact) > 1e-3


def test_finite_difference_path_gives_the_same_result(embedded, pca_prior):
    train, test = embedded
    no_gradient = NoGradientPrior(PcaGaussianConfig(plugin="pca_gaussian")).fit(
        train.segments)
    obs = ortho(azimuth_deg=-40.0, missing_fraction=0.2)
    batch = obs.simulate(test.segments, test.layout, np.random.default_rng(3))
    exact = ClosedFormSolver().solve(pca_prior, obs, batch, test.layout).coeffs
    analytic = scipy_solver(starts=["prior_mean"]).solve(pca_prior, obs, batch, test.layout)
    numeric = scipy_solver(starts=["prior_mean"]).solve(no_gradient, obs, batch, test.layout)
    assert analytic.info["gradient"] == "analytic"
    assert numeric.info["gradient"] == "finite_differences"
    assert relative_difference(numeric.coeffs, analytic.coeffs) < RTOL
    assert relative_difference(numeric.coeffs, exact) < RTOL
    assert numeric.converged.all()


# -- multi-start on a problem with two minima ------------------------------------------------

class BoneLengthObservation(OrthographicObservation):
    """A nonlinear toy: the orthographic image plus every stick's squared 3-D length per
    frame. Mirroring a limb's depth about where it attaches changes neither, so the data
    cannot tell the folds apart and only the prior can (docs/math.md, "The energy of the
    iterative solvers")."""

    name = "bone_lengths"
    capabilities = frozenset({"gaussian_noise", "gradient"})
    length_std = 0.005

    @staticmethod
    def _bones(segments, layout):
        a, b = np.array(layout.sticks).T
        frames = layout.unflatten(np.atleast_2d(segments))
        return frames[..., a, :] - frames[..., b, :]                 # (N, L, S, 3)

    def predict(self, segments, layout):
        bones = self._bones(segments, layout)
        lengths = (bones ** 2).sum(-1).reshape(len(bones), -1)
        return np.concatenate([super().predict(segments, layout), lengths], axis=1)

    def noise_std(self, layout):
        n = layout.n_frames * len(layout.sticks)
        return np.concatenate([super().noise_std(layout), np.full(n, self.length_std)])

    def simulate(self, segments, layout, rng):
        clean = self.predict(segments, layout)
        values = clean + rng.standard_normal(clean.shape) * self.noise_std(layout)
        return ObservationBatch(values, np.ones(values.shape, dtype=bool))

    def jacobian(self, segments, layout):
        bones = self._bones(segments, layout)
        n, frames, sticks = bones.shape[:3]
        a, b = np.array(layout.sticks).T
        lengths = np.zeros((n, frames, sticks, frames, layout.n_markers, 3))
        t, s = np.arange(frames)[:, None], np.arange(sticks)[None, :]
        lengths[:, t, s, t, a[None, :]] += 2 * bones
        lengths[:, t, s, t, b[None, :]] -= 2 * bones
        image = np.broadcast_to(OrthographicObservation.matrix(self, layout),
                                (n, 2 * frames * layout.n_markers, layout.dim))
        return np.concatenate([image, lengths.reshape(n, frames * sticks, -1)], axis=1)


# One frame: a root with three limbs of one marker each (a, b, c); the camera looks along +y.
TOY = SegmentLayout(1, ("root", "a", "b", "c"), ((0, 1), (0, 2), (0, 3)))
A_DEPTH, B_DEPTH = 4, 7          # flat indices of the y (depth) coordinates of a and b


def toy_prior() -> PcaGaussianPrior:
    """A Gaussian over the 12 coordinates: a's and b's depths strongly correlated (they fold
    together), with a mean that has them on opposite sides of the root."""
    mean = np.array([[0.0, 0.0, 1.0], [0.25, 0.15, 1.2], [-0.25, -0.05, 1.2], [0.0, 0.0, 0.5]])
    cov = np.diag(np.full(TOY.dim, 0.05 ** 2))
    cov[A_DEPTH, A_DEPTH] = cov[B_DEPTH, B_DEPTH] = 0.3 ** 2
    cov[A_DEPTH, B_DEPTH] = cov[B_DEPTH, A_DEPTH] = 0.9 * 0.3 ** 2
    variances, vectors = np.linalg.eigh(cov)
    order = np.argsort(variances)[::-1]
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=TOY.dim))
    prior.mean_, prior.basis_, prior.variances_ = mean.ravel(), vectors[:, order], \
        variances[order]
    return prior


def toy_problem(n=3, seed=4):
    """Both limbs 0.4 m in front of the root, observed with their squared lengths: the data
    fix each limb's |depth| only. From the prior mean (a in front, b behind) the descent
    keeps b behind, a minimum the correlated prior makes costly; mirroring one limb of that
    result reaches a better one."""
    truth = np.array([[0.0, 0.0, 1.0], [0.25, 0.4, 1.2], [-0.25, 0.4, 1.2], [0.0, 0.0, 0.5]])
    rng = np.random.default_rng(seed)
    truths = truth.ravel() + rng.normal(scale=0.01, size=(n, TOY.dim))
    obs = BoneLengthObservation(OrthographicConfig(plugin="bone_lengths"))
    return toy_prior(), obs, obs.simulate(truths, TOY, rng)


def limb_depths(prior, coeffs):
    """Depths of a and b relative to the root, per segment."""
    x = prior.decode(coeffs)
    return x[:, A_DEPTH] - x[:, 1], x[:, B_DEPTH] - x[:, 1]


def total_energy(prior, obs, batch, coeffs):
    return prior.energy(coeffs) + obs.energy(prior.decode(coeffs), batch, TOY)


def test_bone_length_jacobian_is_the_derivative_of_predict():
    from bayesmotion.inference.numerics import numerical_jacobian
    prior, obs, batch = toy_problem()
    x = prior.decode(prior.sample(2, np.random.default_rng(5)))
    numeric = numerical_jacobian(lambda s: obs.predict(s, TOY), x)
    np.testing.assert_allclose(obs.jacobian(x, TOY), numeric, atol=1e-8)


def test_a_mirrored_start_escapes_the_prior_means_worse_minimum():
    prior, obs, batch = toy_problem()
    alone = scipy_solver(starts=["prior_mean"]).solve(prior, obs, batch, TOY)
    every = scipy_solver().solve(prior, obs, batch, TOY)
    assert alone.converged.all() and every.converged.all()
    # From the prior mean, a stays in front of the root and b behind: a local minimum that
    # the correlated prior makes costly.
    a_alone, b_alone = limb_depths(prior, alone.coeffs)
    assert (a_alone > 0.3).all() and (b_alone < -0.3).all()
    # A limb mirror of that result finds a fold with both limbs on one side (both in front,
    # the truth, or both behind: the data cannot tell and the prior barely).
    a_every, b_every = limb_depths(prior, every.coeffs)
    assert (np.minimum(np.abs(a_every), np.abs(b_every)) > 0.3).all()
    assert (a_every * b_every > 0).all()
    e_alone = total_energy(prior, obs, batch, alone.coeffs)
    e_every = total_energy(prior, obs, batch, every.coeffs)
    assert (e_every < e_alone - 3.0).all()
    assert every.info["wins"].get("mirrored", 0) >= 1
    assert set(every.info["wins"]) <= {"mirrored", "warm"}
    assert every.info["preconditioner"] == "gauss_newton"


def test_the_lowest_energy_start_wins():
    prior, obs, batch = toy_problem(n=4, seed=6)
    every = scipy_solver().solve(prior, obs, batch, TOY)
    e_every = total_energy(prior, obs, batch, every.coeffs)
    tolerance = ScipyConfig(plugin="scipy").tolerance
    for start in ("prior_mean", "warm", "mirrored"):
        # Alone, "warm" and "mirrored" have nothing to start from in the first segment (no
        # neighbour, no earlier result): it falls back to the prior mean.
        single = scipy_solver(starts=[start]).solve(prior, obs, batch, TOY)
        e_single = total_energy(prior, obs, batch, single.coeffs)
        assert (e_every <= e_single + tolerance * np.maximum(1.0, e_single) + 1e-9).all(), \
            start
    # Lowering the cap can only make the result worse or equal.
    capped = scipy_solver(max_starts=1).solve(prior, obs, batch, TOY)
    assert capped.info["starts_tried"] == len(batch)
    assert (total_energy(prior, obs, batch, capped.coeffs) >= e_every - 1e-9).all()


def test_a_callers_start_is_the_only_one_and_its_minimum_is_kept():
    """solve(..., initial=...): from the prior mean's local minimum (b behind the root) the
    solver stays there, though a lower one exists: the minimum nearest the caller's start."""
    prior, obs, batch = toy_problem()
    alone = scipy_solver(starts=["prior_mean"]).solve(prior, obs, batch, TOY)
    every = scipy_solver().solve(prior, obs, batch, TOY)
    restarted = scipy_solver().solve(prior, obs, batch, TOY, initial=alone.coeffs)
    assert restarted.info["wins"] == {"initial": len(batch)}
    assert restarted.info["starts_tried"] == len(batch)
    a, b = limb_depths(prior, restarted.coeffs)
    assert (a > 0.3).all() and (b < -0.3).all()
    assert (total_energy(prior, obs, batch, restarted.coeffs)
            > total_energy(prior, obs, batch, every.coeffs) + 3.0).all()
    with pytest.raises(ValueError, match="initial must be finite coefficients"):
        scipy_solver().solve(prior, obs, batch, TOY, initial=np.full_like(alone.coeffs, np.nan))


# -- convergence, determinism, config ---------------------------------------------------------

def test_max_iterations_one_is_counted_as_not_converged(embedded, pca_prior):
    test = embedded[1]
    obs = ortho(azimuth_deg=10.0)
    batch = obs.simulate(test.segments, test.layout, np.random.default_rng(7))
    solution = scipy_solver(starts=["prior_mean"], max_iterations=1).solve(
        pca_prior, obs, batch, test.layout)
    assert not solution.converged.any()
    assert solution.info["failures"] == len(batch)
    assert solution.info["start_failures"] == len(batch)
    assert solution.info["iterations"] <= len(batch)
    # The nonlinear toy too, with every start.
    prior, toy_obs, toy_batch = toy_problem()
    toy = scipy_solver(max_iterations=1).solve(prior, toy_obs, toy_batch, TOY)
    assert toy.info["failures"] == int((~toy.converged).sum()) == len(toy_batch)


def test_same_inputs_give_the_same_numbers(embedded, pca_prior):
    test = embedded[1]
    obs = ortho(missing_fraction=0.3)
    batch = obs.simulate(test.segments, test.layout, np.random.default_rng(8))
    first = scipy_solver().solve(pca_prior, obs, batch, test.layout)
    second = scipy_solver().solve(pca_prior, obs, batch, test.layout)
    np.testing.assert_array_equal(first.coeffs, second.coeffs)
    np.testing.assert_array_equal(first.converged, second.converged)
    for info in (first.info, second.info):        # the clock's numbers differ, nothing else
        info.pop("seconds"), info.pop("seconds_per_segment"), info["per_segment"].pop("seconds")
    assert first.info == second.info


@pytest.mark.parametrize("method", ["BFGS", "CG", "TNC", "SLSQP"])
def test_other_methods_reach_the_same_minimum(embedded, pca_prior, method):
    test = embedded[1]
    obs = ortho()
    batch = obs.simulate(test.segments[:2], test.layout, np.random.default_rng(9))
    exact = ClosedFormSolver().solve(pca_prior, obs, batch, test.layout).coeffs
    solution = scipy_solver(method=Method[method], starts=["prior_mean"]).solve(
        pca_prior, obs, batch, test.layout)
    assert solution.info["method"] == method
    assert relative_difference(solution.coeffs, exact) < 1e-5


def test_config_is_validated():
    node = OmegaConf.structured(ScipyConfig(plugin="scipy"))
    assert node.method == Method["L-BFGS-B"]
    assert list(node.starts) == list(StartName)
    node.method = "BFGS"                              # scipy's spelling, as on the CLI
    with pytest.raises(ValidationError):
        node.method = "Nelder-Mead"
    with pytest.raises(ValidationError):
        node.starts = ["prior_mean", "bogus"]
    prior, obs, batch = toy_problem()
    for key, value in [("tolerance", 0.0), ("max_iterations", 0), ("max_starts", 0),
                       ("starts", []), ("method", "Nelder-Mead")]:
        with pytest.raises(ConfigError, match=key):
            scipy_solver(**{key: value}).solve(prior, obs, batch, TOY)


def test_plugin_declaration():
    assert bayesmotion_plugins() == [ScipySolver]
    assert ScipySolver.name == "scipy" and ScipySolver.requires == {}
    assert ScipySolver.capabilities == {"iterative", "multi_start", "warm_start"}


def test_a_segment_with_nothing_observed_gets_the_prior_mean(embedded, pca_prior):
    test = embedded[1]
    obs = ortho()
    batch = obs.simulate(test.segments[:3], test.layout, np.random.default_rng(10))
    values, mask = batch.values.copy(), batch.mask.copy()
    values[1], mask[1] = np.nan, False
    solution = scipy_solver().solve(pca_prior, obs, ObservationBatch(values, mask),
                                    test.layout)
    np.testing.assert_allclose(solution.coeffs[1], 0.0, atol=1e-9)
    assert solution.converged.all()
    empty = scipy_solver().solve(pca_prior, obs, batch.select(slice(0, 0)), test.layout)
    assert empty.coeffs.shape == (0, pca_prior.n_components) and empty.info["segments"] == 0
