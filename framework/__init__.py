"""bayesmotion: 3-D human motion from a single camera's 2-D view, by Bayesian inference with
a motion prior learned from motion capture (Leventon and Freeman, 1998), as a plugin
framework. This package is the core; the built-in plugins live in ``plugins``."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("bayesmotion")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
