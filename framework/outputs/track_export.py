"""Writing a marker track in a file format, the exporter chosen by the file's extension.

The formats are exporter plugins (:class:`bayesmotion.Exporter`): the built-ins write
``.npz``, ``.csv`` and ``.c3d`` (the marker track) and ``.bvh`` (the fitted body); a third
party adds one with one class. A run writes its sequences with the exporters of
``outputs.formats``; :func:`write_markers` is the same for a script or
``bayesmotion-data convert``: the installed exporter of the path's extension.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Sequence

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.interfaces import Exporter, MarkerTrack


@functools.lru_cache(maxsize=1)
def _installed():
    """The installed plugins, discovered once for the scripts' convenience functions."""
    from bayesmotion.plugin_manager import discover

    return discover()


def exporters_by_extension(registry=None) -> dict[str, type[Exporter]]:
    """``extension -> exporter class`` of the installed exporters that write marker tracks."""
    registry = registry or _installed()
    found = {}
    for name in registry.names("exporter"):
        cls = registry.get("exporter", name)
        if "markers" in cls.capabilities:
            found[cls.extension] = cls
    return found


def write_track(path: Path | str, track: MarkerTrack, registry=None) -> Path:
    """Write ``track`` with the installed exporter of ``path``'s extension
    (case-insensitive); an extension no exporter writes is a :class:`ConfigError` listing
    those that are. Returns the path written; the write is atomic."""
    path = Path(path)
    exporters = exporters_by_extension(registry)
    suffix = path.suffix.lower()
    if suffix not in exporters:
        raise ConfigError("export.path", f"cannot write '{path.name}': unknown extension "
                                         f"'{path.suffix}'; supported: "
                                         f"{', '.join(sorted(exporters))}")
    return exporters[suffix]().write(path, track)


def write_markers(path: Path | str, markers: np.ndarray, names: Sequence[str], fps: float,
                  registry=None) -> Path:
    """Write ``markers (T, M, 3)`` (metres, NaN = missing) named ``names`` at ``fps``, in
    the format of ``path``'s extension (:func:`write_track`). Bad markers, names or fps
    are a ``ValueError`` (:class:`bayesmotion.MarkerTrack`)."""
    return write_track(path, MarkerTrack(markers, names, fps), registry)
