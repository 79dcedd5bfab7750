"""The ``c3d`` source: labelled marker trajectories from C3D motion-capture files.

Each ``.c3d`` file is one sequence. Its 3-D points (``POINT:LABELS``, ``POINT:LABELS2``...)
become the markers, converted from the file's ``POINT:UNITS`` to metres and to the
project's axes; ``POINT:RATE`` is the file's frame rate. A point not seen in a frame (a
negative residual, or the all-zero coordinates many systems write for a gap) is NaN, which
the rest of the framework treats as missing. C3D has no skeleton, so there are no sticks.

Files are read with ezc3d, after :mod:`bayesmotion.plugins.c3d.structure` has checked them: a
corrupt file is a :class:`DataError` naming it, never a crash or a hang.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bayesmotion.data.axes import y_up_to_z_up
from bayesmotion.data.file_source import FileSource, FileSourceConfig, ParsedMotion
from bayesmotion.data.units import UNITS_TO_METRES, metres_per
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.c3d.structure import check_structure

log = logging.getLogger(__name__)


UP_AXES = ("z", "y")

#: Changes whenever :meth:`C3dSource.read_file` would give different arrays for the same
#: file and options, so that cached parses of an older reader are not reused.
READER_VERSION = 1


def units_scale(units: str) -> float | None:
    """Metres per unit of a ``POINT:UNITS`` string; None if unknown."""
    return metres_per(units)


@dataclass
class C3dConfig(FileSourceConfig):
    """Options of the ``c3d`` source.

    Attributes:
        up_axis: the file's up axis: "z" (the lab's z is up, as in most C3D files; the
            lab's x and y are kept as the project's x and y) or "y" (a y-up lab, turned
            with :func:`bayesmotion.data.axes.y_up_to_z_up`).
        labels: keep only these markers, in this order (so that files with their points in
            different orders give the same markers); empty keeps all, in the file's order.
        scale: file units to metres; null takes it from the file's ``POINT:UNITS`` (mm,
            cm, m, in, ft...).
    """

    up_axis: str = "z"
    labels: list[str] = field(default_factory=list)


class C3dSource(FileSource):
    """Marker trajectories from C3D files (one file per sequence)."""

    name: ClassVar[str] = "c3d"
    Config: ClassVar[type] = C3dConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers"})
    file_extensions: ClassVar[tuple[str, ...]] = (".c3d",)

    def _up_axis(self) -> str:
        up = str(getattr(self.config, "up_axis", "z")).strip().lower()
        if up not in UP_AXES:
            raise ConfigError("source.up_axis", f"'{self.config.up_axis}' is not an up axis; "
                                                f"use one of: {', '.join(UP_AXES)}")
        return up

    def _scale(self) -> float | None:
        scale = getattr(self.config, "scale", None)
        if scale is None:
            return None
        try:
            scale = float(scale)
        except (TypeError, ValueError):
            raise ConfigError("source.scale", f"'{scale}' is not a number") from None
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError("source.scale", f"must be a positive number (metres per file "
                                              f"unit), got {scale}")
        return scale

    def _labels(self) -> list[str]:
        labels = [str(label) for label in (getattr(self.config, "labels", None) or [])]
        repeated = sorted({label for label in labels if labels.count(label) > 1})
        if repeated:
            raise ConfigError("source.labels", f"repeated label(s): {', '.join(repeated)}")
        return labels

    def cache_options(self, path: Path | None = None) -> dict[str, Any]:
        return {"scale": self._scale(), "labels": self._labels(), "up_axis": self._up_axis(),
                "reader": READER_VERSION}

    def read_file(self, path: Path) -> ParsedMotion:
        """One C3D file's labelled markers in metres, project axes, NaN for gaps."""
        path = Path(path)
        up_axis, scale, wanted = self._up_axis(), self._scale(), self._labels()
        structure = check_structure(path)
        c3d = _read_ezc3d(path)
        try:
            point = c3d["parameters"]["POINT"]
            labels: list[str] = []
            suffix, index = "", 1
            while f"LABELS{suffix}" in point:
                labels.extend(str(v).strip() for v in point[f"LABELS{suffix}"]["value"])
                index += 1
                suffix = str(index)
            units_values = point["UNITS"]["value"] if "UNITS" in point else []
            units = str(units_values[0]).strip() if len(units_values) else ""
            rate_values = np.asarray(point["RATE"]["value"], dtype=np.float64).ravel()
            points = np.asarray(c3d["data"]["points"], dtype=np.float64)
            residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)
        except (KeyError, IndexError, TypeError, ValueError) as error:
            raise DataError(path, f"unexpected C3D content: {error}") from None

        if points.ndim != 3 or points.shape[0] < 3 or points.shape[2] == 0:
            raise DataError(path, f"no point data (points array {points.shape})")
        n_points, n_frames = points.shape[1], points.shape[2]
        if n_points != structure.n_points or n_frames > structure.n_frames:
            raise DataError(path, f"ezc3d read {n_points} points x {n_frames} frames where "
                                  f"the file declares {structure.n_points} x "
                                  f"{structure.n_frames}")
        if len(labels) < n_points:
            raise DataError(path, f"{n_points} points but only {len(labels)} labels")
        labels = labels[:n_points]
        fps = float(rate_values[0]) if rate_values.size else 0.0
        if not (math.isfinite(fps) and fps > 0):
            raise DataError(path, f"POINT:RATE is {fps}; a frame rate must be positive")

        if scale is None:
            scale = units_scale(units)
            if scale is None:
                raise DataError(path, f"unknown POINT:UNITS '{units}'; known: "
                                      f"{', '.join(sorted(set(UNITS_TO_METRES)))}; or set "
                                      f"source.scale (metres per file unit)")

        if wanted:
            unknown = [label for label in wanted if label not in labels]
            if unknown:
                raise ConfigError("source.labels", f"{path.name} has no marker(s) "
                                                   f"{', '.join(unknown)}; its labels: "
                                                   f"{', '.join(labels)}")
            ambiguous = [label for label in wanted if labels.count(label) > 1]
            if ambiguous:
                raise DataError(path, f"label(s) {', '.join(ambiguous)} name more than one "
                                      f"point")
            columns = [labels.index(label) for label in wanted]
        else:
            columns = list(range(n_points))

        positions = points[:3, columns, :].transpose(2, 1, 0)          # (T, M, 3)
        if residuals.shape == (1, n_points, n_frames):
            gone = residuals[0][columns].T < 0                          # (T, M)
        else:
            gone = np.zeros(positions.shape[:2], dtype=bool)
        gone |= ~np.isfinite(positions).all(axis=2)
        gone |= (positions == 0.0).all(axis=2)
        positions = positions * scale
        gone |= ~np.isfinite(positions).all(axis=2)                    # overflowed scale
        positions[gone] = np.nan
        if up_axis == "y":
            positions = y_up_to_z_up(positions)
        names = tuple(labels[i] for i in columns)
        log.debug("%s: %d markers x %d frames at %g fps, units %r, %d gaps", path,
                  len(names), n_frames, fps, units, int(gone.sum()))
        return ParsedMotion(positions, names, fps, (), units)


def _read_ezc3d(path: Path):
    """ezc3d's parse of a checked file; any failure of ezc3d is a DataError."""
    try:
        import ezc3d
    except ImportError:
        raise ConfigError("source", "the c3d source reads C3D files with ezc3d, which is "
                                    "not installed: pip install ezc3d") from None
    try:
        return ezc3d.c3d(str(path))
    except MemoryError as error:
        raise DataError(path, "ezc3d ran out of memory reading the file") from error
    except Exception as error:  # ezc3d's C++ exceptions arrive as many Python types
        raise DataError(path, f"ezc3d cannot read it ({type(error).__name__}: "
                              f"{error})") from error
