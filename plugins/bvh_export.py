"""Exporter ``bvh``: the fitted figure (:mod:`bayesmotion.outputs.body_fit`) as a BVH file.

Animation programs (Blender, MotionBuilder, Maya) read BVH: the joints and their
rotations, frame by frame. The exporter declares ``"body"``: it writes the cylinder figure
fitted to a recovered track (``outputs.figure_fit=true``), not free markers.

``write_bvh(path, figure, scale=0.01)`` writes the standard layout::

    HIERARCHY
    ROOT pelvis                       the figure's root marker
    {
      OFFSET 0 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      JOINT pelvis_to_chest           one joint per bone of a marker with several children
      {
        OFFSET 0 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT chest                   a joint per marker, named like it
        ...
            JOINT head_top            a leaf marker: a joint without motion ...
            {
              OFFSET ...
              CHANNELS 3 Zrotation Xrotation Yrotation
              End Site                ... and a zero End Site, since every marker must be
              {                       a named joint for a reader to give it back
                OFFSET 0 0 0
              }
            }
    MOTION
    Frames: T
    Frame Time: 1 / fps

The joints are the figure's own (:class:`~bayesmotion.outputs.body_fit.FigureModel`): every bone
has its own joint, because one rotation at a marker with several children (the root, the chest)
cannot point each child's bone in its own direction; a marker with several children has a
zero-offset joint ``<marker>_to_<child>`` per child. The rest pose (all channels zero) is
the fit's first frame.

Rotations are written as the file's Euler angles: a joint's rotation relative to its parent
is ``Rz @ Rx @ Ry`` for ``Zrotation Xrotation Yrotation`` (the channels applied in the
listed order, intrinsic; scipy's ``as_euler("ZXY")`` in upper case), the reading of
:mod:`bayesmotion.plugins.bvh.kinematics` and bvhio. At gimbal lock scipy sets the third angle to
zero and the other two still give the same rotation, so no pose is lost.

Axes and units: BVH files are y-up, so points and rotations are taken from the project's
z-up axes by the inverse of :data:`bayesmotion.data.axes.Y_UP_TO_Z_UP` (the project's ``bvh``
source applies that matrix when it reads the file back); lengths are divided by ``scale``
(metres per file unit, 0.01: centimetres). Numbers have six decimals: 1e-8 m at scale 0.01
and 1e-6 degrees. A fitted figure never has NaN (a missing marker is placed by the fit), and
a figure with a non-finite value is refused. The file is written atomically (a temporary
file, then a rename).
"""

from __future__ import annotations

import logging
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from bayesmotion import Exporter, MarkerTrack, PluginConfig, hookimpl, number
from bayesmotion.data.axes import Y_UP_TO_Z_UP
from bayesmotion.outputs.atomic import write_text
from bayesmotion.outputs.body_fit import FittedFigure

logger = logging.getLogger(__name__)

#: The channels of every joint but the root, in file order; the root has the positions first.
ROTATION_CHANNELS: tuple[str, ...] = ("Zrotation", "Xrotation", "Yrotation")
POSITION_CHANNELS: tuple[str, ...] = ("Xposition", "Yposition", "Zposition")
#: scipy's name of the rotation order: upper case is intrinsic, as BVH channels are.
EULER_ORDER = "ZXY"

#: The project's z-up axes to the file's y-up ones (the inverse of a rotation: its transpose).
Z_UP_TO_Y_UP = Y_UP_TO_Z_UP.T

_BAD_NAME = re.compile(r"[\s{}]")


def _number(value: float) -> str:
    text = f"{value:.6f}"
    return "0.000000" if text == "-0.000000" else text


def _check(figure: FittedFigure, scale: float) -> float:
    """The scale as a float, after refusing what cannot be written."""
    try:
        value = float(scale)
    except (TypeError, ValueError):
        value = float("nan")
    if isinstance(scale, bool) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"scale must be a positive number of metres per file unit, got "
                         f"{scale!r}")
    if not (math.isfinite(figure.fps) and figure.fps > 0):
        raise ValueError(f"the figure's fps must be positive, got {figure.fps}")
    if figure.n_frames == 0:
        raise ValueError("the figure has no frames to write")
    for name, array in (("root_positions", figure.root_positions),
                        ("local_rotations", figure.local_rotations),
                        ("rest_offsets", figure.rest_offsets)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"the figure's {name} hold a non-finite value; a BVH file cannot "
                             f"hold a missing joint")
    for name in figure.model.joint_names:
        if not name or _BAD_NAME.search(name):
            raise ValueError(f"joint name {name!r} cannot be written to a BVH file (it must be "
                             f"non-empty, without spaces or braces)")
    return value


def file_rotations(figure: FittedFigure) -> np.ndarray:
    """``(T, J, 3)`` every joint's Euler angles in degrees, in the order of
    :data:`ROTATION_CHANNELS`, in the file's y-up axes."""
    local = Z_UP_TO_Y_UP @ figure.local_rotations @ Y_UP_TO_Z_UP
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Gg]imbal lock.*")
        angles = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler(EULER_ORDER,
                                                                          degrees=True)
    return angles.reshape(local.shape[:2] + (3,))


def _hierarchy(figure: FittedFigure, scale: float) -> list[str]:
    model = figure.model
    offsets = figure.rest_offsets @ Z_UP_TO_Y_UP.T / scale
    children: list[list[int]] = [[] for _ in model.joint_names]
    for j, parent in enumerate(model.joint_parents):
        if parent >= 0:
            children[parent].append(j)
    lines = ["HIERARCHY"]

    def write(j: int, depth: int) -> None:     # depth of a figure: recursion is fine
        pad = "  " * depth
        keyword = "ROOT" if model.joint_parents[j] < 0 else "JOINT"
        channels = (POSITION_CHANNELS + ROTATION_CHANNELS if keyword == "ROOT"
                    else ROTATION_CHANNELS)
        lines.append(f"{pad}{keyword} {model.joint_names[j]}")
        lines.append(f"{pad}{{")
        offset = (0.0, 0.0, 0.0) if keyword == "ROOT" else offsets[j]
        lines.append(f"{pad}  OFFSET {' '.join(_number(v) for v in offset)}")
        lines.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        for child in children[j]:
            write(child, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET 0.000000 0.000000 0.000000", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    roots = [j for j, parent in enumerate(model.joint_parents) if parent < 0]
    write(roots[0], 0)
    return lines


def bvh_text(figure: FittedFigure, scale: float = 0.01) -> str:
    """The BVH file of ``figure`` as text (see the module docstring)."""
    scale = _check(figure, scale)
    lines = _hierarchy(figure, scale)
    root_file = (figure.root_positions + figure.rest_offsets[0]) @ Z_UP_TO_Y_UP.T / scale
    angles = file_rotations(figure)
    # columns in the file's joint order: depth first, which is the figure's joint order
    values = np.concatenate([root_file, angles.reshape(figure.n_frames, -1)], axis=1)
    lines += ["MOTION", f"Frames: {figure.n_frames}", f"Frame Time: {1.0 / figure.fps:.10g}"]
    lines += [" ".join(_number(v) for v in row) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(path: Path | str, figure: FittedFigure, *, scale: float = 0.01) -> Path:
    """Write ``figure`` as a BVH file at ``path`` (atomically), ``scale`` metres per file
    unit (0.01: the file is in centimetres). Returns the path."""
    text = bvh_text(figure, scale)
    out = write_text(path, text)
    # The name alone: a run writes into a staging folder that is renamed when it is done.
    logger.info("wrote %s: %d joints, %d frames at %g fps", out.name, figure.model.n_joints,
                figure.n_frames, figure.fps)
    return out


@dataclass
class BvhExportConfig(PluginConfig):
    # Metres per file unit: 0.01 writes centimetres, what most animation programs expect.
    scale: float = number(0.01, gt=0, le=1000)


class BvhExporter(Exporter):
    name: ClassVar[str] = "bvh"
    Config: ClassVar[type] = BvhExportConfig
    extension: ClassVar[str] = ".bvh"
    capabilities: ClassVar[frozenset[str]] = frozenset({"body"})

    def write(self, path: Path, track: MarkerTrack) -> Path:
        if track.body is None:
            raise ValueError("the bvh exporter writes a fitted figure: the track has none "
                             "(outputs.figure_fit=true fits one)")
        return write_bvh(path, track.body, scale=self.config.scale)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [BvhExporter]
