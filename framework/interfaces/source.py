"""Source plugins: where motion clips come from."""

from __future__ import annotations

from abc import abstractmethod
from pathlib import Path
from typing import ClassVar

from bayesmotion.data.clip import Clip
from bayesmotion.interfaces.base import Plugin


class Source(Plugin):
    """Loads motion clips as marker trajectories.

    ``load`` returns clips in the project's axes (x right, y depth, z up), in metres,
    resampled to ``fps`` frames per second. Every clip of one source has the same markers in
    the same order, so their segments can be stacked. Errors in the files are raised as
    :class:`bayesmotion.errors.DataError`, naming the file and line or frame.
    """

    kind: ClassVar[str] = "source"
    #: File name extensions (lower case, with the dot) of the files :meth:`load_file` reads;
    #: ``bayesmotion-data`` picks the source for a file by its extension.
    file_extensions: ClassVar[tuple[str, ...]] = ()

    @abstractmethod
    def load(self, fps: float) -> list[Clip]:
        """Return every clip of this source, resampled to ``fps``."""

    def load_file(self, path: Path, fps: float | None = None) -> Clip:
        """One file of this source's format as a clip, at ``fps`` (None: the file's rate)."""
        raise NotImplementedError(f"source '{self.name}' does not read single files")
