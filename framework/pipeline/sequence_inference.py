"""``sequences.inference``: the test segments' estimates reconsidered as whole sequences.

``independent`` keeps each segment's own solution (the paper's). ``bone_signs`` keeps what
the observations fix and chooses what one view leaves open over each whole sequence
(:mod:`bayesmotion.inference.depth_signs`): the segments' image-plane parts are made to
fit the observations exactly (the least-norm correction through the observation's linear
form; the estimate's own where it has none or a marker is unseen), blended into one track
per sequence, every bone put back at its training length with its depth sign chosen
jointly over the sequence, and the track cut into the test segments again. The
per-segment estimate stays in the run as ``independent``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from bayesmotion.config.schema import SequenceInference, SequencesConfig
from bayesmotion.data.clip import Clip
from bayesmotion.errors import CapabilityError, ConfigError
from bayesmotion.inference.depth_signs import (
    SIGNIFICANT_DEPTH,
    BoneVectorGaussian,
    choose_signs,
    rebuild,
    sign_agreement,
)
from bayesmotion.inference.forms import has_linear_form, linear_form
from bayesmotion.interfaces import Camera, Observation, ObservationBatch, Solver
from bayesmotion.segments.cutting import SegmentSet
from bayesmotion.segments.sequences import assemble_sequence

log = logging.getLogger(__name__)

#: The name the per-segment estimate keeps beside the sequence-inferred one.
INDEPENDENT_ESTIMATOR = "independent"


@dataclass(frozen=True)
class SequenceSigns:
    """What ``bone_signs`` chose for one test sequence (results.json ``sequence_inference``).

    ``signs (T, B)``; ``runner_up_nats``: the smallest min-marginal gap over the
    significant bone-frames (the best field differing in one sign is ``exp(-gap)`` times
    as probable; None when no bone leaves the image plane); ``median_gap_nats``;
    ``sign_changes``: flips along time, summed over bones;
    ``agreement_before`` / ``agreement_after``: the fraction of significant bone-frames
    whose sign matches the truth for the per-segment estimate and the chosen field (None
    without a truth).
    """

    signs: np.ndarray
    runner_up_nats: float | None
    median_gap_nats: float | None
    sign_changes: int
    starts: dict[str, float]
    agreement_before: tuple[int, int] | None
    agreement_after: tuple[int, int] | None

    def summary(self) -> dict:
        def fraction(pair):
            return None if pair is None or pair[1] == 0 else pair[0] / pair[1]

        return {"runner_up_nats": self.runner_up_nats,
                "median_gap_nats": self.median_gap_nats,
                "sign_changes": self.sign_changes, "start_energies": self.starts,
                "sign_agreement_before": fraction(self.agreement_before),
                "sign_agreement_after": fraction(self.agreement_after),
                "bone_frames_counted": (None if self.agreement_after is None
                                        else self.agreement_after[1])}


def check_sequence_inference(options: SequencesConfig, observation: Observation,
                             camera: Camera | None, solver: Solver) -> None:
    """Refuse, before any work, what ``sequences.inference`` cannot do with these plugins:
    ``blend_restart`` a solver that cannot start from a given solution, ``bone_signs`` an
    observation with no line of sight.

    An observation that projects through the experiment's ``camera`` knows its line of
    sight only once bound to it (each fold); before that, an affine camera's own line of
    sight answers for it (weak perspective projects along parallel rays too)."""
    if options.inference is SequenceInference.blend_restart:
        if "warm_start" not in solver.capabilities:
            raise ConfigError("sequences.inference",
                              f"blend_restart solves every segment again from its sequence's "
                              f"blended track; solver '{solver.name}' does not take a start "
                              f"(capability 'warm_start'): use a solver that does "
                              f"(`bayesmotion plugins`) or sequences.inference=independent")
        return
    if options.inference is not SequenceInference.bone_signs:
        return
    view, offset = observation.view_direction(), observation.unseen_offset()
    if view is None and camera is not None and "affine" in camera.capabilities:
        view = offset = camera.view_direction()
    if view is None or offset is None:
        raise ConfigError("sequences.inference",
                          f"bone_signs needs a line of sight along which one view leaves "
                          f"each bone's depth sign open (a camera projecting "
                          f"along parallel rays); observation '{observation.name}' has none (a "
                          f"perspective camera sees depth): use sequences.inference="
                          f"independent")


def infer_signs(estimate: np.ndarray, test: SegmentSet, batch: ObservationBatch,
                observation: Observation, train_clips: list[Clip],
                options: SequencesConfig) -> tuple[np.ndarray, dict[str, SequenceSigns]]:
    """The test segments ``(N, D)`` after ``bone_signs``, and what was chosen per sequence."""
    layout = test.layout
    sticks = tuple(train_clips[0].sticks)
    if not sticks:
        raise ConfigError("sequences.inference",
                          "bone_signs needs the figure's sticks (bones); the source's clips "
                          "have none")
    view = np.asarray(observation.view_direction(), dtype=np.float64)
    view = view / np.linalg.norm(view)
    model = BoneVectorGaussian.fit([clip.markers for clip in train_clips], sticks,
                                   int(options.azimuths),
                                   train_clips[0].marker_names if options.hinges else None)
    model = dataclasses.replace(model, step_std=model.step_std * float(options.step_std_scale))
    fitted = _fit_image_plane(estimate, batch, observation, layout)
    frames = estimate.reshape(len(estimate), layout.n_frames, layout.n_markers, 3)
    fitted = fitted.reshape(frames.shape)
    truth = test.segments.reshape(frames.shape)
    parent, child = np.array(sticks, dtype=np.int64).T
    out = np.array(frames, copy=True)
    chosen = {}
    for name in dict.fromkeys(test.sequence.tolist()):
        rows = np.flatnonzero(test.sequence == name)
        starts = test.start[rows]
        n_frames = int(starts.max()) + layout.n_frames
        track = assemble_sequence(fitted[rows], starts, n_frames, view)
        covered = np.isfinite(track).all(axis=(1, 2))
        if not covered.all():
            raise ConfigError("sequences.inference",
                              f"sequence '{name}': {int((~covered).sum())} frame(s) have no "
                              f"estimate of every marker, so its bones cannot be rebuilt")
        flat = track - (track @ view)[..., None] * view
        image_vectors = flat[:, child] - flat[:, parent]
        # The solve's own depth differences (the correction moves only the image plane).
        solved_depth = (track[:, child] - track[:, parent]) @ view
        hint = None if options.estimate_std is None else solved_depth
        choice = choose_signs(image_vectors, view, model, hint, options.estimate_std)
        rebuilt = rebuild(track, choice.signs, choice.depth, sticks, view,
                          np.mean(track @ view, axis=0))
        for row, start in zip(rows, starts):
            piece = rebuilt[start:start + layout.n_frames]
            # Each segment at its own solve's mean depth: the sequence's offset along the
            # line of sight is unobservable, and the blend's (its first segment's) drifts.
            shift = np.nanmean(frames[row] @ view) - np.mean(piece @ view)
            out[row] = piece + shift * view
        chosen[name] = _report(choice, solved_depth, model, rows, starts, n_frames, truth,
                               parent, child, view)
        log.info("sequence '%s': bone signs chosen (%d flips; runner-up %s nats worse)",
                 name, chosen[name].sign_changes, chosen[name].runner_up_nats)
    return out.reshape(len(out), -1), chosen


def _fit_image_plane(estimate: np.ndarray, batch: ObservationBatch, observation: Observation,
                     layout) -> np.ndarray:
    """The estimate moved by the least-norm correction that makes its linear form's
    prediction equal the observed values (per pattern of observed values); the estimate
    itself where the observation has no linear form."""
    if not has_linear_form(observation):
        log.info("observation '%s' has no linear form: bone_signs keeps the estimate's own "
                 "image-plane positions", observation.name)
        return np.array(estimate, copy=True)
    try:
        model, rows = linear_form(observation, batch, layout)
        matrix = model.matrix(layout)
    except (CapabilityError, NotImplementedError) as exc:
        log.info("no linear form (%s): bone_signs keeps the estimate's image plane", exc)
        return np.array(estimate, copy=True)
    residual = np.where(rows.mask, rows.values - model.predict(estimate, layout), 0.0)
    out = np.array(estimate, copy=True)
    patterns, which = np.unique(rows.mask, axis=0, return_inverse=True)
    for index, pattern in enumerate(patterns):
        members = np.flatnonzero(which.ravel() == index)
        if not pattern.any():
            continue
        if matrix.ndim == 2:
            out[members] += residual[members][:, pattern] @ np.linalg.pinv(matrix[pattern]).T
            continue
        for member in members:
            out[member] += np.linalg.pinv(matrix[member][pattern]) @ residual[member, pattern]
    return out


def _report(choice, solved_depth, model, rows, starts, n_frames, truth, parent, child,
            view) -> SequenceSigns:
    significant = choice.depth > SIGNIFICANT_DEPTH * model.lengths
    gaps = choice.gaps[significant]
    agreement_before = agreement_after = None
    if np.isfinite(truth[rows]).any():
        true_track = assemble_sequence(truth[rows], starts, n_frames, None)
        true_depth = (true_track[:, child] - true_track[:, parent]) @ view
        before = np.where(solved_depth < 0, -1.0, 1.0)
        agreement_before = sign_agreement(before, true_depth, model.lengths)
        agreement_after = sign_agreement(choice.signs, true_depth, model.lengths)
    return SequenceSigns(
        choice.signs.astype(np.int8), float(gaps.min()) if gaps.size else None,
        float(np.median(gaps)) if gaps.size else None,
        int(np.sum(np.diff(choice.signs, axis=0) != 0)), choice.starts, agreement_before,
        agreement_after)
