"""The built-in marker sets: the DeepMimic humanoid, CMU's 31-joint skeleton, and ``common``.

``common`` is the reduced set that every built-in skeleton maps to (17 markers: pelvis,
neck, head top and both hips, knees, ankles, toes, shoulders, elbows and hands), so a prior
trained on one source can be tested on another. Its ``plug_in_gait`` naming maps Vicon
Plug-in Gait labels in C3D files approximately: those markers sit on the skin, so joint
centres are estimated as means of nearby markers.
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.data.marker_selection import MarkerSet
from bayesmotion.plugins.asf_amc.cmu import BVH_ANATOMICAL_OVERRIDES, BVH_TO_ASF

SIDES = ("left", "right")

# ---------------------------------------------------------------- DeepMimic humanoid (18)
DEEPMIMIC_MARKERS = (
    "pelvis", "chest", "neck", "head_top",
    "right_hip", "right_knee", "right_ankle", "right_toe",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_shoulder", "right_elbow", "right_hand",
    "left_shoulder", "left_elbow", "left_hand",
)
DEEPMIMIC_STICKS = (
    ("pelvis", "chest"), ("chest", "neck"), ("neck", "head_top"),
    *[stick for side in ("right", "left") for stick in (
        ("pelvis", f"{side}_hip"), (f"{side}_hip", f"{side}_knee"),
        (f"{side}_knee", f"{side}_ankle"), (f"{side}_ankle", f"{side}_toe"))],
    *[stick for side in ("right", "left") for stick in (
        ("chest", f"{side}_shoulder"), (f"{side}_shoulder", f"{side}_elbow"),
        (f"{side}_elbow", f"{side}_hand"))],
)

# ---------------------------------------------------------------- CMU 31 joints
# The names of CMU's BVH conversion with `LeftUpLeg` naming (01_01.bvh), in file order,
# and the same joints in the `LeftHip` naming (131_*.bvh).
CMU_UPLEG = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LFingers",
    "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RFingers",
    "RThumb",
)
CMU_HIP = (
    "Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe",
    "RHipJoint", "RightHip", "RightKnee", "RightAnkle", "RightToe",
    "lowerback", "Chest", "Chest2", "lowerneck", "Neck", "Head",
    "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "lhand", "LFingers", "LThumb",
    "RightCollar", "RightShoulder", "RightElbow", "RightWrist", "rhand", "RFingers", "RThumb",
)
CMU_PARENT = {
    "LHipJoint": "Hips", "LeftUpLeg": "LHipJoint", "LeftLeg": "LeftUpLeg",
    "LeftFoot": "LeftLeg", "LeftToeBase": "LeftFoot",
    "RHipJoint": "Hips", "RightUpLeg": "RHipJoint", "RightLeg": "RightUpLeg",
    "RightFoot": "RightLeg", "RightToeBase": "RightFoot",
    "LowerBack": "Hips", "Spine": "LowerBack", "Spine1": "Spine", "Neck": "Spine1",
    "Neck1": "Neck", "Head": "Neck1",
    "LeftShoulder": "Spine1", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm",
    "LeftHand": "LeftForeArm", "LeftFingerBase": "LeftHand", "LFingers": "LeftFingerBase",
    "LThumb": "LeftHand",
    "RightShoulder": "Spine1", "RightArm": "RightShoulder", "RightForeArm": "RightArm",
    "RightHand": "RightForeArm", "RightFingerBase": "RightHand", "RFingers": "RightFingerBase",
    "RThumb": "RightHand",
}

# ---------------------------------------------------------------- common (17)
COMMON_MARKERS = ("pelvis", "neck", "head_top") + tuple(
    f"{side}_{part}" for side in SIDES
    for part in ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "hand"))
COMMON_STICKS = (("pelvis", "neck"), ("neck", "head_top")) + tuple(
    stick for side in SIDES for stick in (
        ("pelvis", f"{side}_hip"), (f"{side}_hip", f"{side}_knee"),
        (f"{side}_knee", f"{side}_ankle"), (f"{side}_ankle", f"{side}_toe"),
        ("neck", f"{side}_shoulder"), (f"{side}_shoulder", f"{side}_elbow"),
        (f"{side}_elbow", f"{side}_hand")))


def _sided(left: dict[str, str], right: dict[str, str]) -> dict[str, str]:
    return {**{f"left_{k}": v for k, v in left.items()},
            **{f"right_{k}": v for k, v in right.items()}}


COMMON_NAMINGS = {
    "deepmimic": {name: name for name in COMMON_MARKERS},
    # DeepMimic's neck joint sits where CMU's upper neck (Neck1) does; toes are the tips.
    "cmu_upleg": {"pelvis": "Hips", "neck": "Neck1", "head_top": "Head_end", **_sided(
        {"hip": "LeftUpLeg", "knee": "LeftLeg", "ankle": "LeftFoot", "toe": "LeftToeBase_end",
         "shoulder": "LeftArm", "elbow": "LeftForeArm", "hand": "LeftHand"},
        {"hip": "RightUpLeg", "knee": "RightLeg", "ankle": "RightFoot",
         "toe": "RightToeBase_end", "shoulder": "RightArm", "elbow": "RightForeArm",
         "hand": "RightHand"})},
    "cmu_hip": {"pelvis": "Hips", "neck": "Neck", "head_top": "Head_end", **_sided(
        {"hip": "LeftHip", "knee": "LeftKnee", "ankle": "LeftAnkle", "toe": "LeftToe_end",
         "shoulder": "LeftShoulder", "elbow": "LeftElbow", "hand": "LeftWrist"},
        {"hip": "RightHip", "knee": "RightKnee", "ankle": "RightAnkle", "toe": "RightToe_end",
         "shoulder": "RightShoulder", "elbow": "RightElbow", "hand": "RightWrist"})},
    # CMU's ASF/AMC originals: the point at the end of each bone (see
    # bayesmotion.plugins.asf_amc.cmu).
    "cmu_asf": {"pelvis": "root", "neck": "lowerneck", "head_top": "head", **_sided(
        {"hip": "lhipjoint", "knee": "lfemur", "ankle": "ltibia", "toe": "ltoes",
         "shoulder": "lclavicle", "elbow": "lhumerus", "hand": "lradius"},
        {"hip": "rhipjoint", "knee": "rfemur", "ankle": "rtibia", "toe": "rtoes",
         "shoulder": "rclavicle", "elbow": "rhumerus", "hand": "rradius"})},
    "plug_in_gait": {
        "pelvis": ("LASI", "RASI", "LPSI", "RPSI"), "neck": "C7",
        "head_top": ("LFHD", "RFHD", "LBHD", "RBHD"), **_sided(
            {"hip": ("LASI", "LPSI"), "knee": "LKNE", "ankle": "LANK", "toe": "LTOE",
             "shoulder": "LSHO", "elbow": "LELB", "hand": ("LWRA", "LWRB")},
            {"hip": ("RASI", "RPSI"), "knee": "RKNE", "ankle": "RANK", "toe": "RTOE",
             "shoulder": "RSHO", "elbow": "RELB", "hand": ("RWRA", "RWRB")})},
}

MARKER_SETS = [
    MarkerSet("deepmimic", DEEPMIMIC_MARKERS, DEEPMIMIC_STICKS,
              {"deepmimic": {name: name for name in DEEPMIMIC_MARKERS}},
              "the DeepMimic humanoid's 18 markers"),
    MarkerSet("cmu31", CMU_UPLEG, tuple((parent, child) for child, parent in CMU_PARENT.items()),
              {"cmu_upleg": {name: name for name in CMU_UPLEG},
               "cmu_hip": dict(zip(CMU_UPLEG, CMU_HIP)),
               # ASF/AMC: each BVH joint's anatomical place among the bone ends.
               "cmu_asf": {name: BVH_ANATOMICAL_OVERRIDES.get(name, BVH_TO_ASF[name][0])
                           for name in CMU_UPLEG}},
              "CMU's 31-joint skeleton: either BVH naming (LeftUpLeg or LeftHip), or ASF/AMC"),
    MarkerSet("common", COMMON_MARKERS, COMMON_STICKS, COMMON_NAMINGS,
              "17 markers every built-in skeleton maps to"),
]


@hookimpl
def bayesmotion_marker_sets() -> list[MarkerSet]:
    return MARKER_SETS
