"""Every (prior, observation, solver) combination of the built-in plugins, on a small
problem: it runs and gives finite estimates, or it is refused up front, naming what is
missing. None of them may fail any other way."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.capabilities import compatibility_matrix, fitting_renderer
from bayesmotion.config.schema import store_schema
from bayesmotion.errors import CapabilityError
from bayesmotion.pipeline.evaluation import estimator_metrics
from bayesmotion.pipeline.runner import run_folds
from bayesmotion.plugin_manager import discover

REGISTRY = discover(os.environ)
BUILTIN = [row for row in compatibility_matrix(REGISTRY)
           if all(REGISTRY.info(kind, name).distribution.startswith("bayesmotion ")
                  for kind, name in zip(("prior", "observation", "solver"), row[:3]))]

# Small enough for every solver: 3 clips, K = 8, a short test clip.
SMALL = ["source.clips=[walk,run,kick]", "split.test=[run]", "segments.augment_angles_deg=[0]",
         "analysis.figures=false"]
OPTIONS = {"prior": {"pca_gaussian": ["prior.n_components=8"],
                     "bone_directions": ["prior.n_components=8"],
                     "gmm": ["prior.n_components=8", "prior.mixture_components=2"]},
           "observation": {"springs": ["observation.every_n_frames=2"],
                           "keypoints_2d": ["camera=pinhole", "markers.set=common"],
                           "keypoints_2d_affine": ["camera=orthographic",
                                                   "markers.set=common"]}}


def composed(prior: str, observation: str, solver: str):
    store_schema()
    REGISTRY.store_configs()
    GlobalHydra.instance().clear()
    observation_cls = REGISTRY.get("observation", observation)
    renderer = fitting_renderer(REGISTRY, observation_cls)
    # An image observation sees the test clip drawn by the built-in OpenGL renderer.
    video = ["video_renderer=pyrender"] if "images" in observation_cls.capabilities else []
    # IPOPT's exact Hessian of the edge sensors' erf expressions costs ~0.5 s an iteration,
    # and its limited-memory one (the default there) needs hundreds from the prior mean at
    # tolerance 1e-10: one start, no constraints and the exact Hessian keep that
    # combination's check short (34 s with the limited-memory one).
    if "images" in observation_cls.capabilities and solver == "casadi_ipopt":
        video += ["solver.starts=[prior_mean]", "solver.constraints=[]",
                  "solver.hessian=exact"]
    overrides = [f"prior={prior}", f"observation={observation}", f"solver={solver}", *SMALL,
                 *([f"renderer={renderer}"] if renderer else []), *video,
                 *OPTIONS["prior"].get(prior, []),
                 *OPTIONS["observation"].get(observation, [])]
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        return compose("config", overrides=overrides)


def test_the_matrix_covers_every_builtin_combination():
    names = {kind: [n for n in REGISTRY.names(kind)
                    if REGISTRY.info(kind, n).distribution.startswith("bayesmotion ")]
             for kind in ("prior", "observation", "solver")}
    assert len(BUILTIN) == len(names["prior"]) * len(names["observation"]) * len(
        names["solver"])


def _with_marks(row: tuple) -> object:
    """An image observation's combination draws its video with OpenGL."""
    images = "images" in REGISTRY.get("observation", row[1]).capabilities
    return pytest.param(*row, id="-".join(row[:3]),
                        marks=[pytest.mark.needs_opengl] if images and not row[3] else [])


@pytest.mark.parametrize("prior, observation, solver, problems",
                         [_with_marks(row) for row in BUILTIN])
def test_every_combination_runs_or_is_refused(prior, observation, solver, problems):
    cfg = composed(prior, observation, solver)
    if problems:
        with pytest.raises(CapabilityError) as refused:
            run_folds(cfg, REGISTRY)
        assert f"'{solver}'" in str(refused.value)
        return
    state = run_folds(cfg, REGISTRY)
    metrics = estimator_metrics(state)
    assert np.isfinite(metrics["bayes"]["mpjpe_depth_aligned_mm"])
    (fold,) = state.folds
    assert fold.solution.coeffs.shape == (len(fold.test), 8)
    assert np.isfinite(fold.solution.coeffs).all()
