"""TRC marker files in and out: the ``trc`` source and the ``trc`` exporter.

TRC is the marker format of OpenSim, Pose2Sim and OpenCap: tab-separated text, five header
lines, then one row per frame::

    PathFileType  4  (X/Y/Z)  NAME.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame ...
    100.0  100.0  500  17  mm  100.0  1 ...
    Frame#  Time  pelvis      neck ...
                  X1  Y1  Z1  X2  Y2  Z2 ...
    1  0.000  x  y  z  x  y  z ...

An empty cell is a marker not seen in that frame (NaN here). ``Units`` is honoured (mm,
cm, m, in, ...; ``scale`` overrides it), and the axes: OpenSim's are y up, so the source turns a
y-up file into the project's z-up axes (``up_axis``, y by default) and the exporter writes
y up. Every number must be finite and the counts must agree with the header; anything else
is a :class:`DataError` naming the file and line.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from bayesmotion import ConfigError, DataError, Exporter, MarkerTrack, hookimpl, input_files
from bayesmotion.data.axes import Y_UP_TO_Z_UP
from bayesmotion.data.file_source import FileSource, FileSourceConfig, ParsedMotion
from bayesmotion.data.units import metres_per
from bayesmotion.outputs.atomic import atomic_write

HEADER_FIELDS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
                 "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames")
#: More markers than any motion-capture setup has: a header claiming more is damaged.
MAX_MARKERS = 10_000
READER_VERSION = 1


#: What writers put in a missing marker's cells besides nothing: OpenSim writes NaN as
#: ``nan`` (C's printf: ``-nan``, MSVC's ``nan(ind)``).
MISSING_WORDS = ("nan", "-nan", "+nan", "nan(ind)", "-nan(ind)")


@dataclass
class TrcConfig(FileSourceConfig):
    # The file's up axis: "y" (OpenSim, Pose2Sim, OpenCap) or "z" (kept as it is).
    up_axis: str = "y"


def _count(cell: str, what: str, path: Path, line: int, low: int, high: int) -> int:
    value = input_files.finite_number(cell, what, path, line)
    if value != int(value) or not low <= value <= high:
        raise DataError(path, f"{what} must be a whole number from {low} to {high}, got "
                              f"{cell[:40]!r}", line=line)
    return int(value)


def parse_trc(text: str, path: Path) -> tuple[np.ndarray, tuple[str, ...], float, str]:
    """The markers ``(T, M, 3)`` in the file's units and axes, their names, the rate and
    the units of a TRC file's text."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise DataError(path, "not a TRC file: the first line must start with PathFileType",
                        line=1)
    names = [c.strip() for c in lines[1].split("\t")]
    if names[:len(HEADER_FIELDS)] != list(HEADER_FIELDS)[:len(names)] or len(names) < 5:
        raise DataError(path, f"the second line must name {' '.join(HEADER_FIELDS)}", line=2)
    values = [c.strip() for c in lines[2].split("\t")]
    if len(values) < 5:
        raise DataError(path, f"the third line has {len(values)} of the header's values",
                        line=3)
    rate = input_files.finite_number(values[0], "DataRate", path, 3)
    if not rate > 0:
        raise DataError(path, f"DataRate must be positive, got {values[0][:40]!r}", line=3)
    n_frames = _count(values[2], "NumFrames", path, 3, 0, input_files.MAX_TEXT_BYTES)
    n_markers = _count(values[3], "NumMarkers", path, 3, 1, MAX_MARKERS)
    units = values[4]
    cells = lines[3].split("\t")
    if cells[:2] != ["Frame#", "Time"]:
        raise DataError(path, "the fourth line must start with Frame# and Time", line=4)
    markers = tuple(c.strip() for c in cells[2:] if c.strip())
    if len(markers) != n_markers:
        raise DataError(path, f"{len(markers)} marker names, NumMarkers says {n_markers}",
                        line=4)
    if len(set(markers)) != len(markers):
        raise DataError(path, "a marker name is repeated", line=4)
    rows = []
    for number, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) < 2 or len(cells) > 2 + 3 * n_markers + 1:
            raise DataError(path, f"{len(cells)} cells; a frame has Frame#, Time and "
                                  f"{3 * n_markers} coordinates", line=number)
        if len(rows) >= n_frames:
            raise DataError(path, f"more frames than NumFrames ({n_frames})", line=number)
        coordinates = cells[2:2 + 3 * n_markers]
        if len(coordinates) < 3 * n_markers:
            # Writers may leave the last markers' empty cells out, whole markers at a time;
            # a marker short of a coordinate, or a last row without its line's end, is a
            # file cut off (its last number may be cut too).
            if len(coordinates) % 3:
                raise DataError(path, f"{len(coordinates)} coordinates: a marker without "
                                      f"all three of x, y, z (the file cut off?)",
                                line=number)
            if number == len(lines):             # the last line, with no line end
                raise DataError(path, f"the last frame has {len(coordinates)} of its "
                                      f"{3 * n_markers} coordinates and no line end: the "
                                      f"file is cut off", line=number)
        coordinates += [""] * (3 * n_markers - len(coordinates))
        row = [math.nan if not c.strip() or c.strip().lower() in MISSING_WORDS
               else input_files.finite_number(c, "a coordinate", path, number)
               for c in coordinates]
        rows.append(row)
    if len(rows) != n_frames:
        raise DataError(path, f"{len(rows)} frames, NumFrames says {n_frames}",
                        line=len(lines))
    if not rows:
        raise DataError(path, "no frames", line=len(lines))
    positions = np.array(rows, dtype=np.float64).reshape(len(rows), n_markers, 3)
    # a marker seen on only some of its axes is not seen
    positions[~np.all(np.isfinite(positions), axis=-1)] = np.nan
    return positions, markers, rate, units


class TrcSource(FileSource):
    """Markers from TRC files (OpenSim, Pose2Sim, OpenCap), one sequence per file."""

    name: ClassVar[str] = "trc"
    Config: ClassVar[type] = TrcConfig
    file_extensions: ClassVar[tuple[str, ...]] = (".trc",)

    def cache_options(self, path: Path | None = None) -> dict:
        return {"scale": self.config.scale, "up_axis": self.config.up_axis,
                "reader": READER_VERSION}

    def read_file(self, path: Path) -> ParsedMotion:
        path = Path(path)
        if self.config.up_axis not in ("y", "z"):
            raise ConfigError("source.up_axis", f"must be y or z, got "
                                                f"'{self.config.up_axis}'")
        text = input_files.read_text(path, "TRC file")
        positions, names, rate, units = parse_trc(text, path)
        scale = self.config.scale
        if scale is None:
            scale = metres_per(units)
            if scale is None:
                raise DataError(path, f"unknown Units '{units[:40]}' (mm, cm, m, in, ...; or "
                                      f"give source.scale, metres per unit)", line=3)
        positions = positions * float(scale)
        if self.config.up_axis == "y":
            positions = positions @ Y_UP_TO_Z_UP.T
        return ParsedMotion(positions, names, rate, (), units)


def write_trc(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float,
              units: str = "mm") -> Path:
    """Write ``markers (T, M, 3)`` (metres, project axes) as a y-up TRC file in ``units``."""
    per_unit = metres_per(units)
    points = np.asarray(markers, dtype=np.float64) @ Y_UP_TO_Z_UP / per_unit    # z -> y up
    count, n = points.shape[:2]
    text = io.StringIO()
    text.write(f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}\n")
    text.write("\t".join(HEADER_FIELDS) + "\n")
    text.write(f"{fps!r}\t{fps!r}\t{count}\t{n}\t{units}\t{fps!r}\t1\t{count}\n")
    text.write("Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in names).rstrip("\t")
               + "\n")
    text.write("\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, n + 1)) + "\n")
    text.write("\n")
    for frame in range(count):
        cells = ["" if not np.isfinite(v) else repr(float(v))
                 for v in points[frame].reshape(-1)]
        # A tab after the last cell, as OpenSim's own writer does: its reader drops an
        # empty last cell, so a row ending in a missing marker would be a cell short.
        text.write(f"{frame + 1}\t{frame / fps!r}\t" + "\t".join(cells) + "\t\n")
    data = text.getvalue().encode("utf-8")
    return atomic_write(Path(path), lambda stream: stream.write(data))


class TrcExporter(Exporter):
    """The marker track as a TRC file (millimetres, y up, as OpenSim reads it)."""

    name: ClassVar[str] = "trc"
    extension: ClassVar[str] = ".trc"
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        for name in track.names:
            if "\t" in name or "\n" in name or "\r" in name:
                raise ValueError(f"marker name {name!r} holds a tab or line break, which a "
                                 f"TRC file cannot")
        return write_trc(path, track.markers, track.names, track.fps)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [TrcSource, TrcExporter]
