"""The ``deepmimic`` source plugin: pybullet's DeepMimic humanoid clips, the default data.

Modules, one job each: :mod:`.urdf` (skeleton), :mod:`.motion_file` (joint-angle files),
:mod:`.resample` (uniform frame rate in joint space), :mod:`.kinematics` (forward
kinematics), :mod:`.markers` (marker points and sticks), :mod:`.axes` (DeepMimic to project
axes), :mod:`.source` (the plugin class and its config).
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, MarkerSet, hookimpl
from bayesmotion.plugins.deepmimic.markers import MARKER_NAMES, STICK_NAMES
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

__all__ = ["DeepMimicConfig", "DeepMimicSource", "bayesmotion_marker_namings",
           "bayesmotion_marker_sets", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``deepmimic`` source."""
    return [DeepMimicSource]


@hookimpl
def bayesmotion_marker_sets() -> list[MarkerSet]:
    """The humanoid's own 18 markers, as the source gives them."""
    return [MarkerSet("deepmimic", MARKER_NAMES, STICK_NAMES,
                      {"deepmimic": {name: name for name in MARKER_NAMES}},
                      "the DeepMimic humanoid's 18 markers")]


@hookimpl
def bayesmotion_marker_namings() -> list[MarkerNaming]:
    """Every marker by its own name: ``common``'s markers are among the humanoid's."""
    return [MarkerNaming("common", "deepmimic", {name: name for name in MARKER_NAMES})]
