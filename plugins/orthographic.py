"""Observation ``orthographic``: the paper's simplified rendering domain.

Every marker is seen orthographically by a camera at ``azimuth_deg`` about the vertical:
its two image-plane coordinates (along the camera's right axis, and up) are kept, its depth
dropped, and independent Gaussian noise is added. With ``P`` the matrix that does this for
every marker of every frame of a segment, ``y = P x + e`` (docs/math.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from bayesmotion import (
    ConfigError,
    Observation,
    ObservationBatch,
    PluginConfig,
    SegmentLayout,
    camera_axes,
    hookimpl,
    number,
    projection_matrix,
)


@dataclass
class OrthographicConfig(PluginConfig):
    # Camera azimuth about the vertical: 0 looks along +y; 90 looks along -x.
    azimuth_deg: float = number(0.0, ge=-360, le=360)
    # Standard deviation of the image noise, metres.
    noise_std: float = number(0.005, ge=1e-9, le=1e3)
    # Per-marker standard deviations overriding noise_std, by marker name.
    marker_noise_std: dict[str, float] = number(default_factory=dict, ge=1e-9, le=1e3)
    # Markers never observed (their rows are removed from P and y).
    missing_markers: list[str] = field(default_factory=list)
    # Probability that a marker is missing in a frame, independently (occlusion).
    missing_fraction: float = number(0.0, ge=0, lt=1)


class OrthographicObservation(Observation):
    """Orthographic projection of every marker with i.i.d. (or per-marker) Gaussian noise.

    Observed values are ordered frame, marker, then (image x, image z): R = L * M * 2.
    """

    name: ClassVar[str] = "orthographic"
    Config: ClassVar[type] = OrthographicConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"linear", "gaussian_noise", "gradient", "casadi"})

    def _check(self, layout: SegmentLayout) -> None:
        """The markers the options name must be the layout's (the numbers were checked
        against their declared bounds when the model was made)."""
        cfg = self.config
        for key, names in (("observation.missing_markers", cfg.missing_markers),
                           ("observation.marker_noise_std", list(cfg.marker_noise_std))):
            unknown = [n for n in names if n not in layout.marker_names]
            if unknown:
                raise ConfigError(key, f"unknown marker(s) {unknown}; the markers are "
                                       f"{', '.join(layout.marker_names)}")

    def matrix(self, layout: SegmentLayout) -> np.ndarray:
        return projection_matrix(layout.n_frames * layout.n_markers, self.config.azimuth_deg)

    def view_direction(self) -> np.ndarray:
        return camera_axes(self.config.azimuth_deg)[1]

    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        self._check(layout)
        per_marker = np.array([self.config.marker_noise_std.get(name, self.config.noise_std)
                               for name in layout.marker_names], dtype=np.float64)
        return np.tile(np.repeat(per_marker, 2), layout.n_frames)

    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        frames = layout.unflatten(segments)
        right, _, up = camera_axes(self.config.azimuth_deg)
        image = np.stack([frames @ right, frames @ up], axis=-1)     # (N, L, M, 2)
        return image.reshape(image.shape[0], -1)

    def observed_mask(self, n_segments: int, layout: SegmentLayout,
                      rng: np.random.Generator) -> np.ndarray:
        """``(N, R)`` True where a value is observed, from the missing-marker options."""
        seen = np.ones((n_segments, layout.n_frames, layout.n_markers), dtype=bool)
        for name in self.config.missing_markers:
            seen[:, :, layout.marker_names.index(name)] = False
        if self.config.missing_fraction > 0:
            seen &= rng.random(seen.shape) >= self.config.missing_fraction
        return np.repeat(seen, 2, axis=-1).reshape(n_segments, -1)

    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        std = self.noise_std(layout)
        clean = self.predict(segments, layout)
        values = clean + rng.standard_normal(clean.shape) * std
        mask = self.observed_mask(len(values), layout, rng) & np.isfinite(clean)
        values[~mask] = np.nan
        return ObservationBatch(values, mask)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [OrthographicObservation]
