"""Writing run outputs so that a failure never leaves a half-written or lost file.

Every file is written to a temporary name in its final folder, flushed, then renamed over
its final name: readers see the old file or the complete new one, never a partial one.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, IO

import numpy as np


def atomic_write(path: Path | str, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def write_text(path: Path | str, text: str) -> Path:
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
    text = json.dumps(data, indent=2, default=_json_default, allow_nan=False)
    return write_text(path, text + "\n")


def write_npz(path: Path | str, arrays: dict[str, np.ndarray]) -> Path:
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
    suffix = path.suffix if suffix is None else suffix
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{suffix}",
                                    dir=path.parent)
    os.close(handle)
    temporary = Path(name)
    try:
        write(temporary)
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path
