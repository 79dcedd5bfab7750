"""The ``c3d`` source plugin: labelled marker trajectories from C3D motion-capture files.

Modules: :mod:`.structure` (a pure-Python check of the file's structure, so that a corrupt
file is an error, not a crash of ezc3d), :mod:`.source` (the plugin class and its config).
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, hookimpl, sided_origins
from bayesmotion.plugins.c3d.source import C3dConfig, C3dSource

__all__ = ["C3dConfig", "C3dSource", "bayesmotion_marker_namings", "bayesmotion_plugins"]

#: Vicon Plug-in Gait labels as ``common``, approximately: those markers sit on the skin, so
#: joint centres are estimated as means of nearby markers.
PLUG_IN_GAIT = MarkerNaming("common", "plug_in_gait", {
    "pelvis": ("LASI", "RASI", "LPSI", "RPSI"), "neck": "C7",
    "head_top": ("LFHD", "RFHD", "LBHD", "RBHD"), **sided_origins(
        {"hip": ("LASI", "LPSI"), "knee": "LKNE", "ankle": "LANK", "toe": "LTOE",
         "shoulder": "LSHO", "elbow": "LELB", "hand": ("LWRA", "LWRB")},
        {"hip": ("RASI", "RPSI"), "knee": "RKNE", "ankle": "RANK", "toe": "RTOE",
         "shoulder": "RSHO", "elbow": "RELB", "hand": ("RWRA", "RWRB")})})


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``c3d`` source."""
    return [C3dSource]


@hookimpl
def bayesmotion_marker_namings() -> list[MarkerNaming]:
    """Plug-in Gait labels as the markers of ``common``."""
    return [PLUG_IN_GAIT]
