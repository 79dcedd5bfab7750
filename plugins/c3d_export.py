"""Exporter ``c3d``: a marker track as a C3D file, the motion-capture labs' format.

Through ezc3d: ``POINT:UNITS "mm"``, positions in millimetres as float32 (``POINT:SCALE
-1``), ``POINT:RATE fps``, ``POINT:LABELS`` the names. A marker missing in a frame (any
coordinate NaN) is written the C3D way, zero coordinates and a negative residual (the float
-1.0 in the fourth word, as Vicon and Qualisys write it), which readers (ezc3d,
:mod:`bayesmotion.plugins.c3d`) give back as NaN. float32 keeps 24 bits, so a coordinate
``x`` metres comes back within ``|x| * 2**-24`` metres (6e-8 m at 1 m). A marker really at
the exact origin (0, 0, 0) is indistinguishable from the all-zero gap many systems write and
is read back as missing. ``fps`` is stored as float32 too (29.97 reads back as 29.9699993).
Labels must be ASCII (at most 255 characters; past the 255th marker they go to
``POINT:LABELS2``...), and a file holds at most 65535 frames: what C3D cannot hold is a
:class:`ConfigError`, so that another format can be chosen.

The file is written atomically (a temporary file in the same folder, then a rename).
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from bayesmotion import ConfigError, Exporter, MarkerTrack, hookimpl
from bayesmotion.outputs.atomic import atomic_path_write

#: Millimetres per metre: C3D files are written in mm, the common lab unit.
C3D_UNITS = "mm"
C3D_SCALE = 1000.0


def _c3d_labels(names: tuple[str, ...]) -> list[str]:
    """C3D labels: ASCII, no outer spaces (readers strip them), at most 255 characters;
    ezc3d puts labels past the 255th in POINT:LABELS2, ... ; POINT:USED is a signed
    16-bit count."""
    for name in names:
        if not name.isascii() or name != name.strip() or len(name) > 255:
            raise ConfigError("export.path", f"C3D marker labels must be ASCII, without "
                                             f"leading or trailing spaces, at most 255 "
                                             f"characters; got {name!r}")
    if len(names) > 32767:
        raise ConfigError("export.path", f"a C3D file holds at most 32767 markers, "
                                         f"got {len(names)}")
    return list(names)


def write_c3d(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float
              ) -> Path:
    """Write ``markers (T, M, 3)`` (metres) as a C3D file in millimetres at ``path``
    through ezc3d (atomically), labelled ``names``, at ``fps``; a missing marker is a point
    with residual -1, as C3D marks it. Returns the path."""
    try:
        import ezc3d
    except ImportError:
        raise ConfigError("export.path", "writing .c3d needs ezc3d, which is not installed: "
                                         "pip install ezc3d") from None

    labels = _c3d_labels(names)
    n_frames, n_markers = markers.shape[:2]
    if n_frames > 65535:
        # ezc3d writes POINT:FRAMES as a 16-bit count: longer files would be cut on reading.
        raise ConfigError("export.path", f"a C3D file counts at most 65535 frames, got "
                                         f"{n_frames}; write .npz or .csv, or split it")
    if not (np.isfinite(fps) and 0 < fps < float(np.finfo(np.float32).max)):
        # POINT:RATE is a float32: a rate beyond it would be written as inf
        raise ConfigError("export.path", f"a C3D file's rate is a float32: {fps:g} fps does "
                                         f"not fit")
    millimetres = markers * C3D_SCALE
    if np.nanmax(np.abs(millimetres), initial=0.0) >= np.finfo(np.float32).max:
        raise ConfigError("export.path", "markers too large for a float32 C3D file")
    missing = np.isnan(millimetres).any(axis=2)                          # (T, M)
    points = np.ones((4, n_markers, n_frames))
    points[:3] = np.where(missing[..., None], 0.0, millimetres).transpose(2, 1, 0)
    residuals = np.where(missing, -1.0, 0.0).T[None]                     # (1, M, T)

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([fps])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    c3d.add_parameter("POINT", "UNITS", C3D_UNITS)
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"]["residuals"] = residuals
    return atomic_path_write(path, lambda temporary: c3d.write(str(temporary)), ".c3d")



class C3dExporter(Exporter):
    name: ClassVar[str] = "c3d"
    extension: ClassVar[str] = ".c3d"
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        return write_c3d(path, track.markers, track.names, track.fps)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [C3dExporter]
