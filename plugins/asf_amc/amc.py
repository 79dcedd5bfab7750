"""Read Acclaim motion files (AMC): per frame, the values of every bone's degrees of freedom.

A file is a header, then frames::

    # comments
    :FULLY-SPECIFIED
    :DEGREES                 # or :RADIANS; neither: the skeleton's angle unit
    1                        # a frame number
    root 9.37 17.87 -17.32 -2.02 -7.60 -3.23   # root: its values in the ASF's root order
    lowerback 2.30 -0.40 1.17                 # a bone: one value per dof, in the ASF's order
    ...
    2
    root ...

An AMC file does not know its frame rate (CMU records at 120 Hz) nor its bones: it is read
against a skeleton, from which each bone's value count comes. Every frame must give every
bone that has dofs exactly once (in any order); a bone without dofs may appear with no
values. Frame numbers must count up by one. What is wrong raises :class:`DataError` with the
file, the line (1-based) and, in the motion, the frame (its number as the file gives it):
a truncated last frame, a wrong number of values, an unknown bone, a value that is not a
finite number, a frame number out of sequence, no frames at all, binary junk. There is no
partial result.

The parse is one pass over the lines that checks their structure and collects the value
tokens, then one numpy conversion of all values; nothing is allocated from a count the file
states (it states none), only from the lines it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from bayesmotion.errors import DataError
from bayesmotion.plugins.asf_amc.text import read_bytes, text_lines

#: A frame number longer than this is refused (and would not be a real file's).
MAX_FRAME_DIGITS = 12


@dataclass(frozen=True)
class Motion:
    """A parsed AMC file.

    Attributes:
        path: the file.
        frame_numbers: ``(T,)`` the frame numbers the file gives (consecutive).
        values: bone name ("root" included) -> ``(T, n)`` its values per frame, in the order
            of its dofs, angles in ``angle_unit``, lengths in file units.
        angle_unit: "deg" (``:DEGREES``), "rad" (``:RADIANS``) or None (the file says neither).
        fully_specified: whether the header says ``:FULLY-SPECIFIED``.
    """

    path: str
    frame_numbers: np.ndarray
    values: dict[str, np.ndarray]
    angle_unit: Optional[str] = None
    fully_specified: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.frame_numbers.shape[0])


def parse_amc(path: Path | str, dof_counts: Mapping[str, int]) -> Motion:
    """Parse the AMC file at ``path`` against a skeleton's value counts.

    ``dof_counts``: every name an AMC line may start with ("root" and the bones) -> the
    number of values its line has (0 for a bone without dofs). Raises :class:`DataError`.
    """
    path = Path(path)
    return parse_amc_bytes(path, read_bytes(path), dof_counts)


def parse_amc_bytes(path: Path | str, data: bytes, dof_counts: Mapping[str, int]) -> Motion:
    """Parse AMC ``data`` (the content of ``path``, which is used in messages)."""
    path = Path(path)
    lines = text_lines(path, data)
    start, angle_unit, fully_specified = _parse_header(path, lines)

    names = list(dof_counts)
    index = {name: k for k, name in enumerate(names)}
    counts = np.array([int(dof_counts[name]) for name in names], dtype=np.int64)
    frame_numbers: list[int] = []
    frame_lines: list[int] = []
    line_frame: list[int] = []
    line_bone: list[int] = []
    line_number: list[int] = []
    tokens_all: list[str] = []
    for number, text in lines[start:]:
        tokens = text.split()
        head = tokens[0]
        if len(tokens) == 1 and head.isascii() and head.isdigit():
            if len(head) > MAX_FRAME_DIGITS:
                raise DataError(path, f"frame number '{head[:20]}...' is too long",
                                line=number)
            value = int(head)
            if frame_numbers and value != frame_numbers[-1] + 1:
                raise DataError(path, f"frame number {value} after frame "
                                      f"{frame_numbers[-1]}; frames must count up by one "
                                      f"(a frame lost or repeated?)", line=number, frame=value)
            frame_numbers.append(value)
            frame_lines.append(number)
            continue
        bone = index.get(head)
        if bone is None:
            frame = frame_numbers[-1] if frame_numbers else None
            if head.startswith(":"):
                raise DataError(path, f"header keyword '{head[:40]}' inside the motion",
                                line=number, frame=frame)
            if not frame_numbers:
                raise DataError(path, f"expected a frame number, got '{text[:40]}'",
                                line=number)
            raise DataError(path, f"'{head[:40]}' is not a bone of the skeleton (nor a frame "
                                  f"number)", line=number, frame=frame)
        if not frame_numbers:
            raise DataError(path, f"values of '{head}' before the first frame number",
                            line=number)
        if len(tokens) - 1 != counts[bone]:
            raise DataError(path, f"'{head}' needs {counts[bone]} value(s), got "
                                  f"{len(tokens) - 1}", line=number, frame=frame_numbers[-1])
        line_frame.append(len(frame_numbers) - 1)
        line_bone.append(bone)
        line_number.append(number)
        tokens_all.extend(tokens[1:])
    if not frame_numbers:
        if not lines:
            raise DataError(path, "no header and no frames: the file is empty or holds only "
                                  "comments", line=1)
        raise DataError(path, "no frames: the motion is empty", line=lines[-1][0])

    frames = np.array(line_frame, dtype=np.int64)
    bones = np.array(line_bone, dtype=np.int64)
    values = _floats(path, tokens_all, counts[bones], line_number, frames, frame_numbers)
    _check_complete(path, names, counts, frames, bones, frame_numbers, frame_lines,
                    np.array(line_number, dtype=np.int64))

    n_frames = len(frame_numbers)
    columns = np.concatenate([[0], np.cumsum(counts)])
    table = np.zeros((n_frames, int(columns[-1])), dtype=np.float64)
    if values.size:
        per_line = counts[bones]
        first = np.concatenate([[0], np.cumsum(per_line)[:-1]])
        target = np.repeat(frames * columns[-1] + columns[bones] - first, per_line)
        target += np.arange(values.size)
        table.reshape(-1)[target] = values
    by_bone = {name: table[:, columns[k]:columns[k + 1]].copy()
               for k, name in enumerate(names)}
    return Motion(str(path), np.array(frame_numbers, dtype=np.int64), by_bone, angle_unit,
                  fully_specified)


def _parse_header(path: Path, lines: list[tuple[int, str]]) -> tuple[int, Optional[str], bool]:
    """The header's keywords; returns the index of the first motion line."""
    angle_unit: Optional[str] = None
    angle_line = 0
    fully_specified = False
    start = 0
    for start, (number, text) in enumerate(lines):
        if not text.startswith(":"):
            return start, angle_unit, fully_specified
        tokens = text.split()
        keyword = tokens[0].upper()
        if len(tokens) != 1:
            raise DataError(path, f"unexpected '{tokens[1][:40]}' after {tokens[0][:40]}",
                            line=number)
        if keyword == ":FULLY-SPECIFIED":
            fully_specified = True
        elif keyword in (":DEGREES", ":RADIANS"):
            unit = "deg" if keyword == ":DEGREES" else "rad"
            if angle_unit is not None and unit != angle_unit:
                raise DataError(path, f"{tokens[0]} contradicts line {angle_line}",
                                line=number)
            angle_unit, angle_line = unit, number
        else:
            raise DataError(path, f"unknown header keyword '{tokens[0][:40]}' (expected "
                                  f":FULLY-SPECIFIED, :DEGREES or :RADIANS)", line=number)
    return len(lines), angle_unit, fully_specified


def _floats(path: Path, tokens: list[str], per_line: np.ndarray, line_number: list[int],
            frames: np.ndarray, frame_numbers: list[int]) -> np.ndarray:
    """All value tokens as finite floats; a bad one is reported at its line and frame."""
    try:
        values = np.array(tokens, dtype=np.float64) if tokens else np.zeros(0)
        bad = None
    except ValueError:
        values = None
        bad = next(i for i, token in enumerate(tokens) if not _is_number(token))
    if values is not None:
        finite = np.isfinite(values)
        if finite.all():
            return values
        bad = int(np.argmin(finite))
    line = int(np.searchsorted(np.cumsum(per_line), bad, side="right"))
    what = "is not a number" if values is None else "is not a finite number"
    raise DataError(path, f"value '{tokens[bad][:40]}' {what}", line=line_number[line],
                    frame=frame_numbers[int(frames[line])])


def _is_number(token: str) -> bool:
    try:
        np.float64(token)
    except ValueError:
        return False
    return True


def _check_complete(path: Path, names: list[str], counts: np.ndarray, frames: np.ndarray,
                    bones: np.ndarray, frame_numbers: list[int], frame_lines: list[int],
                    line_numbers: np.ndarray) -> None:
    """Every frame gives every bone with dofs exactly once (work and memory: O(lines))."""
    n_frames = len(frame_numbers)
    needed = counts[bones] > 0
    frames, bones, line_numbers = frames[needed], bones[needed], line_numbers[needed]
    keys = frames * len(names) + bones
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    again = np.flatnonzero(ordered[1:] == ordered[:-1]) + 1
    if again.size:
        first = int(again[np.argmin(line_numbers[order[again]])])  # the earliest repeat
        frame, bone = divmod(int(ordered[first]), len(names))
        raise DataError(path, f"frame {frame_numbers[frame]} gives '{names[bone]}' a second "
                              f"time (first at line {int(line_numbers[order[first - 1]])})",
                        line=int(line_numbers[order[first]]), frame=frame_numbers[frame])
    given = np.bincount(frames, minlength=n_frames)
    short = np.flatnonzero(given < int(np.count_nonzero(counts > 0)))
    if short.size:
        frame = int(short[0])
        present = set(bones[frames == frame].tolist())
        lacking = [name for k, name in enumerate(names) if counts[k] > 0 and k not in present]
        hint = " (the file may be truncated)" if frame == n_frames - 1 else ""
        raise DataError(path, f"frame {frame_numbers[frame]} has no values for "
                              f"{', '.join(lacking[:5])}{' ...' if len(lacking) > 5 else ''}"
                              f"{hint}", line=frame_lines[frame], frame=frame_numbers[frame])
