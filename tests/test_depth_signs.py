"""Bone depth signs chosen over a whole sequence (bayesmotion.inference.depth_signs) and
``sequences.inference=bone_signs`` in a run."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from bayesmotion.inference import depth_signs
from bayesmotion.inference.depth_signs import (
    MAX_HINGE_SHARE,
    BoneVectorGaussian,
    _chain,
    _descend,
    _field_energy,
    _frame_terms,
    _Hinges,
    choose_signs,
    depth_lengths,
    frame_minima,
    rebuild,
    sign_agreement,
)
from bayesmotion.inference.kinematic_constraints import hinge_values, learn_hinges
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.segments.cutting import rotation_about_vertical

VIEW = np.array([0.0, 1.0, 0.0])
TRAIN = ["run", "jump", "kick", "punch", "dance_a", "spin"]


@pytest.fixture(scope="module")
def clips():
    loaded = DeepMimicSource(DeepMimicConfig(plugin="deepmimic",
                                             clips=TRAIN + ["walk"])).load(20.0)
    return {clip.name: clip for clip in loaded}


@pytest.fixture(scope="module")
def model(clips):
    walk = clips["walk"]
    return BoneVectorGaussian.fit([clips[name].markers for name in TRAIN], walk.sticks, 24)


def image_parts(markers, sticks):
    parent, child = np.array(sticks).T
    bones = markers[:, child] - markers[:, parent]
    return bones - (bones @ VIEW)[..., None] * VIEW, bones @ VIEW


def test_the_prior_knows_bone_lengths_and_is_indifferent_to_heading(clips, model):
    walk = clips["walk"]
    parent, child = np.array(walk.sticks).T
    lengths = np.linalg.norm(walk.markers[:, child] - walk.markers[:, parent], axis=-1)
    # The DeepMimic humanoid is one figure: every clip's bones are the same.
    np.testing.assert_allclose(model.lengths, np.median(lengths, axis=0), atol=1e-9)
    bones = (walk.markers[:, child] - walk.markers[:, parent])
    energy = []
    for angle in (0.0, 15.0, 37.5):     # multiples of 15 degrees: the 24 training headings
        turned = (bones @ rotation_about_vertical(angle).T).reshape(len(bones), -1)
        offset = turned - model.mean
        energy.append(np.einsum("ti,ij,tj->t", offset, model.precision, offset))
    np.testing.assert_allclose(energy[1], energy[0], rtol=1e-6)
    # Between the training headings (37.5 degrees) only a little differs.
    assert np.median(np.abs(energy[2] / energy[0] - 1)) < 0.05


def test_each_chain_is_the_exact_minimum_with_exact_gaps():
    rng = np.random.default_rng(3)
    for _ in range(20):
        local = rng.normal(size=6)
        depth = rng.uniform(0, 0.3, size=6)
        signs, gaps = _chain(local, depth, 0.05)

        def energy(field):
            field = np.asarray(field, dtype=float)
            moved = np.diff(field * depth)
            return np.sum(field * local) + 0.5 * np.sum((moved / 0.05) ** 2)

        fields = list(itertools.product([1.0, -1.0], repeat=6))
        energies = np.array([energy(f) for f in fields])
        assert energy(signs) == pytest.approx(energies.min(), abs=1e-9)
        for t in range(6):
            other = energies[[f[t] != signs[t] for f in fields]].min()
            assert gaps[t] == pytest.approx(other - energies.min(), abs=1e-9)


def test_descent_ends_in_a_minimum_no_single_flip_improves():
    rng = np.random.default_rng(5)
    model = BoneVectorGaussian(np.zeros(9), np.linalg.inv(np.cov(rng.normal(size=(50, 9)).T)),
                               np.ones(3), np.full(3, 0.2))
    image = rng.normal(scale=0.5, size=(7, 3, 3)) * (1 - VIEW)
    depth = depth_lengths(image, model.lengths)
    linear, coupling = _frame_terms(image, depth, VIEW, model)
    signs, _ = _descend(np.ones((7, 3)), linear, coupling, depth, model.step_std, 50)
    best = _field_energy(signs, linear, coupling, depth, model.step_std)
    for t, b in itertools.product(range(7), range(3)):
        flipped = signs.copy()
        flipped[t, b] *= -1
        assert _field_energy(flipped, linear, coupling, depth, model.step_std) >= best - 1e-9
    # The energy is the Gaussian's quadratic form up to a constant: two fields differ by
    # exactly the difference of their bone vectors' Mahalanobis terms.
    def mahalanobis(field):
        bones = (image + (field * depth)[..., None] * VIEW).reshape(7, -1)
        return 0.5 * np.einsum("ti,ij,tj->", bones, model.precision, bones)

    other = -signs
    pose_difference = (_field_energy(other, linear, coupling, depth, np.full(3, np.inf))
                       - _field_energy(signs, linear, coupling, depth, np.full(3, np.inf)))
    assert pose_difference == pytest.approx(mahalanobis(other) - mahalanobis(signs),
                                            rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("n_bones, block", [(6, 2 ** 21), (7, 3 * 2 ** 7), (1, 2)],
                         ids=["shipped", "blocks_of_3_frames_odd_bones", "one_bone"])
def test_each_frames_enumeration_is_its_exact_minimum(monkeypatch, n_bones, block):
    """Every field's energy on every frame, one at a time, against the two halves' sums
    (blocks of 3 frames cross a boundary; an odd count splits unevenly; one bone leaves
    the first half empty); a coupling that is not symmetric counts both its halves."""
    monkeypatch.setattr(depth_signs, "FRAME_BLOCK_VALUES", block)
    rng = np.random.default_rng(11)
    n_frames = 7
    linear = rng.normal(size=(n_frames, n_bones))
    coupling = rng.normal(size=(n_frames, n_bones, n_bones))
    coupling[:, np.arange(n_bones), np.arange(n_bones)] = 0.0
    fields = np.array(list(itertools.product([1.0, -1.0], repeat=n_bones)))
    chosen = frame_minima(linear, coupling)
    for t in range(n_frames):
        energies = [f @ linear[t] + 0.5 * f @ coupling[t] @ f for f in fields]
        np.testing.assert_array_equal(chosen[t], fields[int(np.argmin(energies))])
    # Ties go to the first field: with no energy at all, every frame keeps all +1.
    np.testing.assert_array_equal(frame_minima(0 * linear, 0 * coupling), 1.0)


def test_a_confident_estimate_decides_and_the_prior_alone_does_better_than_chance(
        clips, model):
    walk = clips["walk"]
    image, true_depth = image_parts(walk.markers, walk.sticks)
    truth = np.where(true_depth < 0, -1.0, 1.0)
    followed = choose_signs(image, VIEW, model, hint=true_depth, hint_std=0.01)
    agreeing, counted = sign_agreement(followed.signs, true_depth, model.lengths)
    assert counted > 0.5 * true_depth.size and agreeing == counted
    mirrored = choose_signs(image, VIEW, model, hint=-true_depth, hint_std=0.01)
    # A hint is evidence, not a constraint: where the mirrored pose is very improbable
    # (a knee bent the wrong way) the prior still wins, on a few bone-frames.
    assert sign_agreement(mirrored.signs, true_depth, model.lengths)[0] < 0.05 * counted
    alone = choose_signs(image, VIEW, model)
    agreeing, counted = sign_agreement(alone.signs, true_depth, model.lengths)
    # Without an estimate, the mirror image of the whole figure is as likely: the signs
    # agree with the truth or with its mirror.
    fraction = max(agreeing, counted - agreeing) / counted
    assert fraction > 0.75
    assert np.all(alone.gaps >= -1e-9) and np.all(followed.gaps >= -1e-9)
    assert np.mean(truth == followed.signs) > 0.9


def test_the_rebuilt_track_keeps_the_image_and_the_bone_lengths(clips, model):
    walk = clips["walk"]
    image, true_depth = image_parts(walk.markers, walk.sticks)
    depth = depth_lengths(image, model.lengths)
    signs = np.where(true_depth < 0, -1.0, 1.0)
    root_depth = np.full(walk.markers.shape[1], 0.7)
    track = rebuild(walk.markers, signs, depth, walk.sticks, VIEW, root_depth)
    flat = walk.markers - (walk.markers @ VIEW)[..., None] * VIEW
    np.testing.assert_allclose(track - (track @ VIEW)[..., None] * VIEW, flat, atol=1e-12)
    parent, child = np.array(walk.sticks).T
    lengths = np.linalg.norm(track[:, child] - track[:, parent], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(model.lengths, lengths.shape),
                               atol=1e-9)
    # True signs and lengths give the truth back but for the figure's motion along the
    # line of sight: every marker's error is the root's depth error.
    error = (track - walk.markers) @ VIEW
    np.testing.assert_allclose(error, error[:, :1].repeat(error.shape[1], axis=1),
                               atol=1e-9)


def test_agreement_counts_only_bones_out_of_the_image_plane():
    lengths = np.array([1.0, 1.0])
    true_depth = np.array([[0.5, 0.05], [-0.5, np.nan]])
    signs = np.array([[1.0, -1.0], [1.0, 1.0]])
    assert sign_agreement(signs, true_depth, lengths) == (1, 2)


def results(run_dir):
    return json.loads((run_dir / "results.json").read_text())


def test_a_run_with_bone_signs_reports_agreement_and_beats_independent_segments(cli):
    done = cli(["experiment=quick", "sequences.inference=bone_signs"])
    assert done.returncode == 0, done.output
    out = results(done.run_dir)
    inference = out["sequence_inference"]
    assert inference["inference"] == "bone_signs"
    assert set(inference["sequences"]) == {"walk", "run", "jump", "kick"}
    before, after = inference["sign_agreement_before"], inference["sign_agreement_after"]
    assert 0.5 < before < after <= 1.0
    assert (f"true sign on {before:.1%} of the significant bone-frames before, {after:.1%} "
            f"after" in (done.run_dir / "report.md").read_text())
    metrics = out["metrics"]
    chosen = metrics["bayes"]["mpjpe_depth_aligned_mm"]
    alone = metrics["independent"]["mpjpe_depth_aligned_mm"]
    assert chosen < 0.75 * alone
    walk = inference["sequences"]["walk"]
    assert walk["runner_up_nats"] >= 0 and walk["median_gap_nats"] >= walk["runner_up_nats"]
    estimates = np.load(done.run_dir / "estimates.npz")
    # The coefficients decode to the per-segment estimate, kept beside the rebuilt one.
    prior = np.load(done.run_dir / "prior.npz")
    fold = estimates["fold"]
    decoded = np.stack([prior["mean"][f] + prior["basis"][f] @ c
                        for f, c in zip(fold, estimates["coeffs"])])
    np.testing.assert_allclose(decoded, estimates["independent_estimate"], atol=1e-9)
    assert np.abs(estimates["estimate"] - decoded).max() > 0.01
    # The chosen signs per sequence: the rebuilt segments' bones point that way.
    signs = estimates["depth_signs_walk"]
    rows = estimates["sequence"] == "walk"
    frames = estimates["estimate"][rows].reshape(rows.sum(), 10, -1, 3)
    sticks = np.array(json.loads((done.run_dir / "results.json").read_text())
                      ["sequence_inference"]["sticks"])
    first = frames[0][:, sticks[:, 1]] - frames[0][:, sticks[:, 0]]
    along = first[..., 1]                 # the default camera looks along +y
    significant = np.abs(along) > 1e-3
    assert np.array_equal(np.sign(along)[significant], signs[:10][significant])


def test_bone_signs_is_refused_where_a_camera_sees_depth(cli):
    done = cli(["experiment=keypoints", "sequences.inference=bone_signs",
                "split.mode=named", "split.test=[walk]"])
    assert done.returncode != 0
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    assert lines[-1].startswith("bayesmotion: ") and "sequences.inference" in lines[-1]
    assert "Traceback" not in done.output
    assert not (done.run_dir / "results.json").exists()


def test_bone_signs_takes_the_line_of_sight_of_a_weak_perspective_camera(cli):
    """Keypoints through a weak-perspective camera (parallel rays, as the orthographic
    one): the run is not refused before the observation is bound to its camera, and the
    signs chosen over the walk beat the closed form's segments (measured 101.7 against
    138.8 mm PA-MPJPE)."""
    done = cli(["experiment=keypoints", "camera=weak_perspective",
                "observation=keypoints_2d_affine", "solver=closed_form",
                "sequences.inference=bone_signs"])
    assert done.returncode == 0, done.output
    metrics = results(done.run_dir)["metrics"]
    assert metrics["bayes"]["pa_mpjpe_mm"] < 0.85 * metrics["independent"]["pa_mpjpe_mm"]


def test_a_long_clip_is_not_enumerated_frame_by_frame(clips, model, monkeypatch):
    import bayesmotion.inference.depth_signs as depth_signs

    walk = clips["walk"]
    image, true_depth = image_parts(walk.markers, walk.sticks)
    assert "frames" in choose_signs(image, VIEW, model, true_depth, 0.1).starts
    # The enumeration costs T 2^B: past the budget only the estimate's signs start.
    monkeypatch.setattr(depth_signs, "MAX_ENUMERATED_FIELDS", len(image) * 2 ** 17 - 1)
    choice = choose_signs(image, VIEW, model, true_depth, 0.1)
    assert set(choice.starts) == {"estimate"}


def test_hinges_are_learnt_as_bone_paths_with_their_log_odds(clips):
    walk = clips["walk"]
    model = BoneVectorGaussian.fit([clips[name].markers for name in TRAIN], walk.sticks, 24,
                                   walk.marker_names)
    frames = np.concatenate([clips[name].markers for name in TRAIN])
    learnt = {h.name: h for h in learn_hinges(frames, walk.marker_names, {})}
    assert {side.name for side in model.hinges} == set(learnt) == {
        "left_knee", "right_knee", "left_elbow", "right_elbow"}
    image, true_depth = image_parts(walk.markers, walk.sticks)
    for side in model.hinges:
        hinge = learnt[side.name]
        # The bone paths give the hinge's own value from the markers (tree sums).
        np.testing.assert_allclose(
            side.values(image, true_depth, VIEW),
            hinge_values(walk.markers, hinge.proximal, hinge.joint, hinge.distal,
                         hinge.reference), atol=1e-12)
        share = min(hinge.consistency, MAX_HINGE_SHARE)
        assert side.cost == pytest.approx(np.log(share / (1 - share)), rel=1e-12)
        assert side.sign == hinge.sign
    # Knees bend one way in nearly every training frame, elbows less surely.
    costs = {side.name: side.cost for side in model.hinges}
    assert costs["left_knee"] > costs["left_elbow"] > 0


def test_the_hinge_terms_enter_the_energy_and_the_descent(clips, model):
    walk = clips["walk"]
    hinged = BoneVectorGaussian.fit([clips[name].markers for name in TRAIN], walk.sticks, 24,
                                    walk.marker_names)
    image, true_depth = image_parts(walk.markers[:12], walk.sticks)
    depth = np.abs(true_depth)
    linear, coupling = _frame_terms(image, depth, VIEW, hinged)
    hinges = _Hinges(hinged.hinges, image, VIEW)
    signs = np.where(true_depth < 0, -1.0, 1.0)
    signs[3:6, 13] *= -1                                  # a forearm folded the wrong way
    bent = sum(np.sum(np.where(side.values(image, signs * depth, VIEW) * side.sign < 0,
                               side.cost, 0.0)) for side in hinged.hinges)
    assert bent > 0
    assert _field_energy(signs, linear, coupling, depth, hinged.step_std, hinges) == \
        pytest.approx(_field_energy(signs, linear, coupling, depth, hinged.step_std) + bent,
                      rel=1e-12)
    found, _ = _descend(signs, linear, coupling, depth, hinged.step_std, 50, hinges)
    best = _field_energy(found, linear, coupling, depth, hinged.step_std, hinges)
    for t, b in itertools.product(range(12), range(found.shape[1])):
        flipped = found.copy()
        flipped[t, b] *= -1
        assert _field_energy(flipped, linear, coupling, depth, hinged.step_std,
                             hinges) >= best - 1e-9
    # With the hinges alone deciding (no pose terms, no time), the descent bends every
    # hinge at least as the truth does.
    free = np.full(found.shape[1], np.inf)
    alone, _ = _descend(np.ones_like(signs), np.zeros_like(linear), np.zeros_like(coupling),
                        depth, free, 50, hinges)
    truth = np.where(true_depth < 0, -1.0, 1.0)
    assert hinges.penalty(alone, depth) <= hinges.penalty(truth, depth) + 1e-12
    assert hinges.penalty(np.ones_like(signs), depth) > hinges.penalty(alone, depth)
