"""The 16 markers of the DeepMimic humanoid and the sticks between them.

Most markers are joint centres (link frame origins). Two are points on a link, placed from
the URDF's collision shapes so that the figure reaches the top of the head and the toes:

- ``head_top``: on the neck link, at the top of its collision sphere, i.e. the sphere's
  centre plus its radius along the link's +y (up in the rest pose). pybullet's humanoid:
  sphere at (0, 0.7, 0), radius 0.41, so 1.11 * 0.25 = 0.2775 m above the neck joint.
- ``*_toe``: on the ankle link, at the front bottom edge of the foot box, centred across the
  foot: box centre plus half its size along +x (forward) and minus half along y (down).
  pybullet's humanoid: centre (0.18, -0.09, 0), size (0.708, 0.22, 0.36), so
  (0.534, -0.2, 0) * 0.25 = (0.1335, -0.05, 0) m from the ankle joint. The front bottom
  (not the box centre) is the point that touches the floor at push-off.

The hand markers are the wrist links (fixed joints at the ends of the forearms).
"""

from __future__ import annotations

import numpy as np

from bayesmotion.plugins.deepmimic.kinematics import URDF_SCALE, LinkPoses
from bayesmotion.plugins.deepmimic.urdf import UrdfModel

#: Marker names, in the order of a clip's marker axis.
MARKER_NAMES: tuple[str, ...] = (
    "pelvis", "chest", "neck", "head_top",
    "right_hip", "right_knee", "right_ankle", "right_toe",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_shoulder", "right_elbow", "right_hand",
    "left_shoulder", "left_elbow", "left_hand",
)

#: Markers at a link's frame origin: marker name -> URDF link name.
JOINT_MARKERS: dict[str, str] = {
    "pelvis": "root", "chest": "chest", "neck": "neck",
    "right_hip": "right_hip", "right_knee": "right_knee", "right_ankle": "right_ankle",
    "left_hip": "left_hip", "left_knee": "left_knee", "left_ankle": "left_ankle",
    "right_shoulder": "right_shoulder", "right_elbow": "right_elbow",
    "right_hand": "right_wrist",
    "left_shoulder": "left_shoulder", "left_elbow": "left_elbow", "left_hand": "left_wrist",
}

#: Sticks of the figure, by marker name.
STICK_NAMES: tuple[tuple[str, str], ...] = (
    ("pelvis", "chest"), ("chest", "neck"), ("neck", "head_top"),
    ("pelvis", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
    ("right_ankle", "right_toe"),
    ("pelvis", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
    ("left_ankle", "left_toe"),
    ("chest", "right_shoulder"), ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_hand"),
    ("chest", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"),
)

#: Sticks of the figure, as index pairs into :data:`MARKER_NAMES`.
STICKS: tuple[tuple[int, int], ...] = tuple(
    (MARKER_NAMES.index(a), MARKER_NAMES.index(b)) for a, b in STICK_NAMES)


def surface_points(model: UrdfModel, scale: float = URDF_SCALE
                   ) -> dict[str, tuple[str, np.ndarray]]:
    """The link-fixed markers: marker name -> (link name, local point in metres).

    Read from the collision shapes of the URDF (see the module docstring), so a rescaled or
    edited skeleton moves them with it.
    """
    sphere = model.collision("neck", "sphere")
    head = sphere.xyz + np.array([0.0, sphere.size[0], 0.0])
    points = {"head_top": ("neck", scale * head)}
    for side in ("right", "left"):
        box = model.collision(f"{side}_ankle", "box")
        half = 0.5 * np.asarray(box.size)
        toe = box.xyz + np.array([half[0], -half[1], 0.0])
        points[f"{side}_toe"] = (f"{side}_ankle", scale * toe)
    return points


def marker_positions(model: UrdfModel, poses: LinkPoses, scale: float = URDF_SCALE
                     ) -> np.ndarray:
    """``(T, 16, 3)`` marker positions in the axes of ``poses`` (DeepMimic's)."""
    surface = surface_points(model, scale)
    columns = []
    for name in MARKER_NAMES:
        if name in JOINT_MARKERS:
            columns.append(poses.positions[JOINT_MARKERS[name]])
        else:
            link, local = surface[name]
            columns.append(poses.point(link, local))
    return np.stack(columns, axis=1)
