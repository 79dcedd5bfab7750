"""Exporter ``npz``: a marker track as NumPy arrays, exact.

Arrays ``markers (T, M, 3)`` float64 metres, ``names (M,)`` unicode strings and ``fps`` (a
0-d float64), readable with ``np.load`` without ``allow_pickle``; with the track's
whole-sequence posterior also ``posterior_mean`` and ``posterior_sigma (T, M, 3)`` (metres)
and, where it was asked for, ``posterior_covariance (T, 3M, 3M)`` (metres^2, coordinates in
the order x, y, z of marker 0, then marker 1, ...).
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from bayesmotion import Exporter, MarkerTrack, hookimpl
from bayesmotion.outputs.atomic import write_npz


class NpzExporter(Exporter):
    name: ClassVar[str] = "npz"
    extension: ClassVar[str] = ".npz"
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        arrays = {"markers": track.markers, "names": np.array(track.names, dtype=str),
                  "fps": np.array(track.fps, dtype=np.float64)}
        for name in ("posterior_mean", "posterior_sigma", "posterior_covariance"):
            if getattr(track, name) is not None:
                arrays[name] = getattr(track, name)
        return write_npz(path, arrays)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [NpzExporter]
