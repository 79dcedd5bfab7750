"""The marker set ``common``: the markers every built-in skeleton maps to.

17 markers: pelvis, neck, head top and both hips, knees, ankles, toes, shoulders, elbows
and hands, so a prior trained on one source can be tested on another. The set has no
naming of its own: each source plugin adds how its points map to it (hook
``bayesmotion_marker_namings``): ``deepmimic``, ``cmu_upleg`` and ``cmu_hip`` (BVH),
``cmu_asf`` (ASF/AMC), ``plug_in_gait`` (C3D).
"""

from __future__ import annotations

from bayesmotion import MarkerSet, hookimpl

SIDES = ("left", "right")

COMMON_MARKERS = ("pelvis", "neck", "head_top") + tuple(
    f"{side}_{part}" for side in SIDES
    for part in ("hip", "knee", "ankle", "toe", "shoulder", "elbow", "hand"))
COMMON_STICKS = (("pelvis", "neck"), ("neck", "head_top")) + tuple(
    stick for side in SIDES for stick in (
        ("pelvis", f"{side}_hip"), (f"{side}_hip", f"{side}_knee"),
        (f"{side}_knee", f"{side}_ankle"), (f"{side}_ankle", f"{side}_toe"),
        ("neck", f"{side}_shoulder"), (f"{side}_shoulder", f"{side}_elbow"),
        (f"{side}_elbow", f"{side}_hand")))

COMMON = MarkerSet("common", COMMON_MARKERS, COMMON_STICKS, {},
                   "17 markers every built-in skeleton maps to")


@hookimpl
def bayesmotion_marker_sets() -> list[MarkerSet]:
    return [COMMON]
