"""A test plugin that adds marker namings: one good, and one broken in each way."""

from bayesmotion import MarkerNaming, hookimpl
from bayesmotion.plugins.marker_sets import COMMON_MARKERS

UPPER = {name: name.upper() for name in COMMON_MARKERS}


@hookimpl
def bayesmotion_marker_namings():
    return [
        MarkerNaming("common", "upper_case", {**UPPER, "not_a_common_marker": "X"}),
        MarkerNaming("no_such_set", "orphan", UPPER),
        MarkerNaming("common", "incomplete", {"pelvis": "PELVIS"}),
        MarkerNaming("common", "cmu_asf", UPPER),
        "not a naming",
    ]
