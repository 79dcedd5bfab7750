"""On the default experiment, the iterative solvers without constraints agree with the
closed form (they minimise the same convex energy for a Gaussian prior)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.config.schema import store_schema
from bayesmotion.pipeline.runner import run_folds
from bayesmotion.plugin_manager import discover

REGISTRY = discover(os.environ)
ITERATIVE = [n for n in ("scipy", "casadi_ipopt") if n in REGISTRY.names("solver")]
UNCONSTRAINED = {"casadi_ipopt": ["solver.constraints=[]"]}
#: Five of the default experiment's clips held out (one fold: the prior fitted on the other
#: ten), walking, running, jumping, turning and upside down: every segment of them is
#: compared, in a fifth of the time of all fifteen folds.
FOLDS = ["split.mode=named", "split.test=[walk,run,jump,spin,cartwheel]"]


def coefficients(*overrides: str) -> list[np.ndarray]:
    store_schema()
    REGISTRY.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        cfg = compose("config", overrides=["analysis.figures=false", *FOLDS, *overrides])
    return [fold.solution.coeffs for fold in run_folds(cfg, REGISTRY).folds]


def relative(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    a, b = np.concatenate(a), np.concatenate(b)
    return float(np.abs(a - b).max() / np.abs(b).max())


PRIORS = {"pca_gaussian": ["prior=pca_gaussian"],
          "gmm_one_component": ["prior=gmm", "prior.mixture_components=1"],
          "gmm": ["prior=gmm"],
          "gmm_mmse": ["prior=gmm", "prior.estimate=mmse"]}
# IPOPT runs the two priors; the one-component and mmse variants go through the same code
# in both solvers (bayesmotion.inference.mixture_components), checked on the faster scipy.
CASES = [(prior, solver) for solver in ITERATIVE for prior in PRIORS
         if solver == "scipy" or prior in ("pca_gaussian", "gmm")]


@pytest.mark.slow
@pytest.mark.parametrize("prior_name, solver", CASES, ids=["-".join(c) for c in CASES])
def test_iterative_solvers_agree_with_the_closed_form(prior_name, solver):
    """Every test segment (:data:`FOLDS`), to 1e-6 relative in the coefficients. For the
    mixture (3 components by default) the iterative solvers solve one Gaussian problem per
    component and weight them by the Laplace evidence, exact for this linear observation
    (bayesmotion.inference.mixture_components), so both the heaviest-component and the mixture-mean
    estimate match the closed form's."""
    prior = PRIORS[prior_name]
    exact = coefficients(*prior, "solver=closed_form")
    iterative = coefficients(*prior, f"solver={solver}", *UNCONSTRAINED.get(solver, []))
    assert relative(iterative, exact) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("solver", ITERATIVE)
def test_mixture_energy_mode_is_the_heaviest_components_mean_where_it_dominates(solver):
    """With ``solver.mixture=energy`` Eq. 7's minimum is the posterior's mode, which equals
    the heaviest component's posterior mean (the closed form's `map` estimate) where that
    component carries all the weight; elsewhere the two differ by design."""
    options = ["prior=gmm", "prior.mixture_components=3"]
    exact = coefficients(*options, "solver=closed_form")
    iterative = coefficients(*options, f"solver={solver}", "solver.mixture=energy",
                             *UNCONSTRAINED.get(solver, []))
    scale = np.abs(np.concatenate(exact)).max()
    differences = np.concatenate([np.abs(a - b).max(axis=1) for a, b in zip(iterative, exact)])
    # Most segments are dominated by one component: there the estimates coincide ...
    assert np.mean(differences < 1e-6 * scale) > 0.5
    # ... and not all: the mode is a different estimator where the weight is shared.
    assert np.mean(differences < 1e-6 * scale) < 1.0
