"""Opening the user's files so that none can hang the program, exhaust its memory, or
end it with a traceback.

* Only regular files are read: a FIFO, a socket or a device named as an input would make a
  read block forever (or never end), so it is refused before it is opened, and the file is
  opened non-blocking and checked again, in case it was swapped meanwhile.
* Sizes are bounded: a file larger than its reader's limit is refused before it is read,
  and an ``.npz`` is checked member by member from the arrays' own headers, so a few
  compressed bytes that declare a terabyte array are refused without allocating it.
* JSON is strict: ``NaN`` and ``Infinity`` (which Python's json accepts), numbers beyond
  the range of floats (``1e400``, which Python reads as infinity), integers of thousands
  of digits and nesting too deep to parse are refused, naming the file and the line.

Every refusal is a :class:`~bayesmotion.errors.DataError` naming the file.
"""

from __future__ import annotations

import json
import math
import os
import stat
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.errors import DataError

GIB = 1 << 30
#: Default limits: a JSON file is read whole into Python objects (far larger than the
#: file), arrays become numpy arrays of their declared size.
MAX_JSON_BYTES = 256 << 20
MAX_TEXT_BYTES = 2 * GIB
MAX_ARRAY_BYTES = 8 * GIB
MAX_INTEGER_DIGITS = 30
NPY_MAGIC = b"\x93NUMPY"


def _size(count: int) -> str:
    """A size as people read it: bytes below a mebibyte, MiB above."""
    return f"{count} bytes" if count < 2 ** 20 else f"{count / 2 ** 20:.1f} MiB"


def regular_file(path: Path | str, what: str = "file") -> Path:
    """``path`` if it names a regular file; else a DataError saying what it is instead."""
    path = Path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise DataError(path, f"no such {what}") from None
    except OSError as exc:
        raise DataError(path, f"cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(info.st_mode):
        raise DataError(path, f"is a folder, not a {what}")
    if not stat.S_ISREG(info.st_mode):
        kind = ("a FIFO" if stat.S_ISFIFO(info.st_mode) else "a socket"
                if stat.S_ISSOCK(info.st_mode) else "a device")
        raise DataError(path, f"is {kind}, not a regular {what}: reading it could block "
                              f"forever or never end")
    return path


def finite_number(value: Any, what: str, path: Path | str, line: int | None = None) -> float:
    """``value`` (a file's cell or token) as a finite float, or a :class:`DataError` naming
    the file, the line and ``what`` the value was (its text cut to 40 characters)."""
    shown = repr(value[:40] if isinstance(value, str) else value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise DataError(path, f"{what} is not a number: {shown}", line=line) from None
    if not math.isfinite(number):
        raise DataError(path, f"{what} is not finite: {shown}", line=line)
    return number


def read_bytes(path: Path | str, what: str = "file", max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The content of the regular file ``path``, refused beyond ``max_bytes``."""
    path = regular_file(path, what)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
    try:
        descriptor = os.open(path, flags)
    except OSError as exc:
        raise DataError(path, f"cannot be read ({exc.strerror or exc})") from None
    with os.fdopen(descriptor, "rb") as stream:
        info = os.fstat(stream.fileno())
        if not stat.S_ISREG(info.st_mode):     # swapped for something else since the stat
            raise DataError(path, f"is not a regular {what}")
        if info.st_size > max_bytes:
            raise DataError(path, f"is {_size(info.st_size)}, more than the "
                                  f"{_size(max_bytes)} a {what} may have")
        try:
            data = stream.read(max_bytes + 1)
        except OSError as exc:
            raise DataError(path, f"cannot be read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:                      # it grew while being read
        raise DataError(path, f"is more than the {_size(max_bytes)} a {what} may have")
    return data


def read_text(path: Path | str, what: str = "file", max_bytes: int = MAX_TEXT_BYTES,
              encoding: str = "utf-8") -> str:
    """The file's text, refused beyond ``max_bytes`` and, when it does not decode, with the
    line of the first bad byte. A UTF-8 byte-order mark (what Windows tools such as Excel
    put first) is not part of the text."""
    data = read_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8-sig" if encoding.lower() in ("utf-8", "utf8") else encoding)
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise DataError(path, f"is not {encoding} text (byte {exc.start})", line=line) from None


def _line_of(text: str, fragment: str) -> int | None:
    at = text.find(fragment)
    return None if at < 0 else text.count("\n", 0, at) + 1


def parse_json(text: str, path: Path | str) -> Any:
    """Strict JSON (module docstring); errors name ``path`` and the line."""
    def constant(name: str) -> Any:
        raise DataError(path, f"'{name}' is not a JSON number (JSON has no NaN or Infinity)",
                        line=_line_of(text, name))

    def floating(literal: str) -> float:
        value = float(literal)
        if not math.isfinite(value):
            raise DataError(path, f"the number {literal[:40]} is beyond the range of floats",
                            line=_line_of(text, literal))
        return value

    def integer(literal: str) -> int:
        digits = len(literal.lstrip("-"))
        if digits > MAX_INTEGER_DIGITS:
            raise DataError(path, f"an integer of {digits} digits is too large",
                            line=_line_of(text, literal[:40]))
        return int(literal)

    try:
        return json.loads(text, parse_constant=constant, parse_float=floating,
                          parse_int=integer)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not valid JSON: {exc.msg}", line=exc.lineno) from None
    except RecursionError:
        raise DataError(path, "nested too deeply to read (objects or lists inside one "
                              "another thousands of times)") from None


def load_json(path: Path | str, what: str = "JSON file",
              max_bytes: int = MAX_JSON_BYTES) -> Any:
    """A JSON file, strictly (see :func:`parse_json`)."""
    return parse_json(read_text(path, what, max_bytes), path)


def _member_nbytes(archive: zipfile.ZipFile, member: zipfile.ZipInfo, path: Path) -> int:
    """The bytes the array in ``member`` declares in its .npy header."""
    with archive.open(member) as stream:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(stream)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(stream)
    if dtype.hasobject:
        raise DataError(path, f"array '{member.filename}' holds Python objects, which are "
                              f"not read (they could run code)")
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def load_npz(path: Path | str, what: str = "npz file",
             max_bytes: int = MAX_ARRAY_BYTES) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file (numpy's zip of ``.npy`` arrays), refused if it is
    not one (a bare ``.npy`` renamed, a truncated or damaged zip), if an array holds
    Python objects, or if its arrays declare more than ``max_bytes``."""
    path = regular_file(path, what)
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(NPY_MAGIC))
    except OSError as exc:
        raise DataError(path, f"cannot be read ({exc.strerror or exc})") from None
    if head == NPY_MAGIC:
        raise DataError(path, "is a single .npy array, not an .npz archive; save the "
                              "arrays with numpy.savez")
    if not zipfile.is_zipfile(path):
        raise DataError(path, "is not an .npz archive (numpy.savez writes one); it may be "
                              "truncated")
    try:
        with zipfile.ZipFile(path) as archive:
            members = [m for m in archive.infolist() if m.filename.endswith(".npy")]
            if not members:
                raise DataError(path, "holds no arrays (.npy members)")
            declared = sum(_member_nbytes(archive, m, path) for m in members)
            if declared > max_bytes:
                raise DataError(path, f"its arrays would need {declared / GIB:.1f} GiB, more "
                                      f"than the {max_bytes / GIB:.1f} GiB allowed")
        with np.load(path, allow_pickle=False) as data:
            return {name: np.asarray(data[name]) for name in data.files}
    except DataError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError,
            NotImplementedError) as exc:
        raise DataError(path, f"is damaged or truncated ({type(exc).__name__}: "
                              f"{' '.join(str(exc).split())[:200]})") from None
