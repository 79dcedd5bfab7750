"""The ``asf_amc`` source: CMU's native motion-capture format, an ASF skeleton + AMC motions.

Each AMC file is one sequence. Its skeleton is ``source.skeleton`` when set, else found next
to it by CMU's naming (``01_01.amc`` -> ``01.asf``), else the only ``.asf`` in its folder.
Points: ``root`` and the end of every bone, named by the bone (``lhipjoint``: the hip joint
centre, ``lfemur``: the knee, ``ltibia``: the ankle, ``lfoot``: the toe base, ``head``: the
head top, ...), in metres and the project's axes; sticks join each bone's start and end.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Optional

import numpy as np

from bayesmotion.config.checks import number
from bayesmotion.data.axes import y_up_to_z_up
from bayesmotion.data.file_source import FileSource, FileSourceConfig, ParsedMotion
from bayesmotion.data.parse_cache import file_digest
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.asf_amc.amc import parse_amc
from bayesmotion.plugins.asf_amc.asf import Skeleton, parse_asf
from bayesmotion.plugins.asf_amc.kinematics import forward_kinematics

log = logging.getLogger(__name__)

#: Bumped when a change here changes what a file reads as (part of the cache key).
READER_VERSION = 1
#: CMU's capture rate; AMC files do not state theirs.
CMU_FPS = 120.0


@dataclass
class AsfAmcConfig(FileSourceConfig):
    """Options of the ``asf_amc`` source (and every file source's: paths, scale, trims, cache).

    Attributes:
        skeleton: the ASF file of every AMC file; null: for ``NN_MM.amc`` the file
            ``NN.asf`` in the same folder (CMU's naming), else the only ``.asf`` there.
        file_fps: the AMC files' frame rate (they do not state it); CMU's is 120.
        scale: metres per file unit; null: CMU's rule from the ASF's ``:units length L``,
            lengths in 1/L inch, so ``(1 / L) * 0.0254``.
    """

    skeleton: Optional[str] = None
    file_fps: float = number(CMU_FPS, gt=0, le=100_000)


def skeleton_for(amc: Path) -> Path:
    """The ASF file of ``amc`` by CMU's naming, else the only ASF file of its folder."""
    folder = amc.parent
    try:
        asf_files = sorted(p for p in folder.iterdir()
                           if p.suffix.lower() == ".asf" and p.is_file())
    except OSError as exc:
        raise DataError(amc, f"cannot list its folder to find its skeleton: {exc}") from None
    looked_for = []
    if "_" in amc.stem:
        subject = amc.stem.rsplit("_", 1)[0]
        looked_for.append(f"{subject}.asf")
        for candidate in asf_files:
            if candidate.stem == subject:
                return candidate
        for candidate in asf_files:
            if candidate.stem.lower() == subject.lower():
                return candidate
    if len(asf_files) == 1:
        return asf_files[0]
    looked_for.append("the only .asf file of the folder")
    found = (f"found {len(asf_files)}: {', '.join(p.name for p in asf_files[:5])}"
             if asf_files else "found none")
    raise DataError(amc, f"no skeleton for this motion: looked in {folder} for "
                         f"{' and for '.join(looked_for)}, {found}; set source.skeleton=FILE.asf")


class AsfAmcSource(FileSource):
    """ASF/AMC motion capture (CMU's database) as joint points: the root and every bone end."""

    name: ClassVar[str] = "asf_amc"
    Config: ClassVar[type] = AsfAmcConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers", "sticks"})
    file_extensions: ClassVar[tuple[str, ...]] = (".amc",)

    def _configured_skeleton(self) -> Optional[Path]:
        configured = getattr(self.config, "skeleton", None)
        if not configured:
            return None
        path = Path(configured).expanduser()
        if not path.is_file():
            raise ConfigError("source.skeleton", f"'{configured}' is not a file")
        return path

    def skeleton_path(self, amc: Path) -> Path:
        """The ASF file that ``amc`` is read with."""
        return self._configured_skeleton() or skeleton_for(Path(amc))

    def _file_fps(self) -> float:
        fps = getattr(self.config, "file_fps", CMU_FPS)
        try:
            fps = float(fps)
        except (TypeError, ValueError):
            raise ConfigError("source.file_fps", f"must be a number, got {fps!r}") from None
        if not (math.isfinite(fps) and fps > 0):
            raise ConfigError("source.file_fps", f"must be a positive number, got {fps}")
        return fps

    def cache_options(self, path: Optional[Path] = None) -> dict[str, Any]:
        """What changes a file's result besides its content: scale, frame rate, the skeleton
        (its path and content digest: for ``path``, or the configured one)."""
        skeleton = self.skeleton_path(path) if path is not None else self._configured_skeleton()
        return {"scale": getattr(self.config, "scale", None), "file_fps": self._file_fps(),
                "skeleton": str(skeleton.resolve()) if skeleton else None,
                "skeleton_sha256": file_digest(skeleton) if skeleton else None,
                "reader": READER_VERSION}

    def scale_for(self, skeleton: Skeleton) -> float:
        """Metres per file unit: ``source.scale``, else CMU's 1/L inch."""
        scale = getattr(self.config, "scale", None)
        if scale is None:
            return skeleton.metres_per_unit()
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError("source.scale", f"must be a positive number, got {scale}")
        return scale

    def read_file(self, path: Path) -> ParsedMotion:
        path = Path(path)
        asf_path = self.skeleton_path(path)
        skeleton = parse_asf(asf_path)
        motion = parse_amc(path, skeleton.dof_counts())
        scale = self.scale_for(skeleton)
        with np.errstate(all="ignore"):
            points = y_up_to_z_up(forward_kinematics(skeleton, motion) * scale)
        if not np.isfinite(points).all():  # only absurd (overflowing) values get here
            frame = int(np.argmin(np.isfinite(points).all(axis=(1, 2))))
            raise DataError(path, f"the motion with the skeleton {asf_path} gives positions "
                                  f"too large to represent",
                            frame=int(motion.frame_numbers[frame]))
        names = ("root",) + skeleton.bone_names
        index = {name: k for k, name in enumerate(names)}
        sticks = tuple((index[skeleton.parents[bone.name]], index[bone.name])
                       for bone in skeleton.bones)
        units = f"1/{skeleton.length_unit:g} inch"
        log.debug("asf_amc: %s with %s: %d frames, %d points", path, asf_path,
                  motion.n_frames, len(names))
        return ParsedMotion(points, names, self._file_fps(), sticks, units,
                            {"skeleton": str(asf_path), "first_frame":
                             int(motion.frame_numbers[0])})
