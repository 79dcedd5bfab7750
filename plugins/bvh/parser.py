"""Read BVH (Biovision hierarchy) files: a joint tree, then one line of channel values a frame.

A file is::

    HIERARCHY
    ROOT Hips
    {
        OFFSET 0 0 0
        CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
        JOINT Chest
        {
            OFFSET 0 5.2 0
            CHANNELS 3 Zrotation Xrotation Yrotation
            End Site
            {
                OFFSET 0 3.9 0
            }
        }
    }
    MOTION
    Frames: 2
    Frame Time: 0.0333333
    <one line per frame: every joint's channel values, in the order of the hierarchy>

What this reader accepts beyond that minimum, because real files do it: keywords in any
case, any order and number (0 to 6) of channels per joint (channel names in any case), a
joint name of several words, blank lines and ``#`` comment lines anywhere before the first
frame, CRLF, LF or CR line ends, tabs or spaces, a UTF-8 byte-order mark.

Everything else that is wrong is a :class:`DataError` naming the file and the line (1-based)
and, in the motion block, the frame (counted from 0): there is no partial result, because a
motion with a silently dropped or shifted frame would train a prior on wrong poses. The
declared frame count is only compared with the data, never used to allocate, so a corrupt
``Frames:`` line cannot make the reader allocate or loop for ever.

End sites have no name in the file; they are named ``<parent>_end`` (``<parent>_end2``,
``_end3``, ... when a joint has several), avoiding the names of real joints.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from bayesmotion.data import input_files
from bayesmotion.errors import DataError

logger = logging.getLogger(__name__)

#: The channel names a joint may list, lower case -> the canonical spelling.
CHANNEL_NAMES: dict[str, str] = {name.lower(): name for name in (
    "Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")}

#: The most channels one joint can have: three positions and three rotations.
MAX_CHANNELS = 6

# A number as BVH writers write it (no nan, inf, hex or digit separators).
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
# Characters that are never text in a BVH file: control characters other than tab and line
# ends, and U+FFFD, which decoding puts where the bytes were not UTF-8.
_NOT_TEXT = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ufffd]")
# The only characters of the motion block: ASCII numbers and spaces.
_NOT_MOTION = re.compile(r"[^0-9eE+\-. \t\n]")
_FRAMES = re.compile(r"frames\s*:\s*(\S*)\s*", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s+time\s*:\s*(\S*)\s*", re.IGNORECASE)


@dataclass(frozen=True)
class BvhJoint:
    """One node of the hierarchy: a joint, or an end site (a leaf without channels).

    Attributes:
        name: the file's name of the joint; for an end site, the generated name (see the
            module docstring).
        parent: index of the parent in :attr:`BvhFile.joints`; -1 for the root.
        offset: ``(x, y, z)`` from the parent's origin, in file units and axes.
        channels: the channel names in the file's order, canonical spelling ("Zrotation").
        end_site: True for an End Site.
        line: the line of the file where the node starts (for messages).
    """

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    end_site: bool
    line: int


@dataclass(frozen=True)
class BvhFile:
    """A parsed BVH file: the hierarchy and the motion, exactly as in the file.

    Attributes:
        path: the file (for messages).
        joints: every node, parents before children, in the order of the file.
        frame_time: seconds between frames (> 0).
        motion: ``(T, C)`` channel values, one row a frame, the columns in the order of the
            joints and their channels; angles in degrees, positions in file units.
        frames_line: the line of ``Frames:``.
        frame_lines: ``(T,)`` the line of every frame, so that a problem found later (in the
            kinematics) can still name its line.
    """

    path: str
    joints: tuple[BvhJoint, ...]
    frame_time: float
    motion: np.ndarray
    frames_line: int = 0
    frame_lines: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(joint.name for joint in self.joints)

    @property
    def sticks(self) -> tuple[tuple[int, int], ...]:
        """``(parent, child)`` index pairs: one bone for every node but the root."""
        return tuple((joint.parent, i) for i, joint in enumerate(self.joints)
                     if joint.parent >= 0)

    def line_of_frame(self, frame: int) -> int | None:
        """The file's line of ``frame`` (None when unknown)."""
        if self.frame_lines is None or not 0 <= frame < len(self.frame_lines):
            return None
        return int(self.frame_lines[frame])

    def channel_columns(self) -> list[int]:
        """For each joint, the column of :attr:`motion` where its channels start."""
        columns, column = [], 0
        for joint in self.joints:
            columns.append(column)
            column += len(joint.channels)
        return columns


class _Tokens:
    """The header's tokens with their line numbers; comment and blank lines skipped."""

    def __init__(self, path: str, lines: list[str]) -> None:
        self.path = path
        self.lines = lines
        self.line_index = 0          # next line to read (0-based)
        self.pending: list[str] = []
        self.line = 0                # 1-based line of the tokens in ``pending``

    def _fill(self) -> bool:
        while not self.pending:
            if self.line_index >= len(self.lines):
                return False
            text = self.lines[self.line_index]
            self.line_index += 1
            stripped = text.strip()
            if not stripped or stripped.startswith("#"):
                continue
            self.line = self.line_index
            bad = _NOT_TEXT.search(text)
            if bad:
                raise DataError(self.path, f"the header holds a byte that is not text "
                                           f"({bad.group()!r}): binary data or a damaged "
                                           f"file", line=self.line)
            self.pending = stripped.split()
        return True

    def next(self, expected: str) -> str:
        """The next token; at the end of the file, a DataError saying what was expected."""
        if not self._fill():
            raise DataError(self.path, f"the file ends where {expected} was expected "
                                       f"(truncated?)", line=max(len(self.lines), 1))
        return self.pending.pop(0)

    def rest_of_line(self) -> list[str]:
        """The remaining tokens of the current line (possibly none)."""
        rest, self.pending = self.pending, []
        return rest


def _number(path: str, token: str, what: str, line: int) -> float:
    if not _NUMBER.fullmatch(token):
        raise DataError(path, f"{what}: '{token[:40]}' is not a number", line=line)
    value = float(token)
    if not math.isfinite(value):
        raise DataError(path, f"{what}: {token[:40]} is too large", line=line)
    return value


@dataclass
class _Node:
    """A node being read: what :class:`BvhJoint` will hold."""

    name: str
    parent: int
    line: int
    end_site: bool
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] | None = None

    @property
    def label(self) -> str:
        """How messages name the node."""
        return f"the End Site of '{self.name}'" if self.end_site else f"'{self.name}'"


def _read_offset(tokens: _Tokens, node: _Node) -> None:
    line = tokens.line
    if node.offset is not None:
        raise DataError(tokens.path, f"{node.label} has a second OFFSET", line=line)
    values = tokens.rest_of_line()
    if values and values[-1] == "}":      # "OFFSET 0 0 1 }" of compact writers
        tokens.pending = ["}"]
        values = values[:-1]
    if len(values) != 3:
        raise DataError(tokens.path, f"OFFSET of {node.label} has {len(values)} values, "
                                     f"expected 3 (x y z)", line=line)
    x, y, z = (_number(tokens.path, v, f"OFFSET of {node.label}", line) for v in values)
    node.offset = (x, y, z)


def _read_channels(tokens: _Tokens, node: _Node) -> None:
    line = tokens.line
    if node.end_site:
        raise DataError(tokens.path, f"an End Site (of '{node.name}') cannot have CHANNELS",
                        line=line)
    if node.channels is not None:
        raise DataError(tokens.path, f"'{node.name}' has a second CHANNELS line", line=line)
    words = tokens.rest_of_line()
    if not words or not (words[0].isascii() and words[0].isdigit()):
        raise DataError(tokens.path, f"CHANNELS of '{node.name}' must start with the number "
                                     f"of channels, got '{(words or [''])[0][:40]}'",
                        line=line)
    count = int(words[0]) if len(words[0]) < 4 else MAX_CHANNELS + 1
    if count > MAX_CHANNELS:
        raise DataError(tokens.path, f"CHANNELS of '{node.name}' declares {words[0][:40]} "
                                     f"channels; a joint has at most {MAX_CHANNELS}",
                        line=line)
    names = words[1:]
    if len(names) != count:
        raise DataError(tokens.path, f"CHANNELS of '{node.name}' declares {count} channels "
                                     f"but lists {len(names)}", line=line)
    canonical = []
    for name in names:
        if name.lower() not in CHANNEL_NAMES:
            raise DataError(tokens.path, f"unknown channel '{name[:40]}' of '{node.name}' "
                                         f"(expected X/Y/Z + position/rotation)", line=line)
        canonical.append(CHANNEL_NAMES[name.lower()])
    if len(set(canonical)) != len(canonical):
        raise DataError(tokens.path, f"CHANNELS of '{node.name}' lists a channel twice: "
                                     f"{' '.join(names)}", line=line)
    node.channels = tuple(canonical)


def _joint_name(tokens: _Tokens, keyword: str) -> str:
    line = tokens.line
    words = tokens.rest_of_line()
    if words and words[-1] == "{":        # "JOINT Chest {" on one line
        tokens.pending = ["{"]
        words = words[:-1]
    if not words:
        raise DataError(tokens.path, f"{keyword} without a name", line=line)
    return " ".join(words)


def _parse_hierarchy(tokens: _Tokens) -> list[_Node]:
    """The hierarchy, from ``HIERARCHY`` to the root's closing brace, without recursion."""
    path = tokens.path
    first = tokens.next("HIERARCHY")
    if first.upper() != "HIERARCHY":
        raise DataError(path, f"a BVH file starts with HIERARCHY, not '{first[:40]}'",
                        line=tokens.line)
    keyword = tokens.next("ROOT")
    if keyword.upper() != "ROOT":
        raise DataError(path, f"expected ROOT after HIERARCHY, got '{keyword[:40]}'",
                        line=tokens.line)
    nodes: list[_Node] = []
    stack: list[int] = []                # indices of the open nodes, innermost last
    pending: _Node | None = _Node(_joint_name(tokens, "ROOT"), -1, tokens.line, False)
    while True:
        if pending is not None:          # a node's header was read; its brace must follow
            brace = tokens.next(f"'{{' opening '{pending.name}'")
            if brace != "{":
                raise DataError(path, f"expected '{{' to open '{pending.name}', got "
                                      f"'{brace[:40]}'", line=tokens.line)
            nodes.append(pending)
            stack.append(len(nodes) - 1)
            pending = None
        node = nodes[stack[-1]]
        kind = "End Site" if node.end_site else f"joint '{node.name}'"
        word = tokens.next(f"the rest of {kind} (opened on line {node.line}) or its '}}'")
        upper = word.upper()
        line = tokens.line
        if upper == "OFFSET":
            _read_offset(tokens, node)
        elif upper == "CHANNELS":
            _read_channels(tokens, node)
        elif word == "}":
            if node.offset is None:
                raise DataError(path, f"{kind} has no OFFSET", line=line)
            if node.channels is None:
                if not node.end_site:
                    raise DataError(path, f"{kind} has no CHANNELS line", line=line)
                node.channels = ()
            stack.pop()
            if not stack:
                return nodes
        elif upper in ("JOINT", "END", "ROOT"):
            if node.end_site:
                raise DataError(path, f"an End Site cannot have children ('{word[:40]}'); "
                                      f"a '}}' is missing?", line=line)
            if node.offset is None or node.channels is None:
                raise DataError(path, f"{kind} needs OFFSET and CHANNELS before its "
                                      f"children", line=line)
            if upper == "ROOT":
                raise DataError(path, "a second ROOT inside a joint; a '}' is missing?",
                                line=line)
            if upper == "END":
                site = tokens.rest_of_line()
                if site[-1:] == ["{"]:
                    tokens.pending = ["{"]
                    site = site[:-1]
                if [s.upper() for s in site] != ["SITE"]:
                    raise DataError(path, f"expected 'End Site', got "
                                          f"'End {' '.join(site)[:40]}'", line=line)
                pending = _Node(node.name, stack[-1], line, True)
            else:
                pending = _Node(_joint_name(tokens, "JOINT"), stack[-1], line, False)
        elif word == "{":
            raise DataError(path, f"an extra '{{' in {kind}", line=line)
        elif upper == "MOTION":
            raise DataError(path, f"MOTION inside {kind} (opened on line {node.line}): a "
                                  f"'}}' is missing", line=line)
        else:
            raise DataError(path, f"unexpected '{word[:40]}' in {kind}; expected OFFSET, "
                                  f"CHANNELS, JOINT, End Site or '}}'", line=line)


def _finish_joints(path: str, nodes: list[_Node]) -> tuple[BvhJoint, ...]:
    """Check the names of the joints and name the end sites."""
    seen: dict[str, int] = {}
    for node in nodes:
        if node.end_site:
            continue
        if node.name in seen:
            raise DataError(path, f"two joints are called '{node.name[:60]}' (the first on "
                                  f"line {seen[node.name]})", line=node.line)
        seen[node.name] = node.line
    used = set(seen)
    count: dict[int, int] = {}
    joints = []
    for node in nodes:
        name = node.name
        if node.end_site:
            number = count.get(node.parent, 0)
            while True:
                number += 1
                name = f"{node.name}_end" + (str(number) if number > 1 else "")
                if name not in used:
                    break
            count[node.parent] = number
            used.add(name)
        assert node.offset is not None and node.channels is not None
        joints.append(BvhJoint(name, node.parent, node.offset, node.channels,
                               node.end_site, node.line))
    return tuple(joints)


def _next_content_line(path: str, lines: list[str], start: int, expected: str
                       ) -> tuple[int, str]:
    """The index of the next non-blank, non-comment line from ``start``, and its text."""
    for index in range(start, len(lines)):
        stripped = lines[index].strip()
        if stripped and not stripped.startswith("#"):
            bad = _NOT_TEXT.search(stripped)
            if bad:
                raise DataError(path, f"a byte that is not text ({bad.group()!r}) where "
                                      f"{expected} was expected", line=index + 1)
            return index, stripped
    raise DataError(path, f"the file ends where {expected} was expected (truncated?)",
                    line=max(len(lines), 1))


def _parse_motion_header(path: str, lines: list[str], start: int
                         ) -> tuple[int, float, int, int]:
    """``MOTION``, ``Frames:`` and ``Frame Time:``: (declared frames, frame time, the line
    of ``Frames:``, index of the first line after the header)."""
    index, text = _next_content_line(path, lines, start, "MOTION")
    if text.upper() != "MOTION":
        word = text.split()[0]
        hint = " (the hierarchy has an extra '}' or misses a '{'?)" if word == "}" else ""
        raise DataError(path, f"expected MOTION after the hierarchy, got "
                              f"'{text[:40]}'{hint}", line=index + 1)
    index, text = _next_content_line(path, lines, index + 1, "'Frames: N'")
    match = _FRAMES.fullmatch(text)
    if not match or not match.group(1).isdigit() or not match.group(1).isascii():
        raise DataError(path, f"expected 'Frames: N' with N a whole number, got "
                              f"'{text[:40]}'", line=index + 1)
    frames_line = index + 1
    if len(match.group(1)) > 30:
        raise DataError(path, f"'Frames: {match.group(1)[:40]}...' is not a frame count",
                        line=frames_line)
    declared = int(match.group(1))
    if declared == 0:
        raise DataError(path, "the motion is empty: 'Frames: 0'", line=frames_line)
    index, text = _next_content_line(path, lines, index + 1, "'Frame Time: SECONDS'")
    match = _FRAME_TIME.fullmatch(text)
    if not match:
        raise DataError(path, f"expected 'Frame Time: SECONDS', got '{text[:40]}'",
                        line=index + 1)
    frame_time = _number(path, match.group(1), "Frame Time", index + 1)
    if not frame_time > 0 or not math.isfinite(1.0 / frame_time):
        raise DataError(path, f"Frame Time must be a positive number of seconds, got "
                              f"{match.group(1)[:40]}", line=index + 1)
    return declared, frame_time, frames_line, index + 1


def _frame_rows(lines: list[str], start: int) -> Iterator[tuple[int, str]]:
    """(0-based line index, text) of every non-blank line from ``start``."""
    for index in range(start, len(lines)):
        if lines[index].strip():
            yield index, lines[index]


def _bad_value(path: str, row: list[str], line: int, frame: int) -> DataError:
    """The error for the first token of ``row`` that is not a finite number."""
    for k, token in enumerate(row):
        if not _NUMBER.fullmatch(token):
            return DataError(path, f"value {k} '{token[:40]}' is not a number", line=line,
                             frame=frame)
        if not math.isfinite(float(token)):
            return DataError(path, f"value {k} {token[:40]} is too large", line=line,
                             frame=frame)
    return DataError(path, "a value is not a finite number", line=line, frame=frame)


def _parse_motion(path: str, lines: list[str], start: int, declared: int, n_channels: int,
                  frames_line: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``(T, C)`` motion values, checked line by line; and the line of every frame."""
    rows: list[list[str]] = []
    line_of: list[int] = []
    for index, text in _frame_rows(lines, start):
        frame = len(rows)
        if frame == declared:
            raise DataError(path, f"more frames than the {declared} declared on line "
                                  f"{frames_line}", line=index + 1, frame=frame)
        bad = _NOT_MOTION.search(text)
        if bad:
            if _NOT_TEXT.match(bad.group()):
                what = f"a byte that is not text ({bad.group()!r})"
            elif not bad.group().isascii():
                what = f"the non-ASCII character {bad.group()!r} (values are ASCII numbers)"
            else:
                token = next(t for t in text.split() if bad.group() in t)
                what = f"'{token[:40]}', not a number"
            raise DataError(path, f"{what} in the motion data", line=index + 1, frame=frame)
        row = text.split()
        if len(row) != n_channels:
            hint = "; the file is truncated?" if index == len(lines) - 1 else ""
            raise DataError(path, f"{len(row)} values, expected {n_channels} (one for every "
                                  f"channel of the hierarchy){hint}", line=index + 1,
                            frame=frame)
        rows.append(row)
        line_of.append(index + 1)
    if len(rows) < declared:
        raise DataError(path, f"the motion has {len(rows)} frames, fewer than the {declared} "
                              f"declared (truncated file?)", line=frames_line)
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for frame, row in enumerate(rows):
            try:
                ok = all(math.isfinite(float(t)) for t in row) and \
                    all(_NUMBER.fullmatch(t) for t in row)
            except ValueError:
                ok = False
            if not ok:
                raise _bad_value(path, row, line_of[frame], frame)
        raise DataError(path, "the motion data holds values that are not numbers",
                        line=line_of[0])
    return values.reshape(len(rows), n_channels), np.array(line_of, dtype=np.int64)


def parse_bvh(text: str, path: str = "<string>") -> BvhFile:
    """Parse the text of a BVH file; ``path`` only names it in errors."""
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = text.split("\n")
    if not text.strip():
        raise DataError(path, "the file is empty", line=1)
    tokens = _Tokens(path, lines)
    nodes = _parse_hierarchy(tokens)
    joints = _finish_joints(path, nodes)
    n_channels = sum(len(joint.channels) for joint in joints)
    if n_channels == 0:
        raise DataError(path, "no joint has channels, so the file holds no motion",
                        line=joints[0].line)
    if tokens.pending:
        raise DataError(path, f"unexpected '{tokens.pending[0][:40]}' after the hierarchy's "
                              f"last '}}'", line=tokens.line)
    declared, frame_time, frames_line, start = _parse_motion_header(path, lines,
                                                                    tokens.line_index)
    motion, frame_lines = _parse_motion(path, lines, start, declared, n_channels, frames_line)
    logger.debug("%s: %d joints and end sites, %d channels, %d frames at %g s", path,
                 len(joints), n_channels, motion.shape[0], frame_time)
    return BvhFile(path, joints, frame_time, motion, frames_line, frame_lines)


def read_bvh(path: str | Path) -> BvhFile:
    """Read and check one BVH file (see the module docstring for what is accepted).

    The bytes are decoded as UTF-8 with undecodable bytes replaced, so that binary junk is
    reported as a :class:`DataError` at its line instead of a ``UnicodeDecodeError``.
    """
    path = str(path)
    data = input_files.read_bytes(path, "BVH file")
    return parse_bvh(data.decode("utf-8", errors="replace"), path)
