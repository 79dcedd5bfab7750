"""Pose2Sim's names of BODY_25B's keypoints, as the layouts name them.

Pose2Sim (and the OpenSim tools after it) writes a triangulation's points under CamelCase
names with a side prefix (``RHip``, ``LBigToe``), and calls BODY_25B's upper neck (keypoint
17) ``Neck`` and its head top ``Head``. A lifted track is compared with such a file
(its TRC read by the ``trc`` source's parser) through the layouts' names (``right_hip``,
``left_big_toe``, ``upper_neck``, ``head_top``) and the keypoints its markers make
(:func:`bayesmotion.keypoints.marker_map.keypoint_positions`), once its axes are the
calibration's again (:func:`calibration_world`).
"""

from __future__ import annotations

import re

import numpy as np

#: Pose2Sim's names that are not the layouts' name in CamelCase.
RENAMED = {"Neck": "upper_neck", "Head": "head_top"}

_SIDES = {"R": "right_", "L": "left_"}


def layout_name(name: str) -> str:
    """The layouts' name of Pose2Sim's ``name`` (``RBigToe`` -> ``right_big_toe``)."""
    if name in RENAMED:
        return RENAMED[name]
    match = re.match(r"^([RL])([A-Z].*)$", name)
    prefix, base = (_SIDES[match.group(1)], match.group(2)) if match else ("", name)
    return prefix + re.sub(r"(?<!^)(?=[A-Z])", "_", base).lower()


def calibration_world(trc_markers: np.ndarray) -> np.ndarray:
    """A Pose2Sim TRC's points ``(..., 3)`` in the world frame of its calibration.

    Pose2Sim triangulates in the calibration's world (Z up) and turns it to OpenSim's Y up
    before writing: the file's (X, Y, Z) are the world's (y, z, x), so the world is the
    file's (Z, X, Y)."""
    return np.asarray(trc_markers, dtype=np.float64)[..., [2, 0, 1]]
