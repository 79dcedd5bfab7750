"""CMU's 31-joint BVH skeleton: the marker set ``cmu31`` and the BVH namings of ``common``.

CMU's BVH conversions come in two namings of the same joints: ``LeftUpLeg`` (01_01.bvh) and
``LeftHip`` (131_*.bvh). End sites carry the BVH reader's names, ``<joint>_end``.
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, MarkerSet, sided_origins

#: The joints in the ``LeftUpLeg`` naming, in file order ...
CMU_UPLEG = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LFingers",
    "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RFingers",
    "RThumb",
)
#: ... and the same joints in the ``LeftHip`` naming.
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

CMU31 = MarkerSet(
    "cmu31", CMU_UPLEG, tuple((parent, child) for child, parent in CMU_PARENT.items()),
    {"cmu_upleg": {name: name for name in CMU_UPLEG}, "cmu_hip": dict(zip(CMU_UPLEG, CMU_HIP))},
    "CMU's 31-joint skeleton: either BVH naming (LeftUpLeg or LeftHip), or ASF/AMC")

#: How both BVH namings map to ``common``. DeepMimic's neck joint sits where CMU's upper
#: neck (``Neck1``) does; toes are the tips.
COMMON_NAMINGS = (
    MarkerNaming("common", "cmu_upleg", {
        "pelvis": "Hips", "neck": "Neck1", "head_top": "Head_end", **sided_origins(
            {"hip": "LeftUpLeg", "knee": "LeftLeg", "ankle": "LeftFoot",
             "toe": "LeftToeBase_end", "shoulder": "LeftArm", "elbow": "LeftForeArm",
             "hand": "LeftHand"},
            {"hip": "RightUpLeg", "knee": "RightLeg", "ankle": "RightFoot",
             "toe": "RightToeBase_end", "shoulder": "RightArm", "elbow": "RightForeArm",
             "hand": "RightHand"})}),
    MarkerNaming("common", "cmu_hip", {
        "pelvis": "Hips", "neck": "Neck", "head_top": "Head_end", **sided_origins(
            {"hip": "LeftHip", "knee": "LeftKnee", "ankle": "LeftAnkle", "toe": "LeftToe_end",
             "shoulder": "LeftShoulder", "elbow": "LeftElbow", "hand": "LeftWrist"},
            {"hip": "RightHip", "knee": "RightKnee", "ankle": "RightAnkle",
             "toe": "RightToe_end", "shoulder": "RightShoulder", "elbow": "RightElbow",
             "hand": "RightWrist"})}),
)
