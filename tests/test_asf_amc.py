"""The ``asf_amc`` source: CMU's ASF skeletons and AMC motions.

The real files of CMU trial 01_01 (``../shared/data/cmu``, never copied into the repository)
are read as they are, cut or damaged in a temporary folder. The BVH conversion of the same
trial is read with the independent library bvhio, as the reference for the kinematics.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from bayesmotion.data.axes import y_up_to_z_up
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.asf_amc import AsfAmcConfig, AsfAmcSource, bayesmotion_plugins
from bayesmotion.plugins.asf_amc.amc import parse_amc, parse_amc_bytes
from bayesmotion.plugins.asf_amc.asf import parse_asf, parse_asf_bytes
from bayesmotion.plugins.asf_amc.cmu import BVH_TO_ASF
from bayesmotion.plugins.asf_amc.kinematics import euler_matrix

from conftest import CMU

DATA = CMU
ASF = DATA / "01.asf"
AMC = DATA / "01_01.amc"
BVH = DATA / "01_01.bvh"
needs_data = pytest.mark.needs_cmu
#: CMU: lengths in 1/0.45 inch.
SCALE = (1.0 / 0.45) * 2.54 / 100
#: Agreement with the BVH (mm), no alignment: measured max 0.0052, RMS 0.0020 over all 2751
#: frames and 38 points (0.0052 / 0.0021 on the fast test's every 8th frame); the BVH prints
#: four decimals of file units and degrees (1e-4 units = 0.0056 mm).
BVH_TOLERANCE_MM = 0.006

ASF_BONES = ("lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "rhipjoint", "rfemur",
             "rtibia", "rfoot", "rtoes", "lowerback", "upperback", "thorax", "lowerneck",
             "upperneck", "head", "lclavicle", "lhumerus", "lradius", "lwrist", "lhand",
             "lfingers", "lthumb", "rclavicle", "rhumerus", "rradius", "rwrist", "rhand",
             "rfingers", "rthumb")


def source(**options) -> AsfAmcSource:
    return AsfAmcSource(AsfAmcConfig(plugin="asf_amc", cache=False, **options))


def amc_lines() -> list[bytes]:
    return AMC.read_bytes().splitlines(keepends=True)


def cut_amc(n_frames: int) -> bytes:
    """01_01.amc's header and first ``n_frames`` frames."""
    kept: list[bytes] = []
    for line in amc_lines():
        if line.strip().isdigit() and int(line.strip()) > n_frames:
            break
        kept.append(line)
    return b"".join(kept)


# --------------------------------------------------------------------------- the plugin

def test_plugin_class_and_hook():
    assert bayesmotion_plugins() == [AsfAmcSource]
    assert AsfAmcSource.name == "asf_amc"
    assert AsfAmcSource.file_extensions == (".amc",)
    assert AsfAmcSource.capabilities == frozenset({"markers", "sticks"})
    config = AsfAmcConfig(plugin="asf_amc")
    assert config.skeleton is None and config.file_fps == 120.0 and config.scale is None


@needs_data
def test_skeleton_is_cmu_subject_1():
    skeleton = parse_asf(ASF)
    assert skeleton.bone_names == ASF_BONES
    assert skeleton.length_unit == 0.45 and skeleton.angle_unit == "deg"
    assert skeleton.root.order == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert skeleton.bone("lfemur").dofs == ("rx", "ry", "rz")
    assert skeleton.bone("lfemur").axis_order == "XYZ"
    np.testing.assert_allclose(skeleton.bone("lfemur").axis, [0, 0, 20])
    assert skeleton.bone("lfemur").limits[0] == (-160.0, 20.0)
    assert skeleton.parents["lfemur"] == "lhipjoint" and skeleton.parents["lowerback"] == "root"
    assert skeleton.parents["lthumb"] == "lwrist"
    assert skeleton.bone("lhipjoint").dofs == ()
    order = skeleton.topological_order()
    assert sorted(order) == sorted(ASF_BONES)
    assert all(order.index(skeleton.parents[b]) < order.index(b) for b in order
               if skeleton.parents[b] != "root")


@needs_data
def test_reads_01_01_quickly_as_a_person_in_metres_z_up():
    start = time.perf_counter()
    motion = source().read_file(AMC)
    elapsed = time.perf_counter() - start
    assert elapsed < 2.0, f"reading 01_01.amc took {elapsed:.2f} s"
    points = motion.positions
    assert points.shape == (2751, 31, 3) and np.isfinite(points).all()
    assert motion.names == ("root",) + ASF_BONES
    assert motion.fps == 120.0 and motion.units == "1/0.45 inch"
    index = {name: k for k, name in enumerate(motion.names)}
    # z up: the head top is above the hips, the hips above the ankles, in every frame.
    z = points[..., 2]
    assert (z[:, index["head"]] > z[:, index["root"]]).all()
    assert (z[:, index["root"]] > z[:, index["ltibia"]]).all()
    assert (z[:, index["root"]] > z[:, index["rtibia"]]).all()
    # A person 1.5-2 m tall: head top over the lowest foot point, standing (frame 0).
    feet = [index[n] for n in ("ltoes", "rtoes", "lfoot", "rfoot", "ltibia", "rtibia")]
    height = z[0, index["head"]] - z[0, feet].min()
    assert 1.5 < height < 2.0, height
    # Sticks are the bones; their lengths are the ASF's, the same in every frame (CMU's
    # directions are unit vectors to about six digits).
    skeleton = parse_asf(ASF)
    assert len(motion.sticks) == 30
    for (a, b), bone in zip(motion.sticks, skeleton.bones):
        assert motion.names[b] == bone.name
        assert motion.names[a] == skeleton.parents[bone.name]
        lengths = np.linalg.norm(points[:, b] - points[:, a], axis=-1)
        assert np.ptp(lengths) < 1e-12
        expected = bone.length * np.linalg.norm(bone.direction) * SCALE
        np.testing.assert_allclose(lengths, expected, rtol=1e-12)
        np.testing.assert_allclose(lengths, bone.length * SCALE, rtol=1e-5)


# ------------------------------------------------------------------- against the BVH file

def bvhio_points(bvh_path: Path) -> tuple[list[str], np.ndarray]:
    """World positions of every joint and end site of a BVH file, by bvhio: ``(T, P, 3)``."""
    bvhio = pytest.importorskip("bvhio")
    glm = pytest.importorskip("glm")
    root = bvhio.readAsHierarchy(str(bvh_path))
    joints = [joint for joint, _, _ in root.layout()]
    plain = {joint.Name: joint for joint, _, _ in
             bvhio.readAsBvh(str(bvh_path), loadKeyFrames=False).Root.layout()}
    # bvhio drops end sites; each is a point fixed in its joint's frame, where bvhio turns
    # the file's offsets by the inverse of the joint's rest rotation (its Parser does so).
    ends = {joint.Name: glm.inverse(plain[joint.Name].getRotation()) * plain[joint.Name].EndSite
            for joint in joints if not plain[joint.Name].Children}
    names = [joint.Name for joint in joints] + [f"{name}_end" for name in ends]
    n_frames = len(joints[0].Keyframes)
    points = np.zeros((n_frames, len(names), 3))
    for frame in range(n_frames):
        root.loadPose(frame)
        row = [joint.PositionWorld for joint in joints]
        row += [joint.pointToWorld(ends[joint.Name]) for joint in joints if joint.Name in ends]
        points[frame] = [(p.x, p.y, p.z) for p in row]
    return names, points


def bvh_subset(tmp_path: Path, step: int) -> tuple[Path, np.ndarray]:
    """01_01.bvh with every ``step``-th AMC frame. The BVH has one more frame than the AMC,
    a reference pose first; BVH frame k + 1 is AMC frame k (the file's frame k + 1)."""
    lines = BVH.read_bytes().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.strip().startswith(b"Frame Time"))
    motion = lines[at + 1:]
    frames = np.arange(0, len(motion) - 1, step)
    header = [line if not line.strip().startswith(b"Frames:") else
              f"Frames: {len(frames)}\n".encode() for line in lines[:at + 1]]
    path = tmp_path / "subset.bvh"
    path.write_bytes(b"".join(header + [motion[k + 1] for k in frames]))
    return path, frames


def compare_with_bvh(tmp_path: Path, step: int) -> dict[str, float]:
    bvh_path, frames = bvh_subset(tmp_path, step)
    names, bvh = bvhio_points(bvh_path)
    bvh = y_up_to_z_up(bvh * SCALE)
    motion = source().read_file(AMC)
    asf = motion.positions[frames]
    assert motion.positions.shape[0] == 2751 and bvh.shape[0] == len(frames)
    index = {name: k for k, name in enumerate(motion.names)}
    skeleton = parse_asf(ASF)
    assert set(names) == set(BVH_TO_ASF), "every BVH joint and end site is matched"

    def segment(bone: str) -> np.ndarray:
        return asf[:, index[bone]] - asf[:, index[skeleton.parents[bone]]]

    direct, corrected, raw_offsets = [], [], {}
    for k, name in enumerate(names):
        point, missing = BVH_TO_ASF[name]
        expected = asf[:, index[point]] - sum((segment(b) for b in missing), np.zeros(3))
        error = np.linalg.norm(bvh[:, k] - expected, axis=-1) * 1000
        corrected.append(error)
        if not missing:
            direct.append(error)
        else:
            raw_offsets[name] = np.linalg.norm(bvh[:, k] - asf[:, index[point]], axis=-1) * 1000
    direct, corrected = np.concatenate(direct), np.concatenate(corrected)
    return {"direct_max": direct.max(), "direct_rms": math.sqrt(np.mean(direct**2)),
            "direct_points": sum(not m for _, m in BVH_TO_ASF.values()),
            "max": corrected.max(), "rms": math.sqrt(np.mean(corrected**2)),
            "raw_offsets": raw_offsets, "frames": len(frames)}


def check_agreement(result: dict) -> None:
    # No alignment at all: the BVH's Hips is the ASF root in every frame.
    assert result["direct_points"] == 19
    assert result["direct_max"] < BVH_TOLERANCE_MM, result
    assert result["max"] < BVH_TOLERANCE_MM, result
    assert result["rms"] < 0.0025, result
    # Without taking the missing thorax out the BVH's shoulders are off by its length.
    thorax = 2.06488 * SCALE * 1000
    np.testing.assert_allclose(result["raw_offsets"]["LeftArm"], thorax, atol=0.01)


@needs_data
def test_bvh_and_asf_amc_give_the_same_joints(tmp_path):
    """Every 8th frame: the BVH's joints by bvhio = the ASF bone ends (see
    bayesmotion.plugins.asf_amc.cmu)."""
    check_agreement(compare_with_bvh(tmp_path, step=8))


@pytest.mark.slow
@needs_data
def test_bvh_and_asf_amc_agree_on_every_frame(tmp_path):
    result = compare_with_bvh(tmp_path, step=1)
    assert result["frames"] == 2751
    print(f"01_01, {result['frames']} frames: direct {result['direct_points']} points max "
          f"{result['direct_max']:.4f} mm rms {result['direct_rms']:.4f} mm; all 38 points "
          f"max {result['max']:.4f} mm rms {result['rms']:.4f} mm")
    check_agreement(result)


# ------------------------------------------------------------------ angles, scale, order

@needs_data
def test_radians_give_the_same_motion(tmp_path):
    """A :RADIANS file with every value converted reads as the :DEGREES original."""
    skeleton = parse_asf(ASF)
    text = cut_amc(10).decode()
    out = []
    for line in text.splitlines():
        tokens = line.split()
        if line.strip() == ":DEGREES":
            out.append(":RADIANS")
        elif tokens and tokens[0] in skeleton.dof_counts() and len(tokens) > 1:
            values = [float(v) for v in tokens[1:]]
            if tokens[0] == "root":
                values = values[:3] + [math.radians(v) for v in values[3:]]
            else:
                values = [math.radians(v) for v in values]
            out.append(" ".join([tokens[0]] + [repr(v) for v in values]))
        else:
            out.append(line)
    (tmp_path / "deg").mkdir()
    (tmp_path / "rad").mkdir()
    (tmp_path / "deg" / "01_01.amc").write_text(text)
    (tmp_path / "rad" / "01_01.amc").write_text("\n".join(out) + "\n")
    degrees = source(skeleton=str(ASF)).read_file(tmp_path / "deg" / "01_01.amc").positions
    radians = source(skeleton=str(ASF)).read_file(tmp_path / "rad" / "01_01.amc").positions
    assert degrees.shape == (10, 31, 3)
    np.testing.assert_allclose(radians, degrees, atol=1e-12)


def test_euler_order_is_first_letter_first():
    angles = np.radians([10.0, 20.0, 30.0])
    rx = euler_matrix(np.array([angles[0], 0, 0]), "XYZ")
    ry = euler_matrix(np.array([0, angles[1], 0]), "XYZ")
    rz = euler_matrix(np.array([0, 0, angles[2]]), "XYZ")
    np.testing.assert_allclose(euler_matrix(angles, "XYZ"), rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(euler_matrix(angles[::-1], "ZYX"), rx @ ry @ rz, atol=1e-15)
    np.testing.assert_allclose(rz @ [1, 0, 0], [math.cos(angles[2]), math.sin(angles[2]), 0],
                               atol=1e-15)


MINI_ASF = """\
# a two-bone arm
:version 1.10
:name mini
:units
  mass 1.0
  length 1.0
  angle deg
:documentation
   a test skeleton
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 1 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name upper
     direction 1 0 0
     length 2
     axis 0 0 90 XYZ
    dof rx ry rz
    limits (-180 180)
           (-180 180) (-inf inf)
  end
  begin
     id 2
     name lower
     direction 1 0 0
     length 1
     axis 0 0 0 XYZ
    dof rz l
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""

MINI_AMC = """\
:FULLY-SPECIFIED
:DEGREES
1
root 0 0 0 0 0 0
upper 0 0 0
lower 0 0
2
root 1 0 0 0 0 90
upper 90 0 0
lower 90 0.5
"""


def write_mini(tmp_path: Path, asf: str = MINI_ASF, amc: str = MINI_AMC) -> Path:
    (tmp_path / "mini.asf").write_text(asf)
    (tmp_path / "mini_01.amc").write_text(amc)
    return tmp_path / "mini_01.amc"


def test_mini_skeleton_kinematics(tmp_path):
    """Hand-computed: rotations act in the bone's axis frame, then compose down the chain."""
    motion = source(scale=1.0).read_file(write_mini(tmp_path))
    assert motion.names == ("root", "upper", "lower")
    assert motion.sticks == ((0, 1), (1, 2))
    file_axes = motion.positions @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).T  # z-up -> y-up
    np.testing.assert_allclose(file_axes[0], [[0, 1, 0], [2, 1, 0], [3, 1, 0]], atol=1e-12)
    # Frame 2: root at (1, 1, 0) turned 90 deg about z; upper: rx 90 in a frame whose x is
    # the world's y (axis 0 0 90), i.e. 90 deg about world y before the root's turn; lower:
    # 90 deg about z, length 1.5.
    root = np.array([1.0, 1.0, 0.0])
    turn = euler_matrix(np.radians([0, 0, 90]), "XYZ")
    about_y = euler_matrix(np.radians([0, 90, 0]), "XYZ")
    upper_end = root + turn @ about_y @ [2.0, 0, 0]
    lower_end = upper_end + turn @ about_y @ turn @ [1.5, 0, 0]
    np.testing.assert_allclose(file_axes[1], [root, upper_end, lower_end], atol=1e-12)


def test_translation_dofs_move_the_bone_start(tmp_path):
    asf = MINI_ASF.replace("    dof rz l\n", "    dof tx ty\n")
    amc = MINI_AMC.replace("lower 0 0", "lower 0.5 0.25").replace("lower 90 0.5", "lower 0 0")
    motion = source(scale=1.0).read_file(write_mini(tmp_path, asf, amc))
    file_axes = motion.positions @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).T
    # lower's frame is the world's (axis 0 0 0): its start moves by (0.5, 0.25, 0).
    np.testing.assert_allclose(file_axes[0, 2], [3.5, 1.25, 0], atol=1e-12)


# --------------------------------------------------------------------------- the skeleton

@needs_data
def test_load_finds_the_skeleton_by_cmu_naming(tmp_path, monkeypatch):
    monkeypatch.setenv("BAYESMOTION_CACHE_DIR", str(tmp_path / "cache"))
    src = AsfAmcSource(AsfAmcConfig(plugin="asf_amc", paths=[str(AMC)]))
    assert src.skeleton_path(AMC) == ASF
    clips = src.load(20.0)
    assert len(clips) == 1
    clip = clips[0]
    assert clip.name == "01_01" and clip.fps == 20.0 and clip.n_markers == 31
    assert abs(clip.n_frames - 2751 / 6) <= 1
    assert clip.metadata["source_fps"] == 120.0
    again = src.load(20.0)[0]  # from the cache
    np.testing.assert_array_equal(again.markers, clip.markers)


@needs_data
def test_skeleton_override_and_missing_skeleton(tmp_path):
    (tmp_path / "walk.amc").write_bytes(cut_amc(5))
    with pytest.raises(DataError) as error:
        source().read_file(tmp_path / "walk.amc")
    message = str(error.value)
    assert "walk.amc" in message and "the only .asf file" in message
    assert "source.skeleton" in message and "found none" in message
    motion = source(skeleton=str(ASF)).read_file(tmp_path / "walk.amc")
    assert motion.positions.shape == (5, 31, 3)
    with pytest.raises(ConfigError, match="source.skeleton"):
        source(skeleton=str(tmp_path / "nope.asf")).read_file(tmp_path / "walk.amc")
    # CMU naming wanted 07.asf; two other skeletons: which one is unclear.
    (tmp_path / "07_01.amc").write_bytes(cut_amc(5))
    (tmp_path / "a.asf").write_bytes(ASF.read_bytes())
    (tmp_path / "b.asf").write_bytes(ASF.read_bytes())
    with pytest.raises(DataError, match=r"07\.asf.*found 2: a\.asf, b\.asf"):
        source().read_file(tmp_path / "07_01.amc")
    (tmp_path / "b.asf").unlink()
    assert source().skeleton_path(tmp_path / "07_01.amc") == tmp_path / "a.asf"
    (tmp_path / "07.asf").write_bytes(ASF.read_bytes())
    assert source().skeleton_path(tmp_path / "07_01.amc") == tmp_path / "07.asf"


@needs_data
def test_cache_options_follow_the_skeleton(tmp_path):
    amc = tmp_path / "07_01.amc"
    amc.write_bytes(cut_amc(3))
    asf = tmp_path / "07.asf"
    asf.write_bytes(ASF.read_bytes())
    src = source()
    first = src.cache_options(amc)
    assert first["skeleton"] == str(asf.resolve()) and first["file_fps"] == 120.0
    asf.write_bytes(ASF.read_bytes().replace(b"length 7.1578", b"length 7.2"))
    assert src.cache_options(amc)["skeleton_sha256"] != first["skeleton_sha256"]
    assert source(file_fps=60.0).cache_options(amc)["file_fps"] == 60.0
    assert source(scale=0.01).cache_options(amc)["scale"] == 0.01
    with pytest.raises(ConfigError, match="source.file_fps"):
        source(file_fps=0.0).read_file(amc)


@needs_data
def test_scale_and_file_fps_options(tmp_path):
    (tmp_path / "01_01.amc").write_bytes(cut_amc(4))
    (tmp_path / "01.asf").write_bytes(ASF.read_bytes())
    default = source().read_file(tmp_path / "01_01.amc")
    inches = source(scale=0.0254, file_fps=60.0).read_file(tmp_path / "01_01.amc")
    np.testing.assert_allclose(inches.positions / 0.45, default.positions, rtol=1e-12)
    assert inches.fps == 60.0


# ------------------------------------------------------------------------ broken files

def amc_case(name: str, data: bytes) -> bytes:
    lines = data.splitlines(keepends=True)
    header = 3  # comment, comment, :FULLY-SPECIFIED, :DEGREES are lines 1-4
    if name == "truncated":
        return b"".join(lines[:-3])
    if name == "truncated mid-line":  # the last line keeps its bone name, loses its values
        return data[:data.rstrip().rfind(b" ")]
    if name == "wrong value count":
        return data.replace(b"ltibia 20.088", b"ltibia 20.088 1.0", 1)
    if name == "too few values":
        return data.replace(b"lfoot -16.1868 6.57726", b"lfoot -16.1868", 1)
    if name == "unknown bone":
        return data.replace(b"ltibia 20.088", b"lshin 20.088", 1)
    if name == "not a number":
        return data.replace(b"ltibia 20.088", b"ltibia 2x.088", 1)
    if name == "nan":
        return data.replace(b"ltibia 20.088", b"ltibia nan", 1)
    if name == "infinity":
        return data.replace(b"ltibia 20.088", b"ltibia -inf", 1)
    if name == "frame skipped":
        return data.replace(b"\n3\r\n", b"\n4\r\n", 1)
    if name == "frame repeated":
        return data.replace(b"\n3\r\n", b"\n2\r\n", 1)
    if name == "bone twice":
        return data.replace(b"ltibia 20.088", b"ltibia 20.088\r\nltibia 20.088", 1)
    if name == "bone missing":
        return data.replace(b"ltibia 20.088\r\n", b"", 1)
    if name == "empty motion":
        return b"".join(lines[:header + 1])
    if name == "empty file":
        return b""
    if name == "binary junk":
        return data[:500] + bytes(range(256)) + data[500:]
    if name == "binary file":
        return bytes((i * 37 + 11) % 256 for i in range(4000))
    if name == "values before the first frame":
        return b"".join(lines[:header + 1] + lines[header + 2:])
    if name == "unknown header keyword":
        return data.replace(b":DEGREES", b":DEGREEZ", 1)
    if name == "two angle units":
        return data.replace(b":DEGREES", b":DEGREES\r\n:RADIANS", 1)
    if name == "huge frame number":
        return data.replace(b"\n1\r\n", b"\n" + b"9" * 5000 + b"\r\n", 1)
    raise AssertionError(name)


AMC_CASES = ["truncated", "truncated mid-line", "wrong value count", "too few values",
             "unknown bone", "not a number", "nan", "infinity", "frame skipped",
             "frame repeated", "bone twice", "bone missing", "empty motion", "empty file",
             "binary junk", "binary file", "values before the first frame",
             "unknown header keyword", "two angle units", "huge frame number"]
#: The cases that are about one frame, whose message must name it.
FRAME_CASES = {"truncated", "truncated mid-line", "wrong value count", "too few values",
               "unknown bone", "not a number", "nan", "infinity", "frame skipped",
               "frame repeated", "bone twice", "bone missing"}


@needs_data
@pytest.mark.parametrize("case", AMC_CASES)
def test_broken_amc_files_raise_data_error(tmp_path, case):
    path = tmp_path / "01_01.amc"
    path.write_bytes(amc_case(case, cut_amc(6)))
    start = time.perf_counter()
    with pytest.raises(DataError) as error:
        source(skeleton=str(ASF)).read_file(path)
    assert time.perf_counter() - start < 1.0
    message = str(error.value)
    assert str(path) in message and error.value.path == str(path)
    assert error.value.line is not None or error.value.frame is not None, message
    assert ", line " in message
    if case in FRAME_CASES:
        assert error.value.frame is not None and ", frame " in message, message


def test_amc_needs_no_skeleton_file_for_the_parser(tmp_path):
    counts = {"root": 6, "upper": 3, "lower": 2}
    motion = parse_amc_bytes(tmp_path / "x.amc", MINI_AMC.encode(), counts)
    assert motion.n_frames == 2 and motion.angle_unit == "deg" and motion.fully_specified
    np.testing.assert_array_equal(motion.frame_numbers, [1, 2])
    np.testing.assert_allclose(motion.values["lower"], [[0, 0], [90, 0.5]])
    # A bone without dofs may appear with no values; the order of bones may vary.
    text = MINI_AMC.replace("upper 0 0 0\nlower 0 0", "lower 0 0\nupper 0 0 0\nstub")
    motion = parse_amc_bytes(tmp_path / "x.amc", text.encode(), {**counts, "stub": 0})
    np.testing.assert_allclose(motion.values["upper"], [[0, 0, 0], [90, 0, 0]])
    with pytest.raises(DataError, match="x.amc: no such file"):
        parse_amc(tmp_path / "x.amc", counts)


def asf_case(name: str, text: str) -> str:
    replacements = {
        "no root": (":root", ":roots"),
        "unknown section": (":documentation", ":docs"),
        "unknown bone entry": ("     length 7.1578", "     lenght 7.1578"),
        "not a number": ("length 7.1578", "length 7.1.578"),
        "nan direction": ("direction 0.34202 -0.939693 0  ", "direction nan -0.939693 0"),
        "short direction": ("direction 0.34202 -0.939693 0  ", "direction 0.34202 -0.939693"),
        "negative length": ("length 7.1578", "length -7.1578"),
        "bad axis order": ("axis 0 0 20  XYZ", "axis 0 0 20  XYX"),
        "axis without order": ("axis 0 0 20  XYZ", "axis 0 0 20"),
        "unknown dof": ("dof rx ry rz\n    limits (-160.0 20.0)", "dof rx ry rq\n    limits "
                                                                   "(-160.0 20.0)"),
        "limits count": ("    limits (-10.0 170.0)\n  end\n  begin\n     id 4",
                         "    limits (-10.0 170.0) (1 2)\n  end\n  begin\n     id 4"),
        "limit not closed": ("limits (-10.0 170.0)", "limits (-10.0 170.0"),
        "duplicate bone": ("name ltibia", "name lfemur"),
        "unknown hierarchy bone": ("lfemur ltibia", "lfemur lshin"),
        "two parents": ("ltibia lfoot", "ltibia lfoot ltoes"),
        "unattached bone": ("    lfoot ltoes\n", ""),
        "cycle": ("    lhipjoint lfemur\n", "    ltibia lfemur\n"),
        "no end": ("    limits (-10.0 170.0)\n  end", "    limits (-10.0 170.0)"),
        "root as child": ("lfemur ltibia", "lfemur ltibia root"),
        "bad units": ("angle deg", "angle grad"),
        "zero length unit": ("length 0.45", "length 0"),
        "duplicate section": (":bonedata", ":units\n  mass 2\n:bonedata"),
        "root order": ("order TX TY TZ RX RY RZ", "order TX TY TZ RX RY RW"),
        "hierarchy not closed": ("    rhand rfingers\n  end", "    rhand rfingers"),
    }
    if name == "binary junk":
        return text[:900] + "\x00\x01\x02" + text[900:]
    if name == "empty file":
        return ""
    if name == "no hierarchy":
        return text[:text.index(":hierarchy")]
    old, new = replacements[name]
    assert old in text, name
    return text.replace(old, new, 1)


ASF_CASES = ["no root", "unknown section", "unknown bone entry", "not a number",
             "nan direction", "short direction", "negative length", "bad axis order",
             "axis without order", "unknown dof", "limits count", "limit not closed",
             "duplicate bone", "unknown hierarchy bone", "two parents", "unattached bone",
             "cycle", "no end", "root as child", "bad units", "zero length unit",
             "duplicate section", "root order", "hierarchy not closed", "binary junk",
             "empty file", "no hierarchy"]


@needs_data
@pytest.mark.parametrize("case", ASF_CASES)
def test_broken_asf_files_raise_data_error(tmp_path, case):
    text = ASF.read_bytes().decode("ascii").replace("\r\n", "\n")
    path = tmp_path / "01.asf"
    path.write_text(asf_case(case, text), encoding="latin-1")
    (tmp_path / "01_01.amc").write_bytes(cut_amc(3))
    start = time.perf_counter()
    with pytest.raises(DataError) as error:
        source().read_file(tmp_path / "01_01.amc")
    assert time.perf_counter() - start < 1.0
    message = str(error.value)
    assert error.value.path == str(path) and str(path) in message
    assert error.value.line is not None and ", line " in message, message


def test_asf_parser_on_a_mini_skeleton(tmp_path):
    skeleton = parse_asf_bytes(tmp_path / "m.asf", MINI_ASF.encode())
    assert skeleton.bone_names == ("upper", "lower") and skeleton.name == "mini"
    assert skeleton.bone("upper").limits[2] == (-math.inf, math.inf)
    assert skeleton.bone("lower").dofs == ("rz", "l")
    assert skeleton.documentation == "a test skeleton"
    np.testing.assert_allclose(skeleton.root.position, [0, 1, 0])
    assert skeleton.dof_counts() == {"root": 6, "upper": 3, "lower": 2}
    # CRLF, a byte-order mark, tabs and comments after values are fine.
    messy = "\ufeff" + MINI_ASF.replace("\n", "\r\n").replace("     ", "\t") \
        .replace("length 2", "length 2 # two units")
    again = parse_asf_bytes(tmp_path / "m.asf", messy.encode("utf-8"))
    assert again.bone_names == skeleton.bone_names and again.bone("upper").length == 2.0
