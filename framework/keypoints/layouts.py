"""The keypoint orders 2-D pose detectors write, with one vocabulary of names.

Every layout names its keypoints with the same snake_case words (``left_shoulder``,
``right_big_toe``, ...) whatever the tool calls them, so that one mapping from keypoints to
a prior's markers (:mod:`bayesmotion.plugins.keypoints`) serves every detector. The orders
are the tools' own: OpenPose's BODY_25 and BODY_25B (the latter also Pose2Sim's default),
OpenPose's COCO_18, the 17 keypoints of the COCO dataset (MMPose, Detectron2, YOLO), and
MediaPipe Pose's 33 landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

from bayesmotion.errors import ConfigError


def _sided(*parts: str) -> tuple[str, ...]:
    return tuple(f"{side}_{part}" for part in parts for side in ("left", "right"))


@dataclass(frozen=True)
class KeypointLayout:
    """A detector's keypoint order: ``names`` in that order, and the ``limbs`` (pairs of
    names) drawn between them."""

    name: str
    names: tuple[str, ...]
    limbs: tuple[tuple[str, str], ...]

    def __post_init__(self) -> None:
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"layout {self.name}: duplicate keypoint names")
        for a, b in self.limbs:
            if a not in self.names or b not in self.names:
                raise ValueError(f"layout {self.name}: limb ({a}, {b}) names an unknown "
                                 f"keypoint")

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def skeleton_limbs(names: tuple[str, ...], neck: str | None = None, pelvis: str | None = None
                   ) -> tuple[tuple[str, str], ...]:
    """The usual skeleton lines among the keypoints a layout has."""
    pairs = []
    for side in ("left", "right"):
        chain = [f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"]
        pairs += list(zip(chain, chain[1:]))
        leg = [f"{side}_hip", f"{side}_knee", f"{side}_ankle", f"{side}_big_toe"]
        pairs += list(zip(leg, leg[1:]))
        pairs.append((f"{side}_ankle", f"{side}_heel"))
        if neck:
            pairs.append((neck, f"{side}_shoulder"))
        if pelvis:
            pairs.append((pelvis, f"{side}_hip"))
    pairs += [("left_shoulder", "right_shoulder"), ("left_hip", "right_hip")]
    if neck and pelvis:
        pairs.append((neck, pelvis))
    if neck and "head_top" in names:
        pairs.append((neck, "head_top"))
    if neck and "nose" in names:
        pairs.append((neck, "nose"))
    return tuple((a, b) for a, b in pairs if a in names and b in names)


def _layout(name: str, names: tuple[str, ...], neck: str | None, pelvis: str | None
            ) -> KeypointLayout:
    return KeypointLayout(name, names, skeleton_limbs(names, neck, pelvis))


BODY_25 = _layout("BODY_25", (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "mid_hip", "right_hip", "right_knee", "right_ankle",
    "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear",
    "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe",
    "right_heel"), "neck", "mid_hip")

BODY_25B = _layout("BODY_25B", (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "upper_neck",
    "head_top", "left_big_toe", "left_small_toe", "left_heel", "right_big_toe",
    "right_small_toe", "right_heel"), "upper_neck", None)

COCO_18 = _layout("COCO_18", (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip",
    "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear"),
    "neck", None)

COCO_17 = _layout("COCO_17", ("nose",) + _sided("eye", "ear", "shoulder", "elbow", "wrist",
                                                "hip", "knee", "ankle"), None, None)

MEDIAPIPE_33 = _layout("MEDIAPIPE_33", (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right") + _sided(
    "shoulder", "elbow", "wrist", "pinky", "index", "thumb", "hip", "knee", "ankle",
    "heel", "foot_index"), None, None)

LAYOUTS: dict[str, KeypointLayout] = {
    layout.name: layout for layout in (BODY_25, BODY_25B, COCO_18, COCO_17, MEDIAPIPE_33)}

#: Keypoint counts that name one layout; 25 is BODY_25 or BODY_25B and must be said.
BY_COUNT = {18: "COCO_18", 17: "COCO_17", 33: "MEDIAPIPE_33"}


def layout_named(name: str | None, count: int | None = None,
                 key: str = "keypoints.layout") -> KeypointLayout:
    """The layout ``name`` (any case), or the one ``count`` keypoints imply; a layout of
    another count than the file's is refused, naming ``key``."""
    if name is None:
        if count not in BY_COUNT:
            options = [n for n, layout in LAYOUTS.items() if len(layout) == count]
            hint = (f"{count} keypoints could be {' or '.join(options)}" if options else
                    f"no known layout has {count} keypoints")
            raise ConfigError(key, f"{hint}: give the layout ({', '.join(LAYOUTS)})")
        return LAYOUTS[BY_COUNT[count]]
    layout = LAYOUTS.get(str(name).upper())
    if layout is None:
        raise ConfigError(key, f"unknown layout '{name}'; the layouts are "
                               f"{', '.join(LAYOUTS)}")
    if count is not None and count != len(layout):
        raise ConfigError(key, f"layout {layout.name} has {len(layout)} keypoints, the "
                               f"detections {count}")
    return layout
