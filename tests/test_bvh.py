"""The ``bvh`` source: parsing, forward kinematics against bvhio, real CMU files, loading,
and the error a user sees for every kind of broken file."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.bvh import CMU_SCALE, BvhConfig, BvhSource, bayesmotion_plugins
from bayesmotion.plugins.bvh.kinematics import forward_kinematics, local_rotation
from bayesmotion.plugins.bvh.parser import parse_bvh, read_bvh

from conftest import CMU, require

CMU_FILES = ("01_01", "131_01", "131_02", "131_03")
#: The bvhio comparison covers each whole file at this many frames at most (every k-th
#: frame), since bvhio takes about 1.5 ms a frame to read.
BVHIO_FRAMES = 150


def cmu_file(name: str) -> Path:
    path = CMU / f"{name}.bvh"
    require(path.is_file(), f"the CMU test data is not here: {path} (see "
                            f"shared/data/README.md)")
    return path


def source(paths, **options) -> BvhSource:
    return BvhSource(BvhConfig(plugin="bvh", paths=[str(p) for p in paths], **options))


def write(tmp_path: Path, text: str | bytes, name: str = "test.bvh") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


# A small figure: a root with 6 channels, a spine with a second, non-root 6-channel joint,
# an arm with two end sites and a leaf with none. Frame 0 is the rest pose.
MINI = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Slider
  {
    OFFSET 2 0 0
    CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
    JOINT Hand
    {
      OFFSET 0 0 3
      CHANNELS 1 Yrotation
      End Site
      {
        OFFSET 1 0 0
      }
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
  JOINT Leaf
  {
    OFFSET -2 0 0
    CHANNELS 0
  }
}
MOTION
Frames: 3
Frame Time: 0.05
0 0 0 0 0 0  0 0 0  2 0 0 0 0 0  0
1 2 3 90 0 0  0 0 0  2 0 0 0 0 0  0
0 0 0 0 0 0  0 0 0  4 5 6 0 0 0  90
"""
MINI_NAMES = ("Hips", "Chest", "Chest_end", "Slider", "Hand", "Hand_end", "Hand_end2", "Leaf")


def mini_positions(text: str = MINI) -> np.ndarray:
    return forward_kinematics(parse_bvh(text, "mini.bvh"))


# --- parsing and kinematics on a figure checked by hand ---------------------------------------

def test_mini_names_sticks_and_rate():
    bvh = parse_bvh(MINI, "mini.bvh")
    assert bvh.names == MINI_NAMES
    assert bvh.sticks == ((0, 1), (1, 2), (0, 3), (3, 4), (4, 5), (4, 6), (0, 7))
    assert bvh.n_frames == 3 and bvh.motion.shape == (3, 16)
    assert bvh.frame_time == 0.05
    assert [j.end_site for j in bvh.joints] == [False, False, True, False, False, True, True,
                                                 False]
    assert bvh.frame_lines.tolist() == [42, 43, 44]


def test_mini_positions_by_hand():
    p = mini_positions()
    rest = {"Hips": (0, 0, 0), "Chest": (0, 10, 0), "Chest_end": (0, 15, 0),
            "Slider": (2, 0, 0), "Hand": (2, 0, 3), "Hand_end": (3, 0, 3),
            "Hand_end2": (2, 1, 3), "Leaf": (-2, 0, 0)}
    np.testing.assert_allclose(p[0], [rest[n] for n in MINI_NAMES], atol=1e-12)
    # Frame 1: root at (1, 2, 3) turned 90 degrees about z: its +y points to -x.
    assert p[1, 0].tolist() == [1, 2, 3]
    np.testing.assert_allclose(p[1, 1], [-9, 2, 3], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], [-14, 2, 3], atol=1e-12)
    np.testing.assert_allclose(p[1, 3], [1, 4, 3], atol=1e-12)       # Slider (2, 0, 0) -> +y
    # Frame 2: a non-root joint's position channels replace its OFFSET (bvhio's reading);
    # Hand turned 90 degrees about y sends its end site's +x to -z.
    np.testing.assert_allclose(p[2, 3], [4, 5, 6], atol=1e-12)
    np.testing.assert_allclose(p[2, 4], [4, 5, 9], atol=1e-12)
    np.testing.assert_allclose(p[2, 5], [4, 5, 8], atol=1e-12)


def rotated_tip(order: str, angles: str) -> np.ndarray:
    text = MINI.replace("CHANNELS 3 Zrotation Xrotation Yrotation", f"CHANNELS 3 {order}")
    text = text.replace("1 2 3 90 0 0  0 0 0", f"0 0 0 0 0 0  {angles}")
    return mini_positions(text)[1, 2] - mini_positions(text)[1, 1]


def test_rotation_channels_compose_in_the_listed_order():
    # Rz(90) @ Rx(90) sends +y to +z; Rx(90) @ Rz(90) sends +y to -x.
    np.testing.assert_allclose(rotated_tip("Zrotation Xrotation Yrotation", "90 90 0"),
                               [0, 0, 5], atol=1e-12)
    np.testing.assert_allclose(rotated_tip("Xrotation Zrotation Yrotation", "90 90 0"),
                               [-5, 0, 0], atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX", "ZX", "Y"])
def test_local_rotation_is_scipy_intrinsic_euler(order):
    rng = np.random.default_rng(0)
    angles = rng.uniform(-180, 180, (50, len(order)))
    channels = tuple(f"{axis}rotation" for axis in order)
    expected = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    np.testing.assert_allclose(local_rotation(channels, angles), expected, atol=1e-12)


def baseline() -> np.ndarray:
    return mini_positions()


@pytest.mark.parametrize("variant", [
    "crlf", "cr", "tabs", "comments", "lower_case", "bom", "blank_lines", "brace_on_line",
])
def test_layout_variants_parse_the_same(variant):
    text = MINI
    if variant == "crlf":
        text = text.replace("\n", "\r\n")
    elif variant == "cr":
        text = text.replace("\n", "\r")
    elif variant == "tabs":
        text = "\n".join(line.replace("  ", "\t").replace(" ", "\t ") for line in
                         text.split("\n"))
    elif variant == "comments":
        text = ("# written by hand\n" + text.replace("  JOINT Slider", "# a comment\n"
                "  JOINT Slider").replace("MOTION\n", "MOTION\n  # after MOTION\n"))
    elif variant == "lower_case":
        text = text.replace("Zrotation", "ZROTATION").replace("Xposition", "xposition")
        text = text.replace("OFFSET", "Offset").replace("End Site", "end site")
        text = text.replace("HIERARCHY", "hierarchy").replace("Frame Time", "frame time")
    elif variant == "bom":
        text = "\ufeff" + text
    elif variant == "blank_lines":
        text = text.replace("\n", "\n\n")
    elif variant == "brace_on_line":
        text = text.replace("JOINT Chest\n  {", "JOINT Chest {")
    bvh = parse_bvh(text, "variant.bvh")
    assert bvh.names == MINI_NAMES
    np.testing.assert_array_equal(forward_kinematics(bvh), baseline())


def test_joint_names_of_several_words_and_end_site_names_avoid_joints():
    text = MINI.replace("JOINT Leaf", "JOINT Chest_end").replace("JOINT Hand", "JOINT Left Hand")
    names = parse_bvh(text, "x.bvh").names
    assert names == ("Hips", "Chest", "Chest_end2", "Slider", "Left Hand", "Left Hand_end",
                     "Left Hand_end2", "Chest_end")


def test_other_channel_orders_and_counts():
    text = MINI.replace("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
                        "Yrotation", "CHANNELS 6 Yrotation Zposition Xrotation Xposition "
                        "Zrotation Yposition")
    text = text.replace("1 2 3 90 0 0", "0 3 0 1 90 2")
    np.testing.assert_allclose(mini_positions(text)[1], baseline()[1], atol=1e-12)


# --- real files: bvhio agrees ----------------------------------------------------------------

def bvhio_positions(path: Path, names: tuple[str, ...], end_parents: dict[str, str]
                    ) -> np.ndarray:
    """Every joint's and end site's world position in every frame, computed by bvhio.

    bvhio's joint tree leaves out end sites and gives each joint a rest rotation that
    points its bone along +y; an end site is its joint's ``EndSite`` offset, brought into
    that joint's space by the inverse of that rest rotation (as bvhio does for children).
    """
    bvhio = pytest.importorskip("bvhio")
    glm = pytest.importorskip("glm")
    root = bvhio.readAsHierarchy(str(path))
    joints = {joint.Name: joint for joint, _, _ in root.layout()}
    raw = {joint.Name: joint for joint, _, _ in bvhio.readAsBvh(str(path), False).Root.layout()}
    ends = {name: glm.inverse(raw[parent].getRotation()) * raw[parent].EndSite
            for name, parent in end_parents.items()}
    out = []
    for frame in range(len(root.Keyframes)):
        root.loadPose(frame)
        out.append([list(joints[end_parents[n]].pointToWorld(ends[n])) if n in ends
                    else list(joints[n].PositionWorld) for n in names])
    return np.array(out, dtype=np.float64)


@pytest.mark.parametrize("name", CMU_FILES)
def test_positions_agree_with_bvhio(name, tmp_path):
    lines = cmu_file(name).read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    frames = lines[first:]
    step = math.ceil(len(frames) / BVHIO_FRAMES)
    kept = frames[::step]
    header = [f"Frames: {len(kept)}" if line.startswith("Frames:") else line
              for line in lines[:first]]
    path = write(tmp_path, "\n".join(header + kept) + "\n", f"{name}.bvh")

    bvh = read_bvh(path)
    ours = forward_kinematics(bvh)
    end_parents = {j.name: bvh.joints[j.parent].name for j in bvh.joints if j.end_site}
    theirs = bvhio_positions(path, bvh.names, end_parents)
    assert theirs.shape == ours.shape == (len(kept), 38, 3)
    relative = np.abs(ours - theirs).max() / np.abs(ours).max()
    # bvhio computes in float32 (PyGLM); 1e-6 of the figure's extent is a few float32 ulps.
    assert relative < 1e-6, relative


# --- real files: sanity -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def walk_01():
    return source([cmu_file("01_01")], cache=False).read_file(cmu_file("01_01"))


def test_cmu_01_01_rate_frames_and_names(walk_01):
    assert walk_01.fps == pytest.approx(120.0, rel=1e-5)
    assert walk_01.positions.shape == (2752, 38, 3)
    joints = [n for n in walk_01.names if not n.endswith("_end")]
    assert len(joints) == 31 and len(walk_01.names) == 38
    assert walk_01.names[:3] == ("Hips", "LHipJoint", "LeftUpLeg")
    assert "Head_end" in walk_01.names
    assert len(walk_01.sticks) == 37
    assert walk_01.units == "file units x 0.0564444 m"


def test_cmu_01_01_in_metres_and_z_up(walk_01):
    p = walk_01.positions
    names = walk_01.names
    head, foot = p[:, names.index("Head_end"), 2], p[:, names.index("LeftToeBase"), 2]
    assert np.all(head > foot + 1.0)                 # z up, all frames, jumps included
    # Joint centres from the toes to the head's end site: 1.50 m in frame 0 (1.45 m in the
    # rest pose); the stature is some 10 cm more (the crown and the soles are not joints).
    height = head[0] - min(p[0, :, 2])
    assert 1.4 < height < 2.0, height
    assert 0.0 < min(p[0, :, 2]) < 0.1                 # standing on the floor
    assert 0.8 < p[0, names.index("Hips"), 2] < 1.2    # hips about a metre up


def test_cmu_01_01_bone_lengths_are_constant(walk_01):
    p = walk_01.positions
    for parent, child in walk_01.sticks:
        length = np.linalg.norm(p[:, child] - p[:, parent], axis=1)
        assert np.ptp(length) < 1e-9, (walk_01.names[child], np.ptp(length))


def test_cmu_01_01_parses_fast():
    path = cmu_file("01_01")
    start = time.perf_counter()
    source([path], cache=False).read_file(path)
    assert time.perf_counter() - start < 1.0


# --- the plugin -------------------------------------------------------------------------------

def test_plugin_hook_and_defaults():
    assert bayesmotion_plugins() == [BvhSource]
    assert BvhSource.name == "bvh" and BvhSource.kind == "source"
    assert BvhSource.file_extensions == (".bvh",)
    assert BvhSource.capabilities == frozenset({"markers", "sticks"})
    assert CMU_SCALE == pytest.approx(0.0564444, rel=1e-6)
    assert source([]).cache_options()["scale"] == CMU_SCALE
    assert source([], scale=0.01).cache_options()["scale"] == 0.01


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_bad_scale_is_a_config_error(scale, tmp_path):
    with pytest.raises(ConfigError, match="source.scale"):
        source([], scale=scale).read_file(write(tmp_path, MINI))


def test_scale_and_axes(tmp_path):
    parsed = source([], scale=0.5, cache=False).read_file(write(tmp_path, MINI))
    # Chest_end at file (0, 15, 0), y up, becomes (0, 0, 7.5) m, z up.
    np.testing.assert_allclose(parsed.positions[0, 2], [0, 0, 7.5], atol=1e-12)
    assert parsed.fps == pytest.approx(20.0)
    assert parsed.names == MINI_NAMES


@pytest.mark.parametrize("how", ["file", "folder", "glob"])
def test_load_from_a_file_a_folder_and_a_glob(how, tmp_path, monkeypatch):
    monkeypatch.setenv("BAYESMOTION_CACHE_DIR", str(tmp_path / "cache"))
    path = cmu_file("01_01")
    given = {"file": path, "folder": CMU, "glob": CMU / "01_*.bvh"}[how]
    clips = {clip.name: clip for clip in source([given]).load(20.0)}
    expected = {"file": {"01_01"}, "folder": set(CMU_FILES), "glob": {"01_01"}}[how]
    assert set(clips) == expected
    clip = clips["01_01"]
    assert clip.n_frames == math.floor((2752 - 1) / 120 * 20) + 1 == 459
    assert clip.fps == 20.0
    assert clip.markers.shape == (459, 38, 3)
    # The file's rate is 1 / 0.0083333 s, not quite 120 Hz: frame 1 at 20 fps lies a hair
    # after file frame 6, so it is interpolated, not copied.
    np.testing.assert_allclose(clip.markers[1], source([path], cache=False).read_file(
        path).positions[6], atol=1e-6)


def test_load_from_the_cache_gives_the_same(tmp_path, monkeypatch):
    monkeypatch.setenv("BAYESMOTION_CACHE_DIR", str(tmp_path / "cache"))
    path = write(tmp_path, MINI)
    first = source([path]).load(20.0)[0]
    second = source([path]).load(20.0)[0]
    assert any((tmp_path / "cache" / "bvh").iterdir())
    np.testing.assert_array_equal(first.markers, second.markers)
    assert first.marker_names == second.marker_names == MINI_NAMES


# --- broken files -----------------------------------------------------------------------------

LINES = MINI.split("\n")


def replace_line(number: int, text: str) -> str:
    """MINI with its line ``number`` (1-based) replaced by ``text``."""
    lines = list(LINES)
    lines[number - 1] = text
    return "\n".join(lines)


def delete_line(number: int) -> str:
    return "\n".join(LINES[:number - 1] + LINES[number:])


BROKEN: dict[str, tuple[str | bytes, str, int | None, int | None]] = {
    # case: (file content, message pattern, line, frame)
    "truncated_in_a_frame": (MINI[:MINI.rindex("4 5 6")], r"9 values, expected 16.*"
                             r"truncated", 44, 2),
    "truncated_in_the_header": (MINI[:MINI.index("JOINT Hand")], r"ends where.*truncated",
                                19, None),
    "truncated_after_frame_time": (MINI[:MINI.index("Frame Time: 0.05") + 16],
                                   r"0 frames, fewer than the 3 declared", 40, None),
    "too_few_values": (replace_line(43, "1 2 3 90 0 0 0 0 0 2 0 0 0 0 0"),
                       r"15 values, expected 16", 43, 1),
    "too_many_values": (replace_line(43, "1 2 3 90 0 0 0 0 0 2 0 0 0 0 0 0 7"),
                        r"17 values, expected 16", 43, 1),
    "fewer_frames": (delete_line(44), r"the motion has 2 frames, fewer than the 3 declared",
                     40, None),
    "more_frames": (MINI + "0 0 0 0 0 0 0 0 0 2 0 0 0 0 0 0\n",
                    r"more frames than the 3 declared", 45, 3),
    "not_a_number": (replace_line(43, "1 2 3 90 0 0 0 abc 0 2 0 0 0 0 0 0"),
                     r"'abc', not a number", 43, 1),
    "nan": (replace_line(43, "1 2 3 90 0 0 0 nan 0 2 0 0 0 0 0 0"), r"'nan', not a number",
            43, 1),
    "inf": (replace_line(42, "inf 0 0 0 0 0 0 0 0 2 0 0 0 0 0 0"), r"'inf', not a number",
            42, 0),
    "overflowing_number": (replace_line(42, "1e999 0 0 0 0 0 0 0 0 2 0 0 0 0 0 0"),
                           r"too large", 42, 0),
    "overflowing_positions": (replace_line(8, "    OFFSET 0 1e308 0").replace(
        "1 2 3 90 0 0", "1 1.7e308 3 0 0 0"), r"overflow", 43, 1),
    "number_with_two_points": (replace_line(43, "1 2 3 90 0 0 0 1.2.3 0 2 0 0 0 0 0 0"),
                               r"'1.2.3' is not a number", 43, 1),
    "offset_not_a_number": (replace_line(8, "    OFFSET 0 ten 0"), r"'ten' is not a number",
                            8, None),
    "offset_nan": (replace_line(8, "    OFFSET 0 nan 0"), r"'nan' is not a number", 8, None),
    "offset_two_values": (replace_line(8, "    OFFSET 0 10"), r"2 values, expected 3", 8, None),
    "unknown_channel": (replace_line(9, "    CHANNELS 3 Zrotation Wrotation Yrotation"),
                        r"unknown channel 'Wrotation'", 9, None),
    "channel_count_too_small": (replace_line(9, "    CHANNELS 3 Zrotation Xrotation"),
                                r"declares 3 channels but lists 2", 9, None),
    "channel_count_too_large": (replace_line(9, "    CHANNELS 2 Zrotation Xrotation "
                                                "Yrotation"),
                                r"declares 2 channels but lists 3", 9, None),
    "seven_channels": (replace_line(9, "    CHANNELS 7 Zrotation Xrotation Yrotation "
                                       "Xposition Yposition Zposition Zposition"),
                       r"at most 6", 9, None),
    "channel_twice": (replace_line(9, "    CHANNELS 3 Zrotation Xrotation Zrotation"),
                      r"lists a channel twice", 9, None),
    "channel_count_not_a_number": (replace_line(9, "    CHANNELS x Zrotation"),
                                   r"must start with the number of channels", 9, None),
    "missing_channels": (delete_line(9), r"needs OFFSET and CHANNELS", 9, None),
    "missing_offset": (delete_line(8), r"needs OFFSET and CHANNELS", 9, None),
    "missing_close_brace": (delete_line(14), r"MOTION inside joint 'Hips' \(opened on line 2\)",
                            38, None),
    "missing_last_close_brace": (delete_line(38), r"MOTION inside joint 'Hips'.*'}' is "
                                 r"missing", 38, None),
    "missing_open_brace": (delete_line(7), r"expected '\{' to open 'Chest', got 'OFFSET'",
                           7, None),
    "extra_close_brace": (replace_line(37, "  }\n  }"), r"expected MOTION after the "
                          r"hierarchy, got '}'.*extra", 39, None),
    "extra_open_brace": (replace_line(7, "  {\n  {"), r"an extra '\{'", 8, None),
    "empty_motion": (replace_line(40, "Frames: 0"), r"empty: 'Frames: 0'", 40, None),
    "frames_not_a_number": (replace_line(40, "Frames: many"), r"'Frames: N'", 40, None),
    "negative_frames": (replace_line(40, "Frames: -3"), r"'Frames: N'", 40, None),
    "huge_frame_count": (replace_line(40, "Frames: 999999999999"),
                         r"3 frames, fewer than the 999999999999 declared", 40, None),
    "zero_frame_time": (replace_line(41, "Frame Time: 0"), r"positive", 41, None),
    "negative_frame_time": (replace_line(41, "Frame Time: -0.01"), r"positive", 41, None),
    "frame_time_not_a_number": (replace_line(41, "Frame Time: fast"), r"not a number", 41,
                                None),
    "missing_frame_time": (delete_line(41), r"'Frame Time: SECONDS'", 41, None),
    "missing_motion": (delete_line(39), r"expected MOTION", 39, None),
    "duplicate_joint": (MINI.replace("JOINT Leaf", "JOINT Chest"),
                        r"two joints are called 'Chest' \(the first on line 6\)", 33, None),
    "end_site_with_channels": (replace_line(12, "      OFFSET 0 5 0\n      CHANNELS 0"),
                               r"End Site .* cannot have CHANNELS", 13, None),
    "end_site_misspelt": (replace_line(10, "    End Sight"), r"expected 'End Site'", 10,
                          None),
    "no_channels_at_all": ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION\n"
                           "Frames: 1\nFrame Time: 1\n\n", r"no joint has channels", 2, None),
    "second_root": (MINI.replace("JOINT Leaf", "ROOT Leaf"), r"second ROOT", 33, None),
    "not_hierarchy": ("HIERARCH\n" + MINI[10:], r"starts with HIERARCHY", 1, None),
    "empty_file": ("", r"empty", 1, None),
    "only_spaces": ("  \n\n \r\n", r"empty", 1, None),
    "binary_in_the_header": (MINI.encode().replace(b"Chest\n", b"Ch\x00\xffst\n", 1),
                             r"not text", 6, None),
    "binary_in_the_motion": (MINI.encode().replace(b"1 2 3 90", b"1 \xfe\xff 90"),
                             r"not text", 43, 1),
    "control_in_the_motion": (MINI.replace("1 2 3 90", "1 2\x1c3 90"), r"not text", 43, 1),
    "unicode_digits": (MINI.replace("1 2 3 90", "1 \u0662 3 90"), r"non-ASCII", 43, 1),
    "random_bytes": (bytes(range(256)) * 4, r"not text|starts with HIERARCHY", 1, None),
    "text_after_hierarchy": (replace_line(38, "} trailing"), r"after the hierarchy", 38,
                             None),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_file_is_a_data_error_naming_file_and_line(case, tmp_path):
    content, pattern, line, frame = BROKEN[case]
    path = write(tmp_path, content, f"{case}.bvh")
    start = time.perf_counter()
    with pytest.raises(DataError, match=pattern) as info:
        source([path], cache=False).read_file(path)
    assert time.perf_counter() - start < 1.0
    error = info.value
    assert isinstance(error, ValueError)
    assert str(path) in str(error) and error.path == str(path)
    assert error.line is not None or error.frame is not None
    if line is not None:
        assert error.line == line, str(error)
        assert f"line {line}" in str(error)
    assert error.frame == frame, str(error)


def test_huge_declared_frame_count_is_quick(tmp_path):
    path = write(tmp_path, replace_line(40, "Frames: " + "9" * 30))
    start = time.perf_counter()
    with pytest.raises(DataError, match="fewer than"):
        read_bvh(path)
    assert time.perf_counter() - start < 0.5


def test_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match="nowhere.bvh: no such BVH file"):
        read_bvh(tmp_path / "nowhere.bvh")
