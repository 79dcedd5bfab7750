"""The ``bvh`` source plugin: motion capture in BVH files, such as CMU's.

Modules, one job each: :mod:`.parser` (reading and checking the file), :mod:`.kinematics`
(joint positions from the channels, over all frames), :mod:`.source` (the plugin class, its
config, units and axes).
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.bvh.source import CMU_SCALE, BvhConfig, BvhSource

__all__ = ["CMU_SCALE", "BvhConfig", "BvhSource", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``bvh`` source."""
    return [BvhSource]
