"""The ``pyrender`` renderer plugin: the stick figure drawn as lit cylinders by OpenGL
(pyrender, offscreen; headless through EGL), as grey images in [0, 1].

Modules: :mod:`.gl` (choosing the OpenGL platform, cached offscreen renderers, one clear
error when OpenGL cannot start) and :mod:`.renderer` (the scene, the camera, the
backgrounds and the plugin class). Discovering the plugin imports neither pyrender nor
OpenGL: they load on the first drawing.
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.pyrender_renderer.renderer import PyrenderConfig, PyrenderRenderer

__all__ = ["PyrenderConfig", "PyrenderRenderer", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``pyrender`` renderer."""
    return [PyrenderRenderer]
