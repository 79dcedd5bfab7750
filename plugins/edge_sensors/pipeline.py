"""The paper's image pipeline (section 4): image -> edge-sensor responses, with OpenCV.

Per frame: the gradient magnitude (Sobel), divided by a blurred average of itself (local
contrast normalisation: an edge counts by how it stands out from its neighbourhood, not by
its absolute contrast, so lighting and clothing matter less), blurred, and sampled at the
centres of an ``columns x rows`` sensor grid (paper: 10 x 8). The same pipeline serves real
video and rendered frames, so a prediction model can be checked against rendered truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.errors import ObservationError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces.renderer import SensorGrid


@dataclass(frozen=True)
class PipelineOptions:
    """``blur_px``: standard deviation of the final blur (pixels); ``contrast_blur_px``:
    of the local-contrast average; ``contrast_floor``: added to the average, as a fraction of
    the frame's largest gradient, so flat regions do not divide by zero."""

    blur_px: float = 4.0
    contrast_blur_px: float = 12.0
    contrast_floor: float = 0.05


def check_frames(frames: np.ndarray, grid: SensorGrid, what: str = "frames") -> np.ndarray:
    """Frames as ``(T, H, W)`` float64, refusing what no sensor grid can be read from."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim == 2:
        frames = frames[None]
    if frames.ndim != 3:
        raise ObservationError(f"{what}: expected grey frames (T, H, W), got shape "
                               f"{frames.shape}")
    t, h, w = frames.shape
    if t == 0 or h == 0 or w == 0:
        raise ObservationError(f"{what}: frames of zero size {frames.shape}")
    if h < grid.rows or w < grid.columns:
        raise ObservationError(f"{what}: the image ({w} x {h} pixels) is smaller than the "
                               f"sensor grid ({grid.columns} x {grid.rows})")
    if not np.all(np.isfinite(frames)):
        raise ObservationError(f"{what}: frames contain NaN or infinite pixels")
    return frames


def edge_map(frame: np.ndarray, options: PipelineOptions) -> np.ndarray:
    """The contrast-normalised, blurred gradient magnitude of one frame ``(H, W)``."""
    import cv2

    gx = cv2.Sobel(frame, cv2.CV_64F, 1, 0, ksize=3) / 8.0     # per pixel, like np.gradient
    gy = cv2.Sobel(frame, cv2.CV_64F, 0, 1, ksize=3) / 8.0
    magnitude = np.sqrt(gx * gx + gy * gy)
    top = float(magnitude.max())
    if top == 0.0:
        return np.zeros_like(frame)
    contrast = cv2.GaussianBlur(magnitude, (0, 0), options.contrast_blur_px,
                                borderType=cv2.BORDER_REFLECT)
    normalised = magnitude / (contrast + options.contrast_floor * top)
    return cv2.GaussianBlur(normalised, (0, 0), options.blur_px, borderType=cv2.BORDER_REFLECT)


def sample(image: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image (H, W)`` at pixel ``centres (S, 2)`` (column, row)."""
    import cv2

    coords = centres.astype(np.float32)
    return cv2.remap(image.astype(np.float32), coords[:, 0:1], coords[:, 1:2],
                     interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)[:, 0].astype(np.float64)


def sensor_responses(frames: np.ndarray, grid: SensorGrid, options: PipelineOptions,
                     what: str = "frames") -> np.ndarray:
    """Edge-sensor responses ``(T, grid.size)`` of grey frames ``(T, H, W)``."""
    frames = check_frames(frames, grid, what)
    h, w = frames.shape[1:]
    centres = grid.centres(ImageCamera(width=w, height=h))
    return np.stack([sample(edge_map(frame, options), centres) for frame in frames])
