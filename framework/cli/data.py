"""``bayesmotion-data``: motion files for people who just need the files.

    bayesmotion-data info FILE [--scale M]
    bayesmotion-data convert IN OUT [--fps FPS] [--markers SET] [--scale M]

``info`` also describes a calibration file (``camera.path``: .toml, .yml, .yaml, .xml): each
camera, and whether its world looks z-up and in metres, as a run will want it.

The input format is chosen by extension among the installed source plugins that read
single files (``bayesmotion plugins`` lists them: .bvh, .amc, .c3d, DeepMimic .txt, ...);
the output format by OUT's extension: ``.npz`` (one ``markers (T, M, 3)`` array in metres,
z up, with ``names`` and ``fps``), ``.csv``, ``.c3d`` or ``.trc``. ``--scale``: metres per
unit of a file that does not state its units (a BVH is read as CMU's; bayesmotion's own BVH
is in centimetres, ``--scale 0.01``). A bad file gives one line naming
the file and line or frame, and exit status 2; nothing is written then.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bayesmotion.cli import console
from bayesmotion.cli.console import printable
from bayesmotion.data.clip import Clip
from bayesmotion.data.input_files import regular_file
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.imaging.calibration import CALIBRATION_SUFFIXES
from bayesmotion.interfaces import Source
from bayesmotion.outputs.run_directory import terminate_on_sigterm
from bayesmotion.pipeline.logs import EscapingFormatter
from bayesmotion.plugin_manager import PluginRegistry, discover

log = logging.getLogger(__name__)
PROGRAM = "bayesmotion-data"
EXIT_USAGE = console.EXIT_USAGE
#: The highest rate --fps takes (the experiment's `fps` has the same bound).
MAX_FPS = 1000.0


def source_for(path: Path, registry: PluginRegistry, scale: float | None = None) -> Source:
    """An instance of the source plugin that reads files with ``path``'s extension;
    ``scale``: metres per file unit where the file does not say (--scale)."""
    suffix = path.suffix.lower()
    readers = {ext: info for info in registry if info.kind == "source"
               for ext in getattr(info.cls, "file_extensions", ())}
    if suffix not in readers:
        known = ", ".join(f"{ext} ({readers[ext].name})" for ext in sorted(readers))
        raise DataError(path, f"no installed source reads '{suffix or path.name}' files; "
                              f"readable: {known}")
    cls = readers[suffix].cls
    config = cls.Config(plugin=cls.name)
    if hasattr(config, "paths"):
        config.paths = [str(path)]
    if hasattr(config, "cache"):
        config.cache = False
    if scale is not None:
        if not hasattr(config, "scale"):
            raise ConfigError("--scale", f"{cls.name} files state their own units; --scale "
                                         f"is for those that do not (BVH, TRC)")
        config.scale = float(scale)
    return cls(config)


def read_clip(path: Path, fps: float | None, marker_set: str | None,
              registry: PluginRegistry, scale: float | None = None) -> Clip:
    """The motion file ``path`` read by the source plugin that takes its extension, at ``fps``
    (None: the file's own rate), in metres (``scale``: per file unit, where the format's
    own rule would be wrong), mapped to ``marker_set`` if one is named."""
    regular_file(path, "motion file")
    clip = source_for(path, registry, scale).load_file(path, fps)
    if marker_set:
        clip = registry.marker_set(marker_set).apply(clip)
    return clip


def _vertical_extents(markers: np.ndarray) -> np.ndarray:
    """Each frame's height span ``(T,)`` of ``markers (T, M, 3)``, frames with a point."""
    heights = markers[..., 2]
    return np.nanmax(heights, axis=1) - np.nanmin(heights, axis=1)


def describe(clip: Clip, registry: PluginRegistry) -> str:
    """The facts of a clip a user asks for first: frames, rate, points, duration, units."""
    markers = clip.markers
    finite = np.isfinite(markers).all(axis=-1)
    heights = _vertical_extents(markers[finite.any(axis=1)])   # frames with a point
    height = (f"{np.median(heights):.3f} m (median vertical extent per frame)" if len(heights)
              else "n/a (no frame has a point)")
    namings = {name: ms.naming_for(clip.marker_names)
               for name, (ms, _) in sorted(registry.marker_sets.items())}
    matches = [f"{name} (naming {naming})" for name, naming in namings.items() if naming]
    lines = [
        f"file:      {clip.origin}",
        f"frames:    {clip.n_frames} at {clip.fps:g} fps",
        f"duration:  {clip.duration:.3f} s",
        f"units:     {clip.metadata.get('units', 'm')} (shown here in metres, z up)",
        f"points:    {clip.n_markers}: {', '.join(clip.marker_names)}",
        f"sticks:    {len(clip.sticks)}",
        f"missing:   {100 * (1 - finite.mean()):.1f}% of marker positions",
        f"height:    {height}",
        f"marker sets it maps to: {', '.join(matches) if matches else 'none'}",
    ]
    return "\n".join(lines)


def describe_calibration(path: Path) -> str:
    """Each camera of a calibration file as a run will take it: its image, focal length,
    distance from its world's origin and how far its image up is from the world's z, with
    the ``camera.up`` or ``camera.unit_m`` to give where the world does not look z-up or
    in metres (:mod:`bayesmotion.imaging.world_frame`)."""
    from bayesmotion.imaging.calibration import distinct_cameras, read_calibration
    from bayesmotion.imaging.world_frame import (
        image_up_angle_deg,
        looks_like_millimetres,
        looks_z_up,
        suggested_up,
    )

    cameras = distinct_cameras(read_calibration(path))
    lines = [f"file:      {path}", f"cameras:   {len(cameras)}"]
    for camera in cameras:
        size = ("unknown size" if camera.size is None
                else f"{camera.size[0]} x {camera.size[1]} px")
        lines.append(f"{camera.name}: {size}, focal {camera.matrix[0, 0]:.0f} px, "
                     f"{np.linalg.norm(camera.centre):.2f} m from the world's origin, its "
                     f"image up {image_up_angle_deg(camera):.0f} degrees from the world's z")
        if not looks_z_up(camera):
            lines.append(f"  the world does not look z-up: camera.up={suggested_up(camera)} "
                         f"is this camera's image up in it")
        if looks_like_millimetres(camera):
            lines.append("  lengths that far look like millimetres: camera.unit_m=0.001")
    return "\n".join(lines)


def write_clip(clip: Clip, path: Path, registry: PluginRegistry | None = None) -> Path:
    """Write ``clip`` with the installed exporter of ``path``'s extension."""
    from bayesmotion.outputs.track_export import write_markers

    return write_markers(path, clip.markers, clip.marker_names, clip.fps, registry)


def build_parser() -> argparse.ArgumentParser:
    """The ``bayesmotion-data`` command line: ``info`` and ``convert``."""
    parser = console.OneLineParser(prog="bayesmotion-data",
                                   description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="frames, rate, points, duration and units of a "
                                            "motion file; the cameras of a calibration file")
    info.add_argument("file", type=Path)
    scale_help = ("metres per file unit, for a file that does not state its units (a BVH "
                  "is taken as CMU's, 0.0564 m; the BVH bayesmotion writes is in centimetres: "
                  "--scale 0.01)")
    info.add_argument("--scale", type=float, default=None, metavar="M", help=scale_help)
    convert = commands.add_parser("convert", help="a motion file to marker positions "
                                                  "(.npz, .csv, .c3d or .trc)")
    convert.add_argument("input", type=Path, metavar="IN")
    convert.add_argument("output", type=Path, metavar="OUT")
    convert.add_argument("--fps", type=float, default=None,
                         help="resample to this rate (default: the file's)")
    convert.add_argument("--markers", default=None, metavar="SET",
                         help="map to a marker set (e.g. common); default: the file's points")
    convert.add_argument("--scale", type=float, default=None, metavar="M", help=scale_help)
    return parser


def _check_scale(scale: float | None) -> None:
    if scale is not None and not (math.isfinite(scale) and 0 < scale <= 1e6):
        raise ConfigError("--scale", f"must be metres per file unit in (0, 1e6], got {scale}")


@contextlib.contextmanager
def _keyed(keys: dict[str, str]) -> Iterator[None]:
    """Errors the run's code raises under its config keys, under this command's own words
    instead (``markers.set`` is ``--markers`` here): the user typed no config key."""
    try:
        yield
    except ConfigError as error:
        if error.key not in keys:
            raise
        raise ConfigError(keys[error.key], error.reason) from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bayesmotion-data`` console script: one line and exit status 2
    for any foreseen failure (a bad file, an unwritable output), a traceback and a report
    line for a bug (:mod:`bayesmotion.cli.console`)."""
    args = build_parser().parse_args(argv)
    handler = logging.StreamHandler()
    handler.setFormatter(EscapingFormatter("%(levelname)s: %(message)s"))
    logging.basicConfig(level=logging.WARNING, handlers=[handler])
    registry = None
    try:
        with terminate_on_sigterm():
            registry = discover()
            if args.command == "info" and args.file.suffix.lower() in CALIBRATION_SUFFIXES:
                text = describe_calibration(args.file)
                print(printable(text, keep_newlines=True))
            elif args.command == "info":
                _check_scale(args.scale)
                text = describe(read_clip(args.file, None, None, registry, args.scale),
                                registry)
                print(printable(text, keep_newlines=True))
            else:
                if args.fps is not None and not (math.isfinite(args.fps)
                                                 and 0 < args.fps <= MAX_FPS):
                    raise ConfigError("--fps", f"must be in (0, {MAX_FPS:g}], got {args.fps}")
                _check_scale(args.scale)
                with _keyed({"markers.set": "--markers"}):
                    clip = read_clip(args.input, args.fps, args.markers, registry, args.scale)
                with _keyed({"export.path": "OUT", "outputs.formats": "OUT"}):
                    written = write_clip(clip, args.output, registry)
                print(printable(f"wrote {written}: {clip.n_frames} frames of "
                                f"{clip.n_markers} markers at {clip.fps:g} fps"))
    except BaseException as exc:  # noqa: BLE001 - one line, or a bug report
        from bayesmotion.cli.main import plugin_modules

        return console.handle(PROGRAM, exc, plugin_modules(registry))
    finally:
        console.flush_quietly()
    return 0


if __name__ == "__main__":
    sys.exit(main())
