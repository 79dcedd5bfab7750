"""bayesmotion.outputs.track_export: writing marker trajectories as npz, csv and c3d,
atomically."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from bayesmotion.errors import ConfigError
from bayesmotion.outputs.track_export import exporters_by_extension, write_markers

#: The extensions of the built-in marker exporters.
EXPORT_FORMATS = (".npz", ".csv", ".c3d", ".trc")

ezc3d = pytest.importorskip("ezc3d")

NAMES = ("pelvis", "head top", "left,hand", "r_toe")
FPS = 120.0


@pytest.fixture(scope="module")
def markers() -> np.ndarray:
    """(50, 4, 3) metres in a lab volume, with whole-marker and single-coordinate gaps."""
    rng = np.random.default_rng(7)
    values = rng.uniform([-3.0, -3.0, 0.0], [3.0, 3.0, 2.0], size=(50, len(NAMES), 3))
    values[5:9, 1] = np.nan
    values[20, :] = np.nan
    values[30, 2, 1] = np.nan
    return values


def float32_mm_tolerance(values: np.ndarray) -> float:
    """The worst error of metres -> float32 millimetres -> metres.

    float32 keeps a 24-bit significand, so rounding ``x`` mm errs by at most
    ``|x| * 2**-24`` mm, i.e. ``|x_m| * 2**-24`` m; the float64 scalings add ~1e-16
    relative. For a lab (|x| < 16 m) this is below 1e-6 m.
    """
    return float(np.nanmax(np.abs(values))) * 2.0 ** -24 * (1 + 1e-6)


def test_the_installed_marker_exporters_are_the_built_in_formats():
    """The built-in exporters that write marker tracks, found by extension (bvh writes the
    fitted figure, so is not among them)."""
    exporters = exporters_by_extension()
    assert sorted(exporters) == sorted(EXPORT_FORMATS)
    assert {cls.name for cls in exporters.values()} == {"npz", "csv", "c3d", "trc"}


def test_npz_round_trip(tmp_path, markers):
    path = write_markers(tmp_path / "m.npz", markers, NAMES, FPS)
    assert path == tmp_path / "m.npz"
    with np.load(path, allow_pickle=False) as data:
        assert sorted(data.files) == ["fps", "markers", "names"]
        np.testing.assert_array_equal(data["markers"], markers)      # NaN == NaN here
        assert data["names"].dtype.kind == "U"
        assert tuple(data["names"]) == NAMES
        assert data["fps"].shape == () and float(data["fps"]) == FPS


def test_csv_round_trip(tmp_path, markers):
    path = write_markers(tmp_path / "m.csv", markers, NAMES, FPS)
    with open(path, newline="", encoding="utf-8") as stream:
        rows = list(csv.reader(stream))
    header, body = rows[0], rows[1:]
    assert header == ["frame", "time_s"] + [f"{n}_{a}" for n in NAMES for a in "xyz"]
    assert len(body) == markers.shape[0]
    frames = np.array([int(row[0]) for row in body])
    times = np.array([float(row[1]) for row in body])
    np.testing.assert_array_equal(frames, np.arange(markers.shape[0]))
    np.testing.assert_allclose(times, frames / FPS, rtol=0, atol=1e-12)
    values = np.array([[float(cell) if cell else np.nan for cell in row[2:]] for row in body])
    np.testing.assert_array_equal(values.reshape(markers.shape), markers)   # exact, NaN kept
    assert body[20][2:] == [""] * (3 * len(NAMES))


def read_c3d(path: Path):
    c3d = ezc3d.c3d(str(path))
    point = c3d["parameters"]["POINT"]
    positions = c3d["data"]["points"][:3].transpose(2, 1, 0) / 1000.0
    return c3d, point, positions


def test_c3d_round_trip(tmp_path, markers):
    path = write_markers(tmp_path / "m.c3d", markers, NAMES, FPS)
    c3d, point, positions = read_c3d(path)
    assert point["UNITS"]["value"] == ["mm"]
    assert float(point["RATE"]["value"][0]) == FPS
    assert tuple(point["LABELS"]["value"]) == NAMES
    assert positions.shape == markers.shape

    # A marker with any coordinate missing is written as missing: residual -1, read as NaN.
    missing = np.isnan(markers).any(axis=2)
    residuals = c3d["data"]["meta_points"]["residuals"][0].T
    np.testing.assert_array_equal(residuals < 0, missing)
    np.testing.assert_array_equal(np.isnan(positions).any(axis=2), missing)
    np.testing.assert_array_equal(np.isnan(positions).all(axis=2), missing)

    tolerance = float32_mm_tolerance(markers)
    assert tolerance < 1e-6
    error = np.abs(positions[~missing] - markers[~missing])
    assert error.max() <= tolerance


def test_c3d_raw_gap_convention(tmp_path, markers):
    """Gaps are stored the C3D way: zero coordinates and a negative residual."""
    path = write_markers(tmp_path / "m.c3d", markers, NAMES, FPS)
    raw = path.read_bytes()
    c3d = ezc3d.c3d(str(path))
    start = (int(c3d["parameters"]["POINT"]["DATA_START"]["value"][0]) - 1) * 512
    frames = np.frombuffer(raw, "<f4", count=markers.shape[0] * len(NAMES) * 4, offset=start)
    frames = frames.reshape(markers.shape[0], len(NAMES), 4)
    assert np.all(frames[20, :, :3] == 0.0)
    # The fourth word pair is the float -1.0 (0xBF800000): its high word, the residual
    # readers test, is negative, as Vicon and Qualisys write a missing marker.
    assert np.all(frames[20, :, 3] == -1.0)
    assert np.all(frames[19, :, 3] >= 0.0)


def test_c3d_read_back_with_the_c3d_source(tmp_path, markers):
    from bayesmotion.plugins.c3d import C3dConfig, C3dSource

    path = write_markers(tmp_path / "m.c3d", markers, NAMES, FPS)
    motion = C3dSource(C3dConfig(plugin="c3d")).read_file(path)
    assert motion.names == NAMES and motion.fps == FPS and motion.units == "mm"
    missing = np.isnan(markers).any(axis=2)
    np.testing.assert_array_equal(np.isnan(motion.positions).all(axis=2), missing)
    assert np.abs(motion.positions[~missing] - markers[~missing]).max() \
        <= float32_mm_tolerance(markers)


def test_upper_case_extension(tmp_path, markers):
    for suffix in (".NPZ", ".Csv", ".C3D"):
        path = write_markers(tmp_path / f"m{suffix}", markers, NAMES, FPS)
        assert path.name == f"m{suffix}" and path.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.C3D", "m.Csv", "m.NPZ"]


def test_unknown_extension(tmp_path, markers):
    for name in ("m.txt", "m", "m.c3d.bak"):
        with pytest.raises(ConfigError) as info:
            write_markers(tmp_path / name, markers, NAMES, FPS)
        assert isinstance(info.value, ValueError)
        message = str(info.value)
        assert all(ext in message for ext in EXPORT_FORMATS)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad, match", [
    ({"markers": np.zeros((4, 3))}, r"\(T, M, 3\)"),
    ({"names": ("a", "b")}, "names"),
    ({"names": ("a", "a", "b", "c")}, "repeated"),
    ({"names": ("a", "", "b", "c")}, "non-empty"),
    ({"fps": 0.0}, "fps"),
    ({"fps": float("nan")}, "fps"),
    ({"markers": np.full((3, 4, 3), np.inf)}, "infinite"),
])
def test_invalid_input(tmp_path, bad, match):
    arguments = {"markers": np.zeros((3, 4, 3)), "names": ("a", "b", "c", "d"), "fps": 30.0}
    arguments.update(bad)
    for suffix in EXPORT_FORMATS:
        with pytest.raises(ValueError, match=match):
            write_markers(tmp_path / f"m{suffix}", **arguments)
    assert list(tmp_path.iterdir()) == []


def test_c3d_limits(tmp_path):
    """What C3D cannot hold is a ConfigError on the output (another format can)."""
    with pytest.raises(ConfigError, match="ASCII"):
        write_markers(tmp_path / "m.c3d", np.zeros((2, 1, 3)), ["tête"], 30.0)
    with pytest.raises(ConfigError, match="65535"):
        write_markers(tmp_path / "m.c3d", np.ones((65536, 1, 3)), ["a"], 30.0)
    with pytest.raises(ConfigError, match="rate is a float32: 1e\\+300 fps does not fit"):
        write_markers(tmp_path / "m.c3d", np.ones((2, 1, 3)), ["a"], 1e300)
    assert list(tmp_path.iterdir()) == []
    write_markers(tmp_path / "m.npz", np.zeros((2, 1, 3)), ["tête"], 30.0)   # fine there


def test_c3d_with_more_than_255_markers(tmp_path):
    rng = np.random.default_rng(1)
    values = rng.uniform(-1, 1, size=(6, 300, 3))
    names = [f"m{i}" for i in range(300)]
    path = write_markers(tmp_path / "many.c3d", values, names, 100.0)
    c3d, point, positions = read_c3d(path)
    labels = point["LABELS"]["value"] + point["LABELS2"]["value"]
    assert labels == names
    assert np.abs(positions - values).max() <= float32_mm_tolerance(values)


@pytest.mark.parametrize("suffix", EXPORT_FORMATS)
def test_failed_write_leaves_no_temporary_and_no_half_file(tmp_path, markers, monkeypatch,
                                                           suffix):
    target = tmp_path / f"m{suffix}"

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        write_markers(target, markers, NAMES, FPS)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", EXPORT_FORMATS)
def test_failed_write_keeps_the_previous_file(tmp_path, markers, monkeypatch, suffix):
    target = write_markers(tmp_path / f"m{suffix}", markers, NAMES, FPS)
    before = target.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_markers(target, markers[:10], NAMES, FPS)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == [target.name]


def test_c3d_writer_failing_half_way(tmp_path, markers, monkeypatch):
    """ezc3d writes to a path: if it fails after writing part of the file, that part is a
    temporary beside the target and is removed."""
    written = []

    def half_write(self, path, **kwargs):
        Path(path).write_bytes(b"\x02\x50" + b"\0" * 300)
        written.append(Path(path))
        raise RuntimeError("ezc3d failed")

    monkeypatch.setattr(ezc3d.c3d, "write", half_write)
    with pytest.raises(RuntimeError, match="ezc3d failed"):
        write_markers(tmp_path / "m.c3d", markers, NAMES, FPS)
    assert written and written[0].parent == tmp_path and written[0].name != "m.c3d"
    assert list(tmp_path.iterdir()) == []


def test_creates_the_folder(tmp_path, markers):
    path = write_markers(tmp_path / "a" / "b" / "m.csv", markers, NAMES, FPS)
    assert path.is_file()


def test_an_exporter_that_makes_no_folder_writes_into_the_runs_sequences(tmp_path):
    from conftest import run_cli

    done = run_cli(["experiment=quick", "outputs.formats=[plain]", "analysis.figures=false"],
                   tmp_path / "run", plugins="plain_exporter")
    assert done.returncode == 0, done.stderr
    written = json.loads((tmp_path / "run" / "sequences" / "walk.plain.json").read_text())
    assert written["frames"] > 0 and written["fps"] == 20.0
