"""Starting points for the constrained solver, as segments ``(N, D)`` under their names.

Eq. 7 with bone-length and hinge constraints has one local minimum per way of folding the
limbs in depth (the camera cannot tell a bone pointing towards it from one pointing away), so
one start is not enough. The starts are the prior's mean; the exact linear-Gaussian estimate
of the moment-matched Gaussian (when the observation is linear with Gaussian noise), which is
the global minimum of the unconstrained problem for a Gaussian prior; and that estimate
mirrored in depth, for the whole figure and for each limb alone
(:mod:`bayesmotion.inference.solver_starts`).
"""

from __future__ import annotations

import numpy as np

from bayesmotion.inference.forms import has_linear_form
from bayesmotion.inference.solver_starts import (
    closed_form_estimates,
    depth_mirrored_starts,
    limbs,
    moment_matched,
)
from bayesmotion.interfaces import Observation, ObservationBatch, Prior
from bayesmotion.segments.cutting import SegmentLayout

#: The start kinds a user can choose, in the order they are tried.
START_KINDS = ("prior_mean", "closed_form", "mirror_figure", "mirror_limbs", "gauss_newton")


def starting_segments(kinds: list[str], prior: Prior, observation: Observation,
                      batch: ObservationBatch, layout: SegmentLayout,
                      skipped: dict[str, str]) -> list[tuple[str, np.ndarray]]:
    """The chosen starts as ``(name, segments (N, D))``; starts that cannot be made are
    named in ``skipped`` with the reason."""
    n = len(batch)
    matched = moment_matched(prior)
    mean_coeffs = np.zeros(prior.n_components) if matched is None else matched[0]
    mean_segments = np.broadcast_to(prior.decode(mean_coeffs[None]), (n, layout.dim))
    closed = (closed_form_estimates(prior, observation, batch, layout)[0]
              if has_linear_form(observation) and matched is not None else None)
    if closed is None:
        base = mean_segments
        if "closed_form" in kinds:
            skipped["start closed_form"] = (
                f"observation '{observation.name}' is not linear with Gaussian noise or "
                f"prior '{prior.name}' has no Gaussian form")
    else:
        base = prior.decode(closed)
    out: list[tuple[str, np.ndarray]] = []
    if "prior_mean" in kinds:
        out.append(("prior_mean", np.array(mean_segments)))
    if "closed_form" in kinds and closed is not None:
        out.append(("closed_form", base))
    mirrored = []
    if {"mirror_figure", "mirror_limbs"} & set(kinds):
        mirrored = depth_mirrored_starts(base, layout, observation.view_direction())
        if not mirrored:
            skipped["start mirror"] = (f"observation '{observation.name}' has no view "
                                       f"direction to mirror along")
    if mirrored and "mirror_figure" in kinds:
        out.append(("mirror_figure", mirrored[0]))
    if mirrored and "mirror_limbs" in kinds:
        for (_, chain), segments in zip(limbs(layout.sticks, layout.n_markers), mirrored[1:]):
            out.append((f"mirror_limb_{layout.marker_names[chain[-1]]}", segments))
    return out
