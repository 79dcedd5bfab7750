"""The ``c3d`` source: real motion written as C3D files, read back; corrupt files rejected.

There is no C3D file among the shared data, so the files are made here from real motion
capture: pybullet's DeepMimic "walk" clip, written with
:func:`bayesmotion.outputs.track_export.write_markers` (mm), with ezc3d directly (other units,
y-up, all-zero gaps) and with a small pure-Python C3D assembler (analog channels, DEC processor
files, and corrupt files whose layout is otherwise consistent, so that each hits one ezc3d
weakness the pre-check must catch).
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from bayesmotion.data.axes import Y_UP_TO_Z_UP
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.outputs.track_export import write_markers

ezc3d = pytest.importorskip("ezc3d")

from bayesmotion.plugins.c3d import C3dConfig, C3dSource, bayesmotion_plugins  # noqa: E402
from bayesmotion.plugins.c3d.structure import _dec_float, check_structure  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FPS = 60.0


# --- real motion -------------------------------------------------------------------------

@dataclass(frozen=True)
class Motion:
    markers: np.ndarray            # (T, M, 3) metres, project axes, NaN gaps
    names: tuple[str, ...]
    fps: float

    @property
    def missing(self) -> np.ndarray:
        return np.isnan(self.markers).any(axis=2)


@pytest.fixture(scope="module")
def walk() -> Motion:
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    clip = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(FPS)[0]
    markers = clip.markers.copy()
    markers[10:20, 3] = np.nan          # head_top lost for 10 frames
    markers[40, :5] = np.nan            # five markers lost in one frame
    markers[-1, 7] = np.nan             # a toe lost in the last frame
    return Motion(markers, clip.marker_names, clip.fps)


def tolerance(markers: np.ndarray) -> float:
    """float32 millimetres keep 24 bits: |x| * 2**-24 m at most (see test_export)."""
    return float(np.nanmax(np.abs(markers))) * 2.0 ** -24 * (1 + 1e-6)


def ezc3d_file(path: Path, values: np.ndarray, names, fps: float, units: str, *,
               zero_gaps: bool = False) -> Path:
    """A C3D written by ezc3d: ``values (T, M, 3)`` in ``units``; NaN gaps written with
    residual -1, or (``zero_gaps``) as the all-zero coordinates many systems write."""
    c3d = ezc3d.c3d()
    missing = np.isnan(values).any(axis=2)
    points = np.ones((4,) + values.shape[1::-1])
    points[:3] = np.where(missing[..., None], 0.0, values).transpose(2, 1, 0)
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([fps])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(names)
    c3d.add_parameter("POINT", "UNITS", units)
    c3d["data"]["points"] = points
    residuals = np.zeros((1,) + points.shape[1:])
    if not zero_gaps:
        residuals[0] = np.where(missing, -1.0, 0.0).T
    c3d["data"]["meta_points"]["residuals"] = residuals
    c3d.write(str(path))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory, walk) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("c3d")
    yup_cm = (walk.markers @ Y_UP_TO_Z_UP) * 100.0     # y_up_to_z_up(yup) == walk.markers
    made = {
        "mm": write_markers(folder / "walk.c3d", walk.markers, walk.names, walk.fps),
        "m": ezc3d_file(folder / "walk_m.c3d", walk.markers, walk.names, walk.fps, "m",
                        zero_gaps=True),
        "yup_cm": ezc3d_file(folder / "walk_yup.c3d", yup_cm, walk.names, walk.fps, "cm"),
        "inch": ezc3d_file(folder / "walk_in.c3d", walk.markers / 0.0254, walk.names,
                           walk.fps, "in"),
        "odd_units": ezc3d_file(folder / "walk_odd.c3d", walk.markers * 1000, walk.names,
                                walk.fps, "furlong"),
    }
    return made


def source(**options) -> C3dSource:
    options.setdefault("cache", False)
    return C3dSource(C3dConfig(plugin="c3d", **options))


def assert_motion(positions: np.ndarray, walk: Motion, atol: float | None = None) -> None:
    assert positions.shape == walk.markers.shape
    np.testing.assert_array_equal(np.isnan(positions).all(axis=2), walk.missing)
    np.testing.assert_array_equal(np.isnan(positions).any(axis=2), walk.missing)
    error = np.abs(positions[~walk.missing] - walk.markers[~walk.missing]).max()
    assert error <= (tolerance(walk.markers) if atol is None else atol)


# --- the plugin ----------------------------------------------------------------------------

def test_plugin_declaration():
    assert bayesmotion_plugins() == [C3dSource]
    assert C3dSource.name == "c3d" and C3dSource.kind == "source"
    assert C3dSource.file_extensions == (".c3d",)
    assert C3dSource.capabilities == frozenset({"markers"})
    assert C3dSource.Config is C3dConfig
    config = C3dConfig(plugin="c3d")
    assert config.up_axis == "z" and config.labels == [] and config.scale is None


def test_reads_millimetres(files, walk):
    motion = source().read_file(files["mm"])
    assert motion.names == walk.names
    assert motion.fps == FPS
    assert motion.units == "mm"
    assert motion.sticks == ()
    assert motion.positions.dtype == np.float64
    assert_motion(motion.positions, walk)


@pytest.mark.parametrize("kind, units", [("m", "m"), ("inch", "in")])
def test_unit_conversion_from_the_file(files, walk, kind, units):
    motion = source().read_file(files[kind])
    assert motion.units == units
    # float32 in the file's unit: relative error 2**-24 of the largest value.
    assert_motion(motion.positions, walk, atol=tolerance(walk.markers) * 2)


def test_all_zero_coordinates_are_gaps(files, walk):
    """The "m" file marks gaps only by zero coordinates (residual 0), as many systems do."""
    c3d = ezc3d.c3d(str(files["m"]))
    assert not (c3d["data"]["meta_points"]["residuals"] < 0).any()
    motion = source().read_file(files["m"])
    np.testing.assert_array_equal(np.isnan(motion.positions).all(axis=2), walk.missing)


def test_y_up_file(files, walk):
    motion = source(up_axis="y").read_file(files["yup_cm"])
    assert motion.units == "cm"
    assert_motion(motion.positions, walk, atol=tolerance(walk.markers) * 2)
    raw = source(up_axis="z").read_file(files["yup_cm"])      # the lab's axes kept
    np.testing.assert_allclose(raw.positions, (walk.markers @ Y_UP_TO_Z_UP), atol=1e-6)
    assert source(up_axis=" Y ").read_file(files["yup_cm"]).positions.shape \
        == walk.markers.shape


def test_scale_overrides_the_units(files, walk):
    motion = source(scale=0.001).read_file(files["m"])           # a file wrongly labelled m
    assert motion.units == "m"
    assert_motion(motion.positions * 1000, walk, atol=tolerance(walk.markers) * 2)


def test_unknown_units(files, walk):
    with pytest.raises(DataError) as info:
        source().read_file(files["odd_units"])
    assert str(files["odd_units"]) in str(info.value)
    assert "furlong" in str(info.value) and "source.scale" in str(info.value)
    motion = source(scale=0.001).read_file(files["odd_units"])
    assert motion.units == "furlong"
    assert_motion(motion.positions, walk)


def test_labels_filter_in_the_configured_order(files, walk):
    wanted = ["left_hand", "pelvis", "head_top"]
    motion = source(labels=wanted).read_file(files["mm"])
    assert motion.names == tuple(wanted)
    columns = [walk.names.index(n) for n in wanted]
    picked = Motion(walk.markers[:, columns], tuple(wanted), FPS)
    assert_motion(motion.positions, picked)


def test_unknown_label_lists_the_files_labels(files, walk):
    with pytest.raises(ConfigError) as info:
        source(labels=["pelvis", "tail"]).read_file(files["mm"])
    assert info.value.key == "source.labels"
    message = str(info.value)
    assert "tail" in message and all(name in message for name in walk.names)
    with pytest.raises(ConfigError, match="repeated"):
        source(labels=["pelvis", "pelvis"]).read_file(files["mm"])


@pytest.mark.parametrize("options, key", [({"up_axis": "x"}, "source.up_axis"),
                                          ({"scale": 0.0}, "source.scale"),
                                          ({"scale": -2.0}, "source.scale"),
                                          ({"scale": float("nan")}, "source.scale")])
def test_bad_options(files, options, key):
    with pytest.raises(ConfigError) as info:
        source(**options).read_file(files["mm"])
    assert info.value.key == key


def test_cache_options():
    options = source(labels=["a", "b"], up_axis="y", scale=0.01).cache_options()
    assert options["labels"] == ["a", "b"] and options["up_axis"] == "y"
    assert options["scale"] == 0.01
    assert source().cache_options() != source(up_axis="y").cache_options()


def test_load_resamples_through_the_base_class(files, walk, tmp_path, monkeypatch):
    monkeypatch.setenv("BAYESMOTION_CACHE_DIR", str(tmp_path / "cache"))
    plugin = C3dSource(C3dConfig(plugin="c3d", paths=[str(files["mm"])]))
    clips = plugin.load(20.0)
    assert len(clips) == 1
    clip = clips[0]
    assert clip.name == "walk" and clip.fps == 20.0
    assert clip.marker_names == walk.names
    assert clip.metadata["source_fps"] == FPS and clip.metadata["units"] == "mm"
    expected = walk.markers[::3]                       # 60 -> 20 fps: every third frame
    assert clip.markers.shape == expected.shape
    np.testing.assert_array_equal(np.isnan(clip.markers), np.isnan(expected))
    finite = ~np.isnan(expected)
    assert np.abs(clip.markers[finite] - expected[finite]).max() <= tolerance(walk.markers)
    assert np.isnan(clip.markers[4, 3]).all()          # frame 12 of the head_top gap
    # The second load comes from the on-disk cache and is the same.
    assert list((tmp_path / "cache" / "c3d").glob("*.npz"))
    again = plugin.load(20.0)[0]
    np.testing.assert_array_equal(again.markers, clip.markers)


def test_folder_of_files(files, tmp_path, monkeypatch):
    monkeypatch.setenv("BAYESMOTION_CACHE_DIR", str(tmp_path / "cache"))
    folder = Path(files["mm"]).parent
    plugin = C3dSource(C3dConfig(plugin="c3d", paths=[str(folder)], labels=["pelvis"],
                                 scale=0.001))
    clips = plugin.load(30.0)
    assert [c.name for c in clips] == sorted(p.stem for p in folder.glob("*.c3d"))
    assert all(c.marker_names == ("pelvis",) for c in clips)


# --- a small C3D assembler ---------------------------------------------------------------

CHAR, BYTE, INT, FLOAT = -1, 1, 2, 4


def dec_bytes(value: float) -> bytes:
    """``value`` as a DEC (VAX F) float, the inverse of ezc3d's conversion."""
    b = struct.pack("<f", value)
    if value == 0.0:
        return bytes(4)
    return bytes([b[2], (b[3] + 1) & 0xFF, b[0], b[1]])


@dataclass
class Param:
    group: str
    name: str
    kind: int
    dims: tuple[int, ...]
    values: object
    n_dims_byte: int | None = None       # to write a wrong dimension count
    description: bytes = b""
    description_byte: int | None = None  # to write a wrong description length


def chars(group, name, strings, width=None):
    strings = [strings] if isinstance(strings, str) else list(strings)
    width = width or max([len(s) for s in strings] + [1])
    dims = (width,) if len(strings) == 1 else (width, len(strings))
    return Param(group, name, CHAR, dims, "".join(s.ljust(width) for s in strings))


def number(group, name, value, kind=INT):
    return Param(group, name, kind, (), [value])


def encode(param: Param, processor: int) -> bytes:
    if param.kind == CHAR:
        return param.values.encode("latin-1")
    if param.kind == BYTE:
        return struct.pack(f"<{len(param.values)}b", *param.values)
    if param.kind == INT:
        return struct.pack(f"<{len(param.values)}h", *param.values)
    pack = dec_bytes if processor == 85 else (lambda v: struct.pack("<f", v))
    return b"".join(pack(float(v)) for v in param.values)


def parameter_section(params: list[Param], processor: int, group_descriptions=None) -> bytes:
    group_ids: dict[str, int] = {}
    for p in params:
        group_ids.setdefault(p.group, len(group_ids) + 1)
    entries = []
    for group, gid in group_ids.items():
        described = (group_descriptions or {}).get(group, (b"", None))
        body = bytes([(described[1] if described[1] is not None else len(described[0]))
                      & 0xFF]) + described[0]
        entries.append((group.encode(), -gid, body))
        for p in (q for q in params if q.group == group):
            n_dims = len(p.dims) if p.n_dims_byte is None else p.n_dims_byte
            description = bytes([(p.description_byte if p.description_byte is not None
                                  else len(p.description)) & 0xFF]) + p.description
            body = struct.pack("<bB", p.kind, n_dims & 0xFF) + bytes(p.dims) \
                + encode(p, processor) + description
            entries.append((p.name.encode(), gid, body))
    out = b""
    for name, gid, body in entries:
        out += struct.pack("<bb", len(name), gid) + name + struct.pack("<H", 2 + len(body)) \
            + body
    return out


def assemble(frames: np.ndarray, names, fps: float, *, processor: int = 84, units="mm",
             analogs: np.ndarray | None = None, analog_ratio: int = 1, extra=(),
             replace: dict | None = None, header: dict | None = None,
             group_descriptions=None, integer_scale: float | None = None) -> bytes:
    """A C3D of ``frames (T, M, 4)`` (x, y, z, residual), Intel or DEC; float data, or
    with ``integer_scale`` 16-bit integers of that many units each.

    ``replace`` maps (group, name) to a Param (or None to drop it); ``header`` maps a
    1-based header word number to a value, written after everything else.
    """
    scale = -1.0 if integer_scale is None else float(integer_scale)
    n_frames, n_points = frames.shape[:2]
    n_channels = 0 if analogs is None else analogs.shape[2]

    def params(data_start: int) -> list[Param]:
        listed = [
            number("POINT", "USED", n_points),
            Param("POINT", "SCALE", FLOAT, (), [scale]),
            Param("POINT", "RATE", FLOAT, (), [fps]),
            number("POINT", "DATA_START", data_start),
            number("POINT", "FRAMES", n_frames),
            chars("POINT", "LABELS", names),
            chars("POINT", "UNITS", units),
            number("ANALOG", "USED", n_channels),
            Param("ANALOG", "RATE", FLOAT, (), [fps * analog_ratio if n_channels else 0.0]),
            Param("ANALOG", "GEN_SCALE", FLOAT, (), [1.0]),
            Param("ANALOG", "SCALE", FLOAT, (n_channels,), [1.0] * n_channels),
            Param("ANALOG", "OFFSET", INT, (n_channels,), [0] * n_channels),
            *extra,
        ]
        for key, value in (replace or {}).items():
            index = next((i for i, p in enumerate(listed) if (p.group, p.name) == key), None)
            if index is None:
                listed.append(value)
            elif value is None:
                del listed[index]
            else:
                listed[index] = value
        return listed

    size = len(parameter_section(params(0), processor, group_descriptions)) + 4
    n_blocks = -(-size // 512)
    data_start = 2 + n_blocks
    section = bytes([1, 0x50, n_blocks, processor]) \
        + parameter_section(params(data_start), processor, group_descriptions)
    section = section.ljust(n_blocks * 512, b"\0")

    pack = dec_bytes if processor == 85 else (lambda v: struct.pack("<f", v))
    head = bytearray(512)
    head[0:2] = bytes([2, 0x50])
    words = {2: n_points, 3: n_channels * analog_ratio, 4: 1, 5: n_frames, 6: 10,
             9: data_start, 10: analog_ratio if n_channels else 0}
    for word, value in words.items():
        struct.pack_into("<H", head, 2 * (word - 1), value)
    head[12:16] = pack(scale)
    head[20:24] = pack(fps)
    struct.pack_into("<H", head, 2 * 149, 0x3039)
    for word, value in (header or {}).items():
        struct.pack_into("<H", head, 2 * (word - 1), value & 0xFFFF)

    data = bytearray()
    for t in range(n_frames):
        for m in range(n_points):
            x, y, z, residual = frames[t, m]
            if integer_scale is None:
                data += pack(x) + pack(y) + pack(z)
                words2 = (0, int(residual)) if processor == 84 else (int(residual), 0)
                data += struct.pack("<hh", *words2)
            else:                                    # a gap: the whole fourth word -1
                data += struct.pack("<3hh", *(round(v / integer_scale) for v in (x, y, z)),
                                    -1 if residual < 0 else 0)
        for k in range(analog_ratio if n_channels else 0):
            for c in range(n_channels):
                value = float(analogs[t, k, c])
                data += pack(value) if integer_scale is None \
                    else struct.pack("<h", round(value))
    data = bytes(data).ljust(-(-len(data) // 512) * 512, b"\0")
    return bytes(head) + section + data


def walk_frames(walk: Motion, n_frames=None) -> np.ndarray:
    """The walk in mm as assembler frames: gaps as zero coordinates with residual -1."""
    markers = walk.markers[:n_frames] * 1000.0
    missing = np.isnan(markers).any(axis=2)
    frames = np.zeros(markers.shape[:2] + (4,))
    frames[..., :3] = np.where(missing[..., None], 0.0, markers)
    frames[..., 3] = np.where(missing, -1, 0)
    return frames


def test_dec_float_conversion():
    for value in (0.0, 1.0, -1.0, 60.0, 1234.5678, -0.001):
        assert _dec_float(dec_bytes(value)) == struct.unpack("<f", struct.pack("<f", value))[0]


@pytest.mark.parametrize("processor", [84, 85])
def test_assembled_files_with_analog_channels(tmp_path, walk, processor):
    """Files with analog data, Intel and DEC: the pre-check sizes them as ezc3d does."""
    rng = np.random.default_rng(3)
    analogs = rng.normal(size=(walk.markers.shape[0], 4, 2)).astype(np.float32)
    path = tmp_path / f"walk_{processor}.c3d"
    path.write_bytes(assemble(walk_frames(walk), walk.names, FPS, processor=processor,
                              analogs=analogs, analog_ratio=4))
    structure = check_structure(path)
    assert (structure.processor, structure.n_points, structure.n_frames) \
        == ({84: "intel", 85: "dec"}[processor], 18, walk.markers.shape[0])
    assert (structure.analog_channels, structure.analog_per_frame) == (2, 4)
    c3d = ezc3d.c3d(str(path))
    assert c3d["data"]["analogs"].shape == (1, 2, 4 * walk.markers.shape[0])
    np.testing.assert_allclose(c3d["data"]["analogs"][0, 0, :4], analogs[0, :, 0], rtol=1e-6)
    motion = source().read_file(path)
    assert motion.fps == FPS and motion.names == walk.names
    assert_motion(motion.positions, walk)


def test_integer_format_file(tmp_path, walk):
    """Older systems store 16-bit integers times POINT:SCALE (here 0.1 mm)."""
    path = tmp_path / "walk_int.c3d"
    path.write_bytes(assemble(walk_frames(walk), walk.names, FPS, integer_scale=0.1))
    structure = check_structure(path)
    assert not structure.float_data
    motion = source().read_file(path)
    assert_motion(motion.positions, walk, atol=0.05e-3 * (1 + 1e-6))   # half a step


def test_more_than_255_markers(tmp_path, walk):
    """ezc3d puts labels past the 255th in POINT:LABELS2."""
    markers = np.concatenate([walk.markers[:5]] * 17, axis=1)           # 306 markers
    names = [f"{n}_{i}" for i in range(17) for n in walk.names]
    path = ezc3d_file(tmp_path / "many.c3d", markers * 1000, names, FPS, "mm")
    assert "LABELS2" in ezc3d.c3d(str(path))["parameters"]["POINT"]
    motion = source().read_file(path)
    assert motion.names == tuple(names)
    assert_motion(motion.positions, Motion(markers, tuple(names), FPS))
    assert source(labels=["pelvis_16"]).read_file(path).names == ("pelvis_16",)


# --- corrupt files -------------------------------------------------------------------------

def corrupt_files(walk: Motion, valid: bytes) -> dict[str, bytes]:
    """Corrupt C3D files, each named for what is wrong. Unguarded, ezc3d 1.7.2 crashes the
    interpreter (segfault or abort), hangs or allocates without bound on most of them (see
    plugins/c3d/structure.py); every one must be a DataError."""
    frames = walk_frames(walk, 20)
    names = walk.names

    def build(**kw):
        return assemble(frames, names, FPS, **kw)

    def put(data: bytes, offset: int, raw: bytes) -> bytes:
        return data[:offset] + raw + data[offset + len(raw):]

    n_blocks = valid[512 + 2]
    cases = {
        "empty": b"",
        "junk": np.random.default_rng(0).integers(0, 256, 6000, dtype=np.uint8).tobytes(),
        "zeros": bytes(4096),
        "half_header": valid[:300],
        "bad_key": put(valid, 1, b"\x00"),
        "pointer_past_end": put(valid, 0, bytes([200])),
        "pointer_into_header": put(valid, 0, bytes([1])),
        "parameters_cut": valid[:700],
        "parameter_block_deleted": valid[:512] + valid[1024:],
        "header_block_duplicated": valid[:512] + valid,
        "data_cut": valid[:-3000],
        "data_block_deleted": valid[:(1 + n_blocks) * 512] + valid[(2 + n_blocks) * 512:],
        "junk_in_parameters": valid[:600] + b"\xff" * 40 + valid[600:],
        "unknown_processor": put(valid, 512 + 3, bytes([7])),
        "mips_processor": put(valid, 512 + 3, bytes([86])),
        "section_past_end": put(valid, 512 + 2, bytes([250])),
        "char_without_dimensions": build(replace={("POINT", "UNITS"): Param(
            "POINT", "UNITS", CHAR, (), "m")}),
        "negative_dimension_count": build(replace={("POINT", "DESCRIPTIONS"): Param(
            "POINT", "DESCRIPTIONS", CHAR, (), "", n_dims_byte=-3)}),
        "absurd_dimensions": build(replace={("POINT", "LABELS"): Param(
            "POINT", "LABELS", CHAR, (255, 255, 255), "x" * 64)}),
        "negative_parameter_description": build(replace={("POINT", "RATE"): Param(
            "POINT", "RATE", FLOAT, (), [FPS], description_byte=200)}),
        "negative_group_description": build(group_descriptions={"POINT": (b"", 150)}),
        "unknown_parameter_type": build(replace={("POINT", "RATE"): Param(
            "POINT", "RATE", 3, (), [1, 2, 3])}),
        "empty_rate": build(replace={("POINT", "RATE"): Param("POINT", "RATE", FLOAT, (0,),
                                                               [])}),
        "empty_used": build(replace={("POINT", "USED"): Param("POINT", "USED", INT, (0,), [])}),
        "rate_as_text": build(replace={("POINT", "RATE"): chars("POINT", "RATE", "sixty")}),
        "no_points": build(replace={("POINT", "USED"): number("POINT", "USED", 0)}),
        "negative_point_count": build(replace={("POINT", "USED"): number("POINT", "USED",
                                                                         -2)}),
        "more_points_than_labels": build(replace={("POINT", "LABELS"): chars(
            "POINT", "LABELS", names[:3])}),
        "points_beyond_the_data": build(replace={("POINT", "USED"): number(
            "POINT", "USED", 18000), ("POINT", "LABELS"): Param(
            "POINT", "LABELS", CHAR, (1, 255, 72), "x" * 18360)}),
        "analog_scale_short": assemble(
            frames, names, FPS, analogs=np.zeros((20, 2, 3)), analog_ratio=2,
            replace={("ANALOG", "SCALE"): Param("ANALOG", "SCALE", FLOAT, (1,), [1.0]),
                     ("ANALOG", "OFFSET"): Param("ANALOG", "OFFSET", INT, (1,), [0])}),
        "analog_ratio_huge": build(replace={("ANALOG", "RATE"): Param(
            "ANALOG", "RATE", FLOAT, (), [1e13])}),
        "analog_channels_beyond_the_data": build(
            replace={("ANALOG", "USED"): number("ANALOG", "USED", 12000),
                     ("ANALOG", "RATE"): Param("ANALOG", "RATE", FLOAT, (), [FPS]),
                     ("ANALOG", "SCALE"): Param("ANALOG", "SCALE", FLOAT, (240, 50),
                                                [1.0] * 12000),
                     ("ANALOG", "OFFSET"): Param("ANALOG", "OFFSET", INT, (240, 50),
                                                 [0] * 12000)}),
        "frames_wrap_around": build(header={4: 10, 5: 5},
                                    replace={("POINT", "FRAMES"): number("POINT", "FRAMES",
                                                                         0)}),
        "frames_beyond_the_data": build(replace={("POINT", "FRAMES"): Param(
            "POINT", "FRAMES", FLOAT, (), [1e9])}),
        "negative_frames": build(replace={("POINT", "FRAMES"): Param(
            "POINT", "FRAMES", FLOAT, (), [-5.0])}),
        "data_start_zero": build(header={9: 0}),
        "data_start_past_end": build(header={9: 4000}),
        "rotation_ratio_negative": build(extra=[
            number("ROTATION", "USED", 0), number("ROTATION", "DATA_START", 3),
            number("ROTATION", "RATIO", -1)]),
        "rotation_count_negative": build(extra=[
            number("ROTATION", "USED", -5), number("ROTATION", "DATA_START", 3),
            number("ROTATION", "RATIO", 1)]),
        "rotation_beyond_the_data": build(extra=[
            number("ROTATION", "USED", 30), number("ROTATION", "DATA_START", 3),
            number("ROTATION", "RATIO", 100)]),
        "rotation_rate_overflow": build(
            extra=[number("ROTATION", "USED", 1), number("ROTATION", "DATA_START", 3),
                   Param("ROTATION", "RATE", FLOAT, (), [3e38])],
            replace={("POINT", "RATE"): Param("POINT", "RATE", FLOAT, (), [0.0])},
            header=dict(zip((11, 12), struct.unpack("<HH", struct.pack("<f", 1e-38))))),
        "rotation_without_data_start": build(extra=[
            number("ROTATION", "USED", 1), number("ROTATION", "RATIO", 1)]),
        "nan_rate": build(replace={("POINT", "RATE"): Param("POINT", "RATE", FLOAT, (),
                                                             [math.nan])}),
        "zero_rate": build(replace={("POINT", "RATE"): Param("POINT", "RATE", FLOAT, (),
                                                              [0.0])},
                           header={11: 0, 12: 0}),
    }
    return cases


#: Reads each file named on stdin with C3dSource.read_file in this child process, so that
#: a crash or hang of ezc3d is reported by the test instead of killing pytest.
CHILD = r"""
import json, sys
if sys.platform.startswith("linux"):
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
from pathlib import Path
from bayesmotion.plugins.c3d import C3dConfig, C3dSource
from bayesmotion.errors import DataError
reader = C3dSource(C3dConfig(plugin="c3d", cache=False))
for line in sys.stdin:
    path = line.strip()
    print(json.dumps({"start": path}), flush=True)
    try:
        motion = reader.read_file(Path(path))
        result = {"result": "parsed", "shape": list(motion.positions.shape)}
    except DataError as error:
        result = {"result": "DataError", "message": str(error),
                  "cause": type(error.__cause__).__name__ if error.__cause__ else None}
    except BaseException as error:
        result = {"result": type(error).__name__, "message": str(error)}
    result["path"] = path
    print(json.dumps(result), flush=True)
"""


def read_in_child(paths: list[Path], timeout: float = 120.0) -> dict[str, dict]:
    done = subprocess.run([sys.executable, "-c", CHILD], input="\n".join(map(str, paths)),
                          capture_output=True, text=True, timeout=timeout, cwd=REPO)
    results, current = {}, None
    for line in done.stdout.splitlines():
        record = json.loads(line)
        if "start" in record:
            current = record["start"]
        else:
            results[record["path"]] = record
            current = None
    if current is not None:
        results[current] = {"result": f"child died (exit {done.returncode})",
                            "message": done.stderr[-2000:]}
    return results


@pytest.fixture(scope="module")
def corrupt(tmp_path_factory, walk) -> dict[str, tuple[Path, dict]]:
    folder = tmp_path_factory.mktemp("corrupt")
    valid = assemble(walk_frames(walk, 20), walk.names, FPS)
    paths = {}
    for name, data in corrupt_files(walk, valid).items():
        paths[name] = folder / f"{name}.c3d"
        paths[name].write_bytes(data)
    (folder / "valid.c3d").write_bytes(valid)
    results = read_in_child([*paths.values(), folder / "valid.c3d"])
    return {name: (path, results.get(str(path), {"result": "not read"}))
            for name, path in [*paths.items(), ("valid", folder / "valid.c3d")]}


def test_the_assembled_valid_file_reads(corrupt):
    path, result = corrupt["valid"]
    assert result["result"] == "parsed", result
    assert result["shape"] == [20, 18, 3]


CORRUPT_NAMES = [
    "empty", "junk", "zeros", "half_header", "bad_key", "pointer_past_end",
    "pointer_into_header", "parameters_cut", "parameter_block_deleted",
    "header_block_duplicated", "data_cut", "data_block_deleted", "junk_in_parameters",
    "unknown_processor", "mips_processor", "section_past_end", "char_without_dimensions",
    "negative_dimension_count", "absurd_dimensions", "negative_parameter_description",
    "negative_group_description", "unknown_parameter_type", "empty_rate", "empty_used",
    "rate_as_text", "no_points", "negative_point_count", "more_points_than_labels",
    "points_beyond_the_data", "analog_scale_short", "analog_ratio_huge",
    "analog_channels_beyond_the_data", "frames_wrap_around", "frames_beyond_the_data",
    "negative_frames", "data_start_zero", "data_start_past_end", "rotation_ratio_negative",
    "rotation_count_negative", "rotation_beyond_the_data", "rotation_rate_overflow",
    "rotation_without_data_start",
    "nan_rate", "zero_rate"]


@pytest.mark.parametrize("name", CORRUPT_NAMES)
def test_corrupt_file_is_a_data_error(corrupt, name):
    path, result = corrupt[name]
    assert result["result"] == "DataError", result
    assert result["message"].startswith(str(path) + ": ")
    assert result["cause"] not in ("MemoryError",), result


def test_every_corrupt_case_is_listed(walk):
    valid = assemble(walk_frames(walk, 20), walk.names, FPS)
    assert sorted(corrupt_files(walk, valid)) == sorted(CORRUPT_NAMES)


def test_corrupt_files_in_process(tmp_path, files):
    """The pre-check rejects these before ezc3d runs, so they are safe in this process."""
    valid = Path(files["mm"]).read_bytes()
    for name, data in {"empty.c3d": b"", "short.c3d": valid[:100],
                       "cut.c3d": valid[:len(valid) // 2],
                       "text.c3d": b"frame,time_s\n" * 100}.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(DataError) as info:
            source().read_file(path)
        assert info.value.path == str(path)
    with pytest.raises(DataError, match="missing.c3d: no such C3D file"):
        source().read_file(tmp_path / "missing.c3d")


def test_ezc3d_errors_become_data_errors(tmp_path, files, monkeypatch):
    """Whatever ezc3d raises on a file that passed the pre-check is a DataError too."""
    for error in (RuntimeError("std::bad_alloc"), IndexError("frame 0"), OSError("io"),
                  MemoryError(), ValueError("x"), SystemError("swig")):
        def failing(path, *args, _error=error, **kwargs):
            raise _error

        monkeypatch.setattr(ezc3d, "c3d", failing)
        with pytest.raises(DataError) as info:
            source().read_file(files["mm"])
        assert info.value.path == str(files["mm"])
