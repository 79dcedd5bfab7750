"""The ``asf_amc`` source plugin: CMU's ASF skeleton + AMC motion files.

Modules, one job each: :mod:`.text` (safe line reading), :mod:`.asf` (skeletons),
:mod:`.amc` (motions), :mod:`.kinematics` (forward kinematics, vectorised over frames),
:mod:`.source` (the plugin class and its config).
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, hookimpl
from bayesmotion.plugins.asf_amc.cmu import NAMINGS
from bayesmotion.plugins.asf_amc.source import AsfAmcConfig, AsfAmcSource

__all__ = ["AsfAmcConfig", "AsfAmcSource", "bayesmotion_marker_namings",
           "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``asf_amc`` source."""
    return [AsfAmcSource]


@hookimpl
def bayesmotion_marker_namings() -> list[MarkerNaming]:
    """CMU's ASF/AMC points as ``cmu31`` (the BVH skeleton's set) and as ``common``."""
    return list(NAMINGS)
