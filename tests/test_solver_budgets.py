"""Every iterative solver keeps to ``solver.max_seconds`` per segment and reports, per
segment, its iterations, seconds and convergence (what results.json carries)."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

REGISTRY = discover()
ITERATIVE = [name for name in REGISTRY.names("solver")
             if "iterative" in REGISTRY.get("solver", name).capabilities
             and REGISTRY.info("solver", name).distribution.startswith("bayesmotion ")]
# A constrained problem, so that every solver iterates (the unconstrained one is a
# quadratic that some solve in a step).
OPTIONS = {"casadi_ipopt": {"constraints": ["bone_lengths", "hinges"],
                            "starts": ["closed_form", "mirror_figure"]},
           "gauss_newton": {"constraints": ["bone_lengths", "hinges"]},
           "scipy": {"preconditioner": "prior"}}


@pytest.fixture(scope="module")
def problem():
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != "jump"], [0, 90]),
                         10, 5)
    test = cut_segments([c for c in clips if c.name == "jump"], 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=20)).fit(
        train.segments)
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    batch = observation.simulate(test.segments, test.layout, np.random.default_rng(0))
    return train, test, prior, observation, batch


def solve(problem, name: str, **options):
    train, test, prior, observation, batch = problem
    cls = REGISTRY.get("solver", name)
    solver = cls(cls.Config(plugin=name, **OPTIONS[name], **options))
    solver.prepare(train.segments, test.layout)
    return solver.solve(prior, observation, batch, test.layout)


@pytest.fixture(scope="module")
def unlimited(problem):
    """Each solver's solve without a budget, once for the tests below."""
    return {name: solve(problem, name) for name in ITERATIVE}


def test_every_iterative_solver_is_covered():
    assert set(ITERATIVE) == set(OPTIONS)


@pytest.mark.parametrize("name", ITERATIVE)
def test_results_report_each_segment(problem, unlimited, name):
    solution = unlimited[name]
    report = solution.info["per_segment"]
    n = len(problem[4])
    assert {"iterations", "seconds", "converged", "start"} <= set(report)
    assert len(report["iterations"]) == len(report["seconds"]) == len(report["converged"]) == n
    assert report["converged"] == np.asarray(solution.converged).tolist()
    assert all(i > 0 for i in report["iterations"]) and all(s > 0 for s in report["seconds"])


@pytest.mark.parametrize("name", ITERATIVE)
def test_a_spent_budget_stops_and_is_reported(problem, unlimited, name):
    solution = solve(problem, name, max_seconds=1e-4)
    report = solution.info["per_segment"]
    assert not all(report["converged"])
    assert np.all(np.isfinite(solution.coeffs))
    # Stopped early: far fewer iterations than the solve without a budget.
    full = unlimited[name].info["per_segment"]["iterations"]
    assert np.sum(report["iterations"]) < 0.5 * np.sum(full)
