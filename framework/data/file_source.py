"""The common half of every source that reads motion files (BVH, ASF/AMC, C3D, ...).

A file source plugin only says how to read one file into a :class:`ParsedMotion` (positions
in metres, project axes, at the file's own rate); this base class does the rest the same way
for every format: expanding ``paths`` (files, folders, globs), caching the parse on disk,
trimming, resampling to the experiment's rate, and naming the clips.
"""

from __future__ import annotations

import glob
import logging
from abc import abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Optional

import numpy as np

from bayesmotion.config.checks import number
from bayesmotion.data.clip import Clip
from bayesmotion.data.parse_cache import cached_arrays
from bayesmotion.data.resample import MAX_FRAMES, resample_positions, resampled_count, trim
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.interfaces.base import PluginConfig
from bayesmotion.interfaces.source import Source
from bayesmotion.progress import progress

log = logging.getLogger(__name__)


@dataclass
class ParsedMotion:
    """One file's motion: ``positions (T, M, 3)`` in metres, project axes (x right, y depth,
    z up), NaN where a marker is not seen; the point names; sticks as index pairs; the
    file's frame rate; and the file's own units (for ``bayesmotion-data info``)."""

    positions: np.ndarray
    names: tuple[str, ...]
    fps: float
    sticks: tuple[tuple[int, int], ...] = ()
    units: str = "m"
    metadata: dict[str, Any] = field(default_factory=dict)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"positions": np.asarray(self.positions, dtype=np.float64),
                "names": np.array(self.names, dtype=str),
                "fps": np.array(float(self.fps)),
                "sticks": np.array(self.sticks, dtype=np.int64).reshape(-1, 2),
                "units": np.array(self.units)}

    @staticmethod
    def check_arrays(arrays: dict[str, np.ndarray]) -> None:
        """Raise ValueError unless ``arrays`` are what :meth:`to_arrays` makes: positions
        ``(T, M, 3)`` floats (NaN for gaps, nothing infinite), M names, a positive finite
        rate, sticks joining two of the M points, and the units."""
        missing = {"positions", "names", "fps", "sticks", "units"} - set(arrays)
        if missing:
            raise ValueError(f"no array {', '.join(sorted(missing))}")
        positions, names = arrays["positions"], arrays["names"]
        if positions.dtype.kind != "f" or positions.ndim != 3 or positions.shape[2] != 3:
            raise ValueError(f"positions of shape {positions.shape} and type "
                             f"{positions.dtype}, not (T, M, 3) floats")
        if np.isinf(positions).any():
            raise ValueError("infinite positions")
        if names.ndim != 1 or names.dtype.kind != "U" or len(names) != positions.shape[1]:
            raise ValueError(f"{names.shape} names for {positions.shape[1]} points")
        fps, sticks = arrays["fps"], arrays["sticks"]
        if fps.shape != () or fps.dtype.kind != "f" or not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"frame rate {fps!r}")
        if (sticks.ndim != 2 or sticks.shape[1] != 2 or sticks.dtype.kind not in "iu"
                or (sticks.size and (sticks.min() < 0 or sticks.max() >= len(names)))):
            raise ValueError(f"sticks of shape {sticks.shape} do not join the points")
        if arrays["units"].shape != () or arrays["units"].dtype.kind != "U":
            raise ValueError("units is not one string")

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "ParsedMotion":
        return cls(arrays["positions"], tuple(str(n) for n in arrays["names"]),
                   float(arrays["fps"]), tuple(tuple(int(i) for i in s) for s in arrays["sticks"]),
                   str(arrays["units"]))


@dataclass
class FileSourceConfig(PluginConfig):
    """Options every file source has.

    Attributes:
        paths: files, folders (every file of the format in them) or glob patterns; each
            file is one sequence, named by its file stem.
        scale: file units to metres; null takes the format's own rule (see each source).
        trim_start_s, trim_end_s: keep only this part of every file (seconds; null: to the end).
        cache: keep parsed files on disk (keyed by content and options) for the next run.
    """

    paths: list[str] = field(default_factory=list)
    scale: Optional[float] = number(None, gt=0, le=1e6)
    trim_start_s: float = number(0.0, ge=0, le=1e7)
    trim_end_s: Optional[float] = number(None, ge=0, le=1e7)
    cache: bool = True


class FileSource(Source):
    """A source of motion files of one format; subclasses implement :meth:`read_file`."""

    #: File name extensions of this format, lower case with the dot (".bvh").
    file_extensions: ClassVar[tuple[str, ...]] = ()
    Config: ClassVar[type] = FileSourceConfig

    @abstractmethod
    def read_file(self, path: Path) -> ParsedMotion:
        """Parse one file; raise :class:`DataError` naming the file and line or frame."""

    def cache_options(self, path: Path | None = None) -> dict[str, Any]:
        """What changes :meth:`read_file`'s result for ``path`` besides the file's content
        (part of the cache key): options, and any other file the reading depends on."""
        return {"scale": getattr(self.config, "scale", None)}

    def read_cached(self, path: Path) -> ParsedMotion:
        """:meth:`read_file` through the on-disk cache."""
        enabled = bool(getattr(self.config, "cache", True))
        arrays = cached_arrays(path, self.name, self.cache_options(path),
                               lambda: self.read_file(path).to_arrays(), enabled=enabled,
                               check=ParsedMotion.check_arrays)
        return ParsedMotion.from_arrays(arrays)

    def files(self) -> list[Path]:
        """The files ``paths`` names, sorted, each once."""
        patterns = list(getattr(self.config, "paths", []) or [])
        if not patterns:
            raise ConfigError("source.paths", f"source '{self.name}' needs files: "
                                              f"source.paths=[FILE, FOLDER or GLOB, ...]")
        found: dict[Path, None] = {}
        for pattern in patterns:
            path = Path(pattern).expanduser()
            if path.is_dir():
                matches = [p for p in sorted(path.iterdir())
                           if p.suffix.lower() in self.file_extensions]
            elif path.is_file():
                matches = [path]
            else:
                matches = [Path(p) for p in sorted(glob.glob(str(path), recursive=True))
                           if Path(p).is_file()]
            if not matches:
                raise ConfigError("source.paths", f"'{pattern}' names no "
                                                  f"{'/'.join(self.file_extensions)} file")
            for match in matches:
                found[match.resolve()] = None
        return list(found)

    def clip_from(self, path: Path, motion: ParsedMotion, fps: float | None) -> Clip:
        """Trim and resample one parsed file into a clip at ``fps`` (None: the file's)."""
        cfg = self.config
        positions = trim(motion.positions, motion.fps, float(getattr(cfg, "trim_start_s", 0.0)),
                         getattr(cfg, "trim_end_s", None))
        if positions.shape[0] == 0:
            raise DataError(path, f"no frames left after trimming to "
                                  f"[{cfg.trim_start_s}, {cfg.trim_end_s}] s")
        rate = motion.fps if fps is None else float(fps)
        count = resampled_count(positions.shape[0], motion.fps, rate)
        if not count <= MAX_FRAMES:
            raise DataError(path, f"{positions.shape[0]} frames at {motion.fps:g} fps would "
                                  f"become {count:.3g} frames at {rate:g} fps, more than "
                                  f"{MAX_FRAMES}: is its frame rate right?")
        positions = resample_positions(positions, motion.fps, rate)
        return Clip(path.stem, positions, rate, motion.names, motion.sticks, str(path),
                    {"source_fps": motion.fps, "units": motion.units, **motion.metadata})

    def load_file(self, path: Path, fps: float | None = None) -> Clip:
        path = Path(path)
        return self.clip_from(path, self.read_cached(path), fps)

    def load(self, fps: float) -> list[Clip]:
        clips = []
        names: dict[str, Path] = {}
        files = self.files()
        for path in progress(files, desc=f"{self.name}: reading", unit="file"):
            clip = self.load_file(path, fps)
            if clip.name in names:
                raise ConfigError("source.paths", f"{names[clip.name]} and {path} are both "
                                                  f"called '{clip.name}'; sequence names "
                                                  f"come from file names and must differ")
            names[clip.name] = path
            clips.append(clip)
        log.info("%s: %d file(s), %d frames at %g fps", self.name, len(clips),
                 sum(c.n_frames for c in clips), fps)
        return clips
