"""The ``deepmimic`` source: parsing, forward kinematics against pybullet, resampling, axes,
markers and the errors a user sees for bad files or names."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.deepmimic import DeepMimicConfig, DeepMimicSource, bayesmotion_plugins
from bayesmotion.plugins.deepmimic.axes import DEEPMIMIC_TO_PROJECT, to_project_axes
from bayesmotion.plugins.deepmimic.kinematics import forward_kinematics
from bayesmotion.plugins.deepmimic.markers import MARKER_NAMES, STICKS, marker_positions
from bayesmotion.plugins.deepmimic.motion_file import FRAME_SIZE, read_motion_file
from bayesmotion.plugins.deepmimic.resample import resample_motion, sample_times
from bayesmotion.plugins.deepmimic.source import default_motions_dir, default_urdf
from bayesmotion.plugins.deepmimic.urdf import parse_urdf

CLIP_NAMES = ("backflip", "cartwheel", "crawl", "dance_a", "dance_b", "getup_facedown",
              "getup_faceup", "jump", "kick", "punch", "roll", "run", "spin", "spinkick",
              "walk")
FPS = 20


def motion_path(name: str) -> Path:
    return default_motions_dir() / f"humanoid3d_{name}.txt"


def source(**options) -> DeepMimicSource:
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic", **options))


@pytest.fixture(scope="module")
def model():
    return parse_urdf(default_urdf())


@pytest.fixture(scope="module")
def clips() -> dict[str, Clip]:
    return {clip.name: clip for clip in source().load(FPS)}


def index(name: str) -> int:
    return MARKER_NAMES.index(name)


# --- URDF and forward kinematics -------------------------------------------------------------

def test_urdf_joint_tree(model):
    names = {j.name: j for j in model.joints}
    assert model.root_link == "base"
    assert len(names) == 15
    assert names["right_knee"].type == "revolute"
    np.testing.assert_allclose(names["right_knee"].axis, [0, 0, 1])
    assert names["left_wrist"].type == "fixed" and names["left_wrist"].parent == "left_elbow"
    assert names["neck"].parent == "chest" and names["chest"].parent == "root"
    # Topological order: every joint's parent link is placed before it.
    placed = {model.root_link}
    for joint in model.joints:
        assert joint.parent in placed
        placed.add(joint.child)


@pytest.fixture(scope="module")
def bullet():
    pybullet = pytest.importorskip("pybullet")
    client = pybullet.connect(pybullet.DIRECT)
    body = pybullet.loadURDF(str(default_urdf()), globalScaling=0.25, useFixedBase=True,
                             physicsClientId=client)
    yield pybullet, client, body
    pybullet.disconnect(client)


@pytest.mark.parametrize("name", ["walk", "backflip", "cartwheel", "getup_faceup"])
def test_forward_kinematics_matches_pybullet(bullet, model, name):
    pb, client, body = bullet
    motion = read_motion_file(motion_path(name))
    poses = forward_kinematics(model, motion)
    joints = [pb.getJointInfo(body, j, physicsClientId=client)
              for j in range(pb.getNumJoints(body, physicsClientId=client))]
    worst_position = worst_angle = 0.0
    for frame in np.linspace(0, motion.n_frames - 1, 6).astype(int):
        quat = motion.rotations["root"][frame]
        pb.resetBasePositionAndOrientation(body, motion.root_position[frame],
                                           quat[[1, 2, 3, 0]], physicsClientId=client)
        for info in joints:
            joint, jname, jtype = info[0], info[1].decode(), info[2]
            if jtype == pb.JOINT_SPHERICAL:
                xyzw = motion.rotations[jname][frame][[1, 2, 3, 0]]
                pb.resetJointStateMultiDof(body, joint, xyzw, physicsClientId=client)
            elif jtype == pb.JOINT_REVOLUTE:
                pb.resetJointState(body, joint, motion.angles[jname][frame],
                                   physicsClientId=client)
        for info in joints:
            state = pb.getLinkState(body, info[0], computeForwardKinematics=True,
                                    physicsClientId=client)
            link = info[12].decode()
            # [4], [5]: the URDF link frame (= the joint frame), not the centre of mass.
            worst_position = max(worst_position, float(np.abs(
                np.asarray(state[4]) - poses.positions[link][frame]).max()))
            worst_angle = max(worst_angle, float(
                (Rotation.from_quat(state[5]).inv() * poses.rotations[link][frame]).magnitude()))
    assert worst_position < 1e-6
    assert worst_angle < 1e-5


# --- resampling ------------------------------------------------------------------------------

def test_sample_times():
    np.testing.assert_allclose(sample_times(1.0, 20), np.arange(21) / 20)
    assert len(sample_times(0.799968, 20)) == 16
    assert sample_times(0.0, 20).tolist() == [0.0]
    with pytest.raises(ValueError):
        sample_times(1.0, 0)


def test_resampling_at_the_file_rate_reproduces_the_frames(model):
    # backflip's frames are exactly 1/16 s apart: resampling at 16 fps changes nothing.
    motion = read_motion_file(motion_path("backflip"))
    raw = marker_positions(model, forward_kinematics(model, motion))
    resampled = marker_positions(model, forward_kinematics(model, resample_motion(motion, 16)))
    assert resampled.shape == raw.shape
    np.testing.assert_allclose(resampled, raw, atol=1e-12)


def test_resampled_midpoint_lies_between_frames(model):
    motion = read_motion_file(motion_path("backflip"))
    half = resample_motion(motion, 32)           # every other frame is a midpoint
    assert half.n_frames == 2 * motion.n_frames - 1
    np.testing.assert_allclose(half.root_position[1],
                               0.5 * (motion.root_position[0] + motion.root_position[1]))
    r0, r1, rm = (Rotation.from_quat(q[[1, 2, 3, 0]]) for q in (
        motion.rotations["chest"][0], motion.rotations["chest"][1], half.rotations["chest"][1]))
    assert (r0.inv() * rm).magnitude() == pytest.approx((rm.inv() * r1).magnitude(), abs=1e-9)


# --- the clips -------------------------------------------------------------------------------

def test_all_clips_load(clips):
    assert tuple(clips) == CLIP_NAMES              # sorted by name
    for name, clip in clips.items():
        frames = json.loads(motion_path(name).read_text())["Frames"]
        duration = sum(frame[0] for frame in frames[:-1])
        assert clip.n_frames == math.floor(duration * FPS + 1e-9) + 1, name
        assert clip.fps == FPS
        assert clip.marker_names == MARKER_NAMES and clip.sticks == STICKS
        assert clip.markers.shape == (clip.n_frames, len(MARKER_NAMES), 3)
        assert np.isfinite(clip.markers).all()
        assert clip.origin == str(motion_path(name))
        assert clip.metadata["loop"] in ("wrap", "none")
        assert clip.metadata["source_fps"] > 15


def test_markers_and_sticks():
    assert len(MARKER_NAMES) == len(set(MARKER_NAMES)) == 18
    assert MARKER_NAMES[:4] == ("pelvis", "chest", "neck", "head_top")
    for side in ("right", "left"):
        for part in ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "hand"):
            assert f"{side}_{part}" in MARKER_NAMES
    used = {i for stick in STICKS for i in stick}
    assert used == set(range(len(MARKER_NAMES)))   # the figure is connected, nothing loose
    assert len(STICKS) == len(MARKER_NAMES) - 1    # a tree


def test_fps_is_respected():
    (walk,) = source(clips=["walk"]).load(30)
    assert walk.fps == 30 and walk.n_frames == math.floor(1.266616 * 30) + 1


def test_bone_lengths_are_constant(clips):
    for name, clip in clips.items():
        a, b = np.array(STICKS).T
        lengths = np.linalg.norm(clip.markers[:, a] - clip.markers[:, b], axis=2)
        assert np.ptp(lengths, axis=0).max() < 1e-9, name


def test_figure_is_upright_and_human_sized(clips):
    for name in ("walk", "run", "punch"):
        m = clips[name].markers
        z = m[..., 2]
        ankles = np.maximum(z[:, index("right_ankle")], z[:, index("left_ankle")])
        assert (z[:, index("head_top")] > z[:, index("pelvis")]).all(), name
        assert (z[:, index("pelvis")] > ankles).all(), name
    z = clips["walk"].markers[..., 2]
    height = z[:, index("head_top")] - z.min(axis=1)
    assert 1.5 < height.max() < 1.8
    assert abs(z.min()) < 0.1                       # z is up and the floor is z = 0
    # The walker moves towards the camera (-y), its right side on the image's left (-x).
    m = clips["walk"].markers
    assert m[-1, index("pelvis"), 1] - m[0, index("pelvis"), 1] < -1.0
    assert (m[:, index("right_hip"), 0] < m[:, index("left_hip"), 0]).all()


def test_surface_markers(clips, model):
    m = clips["walk"].markers
    head = np.linalg.norm(m[:, index("head_top")] - m[:, index("neck")], axis=1)
    np.testing.assert_allclose(head, (0.7 + 0.41) * 0.25, atol=1e-12)
    toe = np.linalg.norm(m[:, index("right_toe")] - m[:, index("right_ankle")], axis=1)
    np.testing.assert_allclose(toe, 0.25 * np.hypot(0.18 + 0.354, -0.09 - 0.11), atol=1e-12)


# --- axes ------------------------------------------------------------------------------------

def test_axis_conversion_is_a_proper_rotation():
    m = DEEPMIMIC_TO_PROJECT
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=0)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_array_equal(to_project_axes([0.0, 1.0, 0.0]), [0, 0, 1])   # up
    np.testing.assert_array_equal(to_project_axes([1.0, 0.0, 0.0]), [0, -1, 0])  # forward
    np.testing.assert_array_equal(to_project_axes([0.0, 0.0, 1.0]), [-1, 0, 0])  # right


# --- plugin ----------------------------------------------------------------------------------

def test_plugin_registration_and_config():
    assert bayesmotion_plugins() == [DeepMimicSource]
    assert DeepMimicSource.name == "deepmimic" and DeepMimicSource.kind == "source"
    assert DeepMimicSource.capabilities == frozenset({"markers", "sticks"})
    assert DeepMimicSource.Config is DeepMimicConfig
    conf = OmegaConf.structured(DeepMimicConfig(plugin="deepmimic"))
    assert conf.clips == [] and conf.motions_dir is None and conf.urdf is None
    clips = source(clips=["walk", "backflip"]).load(FPS)
    assert [c.name for c in clips] == ["backflip", "walk"]


def test_unknown_clip_name_lists_the_names():
    with pytest.raises(ConfigError) as err:
        source(clips=["walk", "moonwalk"]).load(FPS)
    assert err.value.key == "source.clips"
    message = str(err.value)
    assert "moonwalk" in message
    assert all(name in message for name in CLIP_NAMES)


def test_bad_motions_dir_and_urdf(tmp_path):
    with pytest.raises(ConfigError, match="source.motions_dir"):
        source(motions_dir=str(tmp_path / "missing")).load(FPS)
    with pytest.raises(ConfigError, match="source.motions_dir"):
        source(motions_dir=str(tmp_path)).load(FPS)        # no *.txt there
    with pytest.raises(ConfigError, match="source.urdf"):
        source(urdf=str(tmp_path / "missing.urdf")).load(FPS)


# --- bad files -------------------------------------------------------------------------------

def _write(tmp_path: Path, text: str, name: str = "humanoid3d_bad.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def walk_frames() -> list[list[float]]:
    return json.loads(motion_path("walk").read_text())["Frames"][:5]


def test_truncated_json(tmp_path):
    text = motion_path("walk").read_text()
    path = _write(tmp_path, text[: len(text) // 2])
    with pytest.raises(DataError) as err:
        read_motion_file(path)
    assert str(path) in str(err.value) and err.value.line is not None


def test_frame_with_43_values(tmp_path, walk_frames):
    frames = [list(f) for f in walk_frames]
    frames[3] = frames[3][:43]
    path = _write(tmp_path, json.dumps({"Loop": "wrap", "Frames": frames}))
    with pytest.raises(DataError) as err:
        read_motion_file(path)
    assert err.value.frame == 3 and str(path) in str(err.value)
    assert "frame 3" in str(err.value) and "43" in str(err.value)


@pytest.mark.parametrize("bad", ["NaN", '"abc"', "Infinity", "null", "true"])
def test_non_numbers(tmp_path, walk_frames, bad):
    rows = ["[" + ", ".join(bad if (i, k) == (2, 5) else json.dumps(v)
                            for k, v in enumerate(frame)) + "]"
            for i, frame in enumerate(walk_frames)]
    path = _write(tmp_path, '{"Loop": "wrap", "Frames": [' + ", ".join(rows) + "]}")
    with pytest.raises(DataError) as err:
        read_motion_file(path)
    assert err.value.frame == 2 and str(path) in str(err.value)


def test_empty_frames(tmp_path):
    path = _write(tmp_path, json.dumps({"Loop": "none", "Frames": []}))
    with pytest.raises(DataError, match="no frames") as err:
        read_motion_file(path)
    assert str(path) in str(err.value)


def test_negative_duration_and_zero_quaternion(tmp_path, walk_frames):
    frames = [list(f) for f in walk_frames]
    frames[1][0] = -0.1
    with pytest.raises(DataError) as err:
        read_motion_file(_write(tmp_path, json.dumps({"Frames": frames})))
    assert err.value.frame == 1
    frames = [list(f) for f in walk_frames]
    frames[4][8:12] = [0, 0, 0, 0]
    with pytest.raises(DataError, match="chest") as err:
        read_motion_file(_write(tmp_path, json.dumps({"Frames": frames})))
    assert err.value.frame == 4


def test_bad_file_through_the_source(tmp_path, walk_frames):
    _write(tmp_path, json.dumps({"Loop": "wrap", "Frames": walk_frames}), "good.txt")
    bad = _write(tmp_path, json.dumps({"Frames": [walk_frames[0][:FRAME_SIZE - 1]]}), "bad.txt")
    src = source(motions_dir=str(tmp_path))
    with pytest.raises(DataError) as err:
        src.load(FPS)
    assert str(bad) in str(err.value) and err.value.frame == 0
    (good,) = source(motions_dir=str(tmp_path), clips=["good"]).load(FPS)
    assert good.name == "good" and good.n_frames == math.floor(4 * 0.033332 * FPS) + 1


def test_bad_urdf(tmp_path):
    path = _write(tmp_path, "<robot><link name='a'/><joint name='j' type='fixed'>", "bad.urdf")
    with pytest.raises(DataError) as err:
        parse_urdf(path)
    assert str(path) in str(err.value)
    path = _write(tmp_path, "<robot><link name='a'/><link name='b'/></robot>", "two.urdf")
    with pytest.raises(DataError, match="one root link"):
        parse_urdf(path)
