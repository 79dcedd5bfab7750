"""The ``c3d`` source plugin: labelled marker trajectories from C3D motion-capture files.

Modules: :mod:`.structure` (a pure-Python check of the file's structure, so that a corrupt
file is an error, not a crash of ezc3d), :mod:`.source` (the plugin class and its config).
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.c3d.source import C3dConfig, C3dSource

__all__ = ["C3dConfig", "C3dSource", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``c3d`` source."""
    return [C3dSource]
