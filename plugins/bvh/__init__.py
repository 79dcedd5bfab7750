"""The ``bvh`` source plugin: motion capture in BVH files, such as CMU's.

Modules, one job each: :mod:`.parser` (reading and checking the file), :mod:`.kinematics`
(joint positions from the channels, over all frames), :mod:`.source` (the plugin class, its
config, units and axes), :mod:`.cmu` (CMU's skeleton as a marker set).
"""

from __future__ import annotations

from bayesmotion import MarkerNaming, MarkerSet, hookimpl
from bayesmotion.plugins.bvh.cmu import CMU31, COMMON_NAMINGS
from bayesmotion.plugins.bvh.source import CMU_SCALE, BvhConfig, BvhSource

__all__ = ["CMU_SCALE", "BvhConfig", "BvhSource", "bayesmotion_marker_namings",
           "bayesmotion_marker_sets", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``bvh`` source."""
    return [BvhSource]


@hookimpl
def bayesmotion_marker_sets() -> list[MarkerSet]:
    """CMU's 31-joint skeleton, ``cmu31``, in both of CMU's BVH namings."""
    return [CMU31]


@hookimpl
def bayesmotion_marker_namings() -> list[MarkerNaming]:
    """Both CMU BVH namings of ``common``."""
    return list(COMMON_NAMINGS)
