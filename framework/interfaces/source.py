"""Source plugins: where motion clips come from."""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

from framework.clip import Clip
from framework.interfaces.base import Plugin


class Source(Plugin):
    """Loads motion clips as marker trajectories.

    ``load`` returns clips in the project's axes (x right, y depth, z up), in metres,
    resampled to ``fps`` frames per second. Every clip of one source has the same markers in
    the same order, so their segments can be stacked. Errors in the files are raised as
    :class:`framework.errors.DataError`, naming the file and line or frame.
    """

    kind: ClassVar[str] = "source"

    @abstractmethod
    def load(self, fps: float) -> list[Clip]:
        """Return every clip of this source, resampled to ``fps``."""
