"""Cameras ``orthographic``, ``weak_perspective`` and ``pinhole``: how world points land in
an image, for observations of image points (2-D keypoints).

* ``orthographic``: the paper's camera, turned ``azimuth_deg`` about the vertical, with a
  known scale (pixels per metre) and principal point. Affine.
* ``weak_perspective``: orthographic projection at a scale and image offset the detections
  decide (:meth:`WeakPerspectiveCamera.fit`), the rotation from a calibration file
  (``camera.path``, ``camera.name``) or ``azimuth_deg``. Affine once fitted, so the closed
  form serves it exactly: the standard approximation of a camera far from a small figure.
* ``pinhole``: OpenCV's camera model, intrinsics, lens distortion (k1, k2, p1, p2[, k3])
  and pose, from a calibration file or given in the config; projected by OpenCV
  (``cv2.projectPoints``, whose Jacobian by the translation, times ``R``, is the Jacobian
  by the points), and as a CasADi expression of the same formula for IPOPT.

Rotations follow OpenCV: ``x_cam = R x_world + t`` with camera x right, y down, z along the
optical axis. A camera turned ``azimuth_deg`` (the project's convention, z up) has the rows
``right, -up, depth`` of :func:`bayesmotion.camera_axes`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import numpy as np

from bayesmotion import (
    Calibration,
    Camera,
    ConfigError,
    FigureReference,
    PluginConfig,
    calibrated_camera,
    camera_axes,
    hookimpl,
    in_metres,
    level_world,
    number,
)
from bayesmotion.imaging.weak_perspective import NoScaleSeen, fit_weak_perspective

log = logging.getLogger(__name__)

#: Points this close to the camera's plane (metres) or behind it are projected as if this
#: far in front, so that no solver step divides by zero or flips a figure through the lens.
MIN_DEPTH_M = 0.05


def azimuth_rotation(azimuth_deg: float) -> np.ndarray:
    """OpenCV's world-to-camera rotation of a level camera turned ``azimuth_deg``."""
    right, depth, up = camera_axes(azimuth_deg)
    return np.stack([right, -up, depth])


def world_up_option() -> Any:
    """The ``up`` option of a camera read from a calibration: which direction of its world
    is up (the prior stands figures along +z). [0, 0, 1] for a world like Pose2Sim's;
    another turns the world so that it is z, and the run's outputs are in that turned world
    (:mod:`bayesmotion.imaging.world_frame`; docs/user-guide.md, "2-D keypoints")."""
    return number(default_factory=lambda: [0.0, 0.0, 1.0], ge=-1e6, le=1e6, max_items=3)


def level_calibration(path: str, name: str | None, up: list[float],
                      unit_m: float = 1.0) -> Calibration:
    """The camera ``name`` of the calibration file ``path`` in metres (``unit_m``) and in
    its world turned so that ``up`` is z, warned about where either looks wrong."""
    found = calibrated_camera(path, name)
    label = f"camera {found.name} of {path}"
    return level_world(in_metres(found, unit_m, label), up, label)


@dataclass
class OrthographicCameraConfig(PluginConfig):
    # Looking along +y at 0 degrees, along -x at 90 (as the orthographic observation).
    azimuth_deg: float = number(0.0, ge=-360, le=360)
    pixels_per_metre: float = number(100.0, gt=0, le=1e6)
    # The pixel (column, row) where the world origin lands.
    principal_point: list[float] = number(default_factory=lambda: [0.0, 0.0], ge=-1e6,
                                          le=1e6, max_items=2)


class AffineCamera(Camera):
    """A camera with ``pixels = A x + b``: the projection, its Jacobian and CasADi form."""

    capabilities: ClassVar[frozenset[str]] = frozenset({"affine", "casadi", "rays"})

    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        return self._affine()

    def project(self, points: np.ndarray) -> np.ndarray:
        a, b = self._affine()
        return np.asarray(points, dtype=np.float64) @ a.T + b

    def project_jacobian(self, points: np.ndarray) -> np.ndarray:
        a, _ = self._affine()
        return np.broadcast_to(a, np.shape(points)[:-1] + (2, 3))

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parallel lines along the null space of ``A``, through the least-norm point
        ``A^+ (pixel - b)``."""
        a, b = self._affine()
        origins = (np.asarray(pixels, dtype=np.float64) - b) @ np.linalg.pinv(a).T
        direction = np.linalg.svd(a)[2][-1]
        return origins, np.broadcast_to(direction, origins.shape)

    def casadi_project(self, point: Any) -> Any:
        import casadi

        a, b = self._affine()
        return casadi.DM(a) @ point + casadi.DM(b.reshape(2, 1))


class OrthographicCamera(AffineCamera):
    """Orthographic projection at a known scale: ``u = c_u + s right.x``, ``v = c_v - s
    up.x``."""

    name: ClassVar[str] = "orthographic"
    Config: ClassVar[type] = OrthographicCameraConfig

    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self.config.principal_point) != 2:
            raise ConfigError("camera.principal_point", "must be two numbers (column, row)")
        rows = azimuth_rotation(self.config.azimuth_deg)[:2]
        return float(self.config.pixels_per_metre) * rows, np.asarray(
            self.config.principal_point, dtype=np.float64)

    def view_direction(self) -> np.ndarray:
        return camera_axes(self.config.azimuth_deg)[1]

    def image_axes(self) -> np.ndarray:
        return azimuth_rotation(self.config.azimuth_deg)[:2]


@dataclass
class WeakPerspectiveConfig(PluginConfig):
    # A calibration file and the camera in it whose rotation (and principal point) to
    # use; without one the camera is level, turned azimuth_deg.
    path: Optional[str] = None
    name: Optional[str] = None
    azimuth_deg: float = number(0.0, ge=-360, le=360)
    # The scale; null estimates it from the detections against the training figures'
    # limb lengths (no limb's image is longer than the limb times the scale).
    pixels_per_metre: Optional[float] = number(None, gt=0, le=1e6)
    # Which direction of the calibration's world is up (world_up_option).
    up: list[float] = world_up_option()


class WeakPerspectiveCamera(AffineCamera):
    """``pixels = s R[:2] x + c``: the scale ``s`` and offset ``c`` fitted to the detections.

    Fitted state: ``scale_`` (pixels per metre) and ``offset_ (2,)``, by
    :func:`bayesmotion.imaging.weak_perspective.fit_weak_perspective` (the scale from the
    limbs' detected lengths against the training figures', the offset from the centroids).
    """

    name: ClassVar[str] = "weak_perspective"
    Config: ClassVar[type] = WeakPerspectiveConfig

    def __init__(self, config=None) -> None:
        super().__init__(config)
        self._calibration: Calibration | None = None
        if self.config.path:
            self._calibration = level_calibration(self.config.path, self.config.name,
                                                  self.config.up)

    def _rows(self) -> np.ndarray:
        if self._calibration is not None:
            return self._calibration.rotation[:2]
        return azimuth_rotation(self.config.azimuth_deg)[:2]

    def fit(self, reference: FigureReference) -> None:
        try:
            self.scale_, self.offset_ = fit_weak_perspective(self._rows(), reference,
                                                             self.config.pixels_per_metre)
        except NoScaleSeen as unseen:
            raise ConfigError("camera.pixels_per_metre", f"{unseen}: give the scale") from None
        log.info("weak perspective: %.1f pixels per metre, offset (%.1f, %.1f) px",
                 self.scale_, *self.offset_)

    def image_axes(self) -> np.ndarray:
        return self._rows()

    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        scale = getattr(self, "scale_", self.config.pixels_per_metre)
        if scale is None:
            raise ConfigError("camera.pixels_per_metre", "the weak-perspective camera's "
                                                         "scale is fitted to detections (fit) "
                                                         "or given")
        offset = getattr(self, "offset_", None)
        if offset is None:
            offset = (np.zeros(2) if self._calibration is None
                      else self._calibration.matrix[:2, 2])
        return float(scale) * self._rows(), offset

    def view_direction(self) -> np.ndarray:
        if self._calibration is not None:
            return self._calibration.rotation[2]
        return camera_axes(self.config.azimuth_deg)[1]

    def image_size(self) -> tuple[int, int] | None:
        return None if self._calibration is None else self._calibration.size


@dataclass
class PinholeConfig(PluginConfig):
    # A calibration file (TOML as anipose and Pose2Sim write it, or OpenCV FileStorage
    # YAML/XML) and the camera in it; given, the options below are not used.
    path: Optional[str] = None
    name: Optional[str] = None
    # Without a file: focal length and principal point in pixels, OpenCV's distortion
    # coefficients, the world-to-camera rotation (Rodrigues vector) and translation (m).
    focal_px: list[float] = number(default_factory=lambda: [1500.0, 1500.0], gt=0, le=1e6,
                                   max_items=2)
    principal_point: list[float] = number(default_factory=lambda: [960.0, 540.0], ge=-1e6,
                                          le=1e6, max_items=2)
    distortion: list[float] = number(default_factory=list, ge=-1e3, le=1e3, max_items=5)
    # The default: a level camera 4 m from the world's origin along -y, 1 m up, looking
    # along +y (x_cam = R x_world + t with R turning the world's z up into the image's up).
    rotation: list[float] = number(default_factory=lambda: [np.pi / 2, 0.0, 0.0], ge=-100,
                                   le=100, max_items=3)
    translation: list[float] = number(default_factory=lambda: [0.0, 1.0, 4.0], ge=-1e5,
                                      le=1e5, max_items=3)
    size: list[int] = number(default_factory=lambda: [1920, 1080], ge=1, le=1_000_000,
                             max_items=2)
    # Metres per unit of the calibration's lengths (its translation, or camera.translation):
    # 0.001 for a calibration in millimetres.
    unit_m: float = number(1.0, gt=0, le=1000)
    # Which direction of the calibration's world is up (world_up_option).
    up: list[float] = world_up_option()


class PinholeCamera(Camera):
    """OpenCV's pinhole camera with lens distortion (a calibrated camera)."""

    name: ClassVar[str] = "pinhole"
    Config: ClassVar[type] = PinholeConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"casadi", "rays"})

    def __init__(self, config=None) -> None:
        super().__init__(config)
        if self.config.path:
            self.calibration = level_calibration(self.config.path, self.config.name,
                                                 self.config.up, self.config.unit_m)
        else:
            label = "the camera of camera.rotation"
            self.calibration = level_world(in_metres(self._from_config(), self.config.unit_m,
                                                     label), self.config.up, label)

    def _from_config(self) -> Calibration:
        import cv2

        cfg = self.config
        for key, count in (("focal_px", 2), ("principal_point", 2), ("rotation", 3),
                           ("translation", 3), ("size", 2)):
            if len(getattr(cfg, key)) != count:
                raise ConfigError(f"camera.{key}", f"must be {count} numbers, got "
                                                   f"{list(getattr(cfg, key))}")
        if len(cfg.distortion) not in (0, 4, 5):
            raise ConfigError("camera.distortion", "OpenCV's k1, k2, p1, p2[, k3]: 4 or 5 "
                                                   "numbers, or none")
        (fx, fy), (cx, cy) = cfg.focal_px, cfg.principal_point
        matrix = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        rotation = cv2.Rodrigues(np.asarray(cfg.rotation, dtype=np.float64).reshape(3, 1))[0]
        return Calibration("config", matrix, np.asarray(cfg.distortion, dtype=np.float64),
                           rotation, np.asarray(cfg.translation, dtype=np.float64),
                           (int(cfg.size[0]), int(cfg.size[1])))

    def _camera_frame(self, points: np.ndarray) -> np.ndarray:
        c = self.calibration
        cam = np.asarray(points, dtype=np.float64) @ c.rotation.T + c.translation
        cam[..., 2] = np.maximum(cam[..., 2], MIN_DEPTH_M)
        return cam

    def _project_flat(self, points: np.ndarray, jacobian: bool):
        import cv2

        c = self.calibration
        flat = np.ascontiguousarray(self._camera_frame(points).reshape(-1, 3))
        if not len(flat):
            return np.zeros((0, 2)), np.zeros((0, 2, 3))
        # The points are already in the camera's frame (depth clamped): project them
        # with the identity pose, so the Jacobian by the translation is the one by them.
        pixels, jac = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), c.matrix,
                                        c.distortion if c.distortion.size else None)
        pixels = pixels.reshape(-1, 2)
        if not jacobian:
            return pixels, None
        by_cam = jac[:, 3:6].reshape(-1, 2, 3)
        return pixels, by_cam @ c.rotation

    def project(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        pixels, _ = self._project_flat(points, jacobian=False)
        return pixels.reshape(points.shape[:-1] + (2,))

    def project_jacobian(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        _, jac = self._project_flat(points, jacobian=True)
        return jac.reshape(points.shape[:-1] + (2, 3))

    def casadi_project(self, point: Any) -> Any:
        """OpenCV's formula: ``x' = x / z``, ``r^2``, radial ``1 + k1 r^2 + k2 r^4 + k3 r^6``,
        tangential ``2 p1 x y + p2 (r^2 + 2 x^2)``; then the intrinsics."""
        import casadi

        c = self.calibration
        coeffs = np.zeros(5)
        coeffs[:min(c.distortion.size, 5)] = c.distortion[:5]
        if c.distortion.size > 5 and np.any(c.distortion[5:] != 0):
            raise ConfigError("camera", "the CasADi form covers OpenCV's k1, k2, p1, p2, k3; "
                                        "this lens has more coefficients")
        k1, k2, p1, p2, k3 = (float(v) for v in coeffs)
        cam = casadi.DM(c.rotation) @ point + casadi.DM(c.translation.reshape(3, 1))
        z = casadi.fmax(cam[2], MIN_DEPTH_M)
        x, y = cam[0] / z, cam[1] / z
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        m = c.matrix
        return casadi.vertcat(m[0, 0] * xd + m[0, 2], m[1, 1] * yd + m[1, 2])

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """From the camera's centre through the undistorted pixels (cv2.undistortPoints)."""
        import cv2

        c = self.calibration
        pixels = np.asarray(pixels, dtype=np.float64)
        flat = np.ascontiguousarray(pixels.reshape(-1, 1, 2))
        if len(flat):
            normalised = cv2.undistortPoints(flat, c.matrix, c.distortion if
                                             c.distortion.size else None).reshape(-1, 2)
        else:
            normalised = np.zeros((0, 2))
        directions = np.column_stack([normalised, np.ones(len(normalised))]) @ c.rotation
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        shape = pixels.shape[:-1] + (3,)
        return (np.broadcast_to(c.centre, shape).copy(), directions.reshape(shape))

    def view_direction(self) -> np.ndarray:
        return self.calibration.rotation[2]

    def image_axes(self) -> np.ndarray:
        """The rotation's first two rows, scaled by the focal lengths' ratio (square pixels
        give the rotation's rows)."""
        fx, fy = self.calibration.matrix[0, 0], self.calibration.matrix[1, 1]
        return self.calibration.rotation[:2] * (np.array([fx, fy]) / fx)[:, None]

    def image_size(self) -> tuple[int, int] | None:
        return self.calibration.size


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [OrthographicCamera, WeakPerspectiveCamera, PinholeCamera]
