"""bayesmotion: 3-D human motion from a single camera's 2-D view, by Bayesian inference with
a motion prior learned from motion capture (Leventon and Freeman, 1998), as a plugin
framework.

The public API, for plugin authors and scripts, is what this module exports: the
interfaces of the plugin kinds, the hook marker, config helpers, the data types plugins
exchange, and the errors. Everything else (``bayesmotion.pipeline``, ``bayesmotion.outputs``,
...) is the framework's own and may change between versions::

    from bayesmotion import PluginConfig, Prior, hookimpl, number

The names are resolved on first use (PEP 562), so ``import bayesmotion`` stays cheap and the
framework's modules can import one another without cycles.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("bayesmotion")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

#: Public name -> the module that defines it.
_PUBLIC = {
    # Extension points.
    "hookimpl": "bayesmotion.hookspecs",
    "hookspec": "bayesmotion.hookspecs",
    # The interfaces of the plugin kinds, and what they exchange.
    "Plugin": "bayesmotion.interfaces",
    "PluginConfig": "bayesmotion.interfaces",
    "Source": "bayesmotion.interfaces",
    "Prior": "bayesmotion.interfaces",
    "Observation": "bayesmotion.interfaces",
    "Renderer": "bayesmotion.interfaces",
    "Camera": "bayesmotion.interfaces",
    "FigureReference": "bayesmotion.interfaces",
    "Solver": "bayesmotion.interfaces",
    "GaussianMixture": "bayesmotion.interfaces",
    "ObservationBatch": "bayesmotion.interfaces",
    "ObservationContext": "bayesmotion.interfaces",
    "StudentT": "bayesmotion.interfaces",
    "SensorGrid": "bayesmotion.interfaces",
    "Solution": "bayesmotion.interfaces",
    "ComponentAnswers": "bayesmotion.interfaces",
    "Metric": "bayesmotion.interfaces",
    "MetricContext": "bayesmotion.interfaces",
    "segment_distance": "bayesmotion.interfaces",
    "joint_distance": "bayesmotion.interfaces",
    "Exporter": "bayesmotion.interfaces",
    "MarkerTrack": "bayesmotion.interfaces",
    "Capability": "bayesmotion.capabilities",
    # Config fields with declared bounds.
    "number": "bayesmotion.config.checks",
    "items": "bayesmotion.config.checks",
    "option": "bayesmotion.config.checks",
    # Data.
    "Clip": "bayesmotion.data.clip",
    "MarkerSet": "bayesmotion.data.marker_selection",
    "MarkerNaming": "bayesmotion.data.marker_selection",
    "sided_origins": "bayesmotion.data.marker_selection",
    "FileSource": "bayesmotion.data.file_source",
    "FileSourceConfig": "bayesmotion.data.file_source",
    "ParsedMotion": "bayesmotion.data.file_source",
    "SegmentLayout": "bayesmotion.segments.cutting",
    "SegmentSet": "bayesmotion.segments.cutting",
    "PcaBasis": "bayesmotion.inference.pca_basis",
    "ImageCamera": "bayesmotion.imaging.camera",
    "camera_axes": "bayesmotion.imaging.camera",
    "projection_matrix": "bayesmotion.imaging.camera",
    "Calibration": "bayesmotion.imaging.calibration",
    "calibrated_camera": "bayesmotion.imaging.calibration",
    "level_world": "bayesmotion.imaging.world_frame",
    "in_metres": "bayesmotion.imaging.world_frame",
    # -- an interactive estimate: springs change, the touched segments re-solve
    "Session": "bayesmotion.pipeline.session",
    "SessionUpdate": "bayesmotion.pipeline.session",
    # Errors a plugin raises for what a user got wrong.
    "BayesmotionError": "bayesmotion.errors",
    "ConfigError": "bayesmotion.errors",
    "DataError": "bayesmotion.errors",
    "ObservationError": "bayesmotion.errors",
    "NumericalError": "bayesmotion.errors",
    "PluginError": "bayesmotion.errors",
    "CapabilityError": "bayesmotion.errors",
}

#: Public modules: opening a user's files without hanging, exhausting memory or a traceback
#: (every source reading its own format needs it).
_PUBLIC_MODULES = {
    "input_files": "bayesmotion.data.input_files",
}

__all__ = ["__version__", *_PUBLIC, *_PUBLIC_MODULES]


def __getattr__(name: str) -> Any:
    if name in _PUBLIC_MODULES:
        value = import_module(_PUBLIC_MODULES[name])
        globals()[name] = value
        return value
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'bayesmotion' has no attribute '{name}'")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC) | set(_PUBLIC_MODULES))
