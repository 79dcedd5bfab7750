"""Prior ``bone_directions`` (a Gaussian over bone directions, every bone at its length),
its chain coordinates (bayesmotion.inference.bone_chain), the solvers that take a decode
that is not linear, and the ``refuses`` of those that cannot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.capabilities import combination_problems
from bayesmotion.errors import ConfigError
from bayesmotion.inference.bone_chain import BoneChain
from bayesmotion.inference.gauss_newton import CoefficientProblem
from bayesmotion.inference.least_squares_terms import ObservationTerms
from bayesmotion.plugins.bone_directions import BoneDirectionsConfig, BoneDirectionsPrior
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianPrior
from bayesmotion.segments.cutting import SegmentLayout, augment_by_rotation, cut_segments


@pytest.fixture(scope="module")
def clips():
    loaded = DeepMimicSource(DeepMimicConfig(plugin="deepmimic",
                                             clips=["walk", "run", "kick"])).load(20.0)
    return {clip.name: clip for clip in loaded}


def _fit(clips, **options):
    """The prior (K = 12, ``options``) fitted to the run and the kick turned by 0 and 90
    degrees, in the walk's layout; with that layout and the training segments."""
    walk = clips["walk"]
    layout = SegmentLayout(10, walk.marker_names, walk.sticks)
    train = cut_segments(augment_by_rotation([clips["run"], clips["kick"]], [0.0, 90.0]),
                         10, 5).segments
    prior = BoneDirectionsPrior(BoneDirectionsConfig(plugin="bone_directions",
                                                     n_components=12, **options))
    prior.prepare(layout)
    return prior.fit(train), layout, train


@pytest.fixture(scope="module")
def fitted(clips):
    return _fit(clips)


def bone_lengths(segments, layout):
    frames = layout.unflatten(segments)
    parent, child = np.array(layout.sticks).T
    return np.linalg.norm(frames[..., child, :] - frames[..., parent, :], axis=-1)


def test_the_chain_gives_back_a_figure_with_its_own_lengths(clips):
    walk = clips["walk"]
    parent, child = np.array(walk.sticks).T
    lengths = np.linalg.norm(walk.markers[0, child] - walk.markers[0, parent], axis=-1)
    chain = BoneChain.from_sticks(walk.sticks, len(walk.marker_names), lengths)
    # The DeepMimic figure is rigid-limbed: its own frames come back exactly.
    np.testing.assert_allclose(chain.from_chain(chain.to_chain(walk.markers)), walk.markers,
                               atol=1e-9)
    with pytest.raises(ValueError, match="positive"):
        BoneChain.from_sticks(walk.sticks, len(walk.marker_names), lengths * 0)


def test_no_coefficients_stretch_a_bone(fitted):
    prior, layout, _ = fitted
    coeffs = prior.sample(20, np.random.default_rng(0)) * 5.0      # far beyond the prior
    lengths = bone_lengths(prior.decode(coeffs), layout)
    np.testing.assert_allclose(lengths, np.broadcast_to(prior.chain_.lengths, lengths.shape),
                               rtol=1e-12)


def test_the_decode_jacobian_is_its_derivative(fitted):
    prior, layout, _ = fitted
    coeffs = prior.sample(3, np.random.default_rng(1))
    jacobian = prior.decode_jacobian(coeffs)
    step = 1e-6
    for k in range(prior.n_components):
        shift = np.zeros(prior.n_components)
        shift[k] = step
        numeric = (prior.decode(coeffs + shift) - prior.decode(coeffs - shift)) / (2 * step)
        # Central differences: error ~ step^2 times the third derivative (bones of ~0.4 m
        # turned by coefficients of ~0.1-1): far below 1e-6.
        np.testing.assert_allclose(jacobian[:, :, k], numeric, atol=1e-6)
    np.testing.assert_allclose(prior.basis_, prior.decode_jacobian(np.zeros((1, 12)))[0],
                               atol=1e-15)
    np.testing.assert_allclose(prior.mean_, prior.decode(np.zeros((1, 12)))[0], atol=1e-15)


def test_training_segments_encode_and_decode_near_themselves(fitted):
    prior, layout, train = fitted
    back = prior.decode(prior.encode(train[:50]))
    error = np.linalg.norm(layout.unflatten(back - train[:50]), axis=-1).mean()
    # 12 modes of a few hundred segments: centimetres, not the metres of a wrong map.
    assert error < 0.05


def test_gauss_newton_takes_the_decode_through_its_jacobian(fitted, clips):
    prior, layout, _ = fitted
    walk = clips["walk"]
    test = cut_segments([walk], 10, 5)
    observation = OrthographicObservation(OrthographicObservation.Config(
        plugin="orthographic"))
    batch = observation.observe(test, np.random.default_rng(2), {"walk": walk.n_frames})
    problem = CoefficientProblem(prior, ObservationTerms(observation, layout), batch, layout)
    theta = prior.sample(len(batch), np.random.default_rng(3)) * 0.3
    rows = np.arange(len(batch))
    energy, gradient, curvature = problem.linearise(theta, rows)
    step = 1e-6
    for k in (0, 5, 11):
        shift = np.zeros_like(theta)
        shift[:, k] = step
        plus = problem.linearise(theta + shift, rows)[0]
        minus = problem.linearise(theta - shift, rows)[0]
        np.testing.assert_allclose(gradient[:, k], (plus - minus) / (2 * step),
                                   rtol=1e-5, atol=1e-4 * np.abs(gradient).max())
    assert np.all(np.linalg.eigvalsh(curvature) > 0)


def test_the_closed_form_and_ipopt_refuse_a_decode_that_is_not_linear():
    selected = {"prior": BoneDirectionsPrior, "solver": ClosedFormSolver,
                "observation": OrthographicObservation}
    (problem,) = combination_problems(selected)
    assert problem == ("solver 'closed_form' cannot work with prior 'bone_directions': "
                       "'bone_directions' declares 'nonlinear_decode', which 'closed_form' "
                       "refuses")
    assert combination_problems({**selected, "prior": PcaGaussianPrior}) == []


def test_a_figure_without_sticks_is_refused():
    prior = BoneDirectionsPrior()
    with pytest.raises(ConfigError, match="sticks"):
        prior.prepare(SegmentLayout(10, ("a", "b")))
    with pytest.raises(ConfigError, match="prepared"):
        BoneDirectionsPrior().fit(np.zeros((5, 60)))


def test_a_run_keeps_every_bone_at_its_length(cli, clips):
    done = cli(["experiment=quick", "prior=bone_directions", "solver=gauss_newton",
                "prior.n_components=20"])
    assert done.returncode == 0, done.output
    estimates = np.load(done.run_dir / "estimates.npz")
    results = json.loads((done.run_dir / "results.json").read_text())
    walk = clips["walk"]
    layout = SegmentLayout(10, walk.marker_names, walk.sticks)
    found = bone_lengths(estimates["estimate"], layout)
    # One DeepMimic figure in every clip: the training lengths are walk's own.
    parent, child = np.array(walk.sticks).T
    own = np.linalg.norm(walk.markers[0, child] - walk.markers[0, parent], axis=-1)
    np.testing.assert_allclose(found, np.broadcast_to(own, found.shape), rtol=1e-8)
    # The Laplace posterior through the decode's Jacobian: every coordinate has one.
    assert results["uncertainty"]["walk"]["mean_mm"] > 0
    refused = cli(["experiment=quick", "prior=bone_directions", "solver=closed_form"])
    assert refused.returncode != 0 and "Traceback" not in refused.output
    assert "nonlinear_decode" in refused.stderr.strip().splitlines()[-1]
    # Its bones keep their lengths already: holding them as a constraint is refused.
    refused = cli(["experiment=quick", "prior=bone_directions", "solver=gauss_newton",
                   "solver.constraints=[bone_lengths]"])
    assert refused.returncode != 0 and "Traceback" not in refused.output
    last = refused.stderr.strip().splitlines()[-1]
    assert "solver.constraints" in last and "bone_lengths" in last
    assert not (refused.run_dir / "results.json").exists()


@pytest.fixture(scope="module")
def free_standing(clips):
    return _fit(clips, translation_std=10.0)


def test_a_free_standing_figure_moves_rigidly_with_its_three_position_modes(free_standing):
    """translation_std: three more modes, orthonormal to the learnt ones, each moving the
    whole figure by c / sqrt(n) (n = frames x roots) at no cost in bone lengths, with the
    variance std^2 n."""
    prior, layout, _ = free_standing
    basis = prior.chain_basis_
    assert basis.shape[1] == 15 and prior.n_components == 15
    np.testing.assert_allclose(basis.T @ basis, np.eye(15), atol=1e-10)
    count = layout.n_frames * len(prior.chain_.roots)
    np.testing.assert_allclose(prior.variances_[12:], 100.0 * count, rtol=1e-12)
    coeffs = prior.sample(2, np.random.default_rng(3))
    for axis, shift in enumerate((0.7, -1.3, 2.1)):
        moved = coeffs.copy()
        moved[:, 12 + axis] += shift * np.sqrt(count)
        offset = layout.unflatten(prior.decode(moved) - prior.decode(coeffs))
        expected = np.zeros(3)
        expected[axis] = shift
        np.testing.assert_allclose(offset, np.broadcast_to(expected, offset.shape), atol=1e-9)


def test_a_free_standing_prior_does_not_learn_where_the_clips_were(free_standing, fitted):
    """The same motion anywhere has the same energy: the learnt modes see no position (the
    anchored prior's do)."""
    prior, layout, train = free_standing
    far = layout.flatten(layout.unflatten(train[:20]) + np.array([30.0, -12.0, 0.5]))
    np.testing.assert_allclose(prior.encode(far)[:, :12], prior.encode(train[:20])[:, :12],
                               atol=1e-9)
    anchored = fitted[0]
    assert np.abs(anchored.encode(far) - anchored.encode(train[:20])).max() > 1.0
