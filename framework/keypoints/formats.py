"""Reading 2-D keypoint detections as the tools write them.

Four formats, each documented in docs/file-formats.md:

``openpose``
    A folder of one JSON file per frame (OpenPose writes ``NAME_000000000000_keypoints.json``,
    Pose2Sim ``cam01.0000.json``), ordered by the last number in the file name; each file's
    ``people[i].pose_keypoints_2d`` holds x, y, confidence triples in pixels (OpenPose
    writes 0, 0, 0 for a keypoint it did not find). A single JSON file is one frame.
``coco``
    COCO keypoint results, what MMPose and Detectron2 write: a JSON list of
    ``{"image_id", "category_id", "keypoints": [x, y, score, ...], "score"}``, or an object
    with that list under ``"annotations"``; frames are the sorted image ids, several
    entries of one image are several people; only category 1 (person) is read.
``mediapipe``
    MediaPipe Pose's 33 landmarks, normalised to the image (x by its width, y by its
    height): a JSON list of frames, each a list of 33 ``{"x", "y", "z", "visibility"}``
    (one person), a list of such lists (several), or an object holding them under
    ``"landmarks"`` or ``"pose_landmarks"`` (the Tasks API); the whole may be an object
    ``{"width", "height", "frames": [...]}``. The confidence is ``visibility`` (else
    ``presence``, else 1).
``csv``
    ``frame,keypoint,x,y,confidence`` and optionally ``person``, one row per keypoint: the
    keypoint by its layout name (``left_knee``) or index, x and y in pixels.

Frames the numbers skip are kept as empty frames (:func:`fill_gaps`). Every reader returns
:class:`Detections`; every refusal is one
:class:`~bayesmotion.errors.DataError` naming the file and the line (JSON: the line of
the value, CSV: the row) or the frame's file.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bayesmotion.data import input_files
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.keypoints.layouts import LAYOUTS, KeypointLayout, layout_named

log = logging.getLogger(__name__)

#: People per frame and keypoints per person a file may hold: bounds on what a few bytes
#: can make the reader allocate.
MAX_PEOPLE = 64
MAX_KEYPOINTS = 200
#: Values (frames x people x keypoints) a recording may hold in memory.
MAX_VALUES = 50_000_000
#: The largest confidence a file may hold (a percentage's 100), before
#: ``keypoints.confidence_scale`` divides it.
MAX_CONFIDENCE = 100.0
#: Scaled confidences up to this are a probability's overshoot (a heatmap's peak, RTMPose's
#: SimCC scores reach about 1.1) and are clipped to 1 without a word; beyond it they are
#: warned about: the weighting and the threshold then see them all as certain.
CONFIDENCE_OVERSHOOT = 1.5


@dataclass(frozen=True)
class Detections:
    """Every person a detector found in every frame.

    ``points (T, P, J, 3)``: x, y (pixels) and confidence; x and y NaN and confidence 0
    where a keypoint was not found, every value NaN/0 for people a frame has fewer of.
    ``frame_numbers (T,)``: each frame's number in the files (file names, image ids);
    ``fps``: the rate the format states, or None. ``source``: the path read.
    """

    points: np.ndarray
    frame_numbers: np.ndarray
    fps: float | None
    source: str
    layout: KeypointLayout

    @property
    def n_frames(self) -> int:
        return int(self.points.shape[0])


class KeypointCount:
    """The one keypoint count of a recording: the first person read sets it, and a person
    with another is refused naming its file and line, where the whole recording's check
    (:func:`_stack`) could name only the recording."""

    def __init__(self) -> None:
        self.count: int | None = None
        self.where = ""

    def checked(self, person: np.ndarray, path: Path, where: str,
                line: int | None) -> np.ndarray:
        if self.count is None:
            self.count, self.where = len(person), f"{where} of {path.name}"
        elif len(person) != self.count:
            raise DataError(path, f"{where}: {len(person)} keypoints, where {self.where} has "
                                  f"{self.count} (one recording, one layout)", line=line)
        return person


def _stack(frames: list[list[np.ndarray]], path: Path) -> np.ndarray:
    """Per frame a list of people ``(J, 3)`` into ``(T, P, J, 3)``, absent people NaN."""
    counts = {len(p) for people in frames for p in people}
    if len(counts) > 1:
        raise DataError(path, f"people with different keypoint counts ({sorted(counts)}) in "
                              f"one recording")
    n_keypoints = counts.pop() if counts else 0
    n_people = max((len(people) for people in frames), default=0)
    if len(frames) * max(n_people, 1) * max(n_keypoints, 1) > MAX_VALUES:
        raise DataError(path, f"{len(frames)} frames of {n_people} people are more than "
                              f"{MAX_VALUES:,} keypoints")
    out = np.full((len(frames), max(n_people, 1), max(n_keypoints, 1), 3), np.nan)
    out[..., 2] = 0.0
    for t, people in enumerate(frames):
        for p, person in enumerate(people):
            out[t, p] = person
    return out


def _person(values: Any, path: Path, where: str, line: int | None = None) -> np.ndarray:
    """A flat ``[x, y, c, ...]`` list as ``(J, 3)``; (0, 0, 0) and confidence 0 mean
    not found (NaN coordinates)."""
    if not isinstance(values, list):
        raise DataError(path, f"{where}: keypoints must be a list of numbers", line=line)
    if len(values) % 3:
        raise DataError(path, f"{where}: {len(values)} numbers are not x, y, confidence "
                              f"triples", line=line)
    if len(values) // 3 > MAX_KEYPOINTS:
        raise DataError(path, f"{where}: {len(values) // 3} keypoints, more than "
                              f"{MAX_KEYPOINTS}", line=line)
    numbers = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise DataError(path, f"{where}: {value!r} is not a finite number", line=line)
        numbers.append(float(value))
    person = np.array(numbers, dtype=np.float64).reshape(-1, 3)
    return _missing_as_nan(person, path, where, line)


def _missing_as_nan(person: np.ndarray, path: Path, where: str,
                    line: int | None) -> np.ndarray:
    if np.any(np.abs(person[:, :2]) > 1e7):
        raise DataError(path, f"{where}: a keypoint beyond 1e7 pixels", line=line)
    confidence = person[:, 2]
    # Scores above 1 are read (heatmap peaks, Detectron2's normalised scores, percentages:
    # :func:`scaled_confidences` judges the whole recording); negative or huge ones mean
    # a wrong file.
    if np.any(confidence < 0) or np.any(confidence > MAX_CONFIDENCE):
        raise DataError(path, f"{where}: a confidence outside [0, {MAX_CONFIDENCE:g}] (a "
                              f"probability, a score or a percentage)", line=line)
    lost = (person[:, 2] <= 0) | ((person[:, 0] == 0) & (person[:, 1] == 0))
    person[lost, :2] = np.nan
    person[lost, 2] = 0.0
    return person


def _frame_number(path: Path) -> int | None:
    found = re.findall(r"\d+", path.stem)
    return int(found[-1]) if found else None


def _key_lines(text: str, key: str) -> list[int]:
    """The line of every occurrence of ``"key"`` in a JSON text, in order (one pass: the
    n-th person's or detection's keypoints are on the n-th line of this list)."""
    lines, line, position = [], 1, 0
    for found in re.finditer(re.escape(f'"{key}"'), text):
        line += text.count("\n", position, found.start())
        position = found.start()
        lines.append(line)
    return lines


def _nth(lines: list[int], index: int) -> int | None:
    return lines[index] if index < len(lines) else None


def read_openpose(path: Path, max_frames: int) -> tuple[list[list[np.ndarray]], np.ndarray,
                                                         None]:
    """The ``openpose`` format (the module's docstring): per frame its people's ``(J, 3)``
    x, y, confidence arrays, the frames' numbers from the file names, and no rate
    (OpenPose's files carry none). At most ``max_frames`` files are read."""
    if path.is_dir():
        files = [f for f in path.iterdir() if f.suffix.lower() == ".json"]
        hidden = [f for f in files if f.name.startswith(".")]
        if hidden:
            # macOS writes ._NAME beside every file copied to a foreign disk; hidden files
            # are no tool's frames.
            log.info("%s: %d hidden file(s) left out (%s)", path, len(hidden),
                     hidden[0].name)
            files = [f for f in files if not f.name.startswith(".")]
        if not files:
            raise DataError(path, "holds no .json files (OpenPose writes one per frame)")
        numbered = [(_frame_number(f), f) for f in files]
        unnumbered = [f.name for n, f in numbered if n is None]
        if unnumbered:
            raise DataError(path / unnumbered[0], "has no frame number in its name "
                                                  "(OpenPose's files end in _NNNN_keypoints)")
        numbered.sort(key=lambda item: (item[0], item[1].name))
        for (number, first), (following, second) in zip(numbered, numbered[1:]):
            if number == following:
                raise DataError(path, f"{first.name} and {second.name} both carry frame "
                                      f"number {number}")
        if len(numbered) > max_frames:
            log.warning("%s: %d frames; reading the first %d (keypoints.max_frames)", path,
                        len(numbered), max_frames)
            numbered = numbered[:max_frames]
    else:
        numbered = [(_frame_number(path) or 0, path)]
    frames = []
    counts = KeypointCount()
    for _, file in numbered:
        text = input_files.read_text(file, "OpenPose JSON file", input_files.MAX_JSON_BYTES)
        data = input_files.parse_json(text, file)
        if not isinstance(data, dict) or not isinstance(data.get("people"), list):
            raise DataError(file, 'not OpenPose output: no "people" list')
        if len(data["people"]) > MAX_PEOPLE:
            raise DataError(file, f"{len(data['people'])} people, more than {MAX_PEOPLE}")
        people = []
        lines = _key_lines(text, "pose_keypoints_2d")
        for index, person in enumerate(data["people"]):
            line = _nth(lines, index)
            if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
                raise DataError(file, f"person {index} has no pose_keypoints_2d", line=line)
            values = person["pose_keypoints_2d"]
            if isinstance(values, list) and not values:
                continue            # OpenPose writes [] for a person with no body
            people.append(counts.checked(_person(values, file, f"person {index}", line),
                                         file, f"person {index}", line))
        frames.append(people)
    return frames, np.array([n for n, _ in numbered], dtype=np.int64), None


def _sort_key(image_id: Any) -> tuple:
    if isinstance(image_id, int) and not isinstance(image_id, bool):
        return (0, image_id, "")
    if isinstance(image_id, str):
        found = re.findall(r"\d+", image_id)
        return (1, int(found[-1]) if found else -1, image_id)
    raise TypeError


def read_coco(path: Path, max_frames: int) -> tuple[list[list[np.ndarray]], np.ndarray, None]:
    """The ``coco`` format: per image id (sorted, numbers before names) its people's
    ``(J, 3)`` arrays, the frames' numbers, and no rate."""
    text = input_files.read_text(path, "COCO keypoints file", input_files.MAX_JSON_BYTES)
    data = input_files.parse_json(text, path)
    entries = data.get("annotations") if isinstance(data, dict) else data
    if not isinstance(entries, list):
        raise DataError(path, 'not COCO keypoint results: expected a list of detections '
                              '(or {"annotations": [...]})')
    by_image: dict[Any, list[np.ndarray]] = {}
    counts = KeypointCount()
    lines = _key_lines(text, "keypoints")
    for index, entry in enumerate(entries):
        line = _nth(lines, index)
        if not isinstance(entry, dict):
            raise DataError(path, f"detection {index} is not an object", line=line)
        missing = [k for k in ("image_id", "keypoints") if k not in entry]
        if missing:
            raise DataError(path, f"detection {index} has no {', '.join(missing)}", line=line)
        if entry.get("category_id", 1) != 1:
            continue
        image_id = entry["image_id"]
        try:
            _sort_key(image_id)
        except TypeError:
            raise DataError(path, f"detection {index}: image_id {image_id!r} is neither a "
                                  f"number nor a string", line=line) from None
        people = by_image.setdefault(image_id, [])
        if len(people) >= MAX_PEOPLE:
            raise DataError(path, f"image {image_id!r} has more than {MAX_PEOPLE} people",
                            line=line)
        people.append(counts.checked(_person(entry["keypoints"], path, f"detection {index}",
                                             line), path, f"detection {index}", line))
    if not by_image:
        raise DataError(path, "holds no person detections (category_id 1)")
    images = sorted(by_image, key=_sort_key)
    if len(images) > max_frames:
        log.warning("%s: %d images; reading the first %d (keypoints.max_frames)", path,
                    len(images), max_frames)
        images = images[:max_frames]
    numbers = np.array([_sort_key(i)[1] for i in images], dtype=np.int64)
    return [by_image[i] for i in images], numbers, None


def _landmarks(value: Any, path: Path, where: str, line: int | None) -> np.ndarray:
    if not isinstance(value, list) or not value:
        raise DataError(path, f"{where}: landmarks must be a list of objects", line=line)
    if len(value) > MAX_KEYPOINTS:
        raise DataError(path, f"{where}: {len(value)} landmarks, more than {MAX_KEYPOINTS}",
                        line=line)
    rows = []
    for index, landmark in enumerate(value):
        if not isinstance(landmark, dict) or "x" not in landmark or "y" not in landmark:
            raise DataError(path, f"{where}, landmark {index}: needs x and y", line=line)
        confidence = landmark.get("visibility", landmark.get("presence", 1.0))
        row = []
        for key, number in (("x", landmark["x"]), ("y", landmark["y"]),
                            ("visibility", confidence)):
            if isinstance(number, bool) or not isinstance(number, (int, float)) \
                    or not math.isfinite(number):
                raise DataError(path, f"{where}, landmark {index}: {key} {number!r} is not "
                                      f"a finite number", line=line)
            row.append(float(number))
        if abs(row[0]) > 1e3 or abs(row[1]) > 1e3:
            raise DataError(path, f"{where}, landmark {index}: x and y are normalised to "
                                  f"the image (about 0 to 1), got ({row[0]:g}, {row[1]:g})",
                            line=line)
        rows.append(row)
    return np.array(rows, dtype=np.float64)


def read_mediapipe(path: Path, max_frames: int, image_size: tuple[int, int] | None
                   ) -> tuple[list[list[np.ndarray]], np.ndarray, float | None]:
    """The ``mediapipe`` format: per frame its people's 33 landmarks as ``(33, 3)`` pixels
    and confidence (normalised coordinates times the image size: the file's
    ``width`` and ``height``, else ``image_size``), the frames' numbers, and the
    file's rate if it gives one."""
    text = input_files.read_text(path, "MediaPipe landmarks file", input_files.MAX_JSON_BYTES)
    data = input_files.parse_json(text, path)
    fps = None
    if isinstance(data, dict):
        if "width" in data and "height" in data:
            size = [input_files.finite_number(data[k], k, path) for k in ("width", "height")]
            if min(size) < 1 or max(size) > 1e6:
                raise DataError(path, f"width and height must be pixels in [1, 1e6], got "
                                      f"{size}")
            image_size = (int(size[0]), int(size[1]))
        if "fps" in data:
            fps = input_files.finite_number(data["fps"], "fps", path)
            if not 0 < fps <= 10_000:
                raise DataError(path, f"fps must be in (0, 10000], got {fps}")
        data = data.get("frames")
    if not isinstance(data, list):
        raise DataError(path, "not MediaPipe landmarks: expected a list of frames (or "
                              '{"frames": [...]})')
    if image_size is None:
        raise ConfigError("keypoints.image_size", f"{path}: MediaPipe's landmarks are "
                                                  f"normalised to the image; give its size "
                                                  f"(width, height) or a calibrated camera")
    if len(data) > max_frames:
        log.warning("%s: %d frames; reading the first %d (keypoints.max_frames)", path,
                    len(data), max_frames)
        data = data[:max_frames]
    width, height = image_size
    first_x = _key_lines(text[:text.find('"x"') + 3], "x") if '"x"' in text else []
    frames = []
    counts = KeypointCount()
    for t, frame in enumerate(data):
        line = _nth(first_x, 0) if t == 0 else None
        where = f"frame {t}"
        if isinstance(frame, dict):
            frame = frame.get("landmarks", frame.get("pose_landmarks"))
            if frame is None:
                raise DataError(path, f"{where}: no landmarks or pose_landmarks", line=line)
        if not isinstance(frame, list):
            raise DataError(path, f"{where}: expected a list of landmarks", line=line)
        people_values = frame if frame and isinstance(frame[0], list) else (
            [frame] if frame else [])
        if len(people_values) > MAX_PEOPLE:
            raise DataError(path, f"{where}: more than {MAX_PEOPLE} people", line=line)
        people = []
        for p, values in enumerate(people_values):
            person = _landmarks(values, path, f"{where}, person {p}", line)
            person[:, 0] *= width
            person[:, 1] *= height
            people.append(counts.checked(
                _missing_as_nan(person, path, f"{where}, person {p}", line), path,
                f"{where}, person {p}", line))
        frames.append(people)
    return frames, np.arange(len(frames), dtype=np.int64), fps


CSV_FIELDS = ("frame", "keypoint", "x", "y", "confidence")


def _is_index(cell: str) -> bool:
    """A keypoint given by its index (ASCII digits only: ``str.isdigit`` takes '²')."""
    return re.fullmatch(r"[0-9]{1,6}", cell) is not None


def read_csv(path: Path, max_frames: int, layout: KeypointLayout | None
             ) -> tuple[list[list[np.ndarray]], np.ndarray, None, KeypointLayout]:
    """The ``csv`` format: per frame its people's ``(J, 3)`` arrays, the frames' numbers,
    no rate, and the layout (``layout``, else the one its keypoint names or count
    imply)."""
    text = input_files.read_text(path, "keypoints CSV file")
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        raise DataError(path, "the keypoints file is empty")
    header = [name.strip().lower() for name in rows[0]]
    unknown = [n for n in header if n not in CSV_FIELDS + ("person",)]
    if unknown or not set(CSV_FIELDS) <= set(header):
        raise DataError(path, f"the header must name the columns {', '.join(CSV_FIELDS)} "
                              f"(and optionally person), got "
                              f"{', '.join(repr(n[:20]) for n in header[:10])}", line=1)
    records = []
    names: set[str] = set()
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise DataError(path, f"{len(row)} values, the header has {len(header)}",
                            line=line)
        record = dict(zip(header, (cell.strip() for cell in row)))
        frame = input_files.finite_number(record["frame"], "frame", path, line)
        person = input_files.finite_number(record.get("person", "0"), "person", path, line)
        for what, value in (("frame", frame), ("person", person)):
            if value != int(value) or value < 0:
                raise DataError(path, f"{what} must be a whole number >= 0, got "
                                      f"{record[what]!r}", line=line)
        if person >= MAX_PEOPLE:
            raise DataError(path, f"person {int(person)}: at most {MAX_PEOPLE} people",
                            line=line)
        values = [input_files.finite_number(record[k], k, path, line)
                  for k in ("x", "y", "confidence")]
        records.append((int(frame), int(person), record["keypoint"], values, line))
        if not _is_index(record["keypoint"]):
            names.add(record["keypoint"])
    if not records:
        raise DataError(path, "holds no keypoint rows")
    if layout is None:
        if names:
            fitting = [l for l in LAYOUTS.values() if names <= set(l.names)]
            if len(fitting) != 1:
                raise ConfigError("keypoints.layout", f"{path}: the keypoint names fit "
                                                      f"{len(fitting)} layouts; give one "
                                                      f"({', '.join(LAYOUTS)})")
            layout = fitting[0]
        else:
            layout = layout_named(None, max(int(r[2]) for r in records) + 1)
    frame_ids = sorted({r[0] for r in records})
    if len(frame_ids) > max_frames:
        log.warning("%s: %d frames; reading the first %d (keypoints.max_frames)", path,
                    len(frame_ids), max_frames)
        frame_ids = frame_ids[:max_frames]
    position = {f: i for i, f in enumerate(frame_ids)}
    n_people = max(r[1] for r in records) + 1
    if len(frame_ids) * n_people * len(layout) > MAX_VALUES:
        raise DataError(path, f"{len(frame_ids)} frames of {n_people} people are more than "
                              f"{MAX_VALUES:,} keypoints")
    people = np.full((len(frame_ids), n_people, len(layout), 3), np.nan)
    people[..., 2] = 0.0
    seen = np.zeros(people.shape[:3], dtype=bool)
    for frame, person, keypoint, values, line in records:
        if frame not in position:
            continue
        if _is_index(keypoint):
            index = int(keypoint)
            if index >= len(layout):
                raise DataError(path, f"keypoint {index}: layout {layout.name} has "
                                      f"{len(layout)}", line=line)
        elif keypoint in layout.names:
            index = layout.index(keypoint)
        else:
            raise DataError(path, f"keypoint {keypoint[:40]!r} is not one of layout "
                                  f"{layout.name}'s ({', '.join(layout.names)})", line=line)
        t = position[frame]
        if seen[t, person, index]:
            raise DataError(path, f"frame {frame}, person {person}: keypoint {keypoint} "
                                  f"given twice", line=line)
        seen[t, person, index] = True
        people[t, person, index] = _missing_as_nan(np.array([values]), path,
                                                   f"frame {frame}", line)[0]
    frames = [[people[t, p] for p in range(n_people) if seen[t, p].any()]
              for t in range(len(frame_ids))]
    return frames, np.array(frame_ids, dtype=np.int64), None, layout


FORMATS: dict[str, Callable] = {"openpose": read_openpose, "coco": read_coco,
                                "mediapipe": read_mediapipe, "csv": read_csv}


def check_detections_path(path: Path | str, fmt: str) -> Path:
    """``path`` if it can hold detections of format ``fmt``: the format known, the path
    there, a folder only for OpenPose's one file per frame. What a run checks before it
    loads any training data, so that a mistyped path costs no wait."""
    if fmt not in FORMATS:
        raise ConfigError("keypoints.format", f"unknown format '{fmt}'; the formats are "
                                              f"{', '.join(FORMATS)}")
    path = Path(path)
    if not path.exists():
        raise DataError(path, "no such file or folder")
    if path.is_dir() and fmt != "openpose":
        raise DataError(path, f"is a folder; the {fmt} format is one file")
    return path


#: Frames missing between numbered ones are filled in only while the recording grows by at
#: most this factor: numbers further apart are ids, not frame numbers.
MAX_GAP_GROWTH = 10


def fill_gaps(frames: list[list[np.ndarray]], numbers: np.ndarray, path: Path,
              max_frames: int) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """The frames with an empty frame for every number missing between two present ones,
    so that time runs as the numbers say: COCO results and CSV rows list only the images
    with detections, and a tool may skip a frame's file. Numbers that are not increasing,
    or that would grow the recording more than :data:`MAX_GAP_GROWTH`-fold or past
    ``max_frames``, are ids rather than frame numbers: the frames stay in their order."""
    numbers = np.asarray(numbers, dtype=np.int64)
    if len(numbers) < 2:
        return frames, numbers
    steps = np.diff(numbers)
    if (steps == 1).all():
        return frames, numbers
    span = int(numbers[-1] - numbers[0]) + 1
    if (steps <= 0).any() or span > min(max_frames, MAX_GAP_GROWTH * len(frames)):
        log.warning("%s: the frame numbers run from %d to %d over %d frames; read as "
                    "consecutive frames, in their order (not frame numbers?)", path,
                    numbers[0], numbers[-1], len(frames))
        return frames, numbers
    filled: list[list[np.ndarray]] = [[] for _ in range(span)]
    for number, people in zip(numbers, frames):
        filled[int(number - numbers[0])] = people
    log.info("%s: %d frame(s) between %d and %d have no detections: kept as empty frames, "
             "so that time runs as the numbers say", path, span - len(frames), numbers[0],
             numbers[-1])
    return filled, np.arange(numbers[0], numbers[-1] + 1, dtype=np.int64)


def scaled_confidences(points: np.ndarray, scale: float, path: Path) -> np.ndarray:
    """``points (T, P, J, 3)`` with their confidences divided by ``scale``
    (``keypoints.confidence_scale``: 100 for percentages) and clipped to 1, in place (the
    reader's own array, up to :data:`MAX_VALUES` keypoints: not copied); a recording
    whose scaled confidences go past :data:`CONFIDENCE_OVERSHOOT` is warned about, since
    ``min_confidence`` and the confidence weighting then see every keypoint as certain."""
    confidence = points[..., 2] / float(scale)
    found = confidence > 0
    highest = float(confidence.max(initial=0.0))
    if highest > CONFIDENCE_OVERSHOOT:
        log.warning("keypoints %s: confidences reach %.3g (%.0f%% of the found keypoints' "
                    "above 1); they are read as 1, so observation.min_confidence and the "
                    "confidence weighting see them as certain. Percentages? "
                    "keypoints.confidence_scale=100 (a score without a maximum, as "
                    "Detectron2's: divide by its typical maximum)", path, highest,
                    100.0 * float((confidence[found] > 1.0).mean()))
    points[..., 2] = np.minimum(confidence, 1.0)
    return points


def read_detections(path: Path | str, fmt: str, layout: str | None = None, *,
                    max_frames: int = 100_000,
                    image_size: tuple[int, int] | None = None,
                    confidence_scale: float = 1.0) -> Detections:
    """The detections of the file or folder ``path`` in format ``fmt`` (``keypoints.format``)
    with the layout ``layout`` (``keypoints.layout``; None: from the count), confidences
    divided by ``confidence_scale`` (:func:`scaled_confidences`)."""
    path = check_detections_path(path, fmt)
    if fmt == "csv":
        chosen = None if layout is None else layout_named(layout)
        frames, numbers, fps, found = read_csv(input_files.regular_file(path), max_frames,
                                               chosen)
        frames, numbers = fill_gaps(frames, numbers, path, max_frames)
        points = scaled_confidences(_stack(frames, path), confidence_scale, path)
        return Detections(points, numbers, fps, str(path), found)
    if fmt == "openpose":
        frames, numbers, fps = read_openpose(path, max_frames)
    elif fmt == "coco":
        frames, numbers, fps = read_coco(input_files.regular_file(path), max_frames)
    else:
        frames, numbers, fps = read_mediapipe(input_files.regular_file(path), max_frames,
                                              image_size)
    frames, numbers = fill_gaps(frames, numbers, path, max_frames)
    points = scaled_confidences(_stack(frames, path), confidence_scale, path)
    if not any(frames):
        raise DataError(path, "no frame holds a detected person")
    return Detections(points, numbers, fps, str(path), layout_named(layout, points.shape[2]))
