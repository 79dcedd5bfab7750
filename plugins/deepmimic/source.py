"""The ``deepmimic`` source: the 15 DeepMimic humanoid clips shipped with pybullet.

These are the project's embedded default data: installed with the ``pybullet`` dependency,
so every run and test has motion capture without a download. Each clip is read from its
joint-angle file, resampled to the requested fps in joint space, put through forward
kinematics on the humanoid URDF, reduced to 18 markers and turned into the project's axes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Optional

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError
from bayesmotion.interfaces.base import PluginConfig
from bayesmotion.interfaces.source import Source
from bayesmotion.plugins.deepmimic.axes import to_project_axes
from bayesmotion.plugins.deepmimic.kinematics import URDF_SCALE, forward_kinematics
from bayesmotion.plugins.deepmimic.markers import MARKER_NAMES, STICKS, marker_positions
from bayesmotion.plugins.deepmimic.motion_file import read_motion_file
from bayesmotion.plugins.deepmimic.resample import resample_motion
from bayesmotion.plugins.deepmimic.urdf import parse_urdf

logger = logging.getLogger(__name__)

#: File-name prefix of pybullet's humanoid clips; dropped from the clip names.
CLIP_PREFIX = "humanoid3d_"


def pybullet_data_dir() -> Path:
    """pybullet's data folder (``pybullet_data.getDataPath()``); a clear error without it."""
    try:
        import pybullet_data
    except ImportError:
        raise ConfigError("source.motions_dir", "pybullet is not installed, so its DeepMimic "
                          "clips are not available; install pybullet or set "
                          "source.motions_dir and source.urdf") from None
    return Path(pybullet_data.getDataPath())


def default_motions_dir() -> Path:
    """Where pybullet keeps the DeepMimic motions."""
    return pybullet_data_dir() / "data" / "motions"


def default_urdf() -> Path:
    """pybullet's DeepMimic humanoid skeleton (drawn at 4x scale)."""
    return pybullet_data_dir() / "humanoid" / "humanoid.urdf"


def clip_name(path: Path) -> str:
    """A clip's name: its file stem without the ``humanoid3d_`` prefix ("walk")."""
    stem = path.stem
    return stem[len(CLIP_PREFIX):] if stem.startswith(CLIP_PREFIX) else stem


def available_clips(motions_dir: Path, default_dir: bool) -> dict[str, Path]:
    """Clip name -> file, for the clips of ``motions_dir``.

    pybullet's folder also holds other robots' motions (``laikago_walk.txt``), so there only
    ``humanoid3d_*.txt`` count; a user's folder contributes every ``*.txt``.
    """
    pattern = f"{CLIP_PREFIX}*.txt" if default_dir else "*.txt"
    clips: dict[str, Path] = {}
    for path in sorted(motions_dir.glob(pattern)):
        name = clip_name(path)
        if name in clips:
            raise ConfigError("source.motions_dir", f"{clips[name]} and {path} both give a "
                                                    f"clip named '{name}'")
        clips[name] = path
    return clips


@dataclass
class DeepMimicConfig(PluginConfig):
    """Options of the ``deepmimic`` source.

    Attributes:
        clips: names of the clips to load ("walk", "backflip", ...: file stems without the
            ``humanoid3d_`` prefix); empty loads them all.
        motions_dir: a folder of DeepMimic humanoid motion files (``*.txt``) to use instead
            of pybullet's.
        urdf: a humanoid URDF to use instead of pybullet's (same joint names, 4x scale).
    """

    clips: list[str] = field(default_factory=list)
    motions_dir: Optional[str] = None
    urdf: Optional[str] = None


class DeepMimicSource(Source):
    """DeepMimic humanoid clips as 18 markers (joint centres, head top, toes)."""

    name: ClassVar[str] = "deepmimic"
    Config: ClassVar[type[PluginConfig]] = DeepMimicConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"markers", "sticks"})
    file_extensions: ClassVar[tuple[str, ...]] = (".txt",)

    def _motions_dir(self) -> tuple[Path, bool]:
        configured = getattr(self.config, "motions_dir", None)
        if not configured:
            return default_motions_dir(), True
        path = Path(configured).expanduser()
        if not path.is_dir():
            raise ConfigError("source.motions_dir", f"'{configured}' is not a folder")
        return path, False

    def _urdf(self) -> Path:
        configured = getattr(self.config, "urdf", None)
        if not configured:
            return default_urdf()
        path = Path(configured).expanduser()
        if not path.is_file():
            raise ConfigError("source.urdf", f"'{configured}' is not a file")
        return path

    def selected_clips(self) -> dict[str, Path]:
        """The clips the config selects, name -> file, sorted by name.

        An unknown name is a :class:`ConfigError` on ``source.clips`` that lists the names
        there are, so a typo is fixed from the message alone.
        """
        motions_dir, default_dir = self._motions_dir()
        available = available_clips(motions_dir, default_dir)
        if not available:
            raise ConfigError("source.motions_dir", f"no motion files (*.txt) in {motions_dir}")
        wanted = list(getattr(self.config, "clips", None) or [])
        unknown = [name for name in wanted if name not in available]
        if unknown:
            raise ConfigError("source.clips", f"unknown clip(s) {', '.join(unknown)}; "
                                              f"available: {', '.join(sorted(available))}")
        names = sorted(set(wanted)) if wanted else sorted(available)
        return {name: available[name] for name in names}

    def load_file(self, path: Path, fps: float | None = None) -> Clip:
        """One DeepMimic motion file as a clip at ``fps``; None takes the file's own rate
        (the nearest whole number of frames per second to its median frame duration)."""
        path = Path(path)
        motion = read_motion_file(path)
        if fps is None:
            fps = float(round(motion.nominal_fps))
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        model = self._model()
        poses = forward_kinematics(model, resample_motion(motion, fps), URDF_SCALE)
        markers = to_project_axes(marker_positions(model, poses, URDF_SCALE))
        clip = Clip(name=clip_name(path), markers=markers, fps=float(fps),
                    marker_names=MARKER_NAMES, sticks=STICKS, origin=str(path),
                    metadata={"source_fps": motion.mean_fps, "source_frames": motion.n_frames,
                              "source_duration": motion.duration, "loop": motion.loop,
                              "urdf": model.path, "units": "m"})
        logger.debug("deepmimic clip '%s': %d frames at %g fps from %s", clip.name,
                     clip.n_frames, fps, path)
        return clip

    def _model(self):
        if getattr(self, "_model_cache", None) is None:
            self._model_cache = parse_urdf(self._urdf())
        return self._model_cache

    def load(self, fps: float) -> list[Clip]:
        """The selected clips at ``fps``, sorted by name, markers in the project's axes."""
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        clips = [self.load_file(path, fps) for path in self.selected_clips().values()]
        logger.info("deepmimic: %d clips, %d frames at %g fps", len(clips),
                    sum(c.n_frames for c in clips), fps)
        return clips

