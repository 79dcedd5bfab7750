"""TRC in and out (plugins/trc.py): the exporter's file read back by the source is the
track it wrote (metres, project axes), files laid out as OpenSim and Pose2Sim write them
(millimetres, y up, the header's counts) read with their units and axes, and every damaged
file refused with one error naming it and its line; 1000 mutated files fuzz the reader."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayesmotion import DataError
from bayesmotion.interfaces import MarkerTrack
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.trc import TrcConfig, TrcExporter, TrcSource

from byte_mutations import mutate

#: A file as Pose2Sim writes one (tabs, millimetres, y up, blank line after the header).
POSE2SIM = ("PathFileType\t4\t(X/Y/Z)\tdemo.trc\n"
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
            "OrigDataStartFrame\tOrigNumFrames\n"
            "30.0\t30.0\t3\t2\tmm\t30.0\t0\t3\n"
            "Frame#\tTime\tHip\t\t\tNeck\t\t\n"
            "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
            "\n"
            "1\t0.000\t10.0\t900.0\t-20.0\t12.0\t1400.0\t-25.0\n"
            "2\t0.033\t11.0\t901.0\t-21.0\t\t\t\n"
            "3\t0.067\t12.0\t902.0\t-22.0\t14.0\t1402.0\t-27.0\n")


def source(**options) -> TrcSource:
    return TrcSource(TrcConfig(plugin="trc", cache=False, **options))


@pytest.fixture(scope="module")
def walk():
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]


def test_a_track_comes_back_as_it_was_written(tmp_path, walk):
    markers = walk.markers.copy()
    markers[3, 2] = np.nan                           # a marker not seen on one frame
    path = TrcExporter().write(tmp_path / "walk.trc", MarkerTrack(markers, walk.marker_names,
                                                                  walk.fps))
    motion = source().read_file(path)
    assert motion.names == walk.marker_names and motion.fps == walk.fps
    assert motion.units == "mm"
    np.testing.assert_allclose(motion.positions, markers, atol=1e-12, equal_nan=True)
    clip = source(paths=[str(path)]).load(walk.fps)[0]
    assert clip.name == "walk" and clip.n_frames == walk.n_frames


def test_the_file_is_in_millimetres_and_y_up(tmp_path, walk):
    path = TrcExporter().write(tmp_path / "walk.trc",
                               MarkerTrack(walk.markers, walk.marker_names, walk.fps))
    lines = path.read_text().split("\n")
    assert lines[2].split("\t")[4] == "mm"
    first = [float(c) for c in lines[6].split("\t")[2:5]]
    x, y, z = walk.markers[0, 0]
    # the project's (x right, y depth, z up) as OpenSim's (X, Y up, Z = -depth)
    np.testing.assert_allclose(first, [1000 * x, 1000 * z, -1000 * y], atol=1e-9)


def test_a_pose2sim_file_is_read_with_its_units_and_axes(tmp_path):
    path = tmp_path / "demo.trc"
    path.write_text(POSE2SIM)
    motion = source().read_file(path)
    assert motion.names == ("Hip", "Neck") and motion.fps == 30.0
    # (X, Y up, Z) in mm -> (x, y = -Z, z = Y) in metres
    np.testing.assert_allclose(motion.positions[0], [[0.010, 0.020, 0.900],
                                                     [0.012, 0.025, 1.400]], atol=1e-12)
    assert np.isnan(motion.positions[1, 1]).all()       # the empty cells: not seen
    kept = source(up_axis="z", scale=1.0).read_file(path)
    np.testing.assert_allclose(kept.positions[0, 0], [10.0, 900.0, -20.0])


@pytest.mark.parametrize("edit, line, message", [
    (lambda t: t.replace("PathFileType", "Path"), 1, "PathFileType"),
    (lambda t: t.replace("DataRate\tCameraRate", "Rate\tCameraRate"), 2, "must name"),
    (lambda t: t.replace("30.0\t30.0\t3", "-30.0\t30.0\t3"), 3, "DataRate must be positive"),
    (lambda t: t.replace("30.0\t30.0\t3", "nan\t30.0\t3"), 3, "DataRate is not finite"),
    (lambda t: t.replace("\t3\t2\tmm", "\t3.5\t2\tmm"), 3, "NumFrames must be a whole"),
    (lambda t: t.replace("\t3\t2\tmm", "\t3\t3\tmm"), 4, "2 marker names, NumMarkers says 3"),
    (lambda t: t.replace("\t3\t2\tmm", "\t4\t2\tmm"), 10, "3 frames, NumFrames says 4"),
    (lambda t: t.replace("\t3\t2\tmm", "\t2\t2\tmm"), 9, "more frames than NumFrames"),
    (lambda t: t.replace("\tmm\t", "\tfurlongs\t"), 3, "unknown Units 'furlongs'"),
    (lambda t: t.replace("Neck", "Hip"), 4, "repeated"),
    (lambda t: t.replace("902.0", "9e999"), 9, "not finite"),
    (lambda t: t.replace("902.0", "abc"), 9, "not a number: 'abc'"),
    (lambda t: t.replace("\t-22.0\t", "\t-22.0\t1\t2\t3\t4\t"), 9, "cells"),
    # cut off: a marker short of a coordinate, and a last row short without its line's end
    (lambda t: t.replace("\t1402.0\t-27.0\n", ""), 9, "a marker without all three"),
    (lambda t: t.replace("\t14.0\t1402.0\t-27.0\n", ""), 9, "the file is cut off"),
])
def test_a_damaged_file_names_its_line(tmp_path, edit, line, message):
    path = tmp_path / "bad.trc"
    path.write_text(edit(POSE2SIM))
    with pytest.raises(DataError, match=message) as error:
        source().read_file(path)
    assert str(path) in str(error.value) and f"line {line}" in str(error.value)


def test_a_row_without_its_last_markers_cells_is_a_marker_not_seen(tmp_path):
    # writers may leave out the empty cells of the last markers: whole markers, line ended
    path = tmp_path / "short.trc"
    path.write_text(POSE2SIM.replace("\t0.033\t11.0\t901.0\t-21.0\t\t\t\n",
                                     "\t0.033\t11.0\t901.0\t-21.0\n"))
    motion = source().read_file(path)
    assert np.isnan(motion.positions[1, 1]).all() and np.isfinite(motion.positions[1, 0]).all()


def test_trc_is_an_installed_source_and_exporter():
    registry = discover()
    assert "trc" in registry.names("source") and "trc" in registry.names("exporter")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("trc_fuzz")


@pytest.mark.slow
@settings(max_examples=1000, deadline=2000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_damaged_files_parse_or_raise_data_error(workdir, data):
    path = workdir / "mutant.trc"
    path.write_bytes(mutate(POSE2SIM.encode(), data.draw))
    try:
        motion = source().read_file(path)
    except DataError as error:
        assert str(path) in str(error) and "\n" not in str(error)
        return
    positions = motion.positions
    assert positions.ndim == 3 and positions.shape[1:] == (len(motion.names), 3)
    assert positions.shape[0] >= 1 and not np.isinf(positions).any()
    assert motion.fps > 0 and np.isfinite(motion.fps)


def test_rows_end_as_opensims_and_its_nan_cells_are_markers_not_seen(tmp_path, walk):
    """OpenSim's reader drops an empty last cell, so each row ends in a tab (as OpenSim's
    writer does) and a missing last marker keeps the row's length; and OpenSim writes a
    missing marker's cells as nan, which is a marker not seen, not a bad number."""
    from bayesmotion.plugins.trc import write_trc

    markers = walk.markers[:4].copy()
    markers[1, -1] = np.nan                               # the last marker missing
    path = write_trc(tmp_path / "w.trc", markers, walk.marker_names, walk.fps)
    rows = path.read_text().split("\n")[6:10]
    assert all(row.endswith("\t") and len(row.split("\t")) == 3 + 3 * len(walk.marker_names)
               for row in rows)
    kept = [cell for cell in rows[1].split("\t")[:-1]]    # as OpenSim keeps them
    assert len(kept) == 2 + 3 * len(walk.marker_names) and kept[-3:] == ["", "", ""]
    opensims = tmp_path / "opensim.trc"
    opensims.write_text(POSE2SIM.replace("\t\t\t\n", "\tnan\tNaN\t-nan\n"))
    motion = source().read_file(opensims)
    assert np.isnan(motion.positions[1, 1]).all() and np.isfinite(motion.positions[2]).all()
