"""The ``deepmimic`` source plugin: pybullet's DeepMimic humanoid clips, the default data.

Modules, one job each: :mod:`.urdf` (skeleton), :mod:`.motion_file` (joint-angle files),
:mod:`.resample` (uniform frame rate in joint space), :mod:`.kinematics` (forward
kinematics), :mod:`.markers` (marker points and sticks), :mod:`.axes` (DeepMimic to project
axes), :mod:`.source` (the plugin class and its config).
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

__all__ = ["DeepMimicConfig", "DeepMimicSource", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``deepmimic`` source."""
    return [DeepMimicSource]
