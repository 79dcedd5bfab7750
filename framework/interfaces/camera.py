"""Camera plugins: where a world point lands in an image, in pixels.

An observation of image points (2-D keypoints) predicts through the experiment's camera
(``camera=NAME``): :meth:`Camera.project` and its Jacobian, so any iterative solver can
minimise the reprojection error, whatever the lens. Capabilities a camera may declare:

``"affine"``
    ``pixels = A x + b`` with a constant ``(A, b)`` from :meth:`Camera.affine` once fitted
    (orthographic, weak perspective): an observation through it is linear, and the closed
    form is exact.
``"casadi"``
    :meth:`Camera.casadi_project` gives the projection as a CasADi expression (IPOPT).

A camera may have parameters the detections decide (a weak-perspective camera's scale):
:meth:`Camera.fit` sees the detections and typical 3-D figures before a fold is solved.
Pixels follow the image convention of the whole project: column ``u`` right, row ``v``
down, pixel centres at integer coordinates.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from bayesmotion.interfaces.base import Plugin


@dataclass(frozen=True)
class FigureReference:
    """What a camera may fit its free parameters to: the detections and the training
    figures' typical geometry, both as the observation's image points.

    ``pixels (T, J, 2)``: the detected points, NaN where missing; ``points (F, J, 3)``:
    the same points of training frames (metres, world axes); ``limbs``: pairs of point
    indices joined in the figure (the lengths a fit compares).
    """

    pixels: np.ndarray
    points: np.ndarray
    limbs: tuple[tuple[int, int], ...]


class Camera(Plugin):
    """Projects world points ``(..., 3)`` (metres) to pixels ``(..., 2)`` (column, row)."""

    kind: ClassVar[str] = "camera"

    def fit(self, reference: FigureReference) -> None:
        """Estimate the parameters the detections decide; the default has none."""

    @abstractmethod
    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels ``(..., 2)`` of world points ``(..., 3)``."""

    @abstractmethod
    def project_jacobian(self, points: np.ndarray) -> np.ndarray:
        """``d pixels / d points``: ``(..., 2, 3)``."""

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A (2, 3), b (2,))`` with ``pixels = A x + b``, for cameras declaring
        ``"affine"``."""
        raise NotImplementedError(f"camera '{self.name}' is not affine")

    def casadi_project(self, point: Any) -> Any:
        """The pixels ``(2, 1)`` of one symbolic point ``(3, 1)``, for ``"casadi"``."""
        raise NotImplementedError(f"camera '{self.name}' has no CasADi form")

    @abstractmethod
    def view_direction(self) -> np.ndarray:
        """The unit 3-vector along the camera's optical axis (world axes)."""

    def image_axes(self) -> np.ndarray | None:
        """``(2, 3)``: the world directions of the image's column and row axes, per metre
        before a scale (what a weak-perspective approximation of this camera projects
        along: :mod:`bayesmotion.imaging.weak_perspective`); None where there are none."""
        return None

    def image_size(self) -> tuple[int, int] | None:
        """(width, height) in pixels where the camera knows it (a calibration), else
        None."""
        return None

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The world lines that land on ``pixels (..., 2)``: origins ``(..., 3)`` and unit
        directions ``(..., 3)`` (every point ``origin + s direction`` projects to the
        pixel), what several views' detections are triangulated from
        (:mod:`bayesmotion.imaging.triangulation`); None where the camera cannot
        back-project. A camera that implements it declares the capability ``rays``."""
        return None
