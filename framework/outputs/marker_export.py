"""Writing marker trajectories to a file other programs read, the format chosen by extension.

``write_markers(path, markers, names, fps)`` writes ``markers (T, M, 3)`` in metres (project
axes, NaN = a marker not seen in a frame) as one of:

``.npz``
    arrays ``markers (T, M, 3)`` float64 metres, ``names (M,)`` unicode strings and ``fps``
    (a 0-d float64), readable with ``np.load`` without ``allow_pickle``. Exact.
``.csv``
    a header ``frame,time_s,NAME_x,NAME_y,NAME_z,...`` and one row per frame (``frame``
    from 0, ``time_s = frame / fps``); values in metres written with Python's shortest
    round-trip ``repr``, so reading them back is exact; an empty cell for NaN. Cells are
    quoted by the ``csv`` module where a name needs it.
``.c3d``
    through ezc3d: ``POINT:UNITS "mm"``, positions in millimetres as float32 (``POINT:SCALE
    -1``), ``POINT:RATE fps``, ``POINT:LABELS`` the names. A marker missing in a frame (any
    coordinate NaN) is written the C3D way, zero coordinates and a negative residual (the
    float -1.0 in the fourth word, as Vicon and Qualisys write it), which readers
    (ezc3d, :mod:`bayesmotion.plugins.c3d`) give back as NaN. float32 keeps 24 bits, so a
    coordinate ``x`` metres comes back within ``|x| * 2**-24`` metres (6e-8 m at 1 m). A marker
    really at the exact origin (0, 0, 0) is indistinguishable from the all-zero gap many systems
    write and is read back as missing. ``fps`` is stored as float32 too (29.97 reads back
    as 29.9699993). Labels must be ASCII (at most 255 characters; past the 255th marker
    they go to ``POINT:LABELS2``...), and a file holds at most 65535 frames: what C3D
    cannot hold is a :class:`ConfigError`, so that another format can be chosen.

Every file is written atomically (a temporary file in the same folder, then a rename): a
failed write leaves the previous file, or none, and no temporary file behind.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.outputs.atomic import atomic_path_write, atomic_write, write_npz

#: The file name extensions :func:`write_markers` can write, lower case with the dot.
EXPORT_FORMATS: tuple[str, ...] = (".npz", ".csv", ".c3d")

#: Millimetres per metre: C3D files are written in mm, the common lab unit.
C3D_UNITS = "mm"
C3D_SCALE = 1000.0


def _checked(markers: np.ndarray, names: Sequence[str], fps: float
             ) -> tuple[np.ndarray, tuple[str, ...], float]:
    markers = np.asarray(markers, dtype=np.float64)
    if markers.ndim != 3 or markers.shape[2] != 3:
        raise ValueError(f"markers must be (T, M, 3), got shape {markers.shape}")
    if isinstance(names, str):
        raise ValueError("names must be a sequence of marker names, not one string")
    names = tuple(names)
    if len(names) != markers.shape[1]:
        raise ValueError(f"{markers.shape[1]} markers but {len(names)} names")
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"marker names must be non-empty strings, got {name!r}")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"marker names must differ; repeated: {', '.join(duplicates)}")
    if np.isinf(markers).any():
        raise ValueError("markers hold an infinite value; only NaN (a missing marker) may be "
                         "non-finite")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"fps must be a positive number, got {fps!r}") from None
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    return markers, names, fps


def _write_npz(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float) -> Path:
    return write_npz(path, {"markers": markers, "names": np.array(names, dtype=str),
                            "fps": np.array(fps, dtype=np.float64)})


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))


def _write_csv(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float) -> Path:
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["frame", "time_s"] + [f"{n}_{axis}" for n in names for axis in "xyz"])
    for frame, row in enumerate(markers.reshape(markers.shape[0], -1).tolist()):
        writer.writerow([str(frame), repr(frame / fps)] + [_cell(v) for v in row])
    data = text.getvalue().encode("utf-8")
    return atomic_write(path, lambda stream: stream.write(data))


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


def _write_c3d(path: Path, markers: np.ndarray, names: tuple[str, ...], fps: float) -> Path:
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


_WRITERS = {".npz": _write_npz, ".csv": _write_csv, ".c3d": _write_c3d}


def write_markers(path: Path | str, markers: np.ndarray, names: Sequence[str],
                  fps: float) -> Path:
    """Write ``markers (T, M, 3)`` (metres, NaN = missing) named ``names`` at ``fps``.

    The format follows ``path``'s extension (case-insensitive), one of
    :data:`EXPORT_FORMATS`; an unknown one is a :class:`ConfigError` listing them. Returns
    the path written. The write is atomic.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _WRITERS:
        raise ConfigError("export.path", f"cannot write '{path.name}': unknown extension "
                                         f"'{path.suffix}'; supported: "
                                         f"{', '.join(EXPORT_FORMATS)}")
    markers, names, fps = _checked(markers, names, fps)
    return _WRITERS[suffix](path, markers, names, fps)
