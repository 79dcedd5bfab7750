"""The ``analytic_blur`` renderer plugin: Gaussian-blurred sticks in closed form.

Modules: :mod:`.model` (the formulas in numpy and CasADi: responses, analytic Jacobian) and
:mod:`.renderer` (the plugin class: markers through the camera to responses and images).
"""

from __future__ import annotations

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.analytic_blur.renderer import AnalyticBlurConfig, AnalyticBlurRenderer

__all__ = ["AnalyticBlurConfig", "AnalyticBlurRenderer", "bayesmotion_plugins"]


@hookimpl
def bayesmotion_plugins() -> list[type]:
    """The plugin classes of this module: the ``analytic_blur`` renderer."""
    return [AnalyticBlurRenderer]
