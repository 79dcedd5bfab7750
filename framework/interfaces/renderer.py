"""Renderer plugins: draw a figure (markers and sticks) as images or as sensor responses.

Two jobs, declared as capabilities:

``"images"``
    :meth:`Renderer.render` draws frames as grey images in [0, 1], what a camera would see
    (pyrender draws the figure as cylinders by OpenGL). The edge-sensor observation turns
    such images into sensor responses with the same pipeline it applies to real video.
``"sensors"``
    :meth:`Renderer.responses` predicts the edge-sensor responses of frames directly (the
    analytic blur of the sticks), what the edge-sensor observation uses as ``f(x)`` in
    paper Eq. 7; with ``"gradient"`` it also gives their Jacobian, with ``"casadi"`` a
    CasADi form (the protocols of :mod:`bayesmotion.inference.forms`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces.base import Plugin


@dataclass(frozen=True)
class SensorGrid:
    """``columns x rows`` sensors over the image (the paper's 10 x 8), each at the centre of
    its cell: sensor ``(i, j)`` (row i, column j) sits at pixel
    ``((j + 0.5) W / columns - 0.5, (i + 0.5) H / rows - 0.5)``. Responses are ordered row
    by row, ``R = rows * columns`` per frame."""

    columns: int = 10
    rows: int = 8

    def centres(self, camera: ImageCamera) -> np.ndarray:
        """Pixel coordinates ``(rows * columns, 2)`` (column, row) of the sensors."""
        u = (np.arange(self.columns) + 0.5) * camera.width / self.columns - 0.5
        v = (np.arange(self.rows) + 0.5) * camera.height / self.rows - 0.5
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu.ravel(), vv.ravel()], axis=1)

    @property
    def size(self) -> int:
        return self.columns * self.rows


class Renderer(Plugin):
    """Draws the stick figure of frames ``(T, M, 3)`` seen by an :class:`ImageCamera`."""

    kind: ClassVar[str] = "renderer"

    def render(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
               camera: ImageCamera) -> np.ndarray:
        """Grey images ``(T, H, W)`` in [0, 1] of frames ``(T, M, 3)``; renderers that
        declare ``"images"`` provide it."""
        raise NotImplementedError(f"renderer '{self.name}' draws no images")

    def responses(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
                  camera: ImageCamera, grid: SensorGrid) -> np.ndarray:
        """Predicted sensor responses ``(T, grid.size)`` of frames ``(T, M, 3)``; renderers
        that declare ``"sensors"`` provide it."""
        raise NotImplementedError(f"renderer '{self.name}' predicts no sensor responses")
