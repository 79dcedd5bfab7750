"""The project's error types.

Every error a user can cause (a bad file, a bad config value, an impossible plugin
combination, bad observations) is raised as a subclass of :class:`BayesmotionError`, so the
command line can print one clear line for it and exit non-zero, while a genuine bug still
shows its traceback. The data and config errors are also ``ValueError`` subclasses, so
library users can catch them the usual way.
"""

from __future__ import annotations


class BayesmotionError(Exception):
    """Base of every error that is the user's input, not the program's fault."""


class ConfigError(BayesmotionError, ValueError):
    """A config value that cannot work; the message names the config key."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.reason = message
        super().__init__(f"config key '{key}': {message}")


class DataError(BayesmotionError, ValueError):
    """A data file that cannot be read; the message names the file and the line or frame."""

    def __init__(self, path: object, message: str, *, line: int | None = None,
                 frame: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.frame = frame
        where = self.path
        if line is not None:
            where += f", line {line}"
        if frame is not None:
            where += f", frame {frame}"
        super().__init__(f"{where}: {message}")


class ObservationError(BayesmotionError, ValueError):
    """Observations that cannot be used as given (NaN where a value is claimed, bad shapes)."""


class NumericalError(BayesmotionError, ArithmeticError):
    """A computed number that is NaN or infinite, caught where it arose; the message names
    the step and the plugin that produced it, and the segment or key where it appeared."""


class PluginError(BayesmotionError):
    """A plugin that cannot be found, loaded or combined with the others."""


class CapabilityError(PluginError):
    """Two plugins that cannot work together; raised before any work is done."""
