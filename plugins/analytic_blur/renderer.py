"""Renderer ``analytic_blur``: the stick figure as Gaussian-blurred line segments, in closed
form (docs/math.md, "Edge sensors").

What the edge-sensor observation predicts as ``f(x)`` in paper Eq. 7: every stick drawn with
a fixed edge strength per pixel of length, blurred by a Gaussian of ``blur_px`` pixels and
sampled at the sensor centres. Being closed form it is exact, differentiable (analytic
Jacobian, CasADi expression) and fast over thousands of frames; the formulas and their
numerics are in :mod:`bayesmotion.plugins.analytic_blur.model`.

Markers go to pixels through the :class:`ImageCamera`, an affine map
``pixels = A @ point + b``, so the Jacobian in metres is the pixel Jacobian times ``A``.
Markers that are NaN (missing) remove the sticks that touch them: those sticks contribute
nothing to the responses, the images or the Jacobian.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from bayesmotion.config.checks import number
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import PluginConfig, Renderer, SensorGrid
from bayesmotion.plugins.analytic_blur import model

log = logging.getLogger(__name__)

Sticks = tuple[tuple[int, int], ...]


@dataclass
class AnalyticBlurConfig(PluginConfig):
    # Standard deviation of the Gaussian blur of the edge map, pixels.
    blur_px: float = number(8.0, gt=0, le=1000)
    # Edge strength per pixel of stick length (the response scale).
    edge_strength: float = number(1.0, gt=0, le=1e9)


def as_frames(markers: np.ndarray) -> np.ndarray:
    """Markers as ``(T, M, 3)`` float64; a single frame ``(M, 3)`` becomes ``(1, M, 3)``."""
    markers = np.asarray(markers, dtype=np.float64)
    if markers.ndim == 2 and markers.shape[1] == 3:
        markers = markers[None]
    if markers.ndim != 3 or markers.shape[2] != 3:
        raise ValueError(f"markers must be (frames, markers, 3) or (markers, 3), got shape "
                         f"{markers.shape}")
    return markers


class AnalyticBlurRenderer(Renderer):
    """Sensor responses, their Jacobian and CasADi form, and images, of Gaussian-blurred
    sticks (see the module docstring)."""

    name: ClassVar[str] = "analytic_blur"
    Config: ClassVar[type] = AnalyticBlurConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"sensors", "images", "gradient", "casadi"})

    def _params(self) -> tuple[float, float]:
        """``(blur_px, edge_strength)``, positive and finite (their declared bounds)."""
        return float(self.config.blur_px), float(self.config.edge_strength)

    @property
    def peak(self) -> float:
        """Response on the line of an infinitely long stick, ``s / (sqrt(2 pi) sigma)``: the
        largest one stick can give, which :meth:`render` divides by."""
        sigma, strength = self._params()
        return strength / (math.sqrt(2.0 * math.pi) * sigma)

    def responses(self, markers: np.ndarray, sticks: Sticks, camera: ImageCamera,
                  grid: SensorGrid) -> np.ndarray:
        sigma, strength = self._params()
        frames = as_frames(markers)
        return model.stick_responses(camera.to_pixels(frames), sticks, grid.centres(camera),
                                     sigma, strength)

    def responses_jacobian(self, markers: np.ndarray, sticks: Sticks, camera: ImageCamera,
                           grid: SensorGrid) -> np.ndarray:
        """``(T, grid.size, M * 3)``: the pixel Jacobian chained through ``A`` of
        :meth:`ImageCamera.pixel_matrix` (d pixels / d point)."""
        return self.responses_and_jacobian(markers, sticks, camera, grid)[1]

    def responses_and_jacobian(self, markers: np.ndarray, sticks: Sticks,
                               camera: ImageCamera, grid: SensorGrid
                               ) -> tuple[np.ndarray, np.ndarray]:
        """Both in one pass (:func:`model.stick_responses_and_jacobian`)."""
        sigma, strength = self._params()
        frames = as_frames(markers)
        responses, pixel_jac = model.stick_responses_and_jacobian(
            camera.to_pixels(frames), sticks, grid.centres(camera), sigma, strength)
        a, _ = camera.pixel_matrix()
        jac = pixel_jac @ a                                          # (T, S, M, 3)
        return responses, jac.reshape(jac.shape[0], jac.shape[1], -1)

    def casadi_responses(self, markers: Any, sticks: Sticks, camera: ImageCamera,
                         grid: SensorGrid) -> Any:
        """``(grid.size, 1)`` for one frame's symbolic markers ``(M * 3, 1)``, x, y, z per
        marker (a row vector is accepted too)."""
        import casadi

        sigma, strength = self._params()
        rows, cols = markers.shape
        if 1 not in (rows, cols) or (rows * cols) % 3:
            raise ValueError(f"CasADi markers must be (M*3, 1), x, y, z per marker, got "
                             f"{markers.shape}")
        points = casadi.reshape(markers if cols == 1 else markers.T, 3, rows * cols // 3)
        a, b = camera.pixel_matrix()
        pixels = casadi.DM(a) @ points + casadi.repmat(casadi.DM(b), 1, points.shape[1])
        return model.stick_responses_casadi(pixels.T, sticks, grid.centres(camera), sigma,
                                            strength)

    def render(self, markers: np.ndarray, sticks: Sticks, camera: ImageCamera) -> np.ndarray:
        """``(T, H, W)`` in [0, 1]: the blurred edge map at every pixel centre divided by
        :attr:`peak` and clipped (crossing sticks add up past one stick's peak)."""
        sigma, strength = self._params()
        frames = as_frames(markers)
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                           np.arange(camera.height, dtype=np.float64))
        centres = np.stack([u.ravel(), v.ravel()], axis=1)
        log.debug("rendering %d frames of %d x %d pixels, blur %.3g px", len(frames),
                  camera.width, camera.height, sigma)
        edge = model.stick_responses(camera.to_pixels(frames), sticks, centres, sigma,
                                     strength)
        images = np.clip(edge / self.peak, 0.0, 1.0)
        return images.reshape(len(frames), camera.height, camera.width)
