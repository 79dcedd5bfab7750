"""Exporter ``csv``: a marker track as a table, one row per frame, exact.

A header ``frame,time_s,NAME_x,NAME_y,NAME_z,...`` and one row per frame (``frame`` from 0,
``time_s = frame / fps``); values in metres written with Python's shortest round-trip
``repr``, so reading them back is exact; an empty cell for NaN. Cells are quoted by the
``csv`` module where a name needs it.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import ClassVar

import numpy as np

from bayesmotion import Exporter, MarkerTrack, hookimpl
from bayesmotion.outputs.atomic import atomic_write


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))


def write_csv(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float
              ) -> Path:
    """Write ``markers (T, M, 3)`` as CSV at ``path`` atomically: one row per frame with its
    time, three columns per marker (``NAME_x``...), empty where a marker is missing."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["frame", "time_s"] + [f"{n}_{axis}" for n in names for axis in "xyz"])
    for frame, row in enumerate(markers.reshape(markers.shape[0], -1).tolist()):
        writer.writerow([str(frame), repr(frame / fps)] + [_cell(v) for v in row])
    data = text.getvalue().encode("utf-8")
    return atomic_write(path, lambda stream: stream.write(data))



class CsvExporter(Exporter):
    name: ClassVar[str] = "csv"
    extension: ClassVar[str] = ".csv"
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        return write_csv(path, track.markers, track.names, track.fps)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [CsvExporter]
