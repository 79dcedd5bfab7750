"""The run's figures, drawn like the paper's (Figs. 3-6), from the computed folds."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.inference.pca_basis import explained_variance_ratio
from bayesmotion.outputs import plotting as plots
from bayesmotion.outputs.results import headline
from bayesmotion.segments.cutting import blend_segments

if TYPE_CHECKING:
    from bayesmotion.pipeline.state import RunState

log = logging.getLogger(__name__)


def _camera_azimuth(view_direction: np.ndarray | None) -> float:
    """The azimuth of a camera looking along ``view_direction`` (0 looks along +y)."""
    if view_direction is None:
        return 0.0
    return float(np.rad2deg(np.arctan2(-view_direction[0], view_direction[1])))


def _figure_fold(state: RunState):
    wanted = state.cfg.analysis.sequence
    if wanted is None:
        return state.folds[0], state.folds[0].fold.test[0]
    for fold in state.folds:
        if wanted in fold.fold.test:
            return fold, wanted
    tested = [name for f in state.folds for name in f.fold.test]
    raise ConfigError("analysis.sequence", f"'{wanted}' is not a test sequence of this run; "
                                           f"test sequences: {', '.join(tested)}")


def _blended(fold, sequence: str, name: str, count: int, layout) -> np.ndarray:
    """The first ``count`` consecutive segments of ``sequence`` blended into frames."""
    rows = np.flatnonzero(fold.test.sequence == sequence)[:count]
    source = fold.test.segments if name == "truth" else fold.estimates[name]
    starts = fold.test.start[rows] - fold.test.start[rows[0]]
    n_frames = int(starts[-1]) + layout.n_frames
    return blend_segments(layout.unflatten(source[rows]), starts, n_frames)


def write_figures(state: RunState, results: dict, folder: Path) -> list[Path]:
    """Write the PNGs of a run into ``folder``; return their paths."""
    layout = state.layout
    sticks = layout.sticks
    fold, sequence = _figure_fold(state)
    prior = fold.prior
    camera = _camera_azimuth(state.observation.view_direction())
    view = camera + float(state.cfg.analysis.view_offset_deg)
    paths = []

    singular_values = prior.learnt_arrays().get("singular_values")
    if singular_values is not None:
        paths.append(plots.plot_spectrum(
            singular_values, prior.n_components, folder / "spectrum.png",
            explained_variance_ratio=explained_variance_ratio(singular_values)))
    if fold.analysis is not None:
        paths.append(plots.plot_variance_reduction(
            fold.analysis.prior_variances, fold.analysis.posterior_variances,
            folder / "prior_vs_posterior_variance.png"))

    rng = np.random.default_rng(int(state.cfg.seed))
    if "sampling" in prior.capabilities:
        draws = prior.decode(prior.sample(int(state.cfg.analysis.n_prior_draws), rng))
        paths.append(plots.plot_prior_draws(layout.unflatten(draws), sticks,
                                            folder / "prior_draws.png", view_azimuth_deg=view))

    count = int(state.cfg.analysis.n_figure_segments)
    truth = _blended(fold, sequence, "truth", count, layout)
    panels = [("(a) original", truth),
              ("(b) camera view", plots.view_project(truth, camera))]
    labels = {"likelihood_only": "likelihood only", "bayes": "Bayesian"}
    letter = "c"
    for name in [n for n in ("likelihood_only", "bayes") if n in fold.estimates] + [
            n for n in fold.estimates if n not in labels]:
        panels.append((f"({letter}) {labels.get(name, name)}",
                       _blended(fold, sequence, name, count, layout)))
        letter = chr(ord(letter) + 1)
    paths.append(plots.plot_reconstructions(panels, sticks,
                                            folder / "bayes_vs_likelihood.png",
                                            view_azimuth_deg=view))

    if fold.analysis is not None:
        mean = layout.unflatten(prior.mean_)
        modes = []
        for k in fold.analysis.least_reduced(int(state.cfg.analysis.n_least_reduced)):
            share = fold.analysis.rigid_depth_share[k]
            modes.append((f"mode {k + 1}: keeps {fold.analysis.reduction[k]:.0%} of its variance, "
                          f"{share:.0%} rigid depth", layout.unflatten(prior.basis_[:, k]),
                          2.0 * np.sqrt(fold.analysis.prior_variances[k])))
        paths.append(plots.plot_modes(mean, modes, sticks, folder / "least_reduced_modes.png",
                                      view_azimuth_deg=view))

    first = headline(results)
    if first is not None and results["metrics"]:
        per_sequence = {}
        for estimator, metric in results["metrics"].items():
            for name, values in metric["per_sequence"].items():
                if first["key"] in values:          # a posterior metric: the primary only
                    per_sequence.setdefault(name, {})[estimator] = values[first["key"]]
        unit = f" ({first['unit']})" if first["unit"] else ""
        paths.append(plots.plot_mpjpe(per_sequence, folder / "mpjpe_per_sequence.png",
                                      label=f"{first['label']}{unit}"))
    # The folder's name: a run writes into a staging folder, renamed when it is done.
    log.info("figures of test sequence %s written to %s/", sequence, folder.name)
    return paths
