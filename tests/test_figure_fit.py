"""The constant-length figure fitted to marker tracks: the tree, exact and noisy fits,
missing markers, the joint rotations, and the errors a user sees."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.outputs.body_fit import (
    FigureModel,
    choose_root,
    fill_gaps,
    fit_clip,
    fit_figure,
    kabsch,
    swing,
)
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource


@pytest.fixture(scope="module")
def clips():
    loaded = DeepMimicSource(DeepMimicConfig(plugin="deepmimic",
                                             clips=["spin", "walk", "backflip"])).load(20.0)
    return {clip.name: clip for clip in loaded}


def true_lengths(clip):
    return np.array([np.linalg.norm(clip.markers[:, a] - clip.markers[:, b], axis=1)
                     for a, b in clip.sticks])


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def stick_lengths(positions, sticks):
    return np.array([np.linalg.norm(positions[:, a] - positions[:, b], axis=1)
                     for a, b in sticks])


# --- the tree ---------------------------------------------------------------------------------

def test_deepmimic_figure_tree_and_joints(clips):
    clip = clips["walk"]
    model = FigureModel.from_sticks(clip.marker_names, clip.sticks)
    names = clip.marker_names
    assert names[model.root] == "pelvis"
    assert model.parents[names.index("left_hand")] == names.index("left_elbow")
    assert model.parents[names.index("chest")] == names.index("pelvis")
    # a joint per marker, plus one per child of the pelvis and the chest (3 children each)
    assert model.n_joints == 18 + 6
    assert "chest_to_left_shoulder" in model.joint_names
    assert "pelvis_to_right_hip" in model.joint_names
    for j, parent in enumerate(model.joint_parents):   # parents first
        assert parent < j
    # the joint orienting each bone sits at the bone's parent marker
    for marker in range(1, model.n_markers):
        joint = model.bone_joint[marker]
        assert model.joint_markers[joint] == model.parents[marker]
        assert model.joint_parents[model.marker_joint(marker)] == joint


def test_root_choice():
    assert choose_root(["a", "Hips", "c"], [(0, 1), (1, 2)]) == 1
    assert choose_root(["a", "mixamorig:Hips", "c"], [(0, 1), (1, 2)]) == 1
    assert choose_root(["root", "pelvis"], [(0, 1)]) == 0
    # no name says root: the marker with most sticks
    assert choose_root(["a", "b", "c", "d"], [(0, 1), (1, 2), (1, 3)]) == 1
    model = FigureModel.from_sticks(["a", "b", "c"], [(0, 1), (1, 2)], root="c")
    assert model.root == 2 and model.parents == (1, 2, -1)
    assert model.joint_names == ("c", "b", "a")      # a chain has no extra joints


@pytest.mark.parametrize("names, sticks, message", [
    (["a", "b", "c"], [(0, 1), (1, 2), (2, 0)], "closes a loop"),
    (["a", "b", "c", "d"], [(0, 1), (2, 3)], "do not join every marker"),
    (["a", "b", "c"], [(0, 1)], "do not join every marker"),
    (["a", "b"], [], "needs sticks"),
    (["a"], [], "needs sticks"),
    (["a", "b"], [(0, 1), (1, 0)], "closes a loop"),
    (["a", "b"], [(0, 0)], "to itself"),
    (["a", "b"], [(0, 2)], "outside"),
    (["a", "a"], [(0, 1)], "must differ"),
])
def test_a_stick_graph_that_is_not_one_tree_is_refused(names, sticks, message):
    with pytest.raises(ValueError, match=message):
        FigureModel.from_sticks(names, sticks)


def test_an_unknown_root_is_refused():
    with pytest.raises(ValueError, match="not one of the markers"):
        FigureModel.from_sticks(["a", "b"], [(0, 1)], root="z")


# --- fits -------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["walk", "backflip"])
def test_exact_markers_are_fitted_exactly(clips, name):
    clip = clips[name]
    figure = fit_clip(clip)
    truth = true_lengths(clip)
    assert np.ptp(truth, axis=1).max() < 1e-9      # DeepMimic's skeleton is rigid
    np.testing.assert_allclose(figure.lengths, truth[:, 0], atol=1e-4)
    positions = figure.positions()
    assert positions.shape == clip.markers.shape
    assert rms(positions, clip.markers) < 2e-3
    assert np.abs(positions - clip.markers).max() < 1e-6
    assert figure.rms < 1e-6 and figure.converged
    assert figure.root_positions.shape == (clip.n_frames, 3)
    assert figure.local_rotations.shape == (clip.n_frames, figure.model.n_joints, 3, 3)
    assert figure.fps == clip.fps and figure.marker_names == clip.marker_names


def test_joint_rotations_are_rotations_and_the_first_frame_is_the_rest_pose(clips):
    figure = fit_clip(clips["backflip"])
    rotations = figure.local_rotations
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, -1, -2),
                               np.broadcast_to(np.eye(3), rotations.shape), atol=1e-10)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-10)
    np.testing.assert_allclose(rotations[0], np.broadcast_to(np.eye(3), rotations[0].shape),
                               atol=1e-9)
    model = figure.model
    for j, name in enumerate(model.joint_names):
        marker = model.joint_markers[j]
        if name != model.marker_names[marker] or marker == model.root:
            np.testing.assert_array_equal(figure.rest_offsets[j], 0.0)
        else:
            assert np.linalg.norm(figure.rest_offsets[j]) == pytest.approx(
                figure.lengths[model.stick_of[marker]])


def test_noise_is_reduced_and_lengths_are_constant(clips):
    clip = clips["spin"]
    rng = np.random.default_rng(3)
    noisy = clip.markers + rng.normal(0.0, 0.01, clip.markers.shape)
    model = FigureModel.from_sticks(clip.marker_names, clip.sticks)
    figure = fit_figure(noisy, model, clip.fps)
    positions = figure.positions()
    lengths = stick_lengths(positions, clip.sticks)
    assert np.ptp(lengths, axis=1).max() < 1e-9
    np.testing.assert_allclose(lengths[:, 0], figure.lengths, atol=1e-9)
    noisy_error, fitted_error = rms(noisy, clip.markers), rms(positions, clip.markers)
    # 37 unknowns per frame for 54 coordinates: about sqrt(37/54) = 0.83 of the noise is left
    assert fitted_error < 0.9 * noisy_error, (fitted_error, noisy_error)
    np.testing.assert_allclose(figure.lengths, true_lengths(clip)[:, 0], atol=3e-3)
    assert 0.008 < figure.rms < 0.011 and figure.converged


def test_missing_markers_are_placed_by_the_figure(clips):
    clip = clips["walk"]
    names = clip.marker_names
    markers = clip.markers.copy()
    markers[3, names.index("right_knee")] = np.nan      # a middle marker
    markers[5, names.index("left_toe")] = np.nan        # a leaf
    markers[7, names.index("pelvis")] = np.nan          # the root
    markers[9, names.index("chest"), 1] = np.nan        # one coordinate: the marker is unseen
    markers[10:12] = np.nan                             # whole frames
    markers[0, names.index("head_top")] = np.nan        # the first frame
    figure = fit_clip(type(clip)(clip.name, markers, clip.fps, names, clip.sticks))
    positions = figure.positions()
    assert np.isfinite(positions).all() and figure.converged
    seen = np.isfinite(markers).all(axis=2)
    assert np.abs(np.linalg.norm(positions - clip.markers, axis=2)[seen]).max() < 1e-3
    np.testing.assert_allclose(figure.lengths, true_lengths(clip)[:, 0], atol=1e-3)
    lengths = stick_lengths(positions, clip.sticks)
    assert np.ptp(lengths, axis=1).max() < 1e-9
    # a missing knee between a seen hip and ankle is where the figure must put it
    knee = names.index("right_knee")
    assert np.linalg.norm(positions[3, knee] - clip.markers[3, knee]) < 0.02


def test_fill_gaps_interpolates_in_time():
    markers = np.arange(15, dtype=float).reshape(5, 1, 3)
    markers[[0, 2, 3]] = np.nan
    filled = fill_gaps(markers, np.isfinite(markers).all(axis=2))
    np.testing.assert_allclose(filled[:, 0, 0], [3.0, 3.0, 6.0, 9.0, 12.0])


def test_a_synthetic_chain_with_a_single_child_root():
    rng = np.random.default_rng(5)
    lengths = np.array([0.3, 0.2, 0.25])
    directions = rng.normal(size=(40, 3, 3))
    directions /= np.linalg.norm(directions, axis=2, keepdims=True)
    markers = np.zeros((40, 4, 3))
    markers[:, 0] = rng.normal(size=(40, 3))
    for b in range(3):
        markers[:, b + 1] = markers[:, b] + lengths[b] * directions[:, b]
    model = FigureModel.from_sticks(["a", "b", "c", "d"], [(2, 3), (0, 1), (1, 2)], root="a")
    figure = fit_figure(markers, model, 30.0)
    np.testing.assert_allclose(figure.lengths, [0.25, 0.3, 0.2], atol=1e-9)  # sticks' order
    np.testing.assert_allclose(figure.positions(), markers, atol=1e-9)


def test_swing_and_kabsch():
    rng = np.random.default_rng(2)
    rest = np.array([0.0, 0.0, 1.0])
    current = rng.normal(size=(20, 3))
    current /= np.linalg.norm(current, axis=1, keepdims=True)
    current[0] = -rest                                   # half a turn
    current[1] = rest
    turned = swing(rest, current)
    np.testing.assert_allclose(turned @ rest, current, atol=1e-12)
    np.testing.assert_allclose(turned[1], np.eye(3), atol=1e-12)
    vectors = rng.normal(size=(4, 3))
    truth = swing(rest, current)
    np.testing.assert_allclose(kabsch(vectors, np.einsum("tij,kj->tki", truth, vectors)),
                               truth, atol=1e-10)


@pytest.mark.parametrize("change, message", [
    (lambda m: m[0], r"\(T, M, 3\)"),
    (lambda m: m[..., :2], r"\(T, M, 3\)"),
    (lambda m: m[:, :5], "markers but the figure has 18"),
    (lambda m: m[:0], "no frames"),
    (lambda m: np.where(np.arange(3) == 1, np.inf, m), "infinite"),
    (lambda m: np.full_like(m, np.nan), "never seen with both ends"),
])
def test_bad_markers_are_refused(clips, change, message):
    clip = clips["walk"]
    model = FigureModel.from_sticks(clip.marker_names, clip.sticks)
    with pytest.raises(ValueError, match=message):
        fit_figure(change(clip.markers), model, clip.fps)


def test_bad_fps_and_a_clip_without_sticks_are_refused(clips):
    clip = clips["walk"]
    model = FigureModel.from_sticks(clip.marker_names, clip.sticks)
    with pytest.raises(ValueError, match="fps"):
        fit_figure(clip.markers, model, 0.0)
    bare = type(clip)(clip.name, clip.markers, clip.fps, clip.marker_names)
    with pytest.raises(ValueError, match="needs sticks"):
        fit_clip(bare)
