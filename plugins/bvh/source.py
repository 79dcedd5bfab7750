"""The ``bvh`` source: motion capture in BVH files (CMU's conversions, most mocap tools).

Each file becomes one clip whose markers are all its joints and end sites (joint centres,
in the file's order), with a stick from every node to its parent. BVH declares no units;
``scale`` says how many metres one file unit is.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bayesmotion.data.axes import y_up_to_z_up
from bayesmotion.data.file_source import FileSource, FileSourceConfig, ParsedMotion
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.bvh.kinematics import forward_kinematics
from bayesmotion.plugins.bvh.parser import read_bvh

logger = logging.getLogger(__name__)

#: Metres per unit of CMU's BVH conversions: their lengths are in 1/0.45 inch
#: (CMU's FAQ): (1 / 0.45) * 2.54 / 100 = 0.056444 m.
CMU_SCALE: float = (1.0 / 0.45) * 2.54 / 100.0

#: Changes whenever a change of the reader changes what ``read_file`` returns, so that
#: cached parses from an older reader are not reused.
READER_VERSION = 2


def frame_rate(frame_time: float) -> float:
    """Frames per second from a BVH ``Frame Time``.

    Files print the frame time with few decimals (CMU: ``.0083333`` for 120 Hz, which is
    120.0005 Hz), so a rate within 0.01% of a whole number is taken as that number: the
    experiment's 20 fps then falls exactly on every 6th frame instead of between frames.
    """
    rate = 1.0 / frame_time
    nearest = round(rate)
    return float(nearest) if nearest > 0 and abs(rate - nearest) <= 1e-4 * rate else rate


@dataclass
class BvhConfig(FileSourceConfig):
    """Options of the ``bvh`` source (those of every file source).

    ``scale`` is metres per file unit. A BVH file does not say its units, so null means
    CMU's: (1 / 0.45) * 2.54 / 100 = 0.056444 m per unit, right for the CMU database's BVH
    conversions (the data the project tests with); set 0.01 for files in centimetres, 1.0
    for metres.
    """


class BvhSource(FileSource):
    """Joints and end sites of BVH files as markers, in metres and the project's axes."""

    name: ClassVar[str] = "bvh"
    Config: ClassVar[type] = BvhConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers", "sticks"})
    file_extensions: ClassVar[tuple[str, ...]] = (".bvh",)

    @property
    def scale(self) -> float:
        """Metres per file unit: ``config.scale``, or :data:`CMU_SCALE` when it is null."""
        configured = getattr(self.config, "scale", None)
        if configured is None:
            return CMU_SCALE
        value = float(configured)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError("source.scale", f"must be a positive number of metres per file "
                                              f"unit, got {configured}")
        return value

    def cache_options(self, path: Path | None = None) -> dict[str, Any]:
        # The resolved scale (not null), so that a change of the default misses the cache.
        return {"scale": self.scale, "reader": READER_VERSION}

    def read_file(self, path: Path) -> ParsedMotion:
        """Parse one BVH file into joint and end-site positions (metres, z up).

        Raises :class:`DataError` (naming the file, and the line or frame) for any file that
        is not a well-formed BVH file; see :mod:`bayesmotion.plugins.bvh.parser`.
        """
        scale = self.scale
        bvh = read_bvh(path)
        with np.errstate(over="ignore", invalid="ignore"):
            positions = y_up_to_z_up(forward_kinematics(bvh) * scale)
        finite = np.isfinite(positions).all(axis=(1, 2))
        if not finite.all():
            frame = int(np.flatnonzero(~finite)[0])
            raise DataError(path, f"joint positions overflow at scale {scale:g}",
                            line=bvh.line_of_frame(frame), frame=frame)
        logger.debug("%s: %d frames of %d joints at %g fps", path, bvh.n_frames,
                     len(bvh.joints), 1.0 / bvh.frame_time)
        return ParsedMotion(positions=positions, names=bvh.names, fps=frame_rate(bvh.frame_time),
                            sticks=bvh.sticks, units=f"file units x {scale:.6g} m")
