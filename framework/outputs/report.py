"""report.md: a short human-readable summary of a run's results.json."""

from __future__ import annotations

from pathlib import PurePath


def shown(value: float | None) -> str:
    """A metric's value as the tables and the run's last line show it (millimetres to a
    tenth, a fraction below 1 to three places, so that 0.015 is not "0.0"); "-" where an
    estimator has no such value (a metric of the posterior, for an estimate without one)."""
    if value is None:
        return "-"
    return f"{value:.1f}" if abs(value) >= 1 or value == 0 else f"{value:.3f}"


def tracks_label(results: dict) -> str:
    """What ``track_metrics`` scored: the exported tracks, or, with no format written
    (``outputs.formats=[]``), the blended tracks, which then are in no file."""
    formats = ((results.get("config") or {}).get("outputs") or {}).get("formats", [None])
    return "exported tracks" if formats else "blended tracks, not exported"


def _percent(share: float) -> str:
    """A share as a percentage, small ones to a tenth or as below it (0.003 is "0.3%",
    not "0%")."""
    if share != 0 and abs(share) < 0.001:
        return "below 0.1%"
    return f"{share:.0%}" if abs(share) >= 0.095 else f"{share:.1%}"


def render(results: dict) -> str:
    """Markdown for the run: plugins, data, prior, the paper's findings, metrics, figures."""
    data, prior, plugins = results["data"], results["prior"], results["plugins"]
    lines = [
        "# bayesmotion run",
        "",
        "Plugins: " + ", ".join(f"{kind} `{name}`" for kind, name in plugins.items()) + ".",
        "",
        f"Data: {len(data['sequences'])} sequences from `{data['source']}` at "
        f"{data['fps']:g} fps, {len(data['markers'])} markers, segments of "
        f"{data['frames_per_segment']} frames every {data['stride']} "
        f"(normalisation `{data['normalize']}`, training turned by "
        f"{', '.join(f'{a:g}' for a in data['augment_angles_deg'])} degrees); "
        f"{len(data['folds'])} fold(s), {data['train_segments_per_fold_mean']:.0f} training "
        f"segments per fold on average, {data['test_segments']} test segments in all.",
        "",
        f"Prior `{prior['name']}` with K = {prior['n_components']}.",
        "",
    ]
    findings = results.get("findings") or {}
    if findings:
        modes = findings["least_reduced_modes_first_fold"]
        lines += [
            "## What one view can see (paper section 3)",
            "",
            f"- Median share of modes whose variance the observation reduces below a tenth of "
            f"the prior's: {findings['median_fraction_of_modes_reduced_below_tenth']:.0%}; "
            f"below half: {findings['median_fraction_of_modes_reduced_below_half']:.0%}.",
            f"- log10 of the posterior-to-prior volume ratio: "
            f"{findings['log10_volume_ratio_mean']:.1f} on average over the folds "
            f"(from {findings['log10_volume_ratio_range'][0]:.1f} to "
            f"{findings['log10_volume_ratio_range'][1]:.1f}).",
            "- Least-reduced modes (first fold): " + "; ".join(
                f"mode {m['mode']} keeps {_percent(m['reduction'])} of its variance, "
                f"{m['rigid_depth_share']:.0%} of it a rigid translation along the line of "
                f"sight" for m in modes) + ".",
            f"- The direction the view leaves most uncertain (the top eigenvector of the "
            f"posterior covariance) is "
            f"{findings['most_uncertain_axis_rigid_depth_share_mean']:.0%} "
            f"a rigid translation along the line of sight on average; one posterior "
            f"standard deviation along it moves a marker by "
            f"{1000 * findings['most_uncertain_axis_std_m_mean']:.0f} mm.",
            "",
        ]
    definitions = results.get("metric_definitions") or []
    headers = [_header(d) for d in definitions]
    lines += ["## Reconstruction error", "",
              "| estimator | " + " | ".join(headers) + " |",
              "| --- |" + " ---: |" * len(headers)]
    for name, metric in results["metrics"].items():
        lines.append(f"| {name} | " + " | ".join(shown(metric.get(d["key"])) for d in definitions)
                     + " |")
    tracks = results.get("track_metrics")
    if tracks and results["metrics"]:
        lines.append(f"| {tracks_label(results)}, each of their {tracks['frames']} frames "
                     f"once | "
                     + " | ".join(shown(tracks.get(d["key"])) for d in definitions) + " |")
    names = list(results["metrics"])
    if not names:
        lines += ["", "No truth (a user's video): no reconstruction error."]
    else:
        first = definitions[0]
        lines += ["", f"Per test sequence ({_header(first)}):", "",
                  "| sequence | " + " | ".join(names) + " |",
                  "| --- |" + " ---: |" * len(names)]
        for sequence in results["metrics"][names[0]]["per_sequence"]:
            row = [shown(results["metrics"][n]["per_sequence"][sequence].get(first["key"]))
                   for n in names]
            lines.append(f"| {sequence} | " + " | ".join(row) + " |")
    lines += _sequence_inference(results.get("sequence_inference") or {})
    lines += _reprojection(results.get("sequences") or {})
    for fold in results.get("view_consensus") or []:
        lines += ["", f"## Views fused (fold {fold['fold'] + 1})", "",
                  f"Detections the other views outvote were dropped before the solve (views "
                  f"agree where their triangulation reprojects within {fold['gate_px']:g} px "
                  f"of them on average; `view_consensus` in results.json names the files):",
                  "", "| sequence | keypoints judged | none agreeing | " + " | ".join(
                      f"dropped in `{PurePath(view).name}`" for view in fold["views"]) + " |",
                  "| --- | ---: | ---: |" + " ---: |" * len(fold["views"])]
        for sequence, counts in fold["sequences"].items():
            lines.append(f"| {sequence} | {counts['judged']} | {counts['unresolved']} | "
                         + " | ".join(str(n) for n in counts["dropped"]) + " |")
    timings = results["timings"]
    lines += ["", f"Timings: fit {timings['fit_s']:.2f} s, solve {timings['solve_s']:.3f} s "
                  f"for {timings['segments_solved']} segments, total {timings['total_s']:.1f} s.",
              ""]
    if results.get("figures"):
        lines += ["## Figures", ""] + [f"![{path}]({path})" for path in results["figures"]]
        lines.append("")
    return "\n".join(lines)


def _reprojection(sequences: dict) -> list[str]:
    """How far each track, seen through the camera, lands from the detections it was lifted
    from (results.json ``sequences.NAME.reprojection``), where the run read any."""
    rows = [(name, item["reprojection"]) for name, item in sequences.items()
            if item.get("reprojection", {}).get("keypoints_counted")]
    if not rows:
        return []
    lines = ["", "## The track against the detections", "",
             "The exported track seen through the camera, against every keypoint the detector "
             "found (pixels):", "",
             "| sequence | detections | median | 90th percentile | RMS |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for name, fit in rows:
        lines.append(f"| {name} | {fit['keypoints_counted']} | {fit['median_px']:.1f} | "
                     f"{fit['p90_px']:.1f} | {fit['rms_px']:.1f} |")
    return lines


def _sequence_inference(inference: dict) -> list[str]:
    """What ``sequences.inference`` did beyond the segments alone (which the metrics table
    scores as ``independent``): each blend restart's movement and the overlaps' agreement,
    or how often the chosen depth signs are the true ones."""
    kind = inference.get("inference")
    if kind == "blend_restart":
        lines = ["", "## Sequence inference", "",
                 "`blend_restart`: every segment solved again from its piece of the blended "
                 "track (`independent` above: the segments as first solved)."]
        for index, fold in enumerate(inference.get("blend_restart", [])):
            apart = " -> ".join(shown(d) for d in fold["disagreement_mm"])
            lines.append(f"- Fold {index + 1}: {fold['rounds']} round(s), the segments moved "
                         f"{', '.join(shown(m) for m in fold['moved_mm'])} mm (RMS); "
                         f"overlapping segments {apart} mm apart on their shared frames.")
        return lines
    if kind == "bone_signs":
        before, after = (inference.get("sign_agreement_before"),
                         inference.get("sign_agreement_after"))
        line = ("`bone_signs`: each bone's depth sign chosen over its whole sequence, every "
                "bone at its training length (`independent` above: the segments alone)")
        if before is not None and after is not None:
            line += (f"; the true sign on {before:.1%} of the significant bone-frames before, "
                     f"{after:.1%} after")
        return ["", "## Sequence inference", "", line + "."]
    return []


def _header(definition: dict) -> str:
    """A metric's column header: its label and unit, ``depth-aligned MPJPE (mm)``."""
    unit = f" ({definition['unit']})" if definition["unit"] else ""
    return f"{definition['label']}{unit}"
