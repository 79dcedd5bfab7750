"""A calibration's world as the prior needs it: z up, lengths in metres.

The prior stands its figures along +z (the project's vertical) and learns them turned only
about it, and the floor of the ``floor`` and ``contact`` constraints is the training feet's
height on z. A calibration's world need not agree: Pose2Sim's and a board laid on the floor
put z up, but OpenCV's stereo calibration and anipose without a board take the first
camera's own frame, where up is the image's -y. Lifted in such a world, a figure is asked
to stand along the line of sight, and the answer is wrong without any error (measured on
Pose2Sim's camera 2 in its own frame: PA-MPJPE 263 mm against 134, 66 px from the
detections against 12).

``camera.up`` says which direction of the calibration's world is up; the camera is then
used in that world turned so that ``up`` is +z (``x_turned = Q x_world``, ``Q`` the
smallest rotation taking ``up`` to z: ``R`` becomes ``R Q^T``), and what the run writes is
in that turned world. A camera whose image up is far from the world's z is told about, with
the direction that is its image up in its world, ready to be given as ``camera.up``.

Lengths too: the figure is in metres, and a calibration in millimetres (anipose measures its
board in the unit of its square size, often mm) puts the camera a thousand times too far.
``camera.unit_m`` scales the translation; a camera further than :data:`FAR_M` from its
world's origin is told about.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Sequence

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.imaging.calibration import Calibration

log = logging.getLogger(__name__)

#: A camera whose image up is further than this from the world's +z is warned about: a
#: level camera is at 0 degrees, one looking 45 degrees down at 45, a world that is the
#: camera's own frame at 90.
UP_WARNING_DEG = 60.0


#: A camera further than this (metres) from its world's origin is warned about: a recording
#: room is metres across, a calibration in millimetres puts its cameras kilometres away.
FAR_M = 100.0


def in_metres(calibration: Calibration, unit_m: float, label: str,
              key: str = "camera.unit_m") -> Calibration:
    """``calibration`` with its translation in metres (``unit_m`` metres per unit of the
    file's lengths), with a warning naming ``key`` when the camera is then further than
    :data:`FAR_M` from the world's origin (``label`` names the camera)."""
    unit = float(unit_m)
    if not (np.isfinite(unit) and unit > 0):
        raise ConfigError(key, f"must be a positive number of metres, got {unit_m}")
    scaled = (calibration if unit == 1.0 else
              dataclasses.replace(calibration, translation=calibration.translation * unit))
    if looks_like_millimetres(scaled):
        log.warning("%s is %.0f m from its world's origin; the figure is in metres, so if "
                    "the calibration's lengths are in millimetres (anipose's board sizes "
                    "often are), say so: %s=0.001", label,
                    float(np.linalg.norm(scaled.centre)), key)
    return scaled


def looks_like_millimetres(calibration: Calibration) -> bool:
    """Whether the camera lies further than :data:`FAR_M` from its world's origin."""
    return bool(np.linalg.norm(calibration.centre) > FAR_M)


def looks_z_up(calibration: Calibration) -> bool:
    """Whether the camera's image up is within :data:`UP_WARNING_DEG` of the world's z."""
    return image_up_angle_deg(calibration) <= UP_WARNING_DEG


def suggested_up(calibration: Calibration) -> str:
    """The camera's image up in its world as a ``camera.up`` value, ``[x,y,z]`` rounded to
    three places (and + 0.0, so that no -0 is printed)."""
    return "[" + ",".join(f"{round(float(v), 3) + 0.0:g}"
                          for v in image_up_in_world(calibration)) + "]"


def up_rotation(up: Sequence[float], key: str = "camera.up") -> np.ndarray:
    """``Q (3, 3)``: the smallest rotation taking the direction ``up`` to +z (the identity
    for +z itself); ``up`` is refused under ``key`` unless three finite numbers, not all
    zero."""
    vector = np.asarray(list(up), dtype=np.float64)
    if vector.shape != (3,) or not np.isfinite(vector).all():
        raise ConfigError(key, f"must be three numbers, the world's up direction, got "
                               f"{list(up)}")
    length = float(np.linalg.norm(vector))
    if length < 1e-9:
        raise ConfigError(key, "must be a direction, not zero")
    unit = vector / length
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(unit, z)
    sine, cosine = float(np.linalg.norm(axis)), float(unit @ z)
    if sine < 1e-12:
        # Along z already, or exactly opposite it: half a turn about x.
        return np.eye(3) if cosine > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sine
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sine * cross + (1.0 - cosine) * (cross @ cross)


def turned_to_z_up(calibration: Calibration, up: Sequence[float],
                   key: str = "camera.up") -> Calibration:
    """The camera in its world turned so that ``up`` is +z: ``R Q^T`` for ``R``, the
    translation unchanged (the turn is about the world's origin). Unchanged for +z."""
    rotation = up_rotation(up, key)
    if np.array_equal(rotation, np.eye(3)):
        return calibration
    return dataclasses.replace(calibration, rotation=calibration.rotation @ rotation.T)


def image_up_angle_deg(calibration: Calibration) -> float:
    """The angle (degrees) between the world's +z and the camera's image up (its -y) as
    the camera sees them: 0 for a level camera, 90 where z is the line of sight."""
    z_in_camera = calibration.rotation @ np.array([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(-z_in_camera[1], -1.0, 1.0))))


def image_up_in_world(calibration: Calibration) -> np.ndarray:
    """The camera's image up (its -y) as a direction of its world: ``-R^T e_y``."""
    return -calibration.rotation[1]


def level_world(calibration: Calibration, up: Sequence[float], label: str,
                key: str = "camera.up") -> Calibration:
    """``calibration`` in its world turned so that ``up`` is +z (:func:`turned_to_z_up`),
    with a warning naming ``key`` when the camera's image up is then further than
    :data:`UP_WARNING_DEG` from +z (``label`` names the camera in it)."""
    turned = turned_to_z_up(calibration, up, key)
    if not looks_z_up(turned):
        given = ",".join(f"{float(v):g}" for v in up)
        log.warning("%s: the world's up (%s=[%s]) is %.0f degrees from the image's up, and "
                    "the prior stands figures along it; if this calibration's world is not "
                    "z-up (OpenCV's stereo calibration and anipose without a board take a "
                    "camera's own frame), say which way is up: %s=%s is this camera's "
                    "image up in its world", label, key, given, image_up_angle_deg(turned),
                    key, suggested_up(calibration))
    return turned
