"""Which points of a motion-capture figure a detector's keypoints are.

Detector joints are not mocap joint centres, and not every keypoint has a marker: each
keypoint of the layouts' shared vocabulary is a fixed weighted mean of the 17 markers every
built-in skeleton maps to (the ``common`` set, ``markers.set=common``). A knee is the knee;
BODY_25's mid hip lies halfway between the hips (COCO has none: the hips observe the
pelvis through the prior); BODY_25B's upper neck a quarter of the way from the neck marker
to the head top; a big toe (or MediaPipe's foot index) the toe marker. Eyes, ears, the nose,
heels, fingers have no marker to match and are not used. The hips are the mocap hips: an
offset outward, measured on Pose2Sim's BODY_25B detections, made the lifted tracks worse
(docs/user-guide.md, "2-D keypoints").
"""

from __future__ import annotations

import numpy as np

KEYPOINT_MARKERS: dict[str, dict[str, float]] = {
    "neck": {"neck": 1.0},
    "upper_neck": {"neck": 0.75, "head_top": 0.25},
    "head_top": {"head_top": 1.0},
    "mid_hip": {"left_hip": 0.5, "right_hip": 0.5},
    **{f"{side}_{part}": {f"{side}_{marker}": 1.0}
       for side in ("left", "right")
       for part, marker in (("shoulder", "shoulder"), ("elbow", "elbow"), ("wrist", "hand"),
                            ("hip", "hip"), ("knee", "knee"), ("ankle", "ankle"),
                            ("big_toe", "toe"), ("foot_index", "toe"))},
}


def keypoint_weights(keypoints: tuple[str, ...], markers: tuple[str, ...]
                     ) -> tuple[np.ndarray, tuple[str, ...]]:
    """``W (J', M)`` with keypoint = W @ markers, and the J' keypoints (of ``keypoints``, in
    their order) that the markers can express; J' may be 0."""
    used, rows = [], []
    for name in keypoints:
        origin = KEYPOINT_MARKERS.get(name)
        if origin is None or not all(m in markers for m in origin):
            continue
        row = np.zeros(len(markers))
        for marker, weight in origin.items():
            row[markers.index(marker)] = weight
        used.append(name)
        rows.append(row)
    return np.array(rows).reshape(len(rows), len(markers)), tuple(used)


def keypoint_positions(markers: np.ndarray, marker_names: tuple[str, ...],
                       keypoints: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
    """The 3-D keypoints ``(..., J', 3)`` a figure's ``markers (..., M, 3)`` make (those of
    ``keypoints`` the markers can express, in their order), and their names: what a lifted
    track is compared with a triangulation of the detector's keypoints through."""
    weights, used = keypoint_weights(tuple(keypoints), tuple(marker_names))
    return np.einsum("jm,...mk->...jk", weights, np.asarray(markers, dtype=np.float64)), used
