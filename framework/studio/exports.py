"""The studio's result written in the field's formats: every installed exporter's (the
built-ins: NPZ, CSV and C3D of the marker track, BVH of the fitted cylinder figure) and the
side-by-side MP4 the video runs write, into the session's output folder.

The written file is named as a run names it (``NAME.EXT``, ``NAME_side_by_side.mp4``) and
covers the tracked range's frames that some segment covers; the figure is fitted to them
as a run fits it (:func:`bayesmotion.outputs.body_fit.fit_figure`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from bayesmotion.interfaces import MarkerTrack
from bayesmotion.plugin_manager import PluginRegistry, discover
from bayesmotion.studio.model import StudioError, StudioModel

log = logging.getLogger(__name__)

VIDEO = ".mp4"


def _exporters(registry: PluginRegistry) -> dict[str, type]:
    """Every installed exporter (markers or the fitted figure) by its extension."""
    return {cls.extension: cls for cls in (registry.get("exporter", name)
                                           for name in registry.names("exporter"))}


def formats(registry: PluginRegistry | None = None) -> list[str]:
    """The extensions the studio writes: every installed exporter's, and the MP4."""
    return sorted(_exporters(registry or discover())) + [VIDEO]


def _covered(model: StudioModel) -> tuple[np.ndarray, np.ndarray]:
    track = model.track()
    covered = np.flatnonzero(np.all(np.isfinite(track), axis=(1, 2)))
    if not len(covered):
        raise StudioError("no frame of the tracked range is estimated yet")
    return track[covered], covered


def export(model: StudioModel, extension: str, registry: PluginRegistry | None = None
           ) -> Path:
    """Write the estimate as ``extension`` (``.bvh``, ``.c3d``, ``.csv``, ``.npz``,
    ``.mp4``) into the session's folder; returns the file."""
    from bayesmotion.outputs.body_fit import FigureModel, fit_figure
    from bayesmotion.outputs.sequence_files import FIT_TOLERANCE

    registry = registry or discover()
    extension = extension.lower()
    folder = model.source.output_dir
    name = model.clip.name
    track, covered = _covered(model)
    if extension == VIDEO:
        return _side_by_side(model, track, covered, folder / f"{name}_side_by_side{VIDEO}")
    by_extension = _exporters(registry)
    if extension not in by_extension:
        raise StudioError(f"no installed exporter writes '{extension}'; the studio writes "
                          f"{', '.join(formats(registry))}")
    cls = by_extension[extension]
    body = None
    if "body" in cls.capabilities:
        if not model.sticks:
            raise StudioError(f"'{extension}' holds a fitted figure, and these markers have "
                              f"no sticks to fit it to")
        body = fit_figure(track, FigureModel.from_sticks(model.marker_names, model.sticks),
                          model.clip.fps, tolerance=FIT_TOLERANCE)
    exporter = cls()
    written = exporter.write(folder / f"{name}{extension}",
                             MarkerTrack(track, model.marker_names, model.clip.fps,
                                         model.sticks, body))
    log.info("studio: wrote %s (frames %d to %d)", written, covered[0], covered[-1])
    return written


def _side_by_side(model: StudioModel, track: np.ndarray, covered: np.ndarray,
                  path: Path) -> Path:
    from bayesmotion.outputs import video_panels

    truth = model.clip.markers[covered] if model.has_truth else None
    views = video_panels.panels(model.source.frames[covered], track, track, model.sticks,
                                model.camera, model.source.video_renderer, truth)
    return video_panels.write_side_by_side(path, views, model.clip.fps)
