"""Reading a text file of the Acclaim formats (ASF, AMC) into numbered lines, safely.

Both formats are line-based ASCII. This module turns a file's bytes into ``(line number,
text)`` pairs with the ``#`` comments removed, and refuses what is not text: a NUL or other
control byte, or a non-ASCII byte outside a comment, is a :class:`DataError` naming the line,
so binary junk never reaches the parsers. Accepted, because real files do it: CRLF, LF or
CR line ends, tabs or spaces, a UTF-8 byte-order mark, any bytes inside a ``#`` comment
(CMU's AMC files start with a Windows path in a comment).
"""

from __future__ import annotations

import re
from pathlib import Path

from bayesmotion.data import input_files
from bayesmotion.errors import DataError

#: Bytes a line may hold outside a comment: tab and printable ASCII.
_BAD_BYTE = re.compile(rb"[^\t\x20-\x7e]")
_BAD_BYTE_IN_FILE = re.compile(rb"[^\t\n\x20-\x7e]")
_BOM = b"\xef\xbb\xbf"


def read_bytes(path: Path) -> bytes:
    """The file's bytes; a missing or unreadable file is a :class:`DataError`."""
    return input_files.read_bytes(path)


def text_lines(path: Path, data: bytes) -> list[tuple[int, str]]:
    """The non-blank lines of ``data`` as ``(1-based line number, text)``, comments removed.

    A comment runs from ``#`` to the end of its line. Raises :class:`DataError` at the first
    line that holds a control or non-ASCII byte outside a comment.
    """
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    lines: list[tuple[int, str]] = []
    if not _BAD_BYTE_IN_FILE.search(data):  # plain ASCII throughout: the fast way
        for number, text in enumerate(data.decode("ascii").split("\n"), start=1):
            if "#" in text:
                text = text[:text.index("#")]
            text = text.strip()
            if text:
                lines.append((number, text))
        return lines
    for number, raw in enumerate(data.split(b"\n"), start=1):
        hash_at = raw.find(b"#")
        if hash_at >= 0:
            raw = raw[:hash_at]
        if _BAD_BYTE.search(raw):
            raise DataError(path, "not a text line (control or non-ASCII bytes outside a "
                                  "'#' comment); is this a binary or damaged file?", line=number)
        text = raw.decode("ascii").strip()
        if text:
            lines.append((number, text))
    return lines
