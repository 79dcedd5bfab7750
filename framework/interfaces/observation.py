"""Observation plugins: how 3-D motion turns into what a camera sees."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from framework.errors import ObservationError
from framework.interfaces.base import Plugin
from framework.segments import SegmentLayout


@dataclass(frozen=True)
class ObservationBatch:
    """Observations of N segments, R values each.

    ``values (N, R)``: the observed numbers, NaN where nothing was observed;
    ``mask (N, R)``: True where a value was observed. Solvers use only masked-in values.
    """

    values: np.ndarray
    mask: np.ndarray

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        mask = np.asarray(self.mask, dtype=bool)
        if values.ndim != 2 or mask.shape != values.shape:
            raise ObservationError(
                f"observations must be (N, R) with a mask of the same shape, got values "
                f"{values.shape} and mask {mask.shape}")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "mask", mask)

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def validate(self, source: str = "observations") -> None:
        """Refuse NaN or infinite values where the mask claims an observation."""
        bad = self.mask & ~np.isfinite(self.values)
        if bad.any():
            segment, row = (int(i) for i in np.argwhere(bad)[0])
            raise ObservationError(
                f"{source}: {int(bad.sum())} observed value(s) are NaN or infinite (first at "
                f"segment {segment}, row {row}); mark missing values in the mask instead")


class Observation(Plugin):
    """Simulates observations of segments and scores segments against observations.

    Capabilities an observation model may declare: ``"linear"`` (``y = P x + e`` with a
    constant matrix from :meth:`matrix`), ``"gaussian_noise"`` (independent Gaussian noise of
    standard deviation :meth:`noise_std` per row).
    """

    kind: ClassVar[str] = "observation"

    @abstractmethod
    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        """Observations of true segments ``(N, D)``, noise and missing values included."""

    @abstractmethod
    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """Noise-free observations ``(N, R)`` of segments: the model's ``f(x)``."""

    @abstractmethod
    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        """Standard deviation of the noise of each of the R observed values, ``(R,)``."""

    def matrix(self, layout: SegmentLayout) -> np.ndarray:
        """``P (R, D)`` with ``predict(x) = x @ P.T``, for models declaring ``"linear"``."""
        raise NotImplementedError(f"observation '{self.name}' is not linear")

    def view_direction(self) -> np.ndarray | None:
        """The unit 3-vector along the camera's line of sight, if the model has one."""
        return None
