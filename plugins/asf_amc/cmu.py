"""How CMU's BVH conversions line up with the ASF/AMC originals (the namings of the marker
sets ``cmu31`` and ``common``, and tests).

CMU's database comes as ASF/AMC and as BVH conversions whose joints carry CMU's BVH names
(``LeftUpLeg``, ``LeftLeg``, ...). A BVH joint sits where an ASF bone *starts*, so it is
named here by the ASF point at that place: the end of the bone before it (the ``asf_amc``
source names every point by the bone that ends there). End sites carry the BVH reader's
names, ``<joint>_end``.

Measured on trial 01_01 (``tests/test_asf_amc.py``): the legs, the hips and the spine up to
``Spine1`` coincide with the ASF points to the BVH's four printed decimals (below 0.01 mm).
The upper body does not, because the conversion leaves out two segments:

* the thorax: ``Spine1`` (the end of ``upperback``) carries the thorax's rotation, but the
  neck and both clavicles start at ``Spine1`` instead of at the thorax's end, so everything
  above is moved by the thorax vector (2.065 units, 11.6 cm in CMU subject 1);
* the wrists: ``LeftHand`` (the end of ``lradius``) carries ``lwrist``'s rotation, but the
  fingers and the thumb start at ``LeftHand`` instead of at the end of ``lwrist``
  (1.74 units, 9.8 cm), so the BVH's hands are that much shorter.

With those two segments taken out of the ASF skeleton the two files agree everywhere.
:data:`BVH_TO_ASF` gives, per BVH point, the ASF point of the same anatomical place and the
ASF segments the BVH omits on the way there.
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, sided_origins

#: BVH joint (CMU names) -> (ASF point, ASF bones the BVH leaves out before it).
#: The BVH point = the ASF point minus the vectors (end - start) of those bones.
BVH_TO_ASF: dict[str, tuple[str, tuple[str, ...]]] = {
    "Hips": ("root", ()),
    "LHipJoint": ("root", ()),
    "LeftUpLeg": ("lhipjoint", ()),          # hip joint centre
    "LeftLeg": ("lfemur", ()),               # knee
    "LeftFoot": ("ltibia", ()),              # ankle
    "LeftToeBase": ("lfoot", ()),            # ball of the foot
    "LeftToeBase_end": ("ltoes", ()),        # toe tip
    "RHipJoint": ("root", ()),
    "RightUpLeg": ("rhipjoint", ()),
    "RightLeg": ("rfemur", ()),
    "RightFoot": ("rtibia", ()),
    "RightToeBase": ("rfoot", ()),
    "RightToeBase_end": ("rtoes", ()),
    "LowerBack": ("root", ()),
    "Spine": ("lowerback", ()),
    "Spine1": ("upperback", ()),             # start of the thorax
    "Neck": ("upperback", ()),               # where the BVH's neck starts (ASF: thorax end)
    "Neck1": ("lowerneck", ("thorax",)),
    "Head": ("upperneck", ("thorax",)),      # base of the head
    "Head_end": ("head", ("thorax",)),       # top of the head
    "LeftShoulder": ("upperback", ()),       # where the BVH's clavicle starts (ASF: thorax end)
    "LeftArm": ("lclavicle", ("thorax",)),   # shoulder joint
    "LeftForeArm": ("lhumerus", ("thorax",)),  # elbow
    "LeftHand": ("lradius", ("thorax",)),    # wrist
    "LeftFingerBase": ("lradius", ("thorax",)),
    "LFingers": ("lhand", ("thorax", "lwrist")),
    "LFingers_end": ("lfingers", ("thorax", "lwrist")),
    "LThumb": ("lradius", ("thorax",)),
    "LThumb_end": ("lthumb", ("thorax", "lwrist")),
    "RightShoulder": ("upperback", ()),
    "RightArm": ("rclavicle", ("thorax",)),
    "RightForeArm": ("rhumerus", ("thorax",)),
    "RightHand": ("rradius", ("thorax",)),
    "RightFingerBase": ("rradius", ("thorax",)),
    "RFingers": ("rhand", ("thorax", "rwrist")),
    "RFingers_end": ("rfingers", ("thorax", "rwrist")),
    "RThumb": ("rradius", ("thorax",)),
    "RThumb_end": ("rthumb", ("thorax", "rwrist")),
}

#: For the three BVH joints that sit at ``Spine1`` by the missing thorax: the ASF point of
#: the same anatomical place (where the neck and the clavicles start), for marker sets that
#: want anatomy rather than the BVH's positions.
BVH_ANATOMICAL_OVERRIDES: dict[str, str] = {
    "Neck": "thorax",
    "LeftShoulder": "thorax",
    "RightShoulder": "thorax",
}

#: The ASF/AMC namings of the sets ``cmu31`` (CMU's BVH skeleton: each BVH joint's
#: anatomical place among the bone ends) and ``common`` (the point at the end of each bone).
NAMINGS = (
    MarkerNaming("cmu31", "cmu_asf", {
        name: BVH_ANATOMICAL_OVERRIDES.get(name, origin)
        for name, (origin, _) in BVH_TO_ASF.items() if not name.endswith("_end")}),
    MarkerNaming("common", "cmu_asf", {
        "pelvis": "root", "neck": "lowerneck", "head_top": "head", **sided_origins(
            {"hip": "lhipjoint", "knee": "lfemur", "ankle": "ltibia", "toe": "ltoes",
             "shoulder": "lclavicle", "elbow": "lhumerus", "hand": "lradius"},
            {"hip": "rhipjoint", "knee": "rfemur", "ankle": "rtibia", "toe": "rtoes",
             "shoulder": "rclavicle", "elbow": "rhumerus", "hand": "rradius"})}),
)
