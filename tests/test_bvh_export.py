"""BVH export of a fitted figure: read back by the project's ``bvh`` source and by bvhio
(the independent library), every marker within 1 mm of where it was."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayesmotion.data.axes import y_up_to_z_up
from bayesmotion.data.clip import Clip
from bayesmotion.outputs.body_fit import FigureModel, FittedFigure, fit_clip, fit_figure
from bayesmotion.plugins.bvh.parser import read_bvh
from bayesmotion.plugins.bvh.source import BvhConfig, BvhSource
from bayesmotion.plugins.bvh_export import bvh_text, file_rotations, write_bvh
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

#: The issue's requirement: "BVH export then import within 1 mm per joint".
TOLERANCE_M = 1e-3


@pytest.fixture(scope="module")
def clips():
    config = DeepMimicConfig(plugin="deepmimic", clips=["walk", "backflip", "cartwheel"])
    loaded = DeepMimicSource(config).load(20.0)
    return {clip.name: clip for clip in loaded}


@pytest.fixture(scope="module")
def figures(clips):
    return {name: fit_clip(clip) for name, clip in clips.items()}


def read_back(path: Path, fps: float, scale: float = 0.01) -> Clip:
    source = BvhSource(BvhConfig(plugin="bvh", paths=[str(path)], scale=scale, cache=False))
    (clip,) = source.load(fps)
    return clip


def by_name(clip: Clip, names) -> np.ndarray:
    return clip.markers[:, [clip.marker_names.index(n) for n in names]]


def bvhio_positions(path: Path, names, scale: float = 0.01) -> np.ndarray:
    """Every named joint's world position in every frame by bvhio, in metres and the
    project's axes (bvhio reads the file's units and y-up axes as they are)."""
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    joints = {joint.Name: joint for joint, _, _ in root.layout()}
    out = []
    for frame in range(len(root.Keyframes)):
        root.loadPose(frame)
        out.append([list(joints[name].PositionWorld) for name in names])
    return y_up_to_z_up(np.array(out, dtype=np.float64) * scale)


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


@pytest.mark.parametrize("name", ["walk", "backflip", "cartwheel"])
def test_round_trip_through_the_project_reader(clips, figures, name, tmp_path):
    clip, figure = clips[name], figures[name]
    path = write_bvh(tmp_path / f"{name}.bvh", figure)
    back = read_back(path, clip.fps)
    assert back.n_frames == clip.n_frames and back.fps == clip.fps
    error = distances(by_name(back, clip.marker_names), clip.markers)
    assert error.max() < TOLERANCE_M, error.max()
    # the intermediate joints sit at their marker
    model = figure.model
    for j, joint in enumerate(model.joint_names):
        marker = model.marker_names[model.joint_markers[j]]
        np.testing.assert_allclose(by_name(back, [joint]), by_name(back, [marker]), atol=1e-6)


@pytest.mark.parametrize("name", ["walk", "backflip"])
def test_round_trip_through_bvhio(clips, figures, name, tmp_path):
    clip, figure = clips[name], figures[name]
    path = write_bvh(tmp_path / f"{name}.bvh", figure)
    theirs = bvhio_positions(path, clip.marker_names)
    assert theirs.shape == clip.markers.shape
    error = distances(theirs, clip.markers)
    assert error.max() < TOLERANCE_M, error.max()


def test_a_noisy_fit_with_missing_markers_round_trips(clips, tmp_path):
    clip = clips["cartwheel"]
    rng = np.random.default_rng(11)
    markers = clip.markers + rng.normal(0.0, 0.01, clip.markers.shape)
    markers[rng.random(markers.shape[:2]) < 0.05] = np.nan
    figure = fit_figure(markers, FigureModel.from_sticks(clip.marker_names, clip.sticks),
                        clip.fps)
    path = write_bvh(tmp_path / "noisy.bvh", figure, scale=1.0)
    back = read_back(path, clip.fps, scale=1.0)
    expected = figure.positions()
    assert distances(by_name(back, clip.marker_names), expected).max() < TOLERANCE_M
    assert distances(bvhio_positions(path, clip.marker_names, 1.0), expected).max() \
        < TOLERANCE_M


def test_header_channels_and_timing(clips, figures, tmp_path):
    clip, figure = clips["walk"], figures["walk"]
    path = write_bvh(tmp_path / "walk.bvh", figure)
    bvh = read_bvh(path)
    assert bvh.n_frames == clip.n_frames
    assert bvh.frame_time == pytest.approx(1.0 / clip.fps, rel=1e-9)
    joints = [j for j in bvh.joints if not j.end_site]
    assert tuple(j.name for j in joints) == figure.model.joint_names
    assert joints[0].name == "pelvis" and joints[0].parent == -1
    assert joints[0].channels == ("Xposition", "Yposition", "Zposition", "Zrotation",
                                  "Xrotation", "Yrotation")
    assert all(j.channels == ("Zrotation", "Xrotation", "Yrotation") for j in joints[1:])
    ends = [j for j in bvh.joints if j.end_site]
    leaves = {"head_top", "right_hand", "left_hand", "right_toe", "left_toe"}
    assert {bvh.joints[j.parent].name for j in ends} == leaves
    assert all(j.offset == (0.0, 0.0, 0.0) for j in ends)
    # the file is y-up in centimetres: the root's height is the Y channel
    root_height_cm = bvh.motion[:, 1]
    np.testing.assert_allclose(root_height_cm / 100.0, figure.root_positions[:, 2], atol=1e-7)
    # the first frame is the rest pose: every rotation channel zero
    np.testing.assert_allclose(bvh.motion[0, 3:], 0.0, atol=1e-5)
    assert bvh.motion.shape == (clip.n_frames, 6 + 3 * (figure.model.n_joints - 1))


def test_euler_angles_follow_the_channel_order():
    # a single bone turned 90 degrees about the project's vertical (the file's y)
    markers = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
                        [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    model = FigureModel.from_sticks(["root", "tip"], [(0, 1)])
    figure = fit_figure(markers, model, 10.0)
    angles = file_rotations(figure)
    # +x to +y about z (project) is +x to -z about y (file): +90 degrees about Y
    np.testing.assert_allclose(angles[1, 0], [0.0, 0.0, 90.0], atol=1e-9)


def test_failed_write_keeps_the_old_file(figures, tmp_path):
    figure = figures["walk"]
    path = write_bvh(tmp_path / "walk.bvh", figure)
    before = path.read_bytes()
    broken = FittedFigure(figure.model, figure.fps, figure.lengths,
                          np.full_like(figure.root_positions, np.nan), figure.rest_offsets,
                          figure.local_rotations)
    with pytest.raises(ValueError, match="non-finite"):
        write_bvh(path, broken)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh"]


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), "cm", True])
def test_bad_scale_is_refused(figures, scale):
    with pytest.raises(ValueError, match="scale"):
        bvh_text(figures["walk"], scale)


def test_names_a_bvh_file_cannot_hold_are_refused():
    markers = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    figure = fit_figure(markers, FigureModel.from_sticks(["left hip", "knee"], [(0, 1)]), 10.0)
    with pytest.raises(ValueError, match="joint name 'left hip'"):
        bvh_text(figure)


@pytest.mark.parametrize("n_frames", [40, 1])
def test_a_chain_with_random_turns_round_trips(n_frames, tmp_path):
    # a root with one child, and bone directions drawn at random every frame (large turns,
    # some near half a turn from the rest pose)
    rng = np.random.default_rng(5)
    lengths = np.array([0.3, 0.2, 0.25])
    directions = rng.normal(size=(n_frames, 3, 3))
    directions /= np.linalg.norm(directions, axis=2, keepdims=True)
    markers = np.zeros((n_frames, 4, 3))
    markers[:, 0] = rng.normal(size=(n_frames, 3))
    for b in range(3):
        markers[:, b + 1] = markers[:, b] + lengths[b] * directions[:, b]
    model = FigureModel.from_sticks(["a", "b", "c", "d"], [(2, 3), (0, 1), (1, 2)], root="a")
    figure = fit_figure(markers, model, 30.0)
    path = write_bvh(tmp_path / "chain.bvh", figure)
    back = read_back(path, 30.0)
    assert back.marker_names == ("a", "b", "c", "d", "d_end")
    assert distances(by_name(back, "abcd"), markers).max() < TOLERANCE_M
    assert distances(bvhio_positions(path, "abcd"), markers).max() < TOLERANCE_M
