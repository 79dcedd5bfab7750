"""The data every source produces: clips of 3-D marker trajectories."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Clip:
    """One motion-capture sequence as marker positions.

    Attributes:
        name: the sequence's name, unique within a source (used for train/test splits).
        markers: ``(T, M, 3)`` float64 positions in metres, project axes (x right, y depth
            away from the camera, z up). NaN marks a marker not seen in a frame.
        fps: frames per second of ``markers``.
        marker_names: the M marker names, in the order of axis 1.
        sticks: pairs of marker indices joined when the figure is drawn.
        origin: where the clip came from (a file path or a package resource), for messages.
    """

    name: str
    markers: np.ndarray
    fps: float
    marker_names: tuple[str, ...]
    sticks: tuple[tuple[int, int], ...] = ()
    origin: str = ""
    metadata: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        markers = np.asarray(self.markers, dtype=np.float64)
        if markers.ndim != 3 or markers.shape[2] != 3:
            raise ValueError(f"clip '{self.name}': markers must be (T, M, 3), got {markers.shape}")
        if markers.shape[1] != len(self.marker_names):
            raise ValueError(
                f"clip '{self.name}': {markers.shape[1]} markers but "
                f"{len(self.marker_names)} marker names")
        for a, b in self.sticks:
            if not (0 <= a < markers.shape[1] and 0 <= b < markers.shape[1]):
                raise ValueError(f"clip '{self.name}': stick ({a}, {b}) names a missing marker")
        if not self.fps > 0:
            raise ValueError(f"clip '{self.name}': fps must be positive, got {self.fps}")
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "marker_names", tuple(self.marker_names))
        object.__setattr__(self, "sticks", tuple(tuple(s) for s in self.sticks))

    @property
    def n_frames(self) -> int:
        return int(self.markers.shape[0])

    @property
    def n_markers(self) -> int:
        return int(self.markers.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps
