"""Writing run outputs so that a failure never leaves a half-written or lost file.

Every file is written to a temporary name in its final folder, flushed, then renamed over
its final name: readers see the old file or the complete new one, never a partial one.
Temporary files are created private (``tempfile.mkstemp`` makes them 0600) and given the
permissions a plain ``open`` would have given them, ``0666`` less the user's umask, before
they take their final name, so outputs are shared exactly as the user's other files are.
"""

from __future__ import annotations

import errno
import io
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np


def current_umask() -> int:
    """The process's file-creation mask. Linux reports it in /proc (reading it there
    changes nothing); elsewhere it is read by setting and restoring it."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The permissions ``open(path, "w")`` gives a new file: 0666 less the umask."""
    return 0o666 & ~current_umask()


def _share_like_open(descriptor: int) -> None:
    if hasattr(os, "fchmod"):          # POSIX; Windows files have no mode bits to set
        os.fchmod(descriptor, file_mode())


def _check_replaceable(path: Path) -> None:
    """Refuse to rename a new file over anything but a regular file: ``path`` may name a
    folder, or a device such as /dev/null that a rename would replace for everyone."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISREG(info.st_mode):
        raise OSError(errno.EISDIR if stat.S_ISDIR(info.st_mode) else errno.EEXIST,
                      "exists and is not a regular file, so it is not replaced", str(path))


def _raise_naming(exc: BaseException, path: Path) -> None:
    """Re-raise ``exc``; a system error that names no file (a full disk fails ``write``,
    not ``open``) is raised again naming the file that could not be written."""
    if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    raise exc


def atomic_write(path: Path | str, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = Path(path)
    _check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            _share_like_open(stream.fileno())
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException as exc:
        Path(temporary).unlink(missing_ok=True)
        _raise_naming(exc, path)
    return path


def write_text(path: Path | str, text: str) -> Path:
    """Write ``text`` as UTF-8 at ``path`` atomically (a reader sees the old file or the new)."""
    return atomic_write(path, lambda stream: stream.write(text.encode("utf-8")))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json(path: Path | str, data: Any) -> Path:
    """Write ``data`` as indented JSON atomically; NaN and infinity are refused, since JSON
    has no such numbers (numpy values are converted)."""
    text = json.dumps(data, indent=2, default=_json_default, allow_nan=False)
    return write_text(path, text + "\n")


def write_npz(path: Path | str, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` as a compressed ``.npz`` atomically."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return atomic_write(path, lambda stream: stream.write(buffer.getvalue()))


def atomic_path_write(path: Path | str, write: Callable[[Path], None],
                      suffix: str | None = None) -> Path:
    """Call ``write`` on a temporary path beside ``path`` (for writers that take a file
    name, not a stream: OpenCV's VideoWriter, ezc3d), sync it, then rename it to ``path``;
    remove it on any failure, leaving whatever was at ``path`` untouched. The temporary
    name ends in ``suffix`` (default ``path``'s), so writers that choose their format by
    name choose right (ezc3d wants a lower-case ``.c3d``).
    """
    path = Path(path)
    _check_replaceable(path)
    suffix = path.suffix if suffix is None else suffix
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{suffix}",
                                    dir=path.parent)
    os.close(handle)
    temporary = Path(name)
    try:
        write(temporary)
        with open(temporary, "rb+") as stream:
            _share_like_open(stream.fileno())
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException as exc:
        temporary.unlink(missing_ok=True)
        _raise_naming(exc, path)
    return path
