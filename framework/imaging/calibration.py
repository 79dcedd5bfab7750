"""Camera calibration files: the intrinsics, lens distortion and pose of calibrated cameras.

Two layouts are read, the ones calibration tools write:

* TOML as anipose and Pose2Sim write it: one table per camera (``[cam_01]``) with ``name``,
  ``size`` ``[width, height]`` in pixels, ``matrix`` (3 x 3 intrinsics), ``distortions``
  (OpenCV's k1, k2, p1, p2[, k3]), ``rotation`` (a Rodrigues vector) and ``translation``
  (metres), mapping world to camera as OpenCV does: ``x_cam = R x_world + t``; other tables
  (``[metadata]``) are not cameras.
* OpenCV FileStorage (``.yml``, ``.yaml``, ``.xml``; :mod:`bayesmotion.imaging.filestorage`,
  since OpenCV's own reader aborts the process on some damaged files): per camera a
  prefix or none, then ``K`` or ``camera_matrix``, ``dist`` / ``distortion_coefficients``
  (``D``), ``R`` (3 x 3, or a Rodrigues vector ``rvec``), ``T`` / ``tvec``, and optionally
  ``image_width`` / ``image_height``. Several cameras in one file are named by prefixes
  (``cam_1_K``, ``cam_1_dist``, ...) or by a ``names`` sequence of such prefixes.

Every refusal is one :class:`~bayesmotion.errors.DataError` naming the file (and, for TOML,
the line where the parser stopped) or a :class:`~bayesmotion.errors.ConfigError` naming
``camera.name`` when the file has no such camera.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.data import input_files
from bayesmotion.errors import ConfigError, DataError

#: The suffixes of calibration files: TOML, and OpenCV's FileStorage.
CALIBRATION_SUFFIXES = (".toml", ".yml", ".yaml", ".xml")
#: A calibration file is a few kilobytes; anything past this is not one.
MAX_CALIBRATION_BYTES = 16 << 20
#: Intrinsics and translations beyond these are no camera (metres, pixels).
MAX_PIXELS = 1e6
MAX_TRANSLATION_M = 1e5


@dataclass(frozen=True, eq=False)
class Calibration:
    """One calibrated camera in OpenCV's model.

    ``matrix (3, 3)`` the intrinsics; ``distortion (n,)`` OpenCV's coefficients (k1, k2,
    p1, p2[, k3, ...]); ``rotation (3, 3)`` and ``translation (3,)`` world to camera
    (``x_cam = R x_world + t``, metres); ``size`` (width, height) in pixels or None.
    """

    name: str
    matrix: np.ndarray
    distortion: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    size: tuple[int, int] | None = None

    @property
    def centre(self) -> np.ndarray:
        """The camera's position in the world, ``-R^T t``."""
        return -self.rotation.T @ self.translation

    @property
    def rvec(self) -> np.ndarray:
        """The rotation as a Rodrigues vector (what OpenCV's projectPoints takes)."""
        import cv2

        return cv2.Rodrigues(self.rotation)[0].ravel()


def _array(value: Any, shape: tuple[int, ...] | str, what: str, path: Path) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (``"vector"``: any length 4 to 14;
    ``"flat"``: any length, flattened)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, f"{what} is not an array of numbers") from None
    if shape == "flat":
        array = array.ravel()
    elif shape == "vector":
        array = array.ravel()
        if array.size not in (0, 4, 5, 8, 12, 14):
            raise DataError(path, f"{what} has {array.size} coefficients; OpenCV's lens "
                                  f"model has 4, 5, 8, 12 or 14")
    elif array.size == int(np.prod(shape)):
        array = array.reshape(shape)
    else:
        raise DataError(path, f"{what} must be {' x '.join(map(str, shape))}, got "
                              f"{array.shape}")
    if not np.all(np.isfinite(array)):
        raise DataError(path, f"{what} holds a value that is not finite")
    return array


def _rotation(value: np.ndarray, what: str, path: Path) -> np.ndarray:
    """A rotation matrix from a 3 x 3 matrix or a Rodrigues vector, checked orthonormal."""
    import cv2

    value = np.asarray(value, dtype=np.float64)
    if value.size == 3:
        if np.linalg.norm(value) > 100:
            raise DataError(path, f"{what}: a Rodrigues vector of length "
                                  f"{np.linalg.norm(value):.3g} is no rotation")
        matrix = cv2.Rodrigues(value.reshape(3, 1))[0]
    elif value.size == 9:
        matrix = value.reshape(3, 3)
    else:
        raise DataError(path, f"{what} must be a 3 x 3 matrix or a Rodrigues vector of 3, "
                              f"got {value.size} numbers")
    if not (np.allclose(matrix @ matrix.T, np.eye(3), atol=1e-4)
            and np.linalg.det(matrix) > 0):
        raise DataError(path, f"{what} is not a rotation (not orthonormal with determinant "
                              f"+1)")
    return matrix


def _checked(name: str, matrix: Any, distortion: Any, rotation: Any, translation: Any,
             size: Any, path: Path) -> Calibration:
    where = f"camera '{name}'"
    matrix = _array(matrix, (3, 3), f"{where}: matrix", path)
    fx, fy, cx, cy = matrix[0, 0], matrix[1, 1], matrix[0, 2], matrix[1, 2]
    if not (0 < fx < MAX_PIXELS and 0 < fy < MAX_PIXELS) or abs(matrix[1, 0]) > 0 \
            or abs(matrix[2, 0]) > 0 or abs(matrix[2, 1]) > 0 or matrix[2, 2] != 1:
        raise DataError(path, f"{where}: matrix is not camera intrinsics (focal lengths in "
                              f"(0, {MAX_PIXELS:g}) px on the diagonal, last row 0 0 1)")
    if abs(matrix[0, 1]) > 1e-9 * fx:
        # OpenCV's lens model (projectPoints, undistortPoints) has no skew: it would be
        # ignored, and every pixel off by up to skew * y / z.
        raise DataError(path, f"{where}: matrix has a skew of {matrix[0, 1]:g} (row 1, "
                              f"column 2); OpenCV's camera model, which projects here, has "
                              f"none: calibrate without skew")
    if not (abs(cx) < MAX_PIXELS and abs(cy) < MAX_PIXELS):
        raise DataError(path, f"{where}: the principal point lies beyond {MAX_PIXELS:g} px")
    distortion = _array(distortion if distortion is not None else [], "vector",
                        f"{where}: distortions", path)
    if np.any(np.abs(distortion) > 1e3):
        raise DataError(path, f"{where}: a distortion coefficient beyond 1000 is no lens")
    rotation = _rotation(_array(rotation, "flat", f"{where}: rotation", path),
                         f"{where}: rotation", path)
    translation = _array(translation, (3,), f"{where}: translation", path)
    if np.any(np.abs(translation) > MAX_TRANSLATION_M):
        raise DataError(path, f"{where}: translation beyond {MAX_TRANSLATION_M:g} m")
    if size is not None:
        size_array = _array(size, (2,), f"{where}: size", path)
        if np.any(size_array < 1) or np.any(size_array > MAX_PIXELS) \
                or np.any(size_array != np.round(size_array)):
            raise DataError(path, f"{where}: size must be whole pixels in [1, "
                                  f"{MAX_PIXELS:g}], got {size_array.tolist()}")
        size = (int(size_array[0]), int(size_array[1]))
    return Calibration(name, matrix, distortion, rotation, translation, size)


def _toml_cameras(path: Path) -> dict[str, Calibration]:
    text = input_files.read_text(path, "calibration file", MAX_CALIBRATION_BYTES)
    try:
        tables = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        if line is None:
            found = re.search(r"line (\d+)", str(exc))
            line = int(found.group(1)) if found else None
        raise DataError(path, f"not valid TOML ({str(exc).split(' (at')[0]})",
                        line=line) from None
    cameras: dict[str, Calibration] = {}
    tables_of: dict[str, str] = {}          # a camera's name: the table that gave it
    camera_tables = {key for key, table in tables.items()
                     if isinstance(table, dict) and "matrix" in table}
    for key, table in tables.items():
        if not isinstance(table, dict) or "matrix" not in table:
            continue
        name = str(table.get("name", key))
        if name in tables_of:
            raise DataError(path, f"tables [{tables_of[name]}] and [{key}] both name the "
                                  f"camera '{name}'; each camera needs its own name")
        if name != key and name in camera_tables:
            raise DataError(path, f"table [{key}] names its camera '{name}', which is the "
                                  f"name of table [{name}]; each camera needs its own name")
        tables_of[name] = key
        missing = [k for k in ("rotation", "translation") if k not in table]
        if missing:
            raise DataError(path, f"camera '{name}' has no {', '.join(missing)}")
        if table.get("fisheye", False) is True:
            raise DataError(path, f"camera '{name}' is a fisheye lens; only OpenCV's "
                                  f"standard lens model (radial and tangential distortion) "
                                  f"is read")
        cameras[name] = _checked(name, table["matrix"], table.get("distortions"),
                                 table["rotation"], table["translation"], table.get("size"),
                                 path)
        if key != name:
            cameras.setdefault(key, cameras[name])
    return cameras


_OPENCV_KEYS = {
    "matrix": ("K", "camera_matrix", "cameraMatrix", "intrinsics"),
    "distortion": ("dist", "D", "distortion_coefficients", "distCoeffs", "dist_coeffs"),
    "rotation": ("R", "rotation", "rvec"),
    "translation": ("T", "t", "translation", "tvec"),
}


def _opencv_cameras(path: Path) -> dict[str, Calibration]:
    from bayesmotion.imaging.filestorage import read_filestorage

    text = input_files.read_text(path, "calibration file", MAX_CALIBRATION_BYTES)
    if not text.strip():
        raise DataError(path, "the calibration file is empty")
    values = read_filestorage(path, text)
    keys = list(values)
    names = values.get("names")
    if names is not None:
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(path, "names must be a sequence of the cameras' prefixes")
        prefixes = list(names)
    else:
        prefixes = sorted({key[:-len(suffix)] for key in keys
                           for suffix in _OPENCV_KEYS["matrix"]
                           if key.endswith(suffix) and len(key) > len(suffix)} | (
            {""} if any(k in keys for k in _OPENCV_KEYS["matrix"]) else set()))
    cameras = {}
    for prefix in prefixes:
        found = {}
        for field, candidates in _OPENCV_KEYS.items():
            for candidate in candidates:
                if prefix + candidate in values:
                    found[field] = values[prefix + candidate]
                    break
        if "matrix" not in found:
            raise DataError(path, f"camera '{prefix or 'the only one'}' has no intrinsics (K "
                                  f"or camera_matrix)")
        width, height = values.get(prefix + "image_width"), values.get(prefix + "image_height")
        size = None if width is None or height is None else (width, height)
        name = prefix.rstrip("_") or path.stem
        cameras[name] = _checked(
            name, found["matrix"], found.get("distortion"), found.get("rotation", np.eye(3)),
            found.get("translation", np.zeros(3)), size, path)
    return cameras


def read_calibration(path: Path | str) -> dict[str, Calibration]:
    """Every camera of a calibration file, by name (TOML by its suffix ``.toml``, else
    OpenCV FileStorage)."""
    path = input_files.regular_file(path, "calibration file")
    cameras = _toml_cameras(path) if path.suffix.lower() == ".toml" else _opencv_cameras(path)
    if not cameras:
        raise DataError(path, "holds no camera (a table with matrix, rotation and "
                              "translation, or OpenCV's K, dist, R, T)")
    return cameras


def distinct_cameras(cameras: dict[str, Calibration]) -> list[Calibration]:
    """The cameras of :func:`read_calibration`'s answer once each (a camera is found under
    its table's name and its own ``name`` both)."""
    return list({id(c): c for c in cameras.values()}.values())


def calibrated_camera(path: Path | str, name: str | None) -> Calibration:
    """The camera ``name`` of a calibration file (``camera.name``); None takes the only
    one, and is refused when there are several."""
    cameras = read_calibration(path)
    unique = distinct_cameras(cameras)
    if name is None:
        if len(unique) > 1:
            raise ConfigError("camera.name", f"{path} holds {len(unique)} cameras "
                                             f"({', '.join(c.name for c in unique)}): name one")
        return unique[0]
    if name not in cameras:
        raise ConfigError("camera.name", f"no camera '{name}' in {path}; it holds "
                                         f"{', '.join(c.name for c in unique)}")
    return cameras[name]
