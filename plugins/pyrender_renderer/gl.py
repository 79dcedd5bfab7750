"""OpenGL for the pyrender renderer: a headless platform, cached offscreen renderers, and
one clear error for every way OpenGL can fail.

PyOpenGL picks its platform (GLX, EGL, OSMesa) from ``PYOPENGL_PLATFORM`` once, when OpenGL
is first imported, and pyrender picks its context the same way. A machine without a display
(a server, CI, a container) has no GLX, so the platform must be set before that first
import; EGL works there with Mesa's software renderer (llvmpipe) as well as with a GPU.
:func:`choose_platform` therefore runs when this module is imported (at plugin discovery),
and pyrender is imported only inside :func:`offscreen_renderer`, so discovering the plugin
loads no OpenGL.

OpenGL fails in many ways (a missing library is an ImportError, no EGL device a
ValueError, a context that cannot be made an OpenGL or EGL error, an old Mesa a shader
error at the first draw); :func:`opengl_error` turns each into one
:class:`~bayesmotion.errors.PluginError` line that says what was tried and how to fix it.
"""

from __future__ import annotations

import atexit
import logging
import os
import sys
from typing import Any

from bayesmotion.errors import PluginError

log = logging.getLogger(__name__)

#: What to tell the user when OpenGL cannot start, by the platform that was tried.
EGL_PACKAGES = "apt-get install libegl1 libgl1-mesa-dri"
FIXES = {
    "egl": f"install Mesa's EGL and software OpenGL drivers (Debian/Ubuntu: {EGL_PACKAGES}), "
           f"or set PYOPENGL_PLATFORM=osmesa (needs libosmesa6)",
    "osmesa": f"install Mesa's off-screen library for PYOPENGL_PLATFORM=osmesa (Debian/Ubuntu: "
              f"apt-get install libosmesa6), or use EGL: PYOPENGL_PLATFORM=egl with "
              f"{EGL_PACKAGES}",
}
OTHER_FIX = (f"set PYOPENGL_PLATFORM=egl (Debian/Ubuntu: {EGL_PACKAGES}) or "
             f"PYOPENGL_PLATFORM=osmesa (libosmesa6) for headless OpenGL, or run with a "
             f"display")

_renderers: dict[tuple[int, int], Any] = {}


def choose_platform() -> str:
    """Set ``PYOPENGL_PLATFORM=egl`` on Linux without a display unless the user chose a
    platform; returns the platform in force ("" is PyOpenGL's default: GLX on Linux, WGL,
    CGL). Runs when this module is imported (plugin discovery), so that it precedes the
    first import of OpenGL in most programs. Where OpenGL was imported earlier, PyOpenGL
    keeps the platform it loaded (GLX) while pyrender opens an EGL context; with Mesa's
    libglvnd (every current Linux distribution) the GL calls still reach that context,
    and without a display GLX could not work anyway."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        if "PYOPENGL_PLATFORM" not in os.environ:
            if "OpenGL.platform" in sys.modules:
                log.debug("OpenGL was imported before PYOPENGL_PLATFORM was set")
            log.debug("no DISPLAY: using the EGL platform (headless OpenGL)")
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    return os.environ.get("PYOPENGL_PLATFORM", "")


def describe_platform() -> str:
    """The platform tried, in words, for error messages."""
    platform = os.environ.get("PYOPENGL_PLATFORM", "")
    if not platform:
        return "PyOpenGL's default platform (PYOPENGL_PLATFORM unset)"
    words = f"PYOPENGL_PLATFORM={platform}"
    if platform == "egl":
        words += f", EGL device {os.environ.get('EGL_DEVICE_ID', '0')}"
    return words


def opengl_error(error: BaseException, doing: str = "initialised") -> PluginError:
    """One line for an OpenGL failure: what failed, on which platform, the cause, the fix."""
    cause = " ".join(str(error).split()) or "no message"
    fix = FIXES.get(os.environ.get("PYOPENGL_PLATFORM", ""), OTHER_FIX)
    if len(cause) > 300:
        cause = cause[:300] + "..."
    return PluginError(f"renderer 'pyrender': OpenGL could not be {doing} "
                       f"({describe_platform()}): {type(error).__name__}: {cause}. "
                       f"To fix: {fix}.")


def offscreen_renderer(width: int, height: int) -> Any:
    """A ``pyrender.OffscreenRenderer`` of ``width x height`` pixels, made once per size and
    kept for the process (making an OpenGL context costs far more than drawing a frame);
    all are freed at exit. Raises :class:`PluginError` if OpenGL cannot start."""
    key = (int(width), int(height))
    if key in _renderers:
        return _renderers[key]
    choose_platform()
    try:
        import pyrender

        renderer = pyrender.OffscreenRenderer(*key)
    except Exception as error:  # every OpenGL failure becomes the one clear error
        raise opengl_error(error) from error
    log.debug("OpenGL offscreen renderer %dx%d on %s", *key, describe_platform())
    _renderers[key] = renderer
    return renderer


def release_all() -> None:
    """Free every cached renderer's OpenGL context (at exit, while the libraries are still
    loaded: pyrender's own ``__del__`` can run after EGL is gone and crash)."""
    while _renderers:
        _, renderer = _renderers.popitem()
        try:
            renderer.delete()
        except Exception as error:  # freeing at exit must never raise
            log.debug("freeing an OpenGL renderer failed: %s", error)


choose_platform()
atexit.register(release_all)
