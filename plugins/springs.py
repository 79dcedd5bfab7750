"""Observation ``springs``: the user's point constraints of paper Eq. 7.

A spring ties marker i at frame t to an image point (x, z) with a standard deviation: the
user's click that says "the left knee is here in this frame". Each spring is one linear
Gaussian observation of two image coordinates, so springs combine exactly with any other
observation model: their energies add (paper Eq. 7), and with a linear model the closed form
stays exact.

Springs come from a file (``path``: CSV or JSON, see :func:`read_springs`), or, for
experiments on motion capture where the truth is known, are drawn from the truth with noise
(``every_n_frames`` and ``markers``), standing in for a user who clicks those markers.
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Mapping, Optional

import numpy as np

from bayesmotion import (
    ConfigError,
    DataError,
    Observation,
    ObservationBatch,
    PluginConfig,
    SegmentLayout,
    SegmentSet,
    camera_axes,
    hookimpl,
    input_files,
    number,
    projection_matrix,
)

log = logging.getLogger(__name__)

FIELDS = ("sequence", "frame", "marker", "x", "z", "std")


#: A spring's standard deviation, in the config and in a springs file alike.
STD_RANGE = (1e-9, 1e6)


@dataclass(frozen=True)
class Spring:
    sequence: str
    frame: int
    marker: str
    x: float
    z: float
    std: float
    line: int          # where it was given (file line or JSON item), for messages


@dataclass
class SpringsConfig(PluginConfig):
    # A CSV (header: sequence,frame,marker,x,z[,std]) or JSON file of springs; frames are
    # counted at the experiment's fps from the start of the sequence.
    path: Optional[str] = None
    # Without a file: springs drawn from the truth every n frames on these markers (all when
    # empty), with `std` noise; 0 disables drawing.
    every_n_frames: int = number(0, ge=0, le=100_000)
    markers: list[str] = field(default_factory=list)
    # Standard deviation (metres) of drawn springs, and of file springs without a `std`.
    std: float = number(0.01, ge=STD_RANGE[0], le=STD_RANGE[1])
    # The camera the springs were clicked in (as the orthographic observation's).
    azimuth_deg: float = number(0.0, ge=-360, le=360)
    # x and z (and std) in metres of the image plane, or in pixels of a video (x the
    # column, z the row from the top), converted with the video's camera.
    units: str = "metres"


def _spring(record: Mapping[str, object], path: Path, line: int, default_std: float) -> Spring:
    missing = [key for key in FIELDS[:5] if record.get(key) in (None, "")]
    if missing:
        raise DataError(path, f"missing {', '.join(missing)} (a spring needs "
                              f"{', '.join(FIELDS[:5])} and optionally std)", line=line)
    frame = input_files.finite_number(record["frame"], "frame", path, line)
    if frame != int(frame) or frame < 0:
        raise DataError(path, f"frame must be a whole number >= 0, got {record['frame']!r}",
                        line=line)
    std = record.get("std")
    std = default_std if std in (None, "") else input_files.finite_number(std, "std", path, line)
    if not STD_RANGE[0] <= std <= STD_RANGE[1]:
        # the config's range: a spring of 1e-300 would overflow the energy's square
        raise DataError(path, f"std must be in [{STD_RANGE[0]:g}, {STD_RANGE[1]:g}] (in "
                              f"the springs' units), got {std:g}", line=line)
    return Spring(str(record["sequence"]), int(frame), str(record["marker"]),
                  input_files.finite_number(record["x"], "x", path, line),
                  input_files.finite_number(record["z"], "z", path, line),
                  float(std), line)


def read_springs(path: Path | str, default_std: float) -> list[Spring]:
    """Springs from a CSV file (a header row naming the columns sequence, frame, marker, x,
    z and optionally std) or a JSON file (a list of objects with those keys, or an object
    with such a list under "springs"). Errors name the file and line (JSON: the item)."""
    path = Path(path)
    text = input_files.read_text(path, "springs file", input_files.MAX_JSON_BYTES)
    if path.suffix.lower() == ".json":
        data = input_files.parse_json(text, path)
        items = data.get("springs") if isinstance(data, dict) else data
        if not isinstance(items, list):
            raise DataError(path, "expected a list of springs (or {\"springs\": [...]})")
        springs = []
        for index, item in enumerate(items, start=1):
            if not isinstance(item, dict):
                raise DataError(path, f"spring {index} is not an object", line=index)
            springs.append(_spring(item, path, index, default_std))
        return _once_each(springs, path)
    # csv's own line splitting (\n, \r\n): str.splitlines would also split inside a
    # cell at the Unicode line separators, and shift every later line number.
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        raise DataError(path, "the springs file is empty")
    header = [name.strip().lower() for name in rows[0]]
    twice = sorted({name for name in header if header.count(name) > 1})
    if twice:
        raise DataError(path, f"the header names {', '.join(twice)} twice", line=1)
    unknown = [name for name in header if name not in FIELDS]
    if unknown or not set(FIELDS[:5]) <= set(header):
        raise DataError(path, f"the header must name the columns {', '.join(FIELDS[:5])} "
                              f"(and optionally std), got {', '.join(header)}", line=1)
    springs = []
    for line_number, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) > len(header):
            raise DataError(path, f"{len(row)} values, the header has {len(header)}",
                            line=line_number)
        row = row + [""] * (len(header) - len(row))    # trailing optional cells left out
        springs.append(_spring(dict(zip(header, (c.strip() for c in row))), path,
                               line_number, default_std))
    return _once_each(springs, path)


def _once_each(springs: list[Spring], path: Path) -> list[Spring]:
    """``springs``, refused where one marker of one frame is pulled twice (the later would
    silently replace the earlier): a marker has one spring per frame."""
    first: dict[tuple[str, int, str], int] = {}
    for spring in springs:
        key = (spring.sequence, spring.frame, spring.marker)
        if key in first:
            raise DataError(path, f"'{spring.sequence}' frame {spring.frame}: marker "
                                  f"'{spring.marker}' has a spring on line {first[key]} "
                                  f"already (one a marker and frame)", line=spring.line)
        first[key] = spring.line
    return springs


def write_springs(path: Path | str, springs: list[Spring]) -> Path:
    """Springs as the CSV :func:`read_springs` reads (header sequence, frame, marker, x, z,
    std), written whole or not at all (an interactive session saves after every change)."""
    from bayesmotion.outputs.atomic import write_text

    rows = io.StringIO(newline="")
    writer = csv.writer(rows, lineterminator="\n")
    writer.writerow(FIELDS)
    for spring in springs:
        writer.writerow([spring.sequence, int(spring.frame), spring.marker,
                         repr(float(spring.x)), repr(float(spring.z)), repr(float(spring.std))])
    write_text(Path(path), rows.getvalue())
    return Path(path)


class SpringsObservation(Observation):
    """Image points of chosen markers at chosen frames, each with its own noise."""

    name: ClassVar[str] = "springs"
    Config: ClassVar[type] = SpringsConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"linear", "gaussian_noise", "gradient", "casadi"})

    def __init__(self, config=None) -> None:
        super().__init__(config)
        self._springs: list[Spring] | None = None
        self._given = False          # springs set by set_springs() replace file and drawing

    def set_springs(self, springs: list[Spring]) -> None:
        """Use these springs from now on instead of the file's or drawn ones (an
        interactive session's, :class:`bayesmotion.pipeline.session.Session`)."""
        self._springs = list(springs)
        self._given = True

    # -- what an interactive editor needs (bayesmotion.studio): springs made from and
    # -- drawn in a video's pixels, whatever units this model reads, and saved as a file
    def spring_from_pixels(self, sequence: str, frame: int, marker: str, u: float, v: float,
                           std_px: float) -> Spring:
        """A spring clicked at pixel (u, v), in the units this model reads."""
        if self._in_pixels():
            return Spring(str(sequence), int(frame), str(marker), float(u), float(v),
                          float(std_px), 0)
        camera = self._bound_camera()
        x, z = camera.pixels_to_plane(np.array([u, v], dtype=np.float64))
        return Spring(str(sequence), int(frame), str(marker), float(x), float(z),
                      float(std_px) / camera.pixels_per_metre, 0)

    def pixels_of(self, spring: Spring) -> tuple[float, float]:
        """Where a spring lies in the video's pixels (u the column, v the row)."""
        if self._in_pixels():
            return float(spring.x), float(spring.z)
        u, v = self._bound_camera().plane_to_pixels(np.array([spring.x, spring.z]))
        return float(u), float(v)

    def save_springs(self, path: Path | str, springs: list[Spring]) -> Path:
        """Write ``springs`` as the CSV file ``path`` this model reads back."""
        return write_springs(path, springs)

    def initial_springs(self, clip, rng: np.random.Generator) -> list[Spring]:
        """The springs this model would use on ``clip``, as records: the file's (those of
        this sequence), else those it draws from the truth (every ``every_n_frames``
        frames on ``markers``, with ``std`` noise in its units)."""
        if self.config.path or self._given:
            every = self.springs()
            springs = [s for s in every if s.sequence == clip.name]
            others = sorted({s.sequence for s in every} - {clip.name})
            if others:
                log.warning("springs %s: %d spring(s) of other sequences (%s) are not "
                            "'%s''s and are left out", self.config.path,
                            len(every) - len(springs), ", ".join(others[:5]), clip.name)
            self.check_springs(springs, {clip.name: clip.n_frames}, clip.marker_names)
            return springs
        step = int(self.config.every_n_frames)
        if step <= 0:
            return []
        names = list(self.config.markers) or list(clip.marker_names)
        unknown = [m for m in names if m not in clip.marker_names]
        if unknown:
            raise ConfigError("observations.springs.markers",
                              f"unknown marker(s) {unknown}; markers: "
                              f"{', '.join(clip.marker_names)}")
        axes = camera_axes(self.config.azimuth_deg)
        drawn = []
        for frame in range(0, clip.n_frames, step):
            for name in names:
                point = clip.markers[frame, clip.marker_names.index(name)]
                if not np.all(np.isfinite(point)):
                    continue
                plane = np.array([point @ axes[0], point @ axes[2]])
                if self._in_pixels():
                    plane = self._bound_camera().plane_to_pixels(plane)
                x, z = plane + rng.normal(0.0, float(self.config.std), 2)
                drawn.append(Spring(clip.name, frame, name, float(x), float(z),
                                    float(self.config.std), 0))
        return drawn

    def _bound_camera(self):
        camera = getattr(self, "_camera", None)
        if camera is None:
            raise ConfigError("observations.springs.units", "springs in pixels need a "
                                                            "video's camera (experiment=video)")
        return camera

    def springs(self) -> list[Spring]:
        if self._springs is None:
            self._springs = (read_springs(self.config.path, self.config.std)
                             if self.config.path else [])
        return self._springs

    def bind(self, context) -> None:
        self._camera = getattr(context, "camera", None)

    def _in_pixels(self) -> bool:
        if self.config.units not in ("metres", "pixels"):
            raise ConfigError("observations.springs.units", f"must be metres or pixels, got "
                                                            f"'{self.config.units}'")
        return self.config.units == "pixels"

    def clicked_pixels(self, sequence: str, frame: int) -> dict[str, tuple[float, float]]:
        """The springs of one frame as ``marker -> (u, v)`` pixels when they are given in
        pixels (a real video's camera is fitted to them); none when in metres."""
        if not self._in_pixels():
            return {}
        return {s.marker: (s.x, s.z) for s in self.springs()
                if s.sequence == sequence and s.frame == frame}

    def _converted(self, spring: Spring) -> tuple[float, float, float]:
        """A spring's (x, z, std) in image-plane metres."""
        if not self._in_pixels():
            return spring.x, spring.z, spring.std
        camera = getattr(self, "_camera", None)
        if camera is None:
            raise ConfigError("observations.springs.units", "springs in pixels need a "
                                                            "video's camera (experiment=video)")
        x, z = camera.pixels_to_plane((spring.x, spring.z))
        return float(x), float(z), spring.std / camera.pixels_per_metre

    def matrix(self, layout: SegmentLayout) -> np.ndarray:
        return projection_matrix(layout.n_frames * layout.n_markers, self.config.azimuth_deg)

    def view_direction(self) -> np.ndarray:
        return camera_axes(self.config.azimuth_deg)[1]

    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        return np.full(layout.n_frames * layout.n_markers * 2, float(self.config.std))

    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        return np.asarray(segments) @ self.matrix(layout).T

    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        """Springs drawn from the true segments every ``every_n_frames`` frames."""
        cfg = self.config
        if cfg.every_n_frames < 0:
            raise ConfigError("observations.springs.every_n_frames",
                              f"must be >= 0, got {cfg.every_n_frames}")
        unknown = [m for m in cfg.markers if m not in layout.marker_names]
        if unknown:
            raise ConfigError("observations.springs.markers",
                              f"unknown marker(s) {unknown}; "
                              f"markers: {', '.join(layout.marker_names)}")
        n = len(segments)
        seen = np.zeros((n, layout.n_frames, layout.n_markers), dtype=bool)
        if cfg.every_n_frames > 0:
            markers = [layout.marker_names.index(m) for m in cfg.markers] or list(
                range(layout.n_markers))
            for frame in range(0, layout.n_frames, cfg.every_n_frames):
                seen[:, frame, markers] = True
        mask = np.repeat(seen, 2, axis=-1).reshape(n, -1)
        clean = self.predict(segments, layout)
        values = np.where(mask, clean + rng.standard_normal(clean.shape) * cfg.std, np.nan)
        return ObservationBatch(values, mask & np.isfinite(values))

    def check_springs(self, springs: list[Spring], frames: Mapping[str, int],
                      marker_names: tuple[str, ...] | list[str]) -> None:
        """Refuse, naming the file's line, a spring of a sequence not among ``frames``
        (sequence -> frame count; empty: any), of an unknown marker, or on a frame the
        sequence does not have: what a run refuses, and the studio alike."""
        for spring in springs:
            if frames and spring.sequence not in frames:
                raise DataError(self.config.path, f"unknown sequence '{spring.sequence}'; "
                                                  f"the test sequences are "
                                                  f"{', '.join(frames)}", line=spring.line)
            if spring.marker not in marker_names:
                raise DataError(self.config.path, f"unknown marker '{spring.marker}'; the "
                                                  f"markers are {', '.join(marker_names)}",
                                line=spring.line)
            if spring.sequence in frames and spring.frame >= frames[spring.sequence]:
                raise DataError(self.config.path, f"frame {spring.frame} is out of range: "
                                                  f"'{spring.sequence}' has frames 0 to "
                                                  f"{frames[spring.sequence] - 1}",
                                line=spring.line)

    def observe(self, test: SegmentSet, rng: np.random.Generator,
                frames: Mapping[str, int]) -> ObservationBatch:
        """The file's springs on the test segments (drawn ones without a file)."""
        if not self.config.path and not self._given:
            return self.simulate(test.segments, test.layout, rng)
        layout = test.layout
        springs = self.springs()
        where = {name: i for i, name in enumerate(layout.marker_names)}
        self.check_springs(springs, frames, layout.marker_names)
        n, size = len(test), layout.n_frames * layout.n_markers * 2
        values = np.full((n, size), np.nan)
        std = np.ones((n, size))
        by_sequence: dict[str, list[int]] = {}
        for row, name in enumerate(test.sequence):
            by_sequence.setdefault(str(name), []).append(row)
        used = 0
        for spring in springs:
            for row in by_sequence.get(spring.sequence, []):
                offset = spring.frame - int(test.start[row])
                if 0 <= offset < layout.n_frames:
                    column = 2 * (offset * layout.n_markers + where[spring.marker])
                    x, z, spring_std = self._converted(spring)
                    values[row, column:column + 2] = (x, z)
                    std[row, column:column + 2] = spring_std
                    used += 1
        log.info("springs: %d of %d springs fall on test segments", used, len(springs))
        return ObservationBatch(values, np.isfinite(values), std)


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [SpringsObservation]
