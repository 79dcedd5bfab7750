"""One person chosen in the detections and followed through the frames.

A detector lists the people of each frame in its own order, which changes from frame to
frame. The person to lift is chosen on one frame (``person_frame``; by default the first
that has anyone): ``largest``, the largest box around the found keypoints; ``nearest``, the
one whose keypoints' centre is nearest a given pixel; or an index into that frame's people.
Then the person is followed forwards and backwards from there: on each frame the detection
whose keypoints lie nearest (median distance over the keypoints both have) to where the
person was last seen is taken, unless even that one is further than 0.3 of the person's
size (:data:`GATE`), when the frame is left without a detection (the person was not found,
or is hidden).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.errors import ConfigError
from bayesmotion.keypoints.formats import Detections
from bayesmotion.keypoints.layouts import KeypointLayout

#: A detection more than this fraction of the person's size from where the person was last
#: seen (the median over their common keypoints) is someone else: the frame stays empty.
GATE = 0.3


@dataclass(frozen=True)
class KeypointTrack:
    """One person's keypoints through a recording.

    ``pixels (T, J, 2)`` NaN where not found; ``confidence (T, J)`` 0 there; ``chosen
    (T,)`` the index of the detection taken on each frame (-1: none); ``fps`` the
    recording's rate (None: unknown). ``recording_numbers``: the frame numbers of the
    recording the track was read from, as its files give them (before any resampling),
    by which a further view's frames are matched with it in time; None where unknown.
    """

    name: str
    layout: KeypointLayout
    pixels: np.ndarray
    confidence: np.ndarray
    chosen: np.ndarray
    fps: float | None
    source: str
    recording_numbers: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.pixels.shape[0])


def _centre(person: np.ndarray) -> np.ndarray:
    return np.nanmean(person[:, :2], axis=0)


def _size(person: np.ndarray) -> float:
    found = person[np.isfinite(person[:, 0]), :2]
    if len(found) < 2:
        return 0.0
    extent = found.max(axis=0) - found.min(axis=0)
    return float(np.hypot(*extent))


def _present(people: np.ndarray) -> list[int]:
    return [p for p in range(len(people)) if np.isfinite(people[p, :, 0]).any()]


def checked_person(person: str, key: str = "keypoints") -> str:
    """``person`` if it is a choice of person at all (``largest``, ``nearest``, ``all`` or
    an index into a frame's people), refused naming ``key``'s ``person`` otherwise: checked
    before any file is read, as well as when the person is chosen."""
    if person in ("largest", "nearest", "all") or (person.isascii() and person.isdigit()):
        return person
    raise ConfigError(f"{key}.person", f"must be largest, nearest, all or a person's index "
                                       f"on that frame (0, 1, ...), got '{person}'")


def check_person_options(person: str, point: list[float] | None,
                         key: str = "keypoints") -> None:
    """The choice of person as far as the options alone can judge it, before any file is
    read: ``person`` a choice at all, and ``nearest`` given its pixel; errors name
    ``key``'s ``person`` and ``person_point``. Whether the frame has that many people is
    judged when the person is chosen."""
    checked_person(person, key)
    if person == "nearest":
        _check_point(point, key)


def _check_point(point: list[float] | None, key: str) -> None:
    if point is None or len(point) != 2:
        raise ConfigError(f"{key}.person_point", "person=nearest needs the pixel "
                                                 "(column, row) to be nearest to")


def first_choice(people: np.ndarray, person: str, point: list[float] | None,
                 key: str = "keypoints") -> int:
    """The index of the chosen person among one frame's ``people (P, J, 3)``; errors name
    ``key``'s ``person`` and ``person_point``."""
    present = _present(people)
    if person == "largest":
        return max(present, key=lambda p: _size(people[p]))
    if person == "nearest":
        _check_point(point, key)
        return min(present, key=lambda p: float(np.hypot(*(_centre(people[p])
                                                            - np.asarray(point)))))
    if checked_person(person, key) == "all":
        raise ConfigError(f"{key}.person", "all lifts every person of the experiment's own "
                                           "detections (keypoints.person); here choose one")
    index = int(person)
    if index >= len(present):
        raise ConfigError(f"{key}.person", f"person {index} chosen, the first frame with "
                                           f"people has {len(present)}")
    return present[index]


def choosing_frame(detections: Detections, frame: int | None, key: str = "keypoints"
                   ) -> int:
    """The index of the frame a person is chosen on: the frame numbered ``frame``
    (``person_frame``, a number as the files give it: a file name's, an image id, the CSV's
    frame), refused unless it holds someone; else the first frame with anyone."""
    points = detections.points
    if frame is None:
        start = next((t for t in range(len(points)) if _present(points[t])), None)
        if start is None:
            raise ConfigError(f"{key}.path", f"{detections.source}: no frame holds a "
                                             f"person")
        return start
    numbers = np.asarray(detections.frame_numbers)
    found = np.flatnonzero(numbers == int(frame))
    if not len(found):
        raise ConfigError(f"{key}.person_frame", f"{detections.source} has no frame "
                                                 f"{int(frame)}: its frames are numbered "
                                                 f"{numbers.min()} to {numbers.max()}")
    start = int(found[0])
    if not _present(points[start]):
        raise ConfigError(f"{key}.person_frame", f"{detections.source}: frame {int(frame)} "
                                                 f"holds no person")
    return start


def people_on(detections: Detections, frame: int) -> int:
    """How many people frame ``frame`` holds (each with a keypoint found)."""
    return len(_present(detections.points[frame]))


def follow_person(detections: Detections, name: str, person: str = "largest",
                  point: list[float] | None = None, fps: float | None = None,
                  frame: int | None = None, key: str = "keypoints") -> KeypointTrack:
    """The track of one person through ``detections``, chosen on ``frame`` (None: the first
    frame with anyone) and followed forwards and backwards from there. ``key``: where the
    options sit in the run's config (``keypoints``, or a further view's
    ``observations.NAME``), which its errors name."""
    points = detections.points
    n_frames, _, n_keypoints, _ = points.shape
    pixels = np.full((n_frames, n_keypoints, 2), np.nan)
    confidence = np.zeros((n_frames, n_keypoints))
    chosen = np.full(n_frames, -1, dtype=np.int64)
    start = choosing_frame(detections, frame, key)
    first = points[start, first_choice(points[start], str(person), point, key)].copy()
    for order in (range(start, n_frames), range(start - 1, -1, -1)):
        last = first.copy()
        for t in order:
            present = _present(points[t])
            if not present:
                continue
            scores = []
            for p in present:
                both = np.isfinite(points[t, p, :, 0]) & np.isfinite(last[:, 0])
                if not both.any():
                    scores.append(np.inf)
                    continue
                distance = np.linalg.norm(points[t, p, both, :2] - last[both, :2], axis=1)
                scores.append(float(np.median(distance)))
            best = int(np.argmin(scores))
            if t != start and not scores[best] <= max(GATE * _size(last), 1.0):
                continue
            index = present[best]
            chosen[t] = index
            found = np.isfinite(points[t, index, :, 0])
            pixels[t, found] = points[t, index, found, :2]
            confidence[t] = np.where(found, points[t, index, :, 2], 0.0)
            last[found] = points[t, index, found]
    return KeypointTrack(name, detections.layout, pixels, confidence, chosen,
                         fps if fps is not None else detections.fps, detections.source,
                         np.asarray(detections.frame_numbers).copy())
