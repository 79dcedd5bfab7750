"""The gauss_newton solver and its parts: Levenberg-Marquardt batched over segments and
starts, the Gauss-Newton terms by frame, the probabilistic PCA segment prior, the
constraint penalties and the bone-length retraction."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.errors import CapabilityError, ConfigError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.inference.forms import observation_jacobian
from bayesmotion.inference.kinematic_constraints import (
    PenaltyWeights,
    constraint_violations,
    learn_constraints,
    penalty_residuals,
    project_bone_lengths,
    stick_tree,
)
from bayesmotion.inference.least_squares_terms import ObservationTerms
from bayesmotion.inference.numerics import numerical_gradient, numerical_jacobian
from bayesmotion.inference.segment_prior import SegmentGaussian, subspace_residual_std
from bayesmotion.interfaces import ObservationBatch, ObservationContext
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.gauss_newton import GaussNewtonConfig, GaussNewtonSolver
from bayesmotion.plugins.gmm import GmmConfig, GmmPrior
from bayesmotion.plugins.mpjpe import per_segment_mpjpe, remove_depth_offset
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.springs import SpringsConfig, SpringsObservation
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

# The promise: on linear Gaussian observations gauss_newton equals closed_form to
# 1e-8 relative (measured with the defaults: 2e-11; 2e-14 for the mixture).
AGREEMENT = 1e-8
EVERY_CONSTRAINT = ["bone_lengths", "hinges", "floor"]


def solver(**options) -> GaussNewtonSolver:
    return GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton", **options))


@pytest.fixture(scope="module")
def clips():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)


class Fold:
    """Train on the other clips (turned by 0 and 90 degrees), observe the held-out ones
    orthographically with 5 mm noise."""

    def __init__(self, clips, held_out: list[str], k: int, prior=None) -> None:
        self.train = cut_segments(augment_by_rotation(
            [c for c in clips if c.name not in held_out], [0, 90]), 10, 5)
        self.test = cut_segments([c for c in clips if c.name in held_out], 10, 5)
        self.layout = self.test.layout
        self.prior = (prior or PcaGaussianPrior(PcaGaussianConfig(
            plugin="pca_gaussian", n_components=k))).fit(self.train.segments,
                                                         np.random.default_rng(0))
        self.observation = OrthographicObservation(
            OrthographicConfig(plugin="orthographic", noise_std=0.005))
        self.batch = self.observation.simulate(self.test.segments, self.layout,
                                               np.random.default_rng(1))

    def solve(self, s, observation=None, batch=None, **options):
        s.prepare(self.train.segments, self.layout)
        return s.solve(self.prior, observation or self.observation, batch or self.batch,
                       self.layout, **options)

    def mpjpe_mm(self, segments: np.ndarray) -> float:
        truth = self.layout.unflatten(self.test.segments)
        aligned = remove_depth_offset(self.layout.unflatten(segments), truth,
                                      self.observation.view_direction())
        return float(per_segment_mpjpe(aligned, truth).mean() * 1000.0)


@pytest.fixture(scope="module")
def fold(clips):
    return Fold(clips, ["walk", "jump"], 50)


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# ---------------------------------------------------------------- against the closed form
def test_equals_the_closed_form_on_markers(fold):
    exact = ClosedFormSolver().solve(fold.prior, fold.observation, fold.batch, fold.layout)
    solution = fold.solve(solver())
    assert relative(solution.coeffs, exact.coeffs) < AGREEMENT
    assert solution.converged.all()
    report = solution.info["per_segment"]
    assert len(report["iterations"]) == len(fold.batch) == len(report["seconds"])
    assert all(report["converged"]) and min(report["iterations"]) >= 1
    assert solution.info["formulation"] == "coefficients"


def test_equals_the_closed_form_on_markers_and_springs(fold):
    springs = SpringsObservation(SpringsConfig(plugin="springs", every_n_frames=3, std=0.02))
    both = CompositeObservation([fold.observation, springs])
    batch = both.join([fold.batch, springs.simulate(fold.test.segments, fold.layout,
                                                     np.random.default_rng(2))],
                       both.parts, fold.layout)
    exact = ClosedFormSolver().solve(fold.prior, both, batch, fold.layout)
    assert relative(fold.solve(solver(), both, batch).coeffs, exact.coeffs) < AGREEMENT


def test_a_mixture_equals_the_closed_form_component_by_component(clips):
    mixture = Fold(clips, ["walk"], 0, GmmPrior(GmmConfig(plugin="gmm", n_components=12,
                                                          mixture_components=2)))
    exact = ClosedFormSolver().solve(mixture.prior, mixture.observation, mixture.batch,
                                     mixture.layout)
    solution = mixture.solve(solver())
    assert relative(solution.coeffs, exact.coeffs) < AGREEMENT
    assert solution.info["mixture"] == "components"


def test_the_callers_start_alone_converges_at_once(fold):
    """An interactive session passes the last solution: from the exact answer, one step."""
    exact = ClosedFormSolver().solve(fold.prior, fold.observation, fold.batch, fold.layout)
    solution = fold.solve(solver(), initial=exact.coeffs)
    assert relative(solution.coeffs, exact.coeffs) < AGREEMENT
    assert max(solution.info["per_segment"]["iterations"]) <= 2
    assert set(solution.info["start_won"]) == {"initial"}


# ---------------------------------------------------------------- the parts
def test_edge_sensor_terms_are_the_energy_its_gradient_and_gauss_newton_curvature(clips):
    clip = next(c for c in clips if c.name == "walk")
    test = cut_segments([clip], 10, 5).select(np.arange(2))
    layout = test.layout
    edges = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors", grid_columns=5,
                                                     grid_rows=4))
    edges.bind(ObservationContext(
        renderer=AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8)),
        camera=ImageCamera.framing(clip.markers, 0.0, 160, 128)))
    batch = edges.simulate(test.segments, layout, np.random.default_rng(0))
    point = test.segments + np.random.default_rng(1).normal(0, 0.02, test.segments.shape)
    terms = ObservationTerms(edges, layout)(point, batch)
    np.testing.assert_allclose(terms.energy, edges.energy(point, batch, layout), rtol=1e-12)
    numeric = numerical_gradient(lambda x: edges.energy(x, batch, layout), point)
    np.testing.assert_allclose(terms.gradient, numeric, rtol=1e-5,
                               atol=1e-6 * np.abs(numeric).max())
    jacobian = observation_jacobian(edges, point, layout)                 # (N, R, D)
    weighted = jacobian / edges.noise_std(layout)[None, :, None]
    dense = np.swapaxes(weighted, 1, 2) @ weighted
    width = layout.n_markers * 3
    for f in range(layout.n_frames):
        block = dense[:, f * width:(f + 1) * width, f * width:(f + 1) * width]
        np.testing.assert_allclose(terms.blocks[:, f], block, rtol=1e-9,
                                   atol=1e-12 * np.abs(dense).max())
    # Off the diagonal blocks the curvature is zero: the frames are independent.
    off = dense.copy()
    for f in range(layout.n_frames):
        off[:, f * width:(f + 1) * width, f * width:(f + 1) * width] = 0
    assert np.abs(off).max() == 0


def test_the_segment_prior_is_the_ppca_gaussian(fold):
    s = subspace_residual_std(fold.train.segments, fold.prior)
    assert 0.005 < s < 0.2                       # metres per coordinate, what K leaves out
    prior = SegmentGaussian.from_prior(fold.prior, s)
    covariance = (fold.prior.basis_ * fold.prior.variances_) @ fold.prior.basis_.T \
        + s ** 2 * np.eye(fold.layout.dim)
    precision = np.linalg.inv(covariance)
    rng = np.random.default_rng(3)
    x = fold.test.segments[:3] + rng.normal(0, 0.05, (3, fold.layout.dim))
    d = x - fold.prior.mean_
    np.testing.assert_allclose(prior.gradient(x), d @ precision, rtol=1e-6,
                               atol=1e-8 * np.abs(d @ precision).max())
    np.testing.assert_allclose(prior.energy(x), 0.5 * np.einsum("ni,ij,nj->n", d, precision,
                                                                 d), rtol=1e-8)
    # The Woodbury solve against a dense one, with random frame blocks.
    width, length = fold.layout.n_markers * 3, fold.layout.n_frames
    a = rng.normal(size=(2, length, width, width))
    blocks = a @ np.swapaxes(a, 2, 3) + s ** -2 * np.eye(width)
    rhs = rng.normal(size=(2, fold.layout.dim))
    dense = np.zeros((2, fold.layout.dim, fold.layout.dim))
    for f in range(length):
        dense[:, f * width:(f + 1) * width, f * width:(f + 1) * width] = blocks[:, f]
    dense -= prior.q @ prior.c @ prior.q.T
    expected = np.linalg.solve(dense, rhs[..., None])[..., 0]
    np.testing.assert_allclose(prior.solve_inplace(blocks.copy(), rhs), expected, rtol=1e-7,
                               atol=1e-9 * np.abs(expected).max())
    # The Laplace evidence's determinants: the covariance's and the curvature's (the
    # determinant lemma) against dense ones.
    assert prior.log_normaliser() == pytest.approx(-0.5 * np.linalg.slogdet(covariance)[1],
                                                   rel=1e-10)
    np.testing.assert_allclose(prior.log_det_curvature(blocks - s ** -2 * np.eye(width)),
                               np.linalg.slogdet(dense)[1], rtol=1e-10)


def dense_segment_problem(fold, residual_std: float, component=None):
    """The whole-segment Gaussian of the fold's prior (or a mixture's component) and the
    observation's design, dense: ``centre (D,)``, ``covariance (D, D)``, ``H (R, D)``."""
    prior = fold.prior
    mean = np.zeros(prior.n_components) if component is None else component[0]
    spread = np.diag(prior.variances_) if component is None else component[1]
    centre = prior.mean_ + prior.basis_ @ mean
    covariance = prior.basis_ @ spread @ prior.basis_.T + residual_std ** 2 * np.eye(
        fold.layout.dim)
    return centre, covariance, fold.observation.matrix(fold.layout)


def exact_log_evidence(fold, rows, centre, covariance, design, noise_std: float):
    """``log int N(x; centre, covariance) exp(-|(H x - y)/sigma|^2 / 2) dx`` per segment:
    the marginal likelihood of the observed values plus the likelihood's normaliser (the
    energy leaves it out)."""
    from scipy.stats import multivariate_normal

    out = []
    for row in rows:
        seen = fold.batch.mask[row]
        h, y = design[seen], fold.batch.values[row][seen]
        marginal = h @ covariance @ h.T + noise_std ** 2 * np.eye(len(y))
        out.append(multivariate_normal(h @ centre, marginal).logpdf(y)
                   + 0.5 * len(y) * np.log(2 * np.pi * noise_std ** 2))
    return np.array(out)


def test_the_segment_laplace_evidence_is_exact_for_linear_gaussian_observations(fold):
    """On markers without penalties the whole-segment posterior is Gaussian, so its
    Laplace evidence at the minimum is the exact marginal likelihood."""
    from bayesmotion.inference.gauss_newton import SegmentProblem

    s, rows = 0.02, np.arange(3)
    centre, covariance, design = dense_segment_problem(fold, s)
    problem = SegmentProblem(SegmentGaussian.from_prior(fold.prior, s),
                             ObservationTerms(fold.observation, fold.layout),
                             fold.batch, fold.layout)
    precision = np.linalg.inv(covariance)
    minima = []
    for row in rows:
        seen = fold.batch.mask[row]
        h, y = design[seen], fold.batch.values[row][seen]
        curvature = precision + h.T @ h / 0.005 ** 2
        minima.append(np.linalg.solve(curvature, precision @ centre + h.T @ y / 0.005 ** 2))
    evidence = problem.log_evidence(np.array(minima), rows)
    expected = exact_log_evidence(fold, rows, centre, covariance, design, 0.005)
    np.testing.assert_allclose(evidence, expected, rtol=1e-9)


def test_a_mixture_solved_on_whole_segments_is_weighed_by_their_exact_evidence(clips):
    """Each component solved in the segment formulation: the weights are the exact
    posterior weights of the whole-segment mixture ``pi_c N(y; H c_c, H Cov_c H^T + R)``
    (the coefficients' evidence, which leaves out the residual, gives others)."""
    from scipy.special import logsumexp

    from bayesmotion.inference.mixture_components import ComponentPrior, laplace_log_weights

    mixture = Fold(clips, ["walk"], 0, GmmPrior(GmmConfig(plugin="gmm", n_components=12,
                                                          mixture_components=2)))
    rows = np.arange(4)
    batch = mixture.batch.select(rows)
    s = 0.02
    gaussian = mixture.prior.gaussian_mixture()
    components = [ComponentPrior(mixture.prior, gaussian, c) for c in range(2)]
    segment_solver = solver(formulation="segment", residual_std=s, tolerance=1e-12)
    segment_solver.prepare(mixture.train.segments, mixture.layout)
    solutions = [segment_solver.solve(c, mixture.observation, batch, mixture.layout)
                 for c in components]
    assert all(sol.log_evidence is not None for sol in solutions)
    weights = laplace_log_weights(components, solutions, mixture.observation, batch,
                                  mixture.layout)
    exact = np.array([np.log(gaussian.weights[c]) + exact_log_evidence(
        mixture, rows, *dense_segment_problem(mixture, s, (gaussian.means[c],
                                                           gaussian.covariances[c])), 0.005)
        for c in range(2)])
    exact -= logsumexp(exact, axis=0)
    np.testing.assert_allclose(weights, exact, rtol=1e-8, atol=1e-6)


def test_penalty_jacobians_are_the_residuals_derivatives(fold):
    learnt = learn_constraints(fold.train.segments, fold.layout, 0.5)
    rng = np.random.default_rng(4)
    noisy = fold.test.segments[:2] + rng.normal(0, 0.05, (2, fold.layout.dim))
    frames = fold.layout.unflatten(noisy)
    frames[..., 2] -= 0.3                        # some feet below the floor
    weights = PenaltyWeights(0.01, 0.05, 0.01)
    residuals, jacobians = penalty_residuals(frames, learnt, EVERY_CONSTRAINT, weights)
    assert residuals.shape[2] == len(fold.layout.sticks) + len(learnt.enabled_hinges) + len(
        learnt.feet)
    assert (residuals[..., len(fold.layout.sticks):] <= 0).all()     # one-sided
    flat = frames.reshape(-1, fold.layout.n_markers * 3)

    def frame_residuals(x):
        r, _ = penalty_residuals(x.reshape(-1, 1, fold.layout.n_markers, 3), learnt,
                                 EVERY_CONSTRAINT, weights)
        return r[:, 0]

    numeric = numerical_jacobian(frame_residuals, flat)              # (F, Q, M3)
    analytic = jacobians.reshape(-1, *jacobians.shape[2:])
    active = np.abs(residuals.reshape(len(flat), -1)) > 1e-3         # away from the kinks
    np.testing.assert_allclose(np.where(active[..., None], analytic, 0),
                               np.where(active[..., None], numeric, 0), rtol=1e-5, atol=1e-4)


def test_contact_puts_each_frames_lowest_foot_on_the_floor_either_way(fold):
    learnt = learn_constraints(fold.train.segments, fold.layout, 0.5)
    frames = np.array(fold.layout.unflatten(fold.test.segments[:3]))
    frames[0, ..., 2] += 0.05                       # floating
    frames[1, ..., 2] -= 0.1                        # sunk
    weights = PenaltyWeights(contact_m=0.02)
    residuals, jacobians = penalty_residuals(frames, learnt, ["contact"], weights)
    lowest = frames[:, :, learnt.feet, 2].min(axis=2)
    assert residuals.shape == frames.shape[:2] + (1,)
    np.testing.assert_allclose(residuals[..., 0], (lowest - learnt.floor) / 0.02, atol=1e-12)
    assert (residuals[0] > 0).all() and (residuals[1] < 0).all()       # two-sided
    flat = frames.reshape(-1, fold.layout.n_markers * 3)

    def frame_residuals(x):
        r, _ = penalty_residuals(x.reshape(-1, 1, fold.layout.n_markers, 3), learnt,
                                 ["contact"], weights)
        return r[:, 0]

    numeric = numerical_jacobian(frame_residuals, flat)
    heights = np.sort(frames[:, :, learnt.feet, 2].reshape(len(flat), -1), axis=1)
    apart = (heights[:, 1] - heights[:, 0]) > 1e-3   # no two feet tied for lowest
    analytic = jacobians.reshape(len(flat), 1, -1)
    np.testing.assert_allclose(analytic[apart], numeric[apart], rtol=1e-5, atol=1e-4)
    assert (np.count_nonzero(analytic, axis=2) == 1).all()              # the lowest foot's z
    assert constraint_violations(frames, learnt, ["contact"])["contact_m"] == pytest.approx(
        np.abs(lowest - learnt.floor).max())


def test_the_retraction_sets_every_bone_length_and_keeps_what_holds(fold):
    learnt = learn_constraints(fold.train.segments, fold.layout, 0.5)
    tree = stick_tree(fold.layout.sticks, fold.layout.n_markers)
    assert len(tree) == len(fold.layout.sticks)                     # the figure is a tree
    rng = np.random.default_rng(5)
    frames = fold.layout.unflatten(fold.test.segments[:2]) + rng.normal(0, 0.03, (2, 10, 18, 3))
    projected = project_bone_lengths(frames, learnt.bone_lengths, tree)
    violation = constraint_violations(projected, learnt, ["bone_lengths"])
    assert violation["bone_length_m"] < 1e-12
    again = project_bone_lengths(projected, learnt.bone_lengths, tree)
    np.testing.assert_allclose(again, projected, atol=1e-12)        # a projection


# ---------------------------------------------------------------- constraints
@pytest.fixture(scope="module")
def walk(clips):
    return Fold(clips, ["walk"], 20)


def test_every_constraint_holds_and_the_estimate_improves(walk):
    free = walk.solve(solver())
    bound = walk.solve(solver(constraints=EVERY_CONSTRAINT))
    assert bound.info["formulation"] == "segment"
    violations = bound.info["constraint_violations"]
    assert violations["bone_length_m"] < 1e-9                       # exact, by retraction
    # Penalties hold to about their standard deviation (1e-3 by default).
    assert violations["hinge"] < 5e-3 and violations["floor_m"] < 5e-3
    # Measured on walk (K = 20): 140 mm without, about 85 with the constraints.
    assert walk.mpjpe_mm(bound.segments) < walk.mpjpe_mm(walk.prior.decode(free.coeffs)) - 30
    np.testing.assert_allclose(bound.coeffs, walk.prior.encode(bound.segments))


def test_pruning_drops_the_hopeless_folds_early(walk):
    """Under constraints the mirrored folds end at different minima: after one step most
    lie far above the best, and pruning them saves their iterations."""
    full = walk.solve(solver(constraints=EVERY_CONSTRAINT, prune_after=0))
    pruned = walk.solve(solver(constraints=EVERY_CONSTRAINT, prune_after=1, prune_margin=1.0))
    assert full.info["starts_pruned"] == 0 < pruned.info["starts_pruned"]
    assert pruned.info["iterations_total"] < full.info["iterations_total"]
    assert np.all(np.isfinite(pruned.info["per_segment"]["energy"]))


def test_a_budget_stops_the_solve_and_says_so(walk):
    solution = walk.solve(solver(max_seconds=1e-6, constraints=EVERY_CONSTRAINT))
    assert solution.info["out_of_time"]
    assert not np.asarray(solution.converged).all()
    assert np.all(np.isfinite(solution.segments))


# ---------------------------------------------------------------- refusals
@pytest.mark.parametrize("options, key", [
    ({"constraints": ["elbows"]}, "solver.constraints"),
    ({"starts": []}, "solver.starts"),
    ({"starts": ["random"]}, "solver"),
])
def test_bad_options_are_refused_naming_the_key(walk, options, key):
    with pytest.raises(ConfigError) as refused:
        walk.solve(solver(**options))
    assert refused.value.key.startswith(key)


def test_constraints_need_prepare_and_initial_needs_its_shape(walk):
    with pytest.raises(ConfigError, match="prepare"):
        solver(constraints=["bone_lengths"]).solve(walk.prior, walk.observation, walk.batch,
                                                   walk.layout)
    with pytest.raises(ValueError, match="initial"):
        walk.solve(solver(), initial=np.zeros((1, 3)))


def test_bone_lengths_with_a_mixtures_own_energy_are_refused_naming_the_key(clips):
    mixture = Fold(clips, ["walk"], 0, GmmPrior(GmmConfig(plugin="gmm", n_components=12,
                                                          mixture_components=2)))
    with pytest.raises(ConfigError) as refused:
        mixture.solve(solver(constraints=["bone_lengths"], mixture="energy"))
    assert refused.value.key == "solver.mixture"


class _JacobianOnly(OrthographicObservation):
    """Markers through ``jacobian()`` alone (no matrix, no frame blocks): the general path."""

    capabilities = frozenset({"gradient", "gaussian_noise"})

    def jacobian(self, segments, layout):
        return OrthographicObservation.matrix(self, layout)


class _FrameDifferences(OrthographicObservation):
    """Each marker's image motion from one frame to the next: rows that span two frames."""

    capabilities = frozenset({"gradient", "gaussian_noise"})

    def _difference_matrix(self, layout):
        p = OrthographicObservation.matrix(self, layout)
        per_frame = p.shape[0] // layout.n_frames
        return p[per_frame:] - p[:-per_frame]

    def predict(self, segments, layout):
        return np.atleast_2d(segments) @ self._difference_matrix(layout).T

    def noise_std(self, layout):
        return np.full(self._difference_matrix(layout).shape[0], self.config.noise_std)

    def jacobian(self, segments, layout):
        return self._difference_matrix(layout)

    def simulate(self, segments, layout, rng):
        clean = self.predict(segments, layout)
        values = clean + rng.normal(0.0, self.config.noise_std, clean.shape)
        return ObservationBatch(values, np.ones(values.shape, dtype=bool))


def test_a_model_with_only_a_jacobian_takes_the_general_path(fold):
    plain = OrthographicObservation(OrthographicConfig(plugin="orthographic", noise_std=0.005))
    general = _JacobianOnly(OrthographicConfig(plugin="orthographic", noise_std=0.005))
    exact = ClosedFormSolver().solve(fold.prior, plain, fold.batch, fold.layout)
    assert relative(fold.solve(solver(), general).coeffs, exact.coeffs) < AGREEMENT


def test_a_model_coupling_frames_is_solved_on_coefficients_and_refused_on_segments(fold):
    """Rows that span frames have no frame blocks: the coefficient formulation uses the full
    Jacobian (checked against the normal equations), whole segments are refused."""
    model = _FrameDifferences(OrthographicConfig(plugin="orthographic", noise_std=0.005))
    batch = model.simulate(fold.test.segments, fold.layout, np.random.default_rng(6))
    solution = fold.solve(solver(), model, batch)
    design = model.jacobian(None, fold.layout) @ fold.prior.basis_
    weight = 1.0 / 0.005 ** 2
    offset = fold.prior.mean_ @ model.jacobian(None, fold.layout).T
    hessian = np.diag(1.0 / fold.prior.variances_) + weight * design.T @ design
    expected = np.linalg.solve(hessian, weight * design.T @ (batch.values - offset).T).T
    assert relative(solution.coeffs, expected) < AGREEMENT
    with pytest.raises(CapabilityError, match="couples frames"):
        fold.solve(solver(formulation="segment", residual_std=0.03), model, batch)


def test_ipopt_on_whole_segments_reports_the_same_evidence(fold):
    """casadi_ipopt in the segment formulation reports the Laplace evidence of its answers
    under the same problem: exact for markers without constraints."""
    from bayesmotion.plugins.casadi_ipopt import CasadiIpoptConfig, CasadiIpoptSolver

    s, rows = 0.02, np.arange(2)
    ipopt = CasadiIpoptSolver(CasadiIpoptConfig(plugin="casadi_ipopt", constraints=[],
                                                formulation="segment", residual_std=s,
                                                starts=["closed_form"]))
    ipopt.prepare(fold.train.segments, fold.layout)
    batch = fold.batch.select(rows)
    solution = ipopt.solve(fold.prior, fold.observation, batch, fold.layout)
    expected = exact_log_evidence(fold, rows, *dense_segment_problem(fold, s), 0.005)
    np.testing.assert_allclose(solution.log_evidence, expected, rtol=1e-7)
