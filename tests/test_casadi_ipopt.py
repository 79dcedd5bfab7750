"""Solver ``casadi_ipopt`` on the embedded DeepMimic data: without constraints it is the
closed form (coefficient formulation) or the probabilistic-PCA posterior mean (segment
formulation); with constraints the estimates keep the training bone lengths, bend the knees
the training way and keep the feet above the floor, and they are closer to the truth on
held-out clips than the closed form; the NLP is built once per fold; non-convergence is
reported."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from bayesmotion.errors import ConfigError
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.casadi_ipopt import (
    CasadiIpoptConfig,
    CasadiIpoptSolver,
    ConstrainedSolution,
    bayesmotion_plugins,
)
from bayesmotion.plugins.casadi_ipopt.constraints import hinge_values, learn_constraints
from bayesmotion.plugins.casadi_ipopt.ipopt_starts import START_KINDS
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.mpjpe import per_segment_mpjpe, remove_depth_offset
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import (
    SegmentLayout,
    augment_by_rotation,
    cut_segments,
    normalize_segments,
)

log = logging.getLogger(__name__)

# IPOPT at tol 1e-10 on a strictly convex quadratic lands ~1e-12 relative from the exact
# minimum (measured: 9e-13); 1e-6 is the agreement the solver promises.
AGREEMENT = 1e-6
# Equality constraints on squared lengths hold to IPOPT's tolerance (~1e-13 m measured).
LENGTH_TOL = 1e-6
# IPOPT relaxes inequality bounds by 1e-8 relative (bound_relax_factor).
INEQUALITY_TOL = 1e-7


def solver(**options) -> CasadiIpoptSolver:
    return CasadiIpoptSolver(CasadiIpoptConfig(plugin="casadi_ipopt", **options))


@pytest.fixture(scope="module")
def clips():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)


class Fold:
    """Train on every clip but the held-out ones (turned by 0 and 90 degrees), observe the
    held-out ones orthographically with 5 mm noise."""

    def __init__(self, clips, held_out: list[str], k: int, seed: int = 0) -> None:
        train = [c for c in clips if c.name not in held_out]
        test = [c for c in clips if c.name in held_out]
        self.train = cut_segments(augment_by_rotation(train, [0, 90]), 10, 5)
        self.test = cut_segments(test, 10, 5)
        self.layout = self.test.layout
        self.prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian",
                                                        n_components=k)).fit(self.train.segments)
        self.observation = OrthographicObservation(
            OrthographicConfig(plugin="orthographic", noise_std=0.005))
        self.batch = self.observation.simulate(self.test.segments, self.layout,
                                               np.random.default_rng(seed))

    def solve(self, s: CasadiIpoptSolver, batch: ObservationBatch | None = None):
        s.prepare(self.train.segments, self.train.layout)
        return s.solve(self.prior, self.observation, batch or self.batch, self.layout)

    def closed_form(self) -> np.ndarray:
        return ClosedFormSolver().solve(self.prior, self.observation, self.batch,
                                        self.layout).coeffs

    def mpjpe_mm(self, segments: np.ndarray) -> float:
        """Depth-aligned MPJPE over the held-out segments, in mm."""
        truth = self.layout.unflatten(self.test.segments)
        estimate = self.layout.unflatten(segments)
        aligned = remove_depth_offset(estimate, truth, self.observation.view_direction())
        return float(per_segment_mpjpe(aligned, truth).mean() * 1000.0)


@pytest.fixture(scope="module")
def walk50(clips):
    return Fold(clips, ["walk"], 50)


@pytest.fixture(scope="module")
def walk20(clips):
    return Fold(clips, ["walk"], 20)


@pytest.fixture(scope="module")
def jump20(clips):
    return Fold(clips, ["jump"], 20)


@pytest.fixture(scope="module")
def walk20_all(walk20):
    """All constraints, training bone lengths, every start: the solver's default."""
    return walk20.solve(solver())


def frames_of(layout: SegmentLayout, segments: np.ndarray) -> np.ndarray:
    return layout.unflatten(segments)


def stick_lengths(layout: SegmentLayout, segments: np.ndarray) -> np.ndarray:
    """(N, L, n_sticks)"""
    frames = frames_of(layout, segments)
    a, b = np.array(layout.sticks).T
    return np.linalg.norm(frames[:, :, b] - frames[:, :, a], axis=-1)


# ---------------------------------------------------------------- (a) agreement
def test_unconstrained_agrees_with_closed_form(walk50):
    """K = 50, from the prior mean only (the closed-form start would start at the answer)."""
    solution = walk50.solve(solver(constraints=[], starts=["prior_mean"]))
    exact = walk50.closed_form()
    relative = np.abs(solution.coeffs - exact).max() / np.abs(exact).max()
    log.info("casadi_ipopt vs closed_form, K=50: %.2e relative", relative)
    assert relative < AGREEMENT
    np.testing.assert_allclose(solution.coeffs, exact, rtol=AGREEMENT,
                               atol=AGREEMENT * np.abs(exact).max())
    assert solution.converged.all()
    assert solution.info["formulation"] == "coefficients"
    assert solution.info["constraints"] == []
    np.testing.assert_allclose(solution.segments, walk50.prior.decode(solution.coeffs))


def test_unconstrained_every_start_agrees(walk20):
    """The energy is a strictly convex quadratic: every start ends at the same minimum."""
    solution = walk20.solve(solver(constraints=[], starts=list(START_KINDS[:4])))
    exact = walk20.closed_form()
    np.testing.assert_allclose(solution.coeffs, exact, rtol=AGREEMENT,
                               atol=AGREEMENT * np.abs(exact).max())
    assert len(solution.info["starts"]) == 8     # mean, closed form, figure, 5 limbs


def test_segment_formulation_is_the_ppca_posterior_mean(walk20):
    """Without constraints the segment formulation minimises a quadratic in (alpha, x):
    solve its normal equations independently with numpy."""
    s = solver(constraints=[], formulation="segment", starts=["prior_mean"])
    solution = walk20.solve(s)
    prior, layout = walk20.prior, walk20.layout
    std = solution.info["residual_std_m"]
    p = walk20.observation.matrix(layout)
    sigma = walk20.observation.noise_std(layout)
    k, d = prior.n_components, layout.dim
    # energy = |alpha/sqrt(lam)|^2/2 + |x - m - U alpha|^2/(2 s^2) + |(P x - y)/sigma|^2/2
    rows = np.block([[np.diag(prior.variances_ ** -0.5), np.zeros((k, d))],
                     [-prior.basis_ / std, np.eye(d) / std],
                     [np.zeros((p.shape[0], k)), p / sigma[:, None]]])
    for i, y in enumerate(walk20.batch.values):
        rhs = np.concatenate([np.zeros(k), prior.mean_ / std, y / sigma])
        z = np.linalg.lstsq(rows, rhs, rcond=None)[0]
        np.testing.assert_allclose(solution.segments[i], z[k:], atol=1e-7)
        np.testing.assert_allclose(solution.coeffs[i], prior.encode(z[k:][None])[0],
                                   atol=1e-7)
    assert solution.converged.all()


# ---------------------------------------------------------------- (b) constraints hold
def test_constraints_hold(walk20, walk20_all):
    solution, layout = walk20_all, walk20.layout
    assert isinstance(solution, ConstrainedSolution)
    assert solution.converged.all(), solution.info["failures"]
    assert solution.info["formulation"] == "segment"
    assert solution.info["constraints"] == ["bone_lengths", "hinges", "floor"]
    learnt = learn_constraints(walk20.train.segments, walk20.train.layout, 0.5)
    # bone lengths: every stick in every frame as long as in the training frames
    error = np.abs(stick_lengths(layout, solution.segments) - learnt.bone_lengths)
    log.info("largest bone-length error: %.1e m", error.max())
    assert error.max() < LENGTH_TOL
    # hinges: the knees are consistent in training (99% here), the elbows are not
    assert solution.info["hinges_enabled"] == ["left_knee", "right_knee"]
    consistency = solution.info["hinge_consistency"]
    assert min(consistency["left_knee"], consistency["right_knee"]) >= 0.98
    assert max(consistency["left_elbow"], consistency["right_elbow"]) < 0.98
    assert "hinge left_elbow" in solution.info["constraints_skipped"]
    frames = frames_of(layout, solution.segments)
    for hinge in learnt.enabled_hinges:
        values = hinge.sign * hinge_values(frames, hinge.proximal, hinge.joint, hinge.distal,
                                           hinge.reference)
        assert values.min() >= -INEQUALITY_TOL
    # floor: feet not below the 0.5th percentile of the training foot heights
    assert frames[:, :, learnt.feet, 2].min() >= learnt.floor - INEQUALITY_TOL
    # the closed form breaks the bone lengths, so the constraints did something
    closed = walk20.prior.decode(walk20.closed_form())
    assert np.abs(stick_lengths(layout, closed) - learnt.bone_lengths).max() > 0.01
    json.dumps(solution.info, allow_nan=False)


def test_estimated_bone_lengths_are_constant_within_a_segment(walk20):
    solution = walk20.solve(solver(constraints=["bone_lengths"], bone_lengths="estimated",
                                   starts=["closed_form", "mirror_figure"]))
    assert solution.converged.all()
    lengths = stick_lengths(walk20.layout, solution.segments)          # (N, L, S)
    assert np.abs(lengths - lengths[:, :1]).max() < LENGTH_TOL
    estimated = np.array(solution.info["estimated_bone_lengths_m"])    # (N, S)
    np.testing.assert_allclose(lengths[:, 0], estimated, atol=LENGTH_TOL)


def test_bone_lengths_cannot_hold_in_the_coefficient_span(walk20):
    """170 equalities in 20 unknowns: refused with the reason, before any solve."""
    with pytest.raises(ConfigError, match="formulation"):
        walk20.solve(solver(constraints=["bone_lengths"], formulation="coefficients"))


# ---------------------------------------------------------------- (c) better estimates
@pytest.mark.slow
def test_constraints_beat_the_closed_form_on_held_out_clips(walk20, walk20_all, jump20):
    for name, fold, solution in [("walk", walk20, walk20_all),
                                 ("jump", jump20, jump20.solve(solver()))]:
        closed = fold.mpjpe_mm(fold.prior.decode(fold.closed_form()))
        constrained = fold.mpjpe_mm(solution.segments)
        projected = fold.mpjpe_mm(fold.prior.decode(solution.coeffs))
        log.info("%s, K=20: depth-aligned MPJPE closed form %.1f mm, constrained %.1f mm "
                 "(its projection on the basis %.1f mm), %.2f s per segment", name, closed,
                 constrained, projected, solution.info["seconds_per_segment"])
        assert constrained < closed
        # what the runner measures today, prior.decode(coeffs), is better as well
        assert projected < closed


# ---------------------------------------------------------------- (d) built once
def test_the_nlp_is_built_once_per_fold(walk20, jump20):
    s = solver(constraints=["hinges", "floor"], starts=["closed_form"])
    walk20.solve(s)
    assert s.builds_ == 1
    again = walk20.solve(s, walk20.batch.select(slice(0, 2)))   # prepare again, same fold
    assert s.builds_ == 1 and again.info["nlp_builds"] == 0
    jump20.solve(s)                                              # another fold: new prior
    assert s.builds_ == 2
    jump20.solve(s)
    assert s.builds_ == 2


# ---------------------------------------------------------------- (e) non-convergence
def test_non_convergence_is_reported(walk20, caplog):
    with caplog.at_level(logging.WARNING):
        solution = walk20.solve(solver(max_iterations=1, starts=["closed_form"]))
    assert not solution.converged.any()
    assert solution.info["converged"] == 0
    assert solution.info["statuses"] == {"Maximum_Iterations_Exceeded": len(walk20.batch)}
    assert len(solution.info["failures"]) == len(walk20.batch)
    assert "did not converge" in caplog.text
    assert np.isfinite(solution.coeffs).all()
    json.dumps(solution.info, allow_nan=False)


# ---------------------------------------------------------------- what is skipped
def test_centred_segments_have_no_floor(walk20):
    layout = walk20.layout
    centred = normalize_segments(walk20.train.segments, layout, "center")
    s = solver(constraints=["floor", "hinges"], starts=["closed_form"])
    s.prepare(centred, layout)
    assert s.learnt_.floor is None
    test = normalize_segments(walk20.test.segments, layout, "center")
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=10)).fit(
        centred)
    batch = walk20.observation.simulate(test, layout, np.random.default_rng(0))
    solution = s.solve(prior, walk20.observation, batch, layout)
    assert solution.info["constraints"] == ["hinges"]
    assert "centred" in solution.info["constraints_skipped"]["floor"]


def test_missing_hinge_markers_are_skipped():
    layout = SegmentLayout(2, ("pelvis", "left_hip", "right_hip", "left_knee", "left_ankle",
                               "right_knee"), ((0, 1), (0, 2), (1, 3), (3, 4), (2, 5)))
    train = np.random.default_rng(0).normal(size=(5, layout.dim)) + 1.0
    learnt = learn_constraints(train, layout, 0.5)
    assert [h.name for h in learnt.hinges] == ["left_knee"]
    assert "right_ankle" in learnt.skipped["hinge right_knee"]
    assert "left_shoulder" in learnt.skipped["hinge left_elbow"]
    assert learnt.feet == [4]


def test_a_callers_start_is_the_only_one_and_keeps_the_constraints(walk20, walk20_all):
    """solve(..., initial=...) (an interactive session, sequences.inference=blend_restart):
    IPOPT runs from the caller's coefficients alone, under the same constraints."""
    s = solver()
    s.prepare(walk20.train.segments, walk20.train.layout)
    restarted = s.solve(walk20.prior, walk20.observation, walk20.batch, walk20.layout,
                        initial=walk20_all.coeffs)
    assert restarted.info["starts"] == ["initial"]
    assert set(restarted.info["winner_per_segment"]) == {"initial"}
    assert restarted.converged.all(), restarted.info["failures"]
    learnt = learn_constraints(walk20.train.segments, walk20.train.layout, 0.5)
    error = np.abs(stick_lengths(walk20.layout, restarted.segments) - learnt.bone_lengths)
    assert error.max() < LENGTH_TOL
    with pytest.raises(ValueError, match="initial must be finite coefficients"):
        s.solve(walk20.prior, walk20.observation, walk20.batch, walk20.layout,
                initial=walk20_all.coeffs[:, :3])


def test_plugin_declarations_and_config_errors():
    assert bayesmotion_plugins() == [CasadiIpoptSolver]
    assert CasadiIpoptSolver.name == "casadi_ipopt"
    assert CasadiIpoptSolver.requires == {"prior": {"casadi"}, "observation": {"casadi"}}
    assert {"iterative", "constraints", "multi_start", "warm_start"} <= \
        CasadiIpoptSolver.capabilities
    train = np.zeros((3, 6))
    layout = SegmentLayout(1, ("a", "b"))
    with pytest.raises(ConfigError, match="solver.constraints"):
        solver(constraints=["knees"]).prepare(train, layout)
    with pytest.raises(ConfigError, match="not handled by this solver.*gauss_newton"):
        solver(constraints=["bone_lengths", "contact"]).prepare(train, layout)
    with pytest.raises(ConfigError, match="solver.starts"):
        solver(starts=["random"]).prepare(train, layout)
    with pytest.raises(ConfigError, match="solver.tolerance"):
        solver(tolerance=0.0).prepare(train, layout)


class _NoJacobian(OrthographicObservation):
    """Markers seen through a CasADi form only: no matrix, no Jacobian, so no Gauss-Newton."""

    capabilities = frozenset({"casadi", "gaussian_noise"})

    def casadi_predict(self, segment, layout):
        import casadi

        return casadi.DM(OrthographicObservation.matrix(self, layout)) @ segment


def test_the_gauss_newton_start_gives_way_where_it_cannot_apply(walk20):
    observation = _NoJacobian(OrthographicConfig(plugin="orthographic", noise_std=0.005))
    s = solver(constraints=[], hessian="exact")     # auto: limited memory, not linear
    s.prepare(walk20.train.segments, walk20.layout)
    solution = s.solve(walk20.prior, observation, walk20.batch, walk20.layout)
    assert "no Jacobian" in solution.info["constraints_skipped"]["start gauss_newton"]
    assert solution.info["starts"] == ["prior_mean"]
    assert solution.converged.all()
    np.testing.assert_allclose(solution.coeffs, walk20.closed_form(), rtol=AGREEMENT,
                               atol=AGREEMENT * np.abs(walk20.closed_form()).max())


def test_the_hessian_is_exact_for_linear_models_and_limited_memory_otherwise():
    from bayesmotion.plugins.casadi_ipopt.solver import hessian_choice

    linear = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    assert hessian_choice("auto", linear) == "exact"
    assert hessian_choice("auto", _NoJacobian(OrthographicConfig(plugin="orthographic"))) \
        == "limited_memory"
    assert hessian_choice("exact", _NoJacobian(OrthographicConfig(plugin="orthographic"))) \
        == "exact"


@pytest.mark.parametrize("overrides, message", [
    (["observation.noise=student_t"], "heavy-tailed noise (Student-t): use solver=gauss_newton"),
    (["solver.constraints=[bone_lengths,contact]"], "not handled by this solver"),
])
def test_what_its_config_cannot_do_is_refused_before_any_data_is_loaded(cli, tmp_path,
                                                                        overrides, message):
    """A further source that does not exist would be the first thing loaded: the solver's
    refusal comes first, in one line, and the run directory holds only its record."""
    missing = tmp_path / "nowhere.bvh"
    done = cli(["experiment=keypoints", "solver=casadi_ipopt", *overrides,
                "+source@sources.more=bvh", f"sources.more.paths=[{missing}]"])
    assert done.returncode == 2, done.output
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "nowhere" not in lines[0], lines
    assert [p.name for p in done.run_dir.iterdir()] == ["failure.json"]
