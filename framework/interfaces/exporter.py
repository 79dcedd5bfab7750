"""Exporter plugins: writing a recovered sequence in a file format other programs read.

``outputs.formats=[...]`` names the exporters a run writes every test sequence with
(``sequences/NAME.EXT``); ``bayesmotion-data convert`` picks one by the output file's
extension. An exporter declares what it writes: ``"markers"`` (the blended marker track)
or ``"body"`` (the cylinder figure fitted to it, which needs ``outputs.figure_fit``).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bayesmotion.interfaces.base import Plugin


@dataclass(frozen=True)
class MarkerTrack:
    """A sequence to export: ``markers (T, M, 3)`` in metres in the project's axes (x
    right, y depth, z up; NaN = a marker not seen in a frame), their ``names``, ``fps``,
    the ``sticks`` joining them (index pairs), the fitted ``body``
    (:class:`bayesmotion.outputs.body_fit.FittedFigure`) when one was fitted, and the
    whole-sequence posterior where the run has one (``posterior_mean`` and
    ``posterior_sigma (T, M, 3)``, ``posterior_covariance (T, 3M, 3M)`` when asked for;
    :mod:`bayesmotion.inference.sequence_posterior`): exporters whose format has no place
    for it leave it out.

    Checked on construction (``ValueError``): the shape, one non-empty distinct name per
    marker, no infinite coordinate, a positive finite frame rate, the posterior's shapes
    and no negative deviation."""

    markers: np.ndarray
    names: tuple[str, ...]
    fps: float
    sticks: tuple[tuple[int, int], ...] = ()
    body: Any = None
    posterior_mean: np.ndarray | None = None
    posterior_sigma: np.ndarray | None = None
    posterior_covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        markers = np.asarray(self.markers, dtype=np.float64)
        if markers.ndim != 3 or markers.shape[2] != 3:
            raise ValueError(f"markers must be (T, M, 3), got shape {markers.shape}")
        if isinstance(self.names, str):
            raise ValueError("names must be a sequence of marker names, not one string")
        names = tuple(self.names)
        if len(names) != markers.shape[1]:
            raise ValueError(f"{markers.shape[1]} markers but {len(names)} names")
        for name in names:
            if not isinstance(name, str) or not name.strip():
                raise ValueError(f"marker names must be non-empty strings, got {name!r}")
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"marker names must differ; repeated: {', '.join(duplicates)}")
        if np.isinf(markers).any():
            raise ValueError("markers hold an infinite value; only NaN (a missing marker) "
                             "may be non-finite")
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise ValueError(f"fps must be a positive number, got {self.fps!r}") from None
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number, got {fps}")
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "fps", fps)
        self._check_posterior()

    def _check_posterior(self) -> None:
        n_coords = self.markers.shape[1] * 3
        shapes = {"posterior_mean": self.markers.shape, "posterior_sigma": self.markers.shape,
                  "posterior_covariance": (len(self.markers), n_coords, n_coords)}
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"{name} must be {shape} for {self.markers.shape[0]} frames "
                                 f"of {self.markers.shape[1]} markers, got {value.shape}")
            if np.isinf(value).any():
                raise ValueError(f"{name} holds an infinite value")
            object.__setattr__(self, name, value)
        if self.posterior_sigma is not None and (self.posterior_sigma < 0).any():
            raise ValueError("posterior_sigma holds a negative standard deviation")


class Exporter(Plugin):
    """Writes a :class:`MarkerTrack` as one file of its format.

    Class attribute ``extension``: the file name extension it writes, lower case with the
    dot (``".c3d"``), unique among the installed exporters.
    """

    kind: ClassVar[str] = "exporter"
    extension: ClassVar[str] = ""

    @abstractmethod
    def write(self, path: Path, track: MarkerTrack) -> Path:
        """Write ``track`` to ``path`` atomically (a failure leaves no partial file, and
        nothing the path held before is lost); return the path written."""
