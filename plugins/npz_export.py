"""Exporter ``npz``: a marker track as NumPy arrays, exact.

Arrays ``markers (T, M, 3)`` float64 metres, ``names (M,)`` unicode strings and ``fps`` (a
0-d float64), readable with ``np.load`` without ``allow_pickle``.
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
        return write_npz(path, {"markers": track.markers,
                                "names": np.array(track.names, dtype=str),
                                "fps": np.array(track.fps, dtype=np.float64)})


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [NpzExporter]
