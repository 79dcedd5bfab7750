"""Renderer plugins: draw a figure (markers and sticks) as an image or as sensor responses."""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

import numpy as np

from framework.interfaces.base import Plugin


class Renderer(Plugin):
    """Draws the stick figure of one frame ``(M, 3)`` as an image ``(H, W)`` in [0, 1]."""

    kind: ClassVar[str] = "renderer"

    @abstractmethod
    def render(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
               azimuth_deg: float) -> np.ndarray:
        """The image of one frame seen from a camera at ``azimuth_deg`` about the vertical."""
