"""A pure-Python check of a C3D file's structure, run before ezc3d sees the file.

ezc3d (C++, 1.7.2) trusts the file: it reads counts and offsets from it and loops,
allocates and indexes by them without checking them against the file, and it reads past
the end of the file without noticing (a failed read leaves the previous bytes in its
buffer). Found by fuzzing files of real motion (``tests/test_c3d_fuzz.py``: about 1 in 80
random mutations of a valid file crashed or hung it, as many again ran out of memory) and
by the crafted files of ``tests/test_c3d.py``, unguarded ezc3d

- crashes the interpreter with a segmentation fault: a CHAR parameter with no dimensions,
  a parameter with a negative dimension count, absurd dimensions (255 x 255 x 255
  characters read past the end), a mandatory parameter (``POINT:RATE``, ``POINT:USED``...)
  present but empty (its ``[0]`` read out of bounds), junk bytes inserted in the parameter
  section;
- aborts (an uncaught C++ ``std::out_of_range``): rotations declared beyond the data;
- hangs, spinning at 100 % CPU: a file cut inside its parameter section;
- allocates without bound (``std::bad_alloc`` under a memory limit; without one, as much
  memory as the system gives): a description length byte >= 128 (read as negative, then
  as about 4 GiB), a negative point or rotation count, an analog or rotation ratio of
  billions (``ANALOG:RATE`` 1e13, a NaN ``POINT:RATE``);
- returns garbage without an error: a file cut or with a block deleted in its data (fewer
  frames, the last ones repeating stale bytes), a data start block of 0 or a frame range
  that runs backwards (frames read from the wrong place), ``ANALOG:USED`` larger than
  ``ANALOG:SCALE`` or ``ANALOG:OFFSET`` (read out of bounds).

Its other failures are ordinary exceptions (``RuntimeError``, ``OSError``, ``ValueError``,
``IndexError``), which :mod:`bayesmotion.plugins.c3d.source` turns into :class:`DataError`.

:func:`check_structure` reads the header block and the parameter section (at most 255
blocks, the most a C3D can declare) and checks, the way ezc3d will use them, every field
that sizes a loop, an allocation or an index: the parameter-section pointer, the 0x50 key,
the processor type, the parameter entries (each inside the file, a known type, sizes that
fit, the chain moving forward and ending), the mandatory parameters (right type, not
empty), the point, analog and rotation counts and ratios, the frame range, the data start
block, and that the file holds all the declared data. Anything wrong is a
:class:`DataError` naming the file and the field, before ezc3d runs. The check reads the
header and the parameter section only, a small fraction of the cost of reading the file.

It is stricter than ezc3d in a few ways, all signs of a damaged file: the parameter
section must fit in the file as declared, entries must follow each other without gaps
(ezc3d refuses gaps too), the data must be complete, and the Vicon quirk of zero bytes
before the header (which ezc3d skips) is refused, as are big-endian (MIPS) files, which
ezc3d does not read either.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

from bayesmotion.data import input_files
from bayesmotion.errors import DataError

BLOCK = 512
KEY = 0x50
PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}
#: The parameter section's block count is one byte.
MAX_PARAMETER_BLOCKS = 255

CHAR, BYTE, INT, FLOAT = -1, 1, 2, 4
TYPE_NAMES = {CHAR: "CHAR", BYTE: "BYTE", INT: "INT", FLOAT: "FLOAT"}

Value = Union[int, float, str]


@dataclass
class Parameter:
    """One parameter: its type (-1 char, 1 byte, 2 int, 4 float), dimensions and values
    (numbers, or for CHAR the strings, trailing spaces and NULs removed)."""

    name: str
    type: int
    dims: tuple[int, ...]
    values: list[Value]


@dataclass
class C3dStructure:
    """What :func:`check_structure` found: enough to size the read and name what is wrong."""

    file_size: int
    processor: str
    parameter_block: int
    data_start_block: int
    float_data: bool
    n_points: int
    n_frames: int
    point_rate: float
    analog_channels: int
    analog_per_frame: int
    groups: dict[str, dict[str, Parameter]] = field(default_factory=dict)

    def parameter(self, group: str, name: str) -> Optional[Parameter]:
        return self.groups.get(group, {}).get(name)


def _dec_float(raw: bytes) -> float:
    """A DEC (VAX F) float as ezc3d reads it: words swapped, exponent less 2 (/4)."""
    high = raw[1] - 1 if raw[1] != 0 else 0
    return struct.unpack("<f", bytes([raw[2], raw[3], raw[0], high & 0xFF]))[0]


class _Reader:
    """Little-endian (Intel and DEC integers) access to a bytes buffer at a file offset."""

    def __init__(self, path: Path, data: bytes, base: int, processor: str) -> None:
        self.path, self.data, self.base, self.processor = path, data, base, processor

    def need(self, offset: int, count: int, what: str) -> None:
        if offset < self.base or offset + count > self.base + len(self.data):
            raise DataError(self.path, f"{what} at byte {offset} runs past the end of the "
                                       f"parameter section or file")

    def int8(self, offset: int, what: str) -> int:
        self.need(offset, 1, what)
        value = self.data[offset - self.base]
        return value - 256 if value > 127 else value

    def uint16(self, offset: int, what: str) -> int:
        self.need(offset, 2, what)
        return struct.unpack_from("<H", self.data, offset - self.base)[0]

    def raw(self, offset: int, count: int, what: str) -> bytes:
        self.need(offset, count, what)
        return self.data[offset - self.base:offset - self.base + count]

    def float32(self, raw: bytes) -> float:
        if self.processor == "dec":
            return _dec_float(raw)
        return struct.unpack("<f", raw)[0]


def _values(reader: _Reader, kind: int, dims: tuple[int, ...], raw: bytes) -> list[Value]:
    if kind == CHAR:
        if not dims:
            return []
        length = dims[0]
        count = math.prod(dims[1:]) if len(dims) > 1 else 1
        text = [raw[i * length:(i + 1) * length].replace(b"\0", b"").decode("latin-1")
                for i in range(count)]
        return [t.rstrip(" ") for t in text]
    if kind == BYTE:
        return [b - 256 if b > 127 else b for b in raw]
    if kind == INT:
        return [v for (v,) in struct.iter_unpack("<h", raw)]
    return [reader.float32(raw[i:i + 4]) for i in range(0, len(raw), 4)]


def _parse_parameters(path: Path, reader: _Reader, start: int
                      ) -> dict[int, tuple[str, dict[str, Parameter]]]:
    """Walk the chain of group and parameter entries from ``start``, as ezc3d does."""
    groups: dict[int, tuple[str, dict[str, Parameter]]] = {}
    position = start
    while True:
        name_length = reader.int8(position, "a parameter entry")
        if name_length == 0:
            break
        group_id = reader.int8(position + 1, "a parameter entry's group id")
        if group_id == 0:
            raise DataError(path, f"parameter entry at byte {position} has group id 0")
        count = abs(name_length)
        name = reader.raw(position + 2, count, "a parameter name").split(b"\0")[0] \
            .decode("latin-1")
        offset_at = position + 2 + count
        offset = reader.uint16(offset_at, "a parameter entry's offset")
        cursor = offset_at + 2
        if group_id < 0:
            described = reader.int8(cursor, "a group description length")
            if described < 0:
                raise DataError(path, f"group '{name}' at byte {position} has a negative "
                                      f"description length ({described})")
            reader.need(cursor + 1, described, f"group '{name}' description")
            end = cursor + 1 + described
            entry = groups.setdefault(-group_id, ("", {}))
            groups[-group_id] = (name, entry[1])
        else:
            kind = reader.int8(cursor, f"parameter '{name}' type")
            if kind not in TYPE_NAMES:
                raise DataError(path, f"parameter '{name}' at byte {position} has unknown "
                                      f"type {kind} (not -1, 1, 2 or 4)")
            n_dims = reader.int8(cursor + 1, f"parameter '{name}' dimension count")
            if n_dims < 0 or (n_dims == 0 and kind == CHAR):
                raise DataError(path, f"parameter '{name}' at byte {position} has "
                                      f"{n_dims} dimensions")
            dims = tuple(reader.raw(cursor + 2, n_dims, f"parameter '{name}' dimensions"))
            size = (math.prod(dims) if dims else 1) * abs(kind)
            data_at = cursor + 2 + n_dims
            raw = reader.raw(data_at, size, f"parameter '{name}' values ({size} bytes)")
            described = reader.int8(data_at + size, f"parameter '{name}' description length")
            if described < 0:
                raise DataError(path, f"parameter '{name}' at byte {position} has a negative "
                                      f"description length ({described})")
            reader.need(data_at + size + 1, described, f"parameter '{name}' description")
            end = data_at + size + 1 + described
            values = _values(reader, kind, dims, raw)
            groups.setdefault(group_id, ("", {}))[1][name] = Parameter(name, kind, dims,
                                                                       values)
        if offset == 0:
            break
        following = offset_at + offset
        if following != end:
            raise DataError(path, f"parameter entry '{name}' at byte {position} says the next "
                                  f"entry is at byte {following}, but it ends at byte {end}")
        position = following
    return groups


def _by_name(groups: dict[int, tuple[str, dict[str, Parameter]]]
             ) -> dict[str, dict[str, Parameter]]:
    """Group name -> parameters; of two groups of one name the first counts (as in ezc3d)."""
    named: dict[str, dict[str, Parameter]] = {}
    for index in sorted(groups):
        name, params = groups[index]
        named.setdefault(name, params)
    return named


def _scalar(path: Path, groups: dict[str, dict[str, Parameter]], group: str, name: str,
            kinds: tuple[int, ...], default: Optional[float]) -> Optional[float]:
    """The first value of a numeric parameter ezc3d reads as ``[0]``; checked for type."""
    param = groups.get(group, {}).get(name)
    if param is None:
        return default
    if param.type not in kinds:
        raise DataError(path, f"parameter {group}:{name} is {TYPE_NAMES[param.type]}, not "
                              f"{' or '.join(TYPE_NAMES[k] for k in kinds)}")
    if not param.values:
        raise DataError(path, f"parameter {group}:{name} is empty")
    value = param.values[0]
    if isinstance(value, float) and not math.isfinite(value):
        raise DataError(path, f"parameter {group}:{name} is {value}")
    return value


def _count(groups: dict[str, dict[str, Parameter]], group: str, name: str) -> int:
    total, index, suffix = 0, 1, ""
    while (param := groups.get(group, {}).get(name + suffix)) is not None:
        total += len(param.values)
        index += 1
        suffix = str(index)
    return total


def check_structure(path: Path | str) -> C3dStructure:
    """Check ``path``'s C3D structure as described in the module docstring: the header and
    the parameter section, then the counts ezc3d derives from them (points, frames, analog
    channels) against what the file holds, then the optional rotations."""
    path = input_files.regular_file(path, "C3D file")
    size, header, section, pointer = _read_sections(path)
    processor, first_byte = _section_processor(path, section, pointer, size)
    start = (pointer - 1) * BLOCK
    reader = _Reader(path, section, start, processor)
    first_entry = start + 3 + (first_byte if first_byte else 1)
    groups = _by_name(_parse_parameters(path, reader, first_entry))

    head = _Reader(path, header, 0, processor)
    words = struct.unpack_from("<12H", header)              # header words 1-12, 1-based
    header_scale = head.float32(header[12:16])
    data_start = words[8]
    header_rate = head.float32(header[20:24])

    n_points, point_rate = _points(path, groups)
    n_frames = _frames(path, groups, words[3], words[4])
    analog_channels, analog_per_frame = _analog(path, groups, point_rate, words[9], n_frames,
                                                size)
    float_data = header_scale < 0
    element = 4 if float_data else 2
    per_frame = n_points * 4 * element + analog_channels * analog_per_frame * element
    if data_start < 2 or data_start < pointer:
        raise DataError(path, f"the header's data start block {data_start} is not after the "
                              f"header and parameter section (block {pointer})")
    data_offset = (data_start - 1) * BLOCK
    needed = n_frames * per_frame
    if data_offset + needed > size:
        raise DataError(path, f"truncated or inconsistent: {n_frames} frames of {n_points} "
                              f"points and {analog_channels} analog channels need {needed} "
                              f"bytes from block {data_start} (byte {data_offset}), but the "
                              f"file has {max(size - data_offset, 0)}")
    if "ROTATION" in groups:
        _check_rotations(path, groups, point_rate or header_rate, n_frames, size)
    return C3dStructure(size, processor, pointer, data_start, float_data, n_points, n_frames,
                        point_rate, analog_channels, analog_per_frame, groups)


def _read_sections(path: Path) -> tuple[int, bytes, bytes, int]:
    """The file's size, its 512-byte header, the bytes of its parameter section (at most
    :data:`MAX_PARAMETER_BLOCKS` blocks) and the section's block number."""
    try:
        size = os.stat(path).st_size
        with open(path, "rb") as stream:
            header = stream.read(BLOCK)
            if len(header) < BLOCK:
                raise DataError(path, f"not a C3D file: {size} bytes, shorter than the "
                                      f"{BLOCK}-byte header")
            pointer, key = header[0], header[1]
            if key != KEY:
                raise DataError(path, f"not a C3D file: byte 2 is 0x{key:02x}, not the C3D "
                                      f"key 0x50")
            if pointer < 2:
                raise DataError(path, f"the header's parameter-section pointer is block "
                                      f"{pointer}, not after the header")
            start = (pointer - 1) * BLOCK
            if start + 4 > size:
                raise DataError(path, f"the parameter section (block {pointer}) is past the "
                                      f"end of the {size}-byte file")
            stream.seek(start)
            section = stream.read(MAX_PARAMETER_BLOCKS * BLOCK)
    except OSError as error:
        raise DataError(path, f"cannot read: {error}") from None
    return size, header, section, pointer


def _section_processor(path: Path, section: bytes, pointer: int, size: int
                       ) -> tuple[str, int]:
    """The parameter section's processor (byte order) and its first byte, checked."""
    first_byte, section_key, n_blocks, processor_id = section[:4]
    if section_key != KEY and not (section_key == 0 and first_byte == 0):
        raise DataError(path, f"the parameter section (block {pointer}) does not start with "
                              f"the C3D key 0x50")
    processor = PROCESSORS.get(processor_id)
    if processor is None:
        raise DataError(path, f"unknown processor type {processor_id} in the parameter "
                              f"section (84 Intel, 85 DEC, 86 MIPS)")
    if processor == "mips":
        raise DataError(path, "big-endian (MIPS/SGI) C3D files are not supported by ezc3d")
    if (pointer - 1) * BLOCK + n_blocks * BLOCK > size:
        raise DataError(path, f"the parameter section declares {n_blocks} blocks from block "
                              f"{pointer}, past the end of the {size}-byte file")
    return processor, first_byte


def _points(path: Path, groups: dict) -> tuple[int, float]:
    """POINT:USED and POINT:RATE, as ezc3d derives the counts (parameters win over the
    header), with the labels and scale they need."""
    n_points = _scalar(path, groups, "POINT", "USED", (INT,), 0)
    if n_points <= 0:
        raise DataError(path, f"no 3-D points: POINT:USED is {n_points}")
    point_rate = float(_scalar(path, groups, "POINT", "RATE", (FLOAT,), 0.0))
    if point_rate < 0:
        raise DataError(path, f"POINT:RATE is negative ({point_rate})")
    if "POINT" in groups and "SCALE" in groups["POINT"]:
        _scalar(path, groups, "POINT", "SCALE", (FLOAT,), -1.0)
    if "POINT" in groups and "LABELS" in groups["POINT"] \
            and groups["POINT"]["LABELS"].type != CHAR:
        raise DataError(path, "parameter POINT:LABELS is not CHAR")
    n_labels = _count(groups, "POINT", "LABELS")
    if n_labels < n_points:
        raise DataError(path, f"POINT:USED is {n_points} but POINT:LABELS names only "
                              f"{n_labels} points")
    return n_points, point_rate


def _frames(path: Path, groups: dict, header_first: int, header_last: int) -> int:
    """The number of frames: the header's range, unless POINT:FRAMES says otherwise (read
    as ezc3d does, unsigned when it is an INT)."""
    frames_param = _scalar(path, groups, "POINT", "FRAMES", (INT, FLOAT), 0)
    first = header_first - 1 if header_first else 0
    last = header_last - 1 if (header_last and header_first) else header_last
    n_frames = last - first + 1
    frames_kind = groups.get("POINT", {}).get("FRAMES")
    if frames_kind is not None and frames_kind.type == INT and frames_param < 0:
        frames_param += 1 << 16         # ezc3d reads an INT POINT:FRAMES as unsigned
    frames_param = int(frames_param)
    if frames_param < 0:
        raise DataError(path, f"POINT:FRAMES is negative ({frames_param})")
    if frames_param and frames_param != n_frames:
        n_frames = frames_param
    if n_frames <= 0:
        raise DataError(path, f"no frames: the header's frames run from {header_first} to "
                              f"{header_last} and POINT:FRAMES is {frames_param}")
    return n_frames


def _analog(path: Path, groups: dict, point_rate: float, header_per_frame: int,
            n_frames: int, size: int) -> tuple[int, int]:
    """The analog channels and samples per frame ezc3d will read, with the scales and
    offsets each channel needs."""
    analog_used = _scalar(path, groups, "ANALOG", "USED", (INT,), 0)
    analog_rate = float(_scalar(path, groups, "ANALOG", "RATE", (FLOAT,), 0.0))
    _scalar(path, groups, "ANALOG", "GEN_SCALE", (FLOAT,), 1.0)
    if analog_used < 0 or analog_rate < 0:
        raise DataError(path, f"ANALOG:USED ({analog_used}) or ANALOG:RATE ({analog_rate}) is "
                              f"negative")
    per_frame = header_per_frame
    if int(point_rate) != 0 and int(analog_rate / point_rate) != per_frame:
        if not (per_frame == 1 and "SHADOW" in groups):
            per_frame = int(analog_rate / point_rate)
    if per_frame * n_frames > size:
        raise DataError(path, f"{per_frame} analog samples per frame over {n_frames} "
                              f"frames cannot be in a {size}-byte file")
    channels = analog_used if per_frame else 0
    if channels:
        for name in ("SCALE", "OFFSET"):
            have = _count(groups, "ANALOG", name)
            param = groups.get("ANALOG", {}).get(name)
            if have < channels or (param is not None and param.type == CHAR):
                raise DataError(path, f"ANALOG:USED is {channels} but ANALOG:{name} "
                                      f"has {have} numeric values")
    return channels, per_frame


def _check_rotations(path: Path, groups: dict, frame_rate: float, n_frames: int,
                     size: int) -> None:
    """The optional ROTATION group: its count, its ratio to the frame rate, and that its
    data fit in the file."""
    used = _scalar(path, groups, "ROTATION", "USED", (INT,), None)
    rotation_start = _scalar(path, groups, "ROTATION", "DATA_START", (INT,), None)
    if used is None or rotation_start is None:
        raise DataError(path, "group ROTATION lacks USED or DATA_START")
    if "RATIO" in groups["ROTATION"]:
        ratio = _scalar(path, groups, "ROTATION", "RATIO", (INT,), None)
    else:
        rate = _scalar(path, groups, "ROTATION", "RATE", (FLOAT,), None)
        if rate is None:
            raise DataError(path, "group ROTATION lacks RATIO and RATE")
        if not (math.isfinite(frame_rate) and frame_rate > 0):
            raise DataError(path, "ROTATION:RATE with no valid point rate")
        ratio = rate / frame_rate
        if not math.isfinite(ratio):
            raise DataError(path, f"ROTATION:RATE {rate} over the point rate "
                                  f"{frame_rate} is not a finite ratio")
        ratio = int(ratio)
    if used < 0 or ratio < 0 or ratio * n_frames > size:
        raise DataError(path, f"ROTATION:USED ({used}) or its ratio ({ratio}) is invalid")
    if used and ratio:
        rotation_bytes = n_frames * ratio * used * 16 * 4
        if rotation_start < 2 or (rotation_start - 1) * BLOCK + rotation_bytes > size:
            raise DataError(path, f"{used} rotations at {ratio} per frame from block "
                                  f"{rotation_start} do not fit in the {size}-byte file")
