"""The image camera shared by renderers and image observations.

An orthographic camera turned ``azimuth_deg`` about the vertical (the marker observation's
camera, :func:`camera_axes`) plus the image it makes: a size in pixels and the world-to-pixel
scale and centre. Renderers draw with it and the edge-sensor observation predicts with it,
so a drawn frame and a predicted response agree on where every marker lands.

Pixels follow the image convention (docs/architecture.md, "Conventions"): column ``u`` to the
right, row ``v`` down from the top; pixel centres at integer coordinates, so the image spans
``u`` in ``[-0.5, width - 0.5]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from bayesmotion.errors import ConfigError


def camera_axes(azimuth_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, depth, up) unit vectors of a camera turned ``azimuth_deg`` about +z.

    Azimuth 0 looks along +y (right is +x); 90 looks along -x.
    """
    a = np.deg2rad(azimuth_deg)
    right = np.array([np.cos(a), np.sin(a), 0.0])
    depth = np.array([-np.sin(a), np.cos(a), 0.0])
    return right, depth, np.array([0.0, 0.0, 1.0])


@functools.lru_cache(maxsize=32)
def projection_matrix(n_points: int, azimuth_deg: float) -> np.ndarray:
    """``P (2 n, 3 n)``: the image-plane x and z of each of n points seen orthographically
    from ``azimuth_deg`` (every observation of markers that drops depth uses it); cached
    (iterative solvers ask for it at every step), and read-only so no caller can change the
    cached copy."""
    right, _, up = camera_axes(azimuth_deg)
    matrix = np.kron(np.eye(n_points), np.stack([right, up]))
    matrix.setflags(write=False)
    return matrix


@dataclass(frozen=True)
class ImageCamera:
    """An orthographic camera and its image.

    ``centre`` is the point of the image plane (camera-right coordinate, height; metres)
    that lands on the image centre; ``pixels_per_metre`` the scale.
    """

    azimuth_deg: float = 0.0
    width: int = 160
    height: int = 128
    pixels_per_metre: float = 50.0
    centre: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            value = getattr(self, key)
            if int(value) != value or value < 1:
                raise ConfigError(f"camera.{key}", f"must be a positive number of pixels, "
                                                   f"got {value}")
        if not (np.isfinite(self.pixels_per_metre) and self.pixels_per_metre > 0):
            raise ConfigError("camera.pixels_per_metre",
                              f"must be a positive number, got {self.pixels_per_metre}")

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return camera_axes(self.azimuth_deg)

    @property
    def view_direction(self) -> np.ndarray:
        return self.axes[1]

    def image_plane(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` to image-plane metres ``(..., 2)``: (right, up)."""
        right, _, up = self.axes
        points = np.asarray(points, dtype=np.float64)
        return np.stack([points @ right, points @ up], axis=-1)

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` to pixel coordinates ``(..., 2)``: (column, row)."""
        plane = self.image_plane(points)
        return self.plane_to_pixels(plane)

    def plane_to_pixels(self, plane: np.ndarray) -> np.ndarray:
        """Image-plane metres ``(..., 2)`` to pixels ``(..., 2)`` (column, row)."""
        plane = np.asarray(plane, dtype=np.float64)
        u = (self.width - 1) / 2.0 + (plane[..., 0] - self.centre[0]) * self.pixels_per_metre
        v = (self.height - 1) / 2.0 - (plane[..., 1] - self.centre[1]) * self.pixels_per_metre
        return np.stack([u, v], axis=-1)

    def pixels_to_plane(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels ``(..., 2)`` (column, row from the top) to image-plane metres ``(..., 2)``
        (right, up): the inverse of :meth:`plane_to_pixels`, for the user's clicks."""
        pixels = np.asarray(pixels, dtype=np.float64)
        x = self.centre[0] + (pixels[..., 0] - (self.width - 1) / 2.0) / self.pixels_per_metre
        z = self.centre[1] - (pixels[..., 1] - (self.height - 1) / 2.0) / self.pixels_per_metre
        return np.stack([x, z], axis=-1)

    def pixel_matrix(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A (2, 3), b (2,))`` with ``pixels = A @ point + b``: the map is affine, which
        the analytic renderer's Jacobian and CasADi form use."""
        right, _, up = self.axes
        s = self.pixels_per_metre
        a = np.stack([s * right, -s * up])
        b = np.array([(self.width - 1) / 2.0 - s * self.centre[0],
                      (self.height - 1) / 2.0 + s * self.centre[1]])
        return a, b

    @classmethod
    def framing(cls, markers: np.ndarray, azimuth_deg: float, width: int, height: int,
                margin: float = 0.1) -> "ImageCamera":
        """The camera that fits every finite marker of ``markers (..., 3)`` in the image with
        ``margin`` (a fraction of the image) to spare on every side."""
        plane = camera_axes(azimuth_deg)
        points = np.asarray(markers, dtype=np.float64).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        if not len(points):
            raise ValueError("no finite marker to frame")
        x, z = points @ plane[0], points @ plane[2]
        span_x = max(float(x.max() - x.min()), 1e-3)
        span_z = max(float(z.max() - z.min()), 1e-3)
        usable = 1.0 - 2.0 * margin
        scale = min(usable * (width - 1) / span_x, usable * (height - 1) / span_z)
        return cls(float(azimuth_deg), int(width), int(height), float(scale),
                   (float(x.min() + x.max()) / 2.0, float(z.min() + z.max()) / 2.0))
