"""The run directory's contents: results.json, prior.npz, estimates.npz, figures, report.md.

The layout is the contract of docs/file-formats.md. Arrays are saved so that the estimates can
be recomputed outside the project: for segment i of fold f, with ``U = basis[f]``,
``Lam = diag(variances[f])``, ``A = projection @ U`` and ``S = diag(noise_std**2)``,
``coeffs[i] = Lam A^T (A Lam A^T + S)^-1 (observations[i] - projection @ mean[f])`` (Eq. 5).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from omegaconf import OmegaConf

import bayesmotion
from bayesmotion.inference.pca_basis import explained_variance_ratio
from bayesmotion.outputs import report
from bayesmotion.outputs.atomic import write_json, write_npz, write_text

if TYPE_CHECKING:
    from bayesmotion.pipeline.state import RunState

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1


def _padded(rows: list[np.ndarray], width: int) -> np.ndarray:
    """Stack 1-D or 2-D arrays along a new first axis, zero-padding their last axis."""
    out = np.zeros((len(rows),) + rows[0].shape[:-1] + (width,))
    for index, row in enumerate(rows):
        out[index, ..., :row.shape[-1]] = row
    return out


def prior_arrays(state: RunState) -> dict[str, np.ndarray]:
    """prior.npz: ``mean (F, D)``, ``basis (F, D, K)``, ``variances (F, K)`` and more.

    With K differing between folds, basis and variances are zero-padded to the largest K
    (a zero-variance mode contributes nothing to Eq. 5)."""
    priors = [f.prior for f in state.folds]
    learnt = [p.learnt_arrays() for p in priors]
    k_max = max(p.n_components for p in priors)
    arrays = {
        "mean": np.stack([p.mean_ for p in priors]),
        "basis": _padded([p.basis_ for p in priors], k_max),
        "variances": _padded([np.asarray(learnt[f].get("variances", np.zeros(p.n_components)))
                              for f, p in enumerate(priors)], k_max),
        "n_components": np.array([p.n_components for p in priors]),
        "test_sequences": np.array([",".join(f.fold.test) for f in state.folds]),
    }
    mixtures = [p.gaussian_mixture() for p in priors
                if "gaussian_mixture" in p.capabilities and "gaussian" not in p.capabilities]
    if len(mixtures) == len(priors):     # a mixture prior: its parameters, zero-padded
        c_max = max(len(m.weights) for m in mixtures)
        arrays["mixture_weights"] = _padded([m.weights for m in mixtures], c_max)
        means = np.zeros((len(priors), c_max, k_max))
        covariances = np.zeros((len(priors), c_max, k_max, k_max))
        for f, m in enumerate(mixtures):
            c, k = m.means.shape
            means[f, :c, :k] = m.means
            covariances[f, :c, :k, :k] = m.covariances
        arrays["mixture_means"], arrays["mixture_covariances"] = means, covariances
    if all("singular_values" in a for a in learnt):
        width = max(len(a["singular_values"]) for a in learnt)
        arrays["singular_values"] = _padded([a["singular_values"] for a in learnt], width)
    return arrays


def estimate_arrays(state: RunState) -> dict[str, np.ndarray]:
    """estimates.npz: per test segment the observation, coefficients, estimate, truth."""
    folds = state.folds
    k_max = max(f.prior.n_components for f in folds)
    arrays = {
        "observations": np.concatenate([f.batch.values for f in folds]),
        "mask": np.concatenate([f.batch.mask for f in folds]),
        "coeffs": np.concatenate([_padded([f.solution.coeffs], k_max)[0] for f in folds]),
        "estimate": np.concatenate([f.estimates["bayes"] for f in folds]),
        "truth": np.concatenate([f.test.segments for f in folds]),
        "projection": (state.observation.matrix(state.layout)
                       if "linear" in state.observation.capabilities else np.zeros((0, 0))),
        "noise_std": state.observation.noise_std(state.layout),
        # Per value, where models give their own (springs); else noise_std in every row.
        "observation_noise_std": np.concatenate(
            [state.observation.batch_noise_std(f.batch, state.layout) for f in folds]),
        "fold": np.concatenate([np.full(len(f.test), i) for i, f in enumerate(folds)]),
        "sequence": np.concatenate([f.test.sequence.astype(str) for f in folds]),
        "start": np.concatenate([f.test.start for f in folds]),
        "marker_names": np.array(state.layout.marker_names),
        "frames_per_segment": np.array(state.layout.n_frames),
    }
    for name in folds[0].solution.alternatives:
        arrays[f"{name}_coeffs"] = np.concatenate(
            [_padded([f.solution.alternatives[name]], k_max)[0] for f in folds])
        arrays[f"{name}_estimate"] = np.concatenate([f.estimates[name] for f in folds])
    for name in folds[0].estimates:
        # The other estimators (compare_without's, and sequences.inference's `independent`:
        # then `estimate` is the rebuilt one and `coeffs` decode to this).
        if name != "bayes" and f"{name}_estimate" not in arrays:
            arrays[f"{name}_estimate"] = np.concatenate([f.estimates[name] for f in folds])
    for fold in folds:
        # sequences.inference=bone_signs: each sequence's chosen signs (T, B), +1 where the
        # stick's second marker is farther along the line of sight than its first.
        for sequence, chosen in fold.sequence_signs.items():
            arrays[f"depth_signs_{sequence}"] = np.asarray(chosen.signs, dtype=np.int8)
    return arrays


def metric_definitions(metrics) -> list[dict]:
    """results.json's ``metric_definitions``: per metric of the run, in order (the first is
    the headline), its plugin name, its key in ``metrics``, its label and unit."""
    return [{"name": m.name, "key": m.key(), "label": m.label or m.name,
             "unit": m.shown_unit if m.shown_unit is not None else m.unit}
            for m in metrics]


def headline(results: dict) -> dict | None:
    """The run's headline metric (the first of ``metric_definitions``), or None."""
    definitions = results.get("metric_definitions") or []
    return definitions[0] if definitions else None


def _findings(posterior: list[dict], metrics: dict, headline_key: str | None) -> dict:
    """The paper's section-3 findings, stated with this run's numbers (the comparison of
    estimators in the headline metric)."""
    if not posterior:
        return {}
    below_half = float(np.median([p["fraction_reduced_below_half"] for p in posterior]))
    below_tenth = float(np.median([p["fraction_reduced_below_tenth"] for p in posterior]))
    volume = [p["log10_volume_ratio"] for p in posterior]
    first = posterior[0]
    findings = {
        "median_fraction_of_modes_reduced_below_half": below_half,
        "median_fraction_of_modes_reduced_below_tenth": below_tenth,
        "most_modes_reduced_by_far_more_than_half": bool(below_tenth > 0.5),
        "log10_volume_ratio_mean": float(np.mean(volume)),
        "log10_volume_ratio_range": [float(np.min(volume)), float(np.max(volume))],
        "least_reduced_modes_first_fold": first["least_reduced_modes"],
        "least_reduced_mode_rigid_depth_share_mean": float(np.mean(
            [p["least_reduced_modes"][0]["rigid_depth_share"] for p in posterior])),
        # The direction the view leaves most uncertain (top eigenvector of Q), in every fold.
        "most_uncertain_axis_rigid_depth_share_mean": float(np.mean(
            [p["posterior_principal_axes"][0]["rigid_depth_share"] for p in posterior])),
        # How far one posterior std along that direction moves a marker (RMS, metres).
        "most_uncertain_axis_std_m_mean": float(np.mean(
            [p["posterior_principal_axes"][0]["marker_std_m"] for p in posterior])),
    }
    if "likelihood_only" in metrics and "bayes" in metrics and headline_key \
            and headline_key in metrics["bayes"] and headline_key in metrics["likelihood_only"]:
        bayes, ml = metrics["bayes"][headline_key], metrics["likelihood_only"][headline_key]
        findings["bayes_no_worse_than_likelihood_only"] = bool(bayes <= ml)
        findings["bayes_vs_likelihood_only"] = {"metric": headline_key, "values": [bayes, ml]}
    return findings


def _agreement_summary(folds) -> dict:
    """The primary observation model at the truth against the observations, per fold and
    pooled (mean correlation): how far the model explains what was seen."""
    per_fold = [dict(f.agreement, fold=f.index, test=list(f.fold.test)) for f in folds
                if f.agreement is not None]
    if not per_fold:
        return {}
    return {"correlation_mean": float(np.mean([a["correlation"] for a in per_fold])),
            "residual_rms_mean": float(np.mean([a["residual_rms"] for a in per_fold])),
            "folds": per_fold}


def _cameras(folds) -> list[dict]:
    """The image camera of each fold that had one (the video's: rendered, or fitted to the
    user's clicks), so that the estimates can be projected into the video again."""
    cameras = []
    for f in folds:
        camera = getattr(f.context, "camera", None)
        if camera is None:
            continue
        cameras.append({"fold": f.index, "test": list(f.fold.test),
                        "azimuth_deg": float(camera.azimuth_deg),
                        "width": int(camera.width), "height": int(camera.height),
                        "pixels_per_metre": float(camera.pixels_per_metre),
                        "centre_m": [float(c) for c in camera.centre]})
    return cameras


def _uncertainty(state: RunState) -> dict:
    """Per test sequence, how well the primary estimate knows each joint (mm): each
    coordinate's posterior standard deviation (Laplace, at the estimate) averaged over the
    sequence's segment frames, per marker (the root of its three variances' mean) and per
    world axis."""
    layout = state.layout
    out: dict[str, dict] = {}
    for fold in state.folds:
        if fold.posterior_std is None:
            continue
        std = layout.unflatten(fold.posterior_std)                           # (N, L, M, 3)
        for sequence in dict.fromkeys(fold.test.sequence.tolist()):
            rows = std[fold.test.sequence == sequence]
            per_marker = np.sqrt(np.mean(rows ** 2, axis=-1)).mean(axis=(0, 1)) * 1000.0
            out[sequence] = {
                "mean_mm": float(per_marker.mean()),
                "per_axis_mm": [float(v) for v in rows.mean(axis=(0, 1, 2)) * 1000.0],
                "per_marker_mm": {name: float(v) for name, v in
                                  zip(layout.marker_names, per_marker)}}
    return out


def _restart_summary(fold) -> dict:
    """One fold's blend_restart report, with each compare_without solve's own."""
    out = fold.blend_restart.summary()
    if fold.extra_restarts:
        out["compare_without"] = {label: report.summary()
                                  for label, report in fold.extra_restarts.items()}
    return out


def _sequence_inference(state: RunState) -> dict:
    """``sequences.inference``; for blend_restart, per fold how far each round moved the
    segments and how far apart overlapping ones were; for bone_signs, per test sequence
    what was chosen and the fraction of bone-frames whose depth sign matches the truth
    before and after (over every sequence too)."""
    chosen = {name: signs for fold in state.folds
              for name, signs in fold.sequence_signs.items()}
    out: dict = {"inference": state.cfg.sequences.inference.value}
    restarted = [fold for fold in state.folds if fold.blend_restart is not None]
    if restarted:
        out["blend_restart"] = [_restart_summary(fold) for fold in restarted]
    if not chosen:
        return out
    out["sequences"] = {name: signs.summary() for name, signs in chosen.items()}
    # The bones the signs are of (estimates.npz depth_signs_NAME columns), as marker pairs.
    out["sticks"] = [list(map(int, stick)) for stick in state.clips[next(iter(
        state.clips))].sticks]
    for when in ("before", "after"):
        pairs = [getattr(signs, f"agreement_{when}") for signs in chosen.values()]
        pairs = [pair for pair in pairs if pair is not None]
        counted = sum(pair[1] for pair in pairs)
        out[f"sign_agreement_{when}"] = (sum(pair[0] for pair in pairs) / counted
                                         if counted else None)
    return out


def build_results(state: RunState, metrics: dict) -> dict:
    """The content of results.json (docs/file-formats.md)."""
    cfg = state.cfg
    folds = state.folds
    posterior = []
    for f in folds:
        if f.analysis is None:
            continue
        entry = {"test": list(f.fold.test)}
        entry.update(f.analysis.summary(int(cfg.analysis.n_least_reduced), f.prior.basis_,
                                        state.layout, state.observation.view_direction()))
        posterior.append(entry)
    prior_info = []
    for f in folds:
        p = f.prior
        item = {"test": list(f.fold.test), "n_components": p.n_components}
        learnt = p.learnt_arrays()
        if "singular_values" in learnt:
            item["explained_variance"] = float(explained_variance_ratio(
                learnt["singular_values"])[:p.n_components].sum())
        item.update({name: np.asarray(values).tolist() for name, values in learnt.items()})
        prior_info.append(item)
    failed = [{"fold": f.index, "sequence": str(f.test.sequence[i]), "start": int(f.test.start[i])}
              for f in folds if f.solution.converged is not None
              for i in np.flatnonzero(~np.asarray(f.solution.converged))]
    n_components = sorted({p["n_components"] for p in prior_info})
    return {
        "schema_version": SCHEMA_VERSION,
        "bayesmotion_version": bayesmotion.__version__,
        "plugins": {kind: sel.cls.name for kind, sel in state.plugins.items()},
        "observation_models": state.observation.name,
        "config": OmegaConf.to_container(OmegaConf.structured(cfg), enum_to_str=True),
        "data": {
            "source": state.plugins["source"].cls.name,
            "test_source": (state.plugins["test_source"].cls.name
                            if "test_source" in state.plugins else None),
            "marker_set": state.cfg.markers.set,
            "normalize_bones": bool(state.cfg.markers.normalize_bones),
            "sequences": list(state.clips),
            "test_sequences": list(state.test_clips),
            "frames": {name: clip.n_frames for name, clip in
                       {**state.clips, **state.test_clips}.items()},
            "fps": float(cfg.fps),
            "markers": list(state.layout.marker_names),
            "frames_per_segment": state.layout.n_frames,
            "stride": int(cfg.segments.stride),
            "normalize": cfg.segments.normalize.value,
            "augment_angles_deg": [float(a) for a in cfg.segments.augment_angles_deg],
            "folds": [{"train": list(f.fold.train), "test": list(f.fold.test),
                       "train_segments": f.n_train, "test_segments": len(f.test),
                       "train_segments_left_out_for_missing_markers": f.train_dropped}
                      for f in folds],
            "train_segments_per_fold_mean": float(np.mean([f.n_train for f in folds])),
            "test_segments": int(sum(len(f.test) for f in folds)),
            "dimension": state.layout.dim,
        },
        "prior": {"name": state.plugins["prior"].cls.name,
                  "n_components": n_components[0] if len(n_components) == 1 else n_components,
                  "folds": prior_info},
        "posterior": posterior,
        "uncertainty": _uncertainty(state),
        "sequence_inference": _sequence_inference(state),
        "findings": _findings(posterior, metrics,
                              state.metrics[0].key() if state.metrics else None),
        "metric_definitions": metric_definitions(state.metrics),
        "metrics": metrics,
        "observation_check": _agreement_summary(folds),
        "cameras": _cameras(folds),
        # Several views fused: the detections dropped because the other views outvoted them.
        "view_consensus": [dict(f.view_consensus, fold=f.index) for f in folds
                           if f.view_consensus is not None],
        "solver": {"name": state.plugins["solver"].cls.name,
                   "segments_solved": int(sum(len(f.test) for f in folds)),
                   "failed": failed,
                   "info": [f.solution.info for f in folds],
                   # The second solves of compare_without, with their own failures.
                   "compare_without": {
                       label: {"failed": [
                           {"fold": f.index, "sequence": str(f.test.sequence[i]),
                            "start": int(f.test.start[i])}
                           for f in folds if label in f.extra_solutions
                           and f.extra_solutions[label].converged is not None
                           for i in np.flatnonzero(~np.asarray(
                               f.extra_solutions[label].converged))]}
                       for label in (folds[0].extra_solutions if folds else {})}},
        "timings": dict(state.timings, segments_solved=int(sum(len(f.test) for f in folds))),
    }


def write_outputs(state: RunState, results: dict, run_dir: Path) -> None:
    """Write figures, arrays and the report, then results.json last, each atomically."""
    run_dir.mkdir(parents=True, exist_ok=True)
    figures = []
    if state.cfg.analysis.figures:
        from bayesmotion.outputs import run_plots as run_figures

        figures = run_figures.write_figures(state, results, run_dir / "figures")
    write_npz(run_dir / "prior.npz", prior_arrays(state))
    write_npz(run_dir / "estimates.npz", estimate_arrays(state))
    if state.cfg.outputs.sequences:
        from bayesmotion.outputs.sequence_files import write_sequence_outputs
        from bayesmotion.pipeline.evaluation import track_metric_overall

        sequences, video_files = write_sequence_outputs(state, run_dir)
        results["sequences"] = sequences
        results["track_metrics"] = track_metric_overall(
            {name: item.get("metrics", {}) for name, item in sequences.items()})
        figures = figures + video_files
    results["figures"] = [str(path.relative_to(run_dir)) for path in figures]
    write_text(run_dir / "report.md", report.render(results))
    write_json(run_dir / "results.json", results)
    log.debug("outputs written to %s", run_dir)
