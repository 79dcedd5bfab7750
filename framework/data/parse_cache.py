"""A cache of parsed motion files on disk, so that a second run does not parse again.

An entry is keyed by the file's content (SHA-256), the loader's name and options, and the
cache format version: editing a file, changing a loader option or upgrading the cache
format all miss. Entries are npz files written atomically; an unreadable entry is parsed
again and replaced. The folder is ``$BAYESMOTION_CACHE_DIR``, else
``$XDG_CACHE_HOME/bayesmotion``, else ``~/.cache/bayesmotion``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bayesmotion.data.input_files import load_npz
from bayesmotion.errors import DataError
from bayesmotion.outputs.atomic import write_npz

log = logging.getLogger(__name__)

CACHE_VERSION = 1
ENV_VAR = "BAYESMOTION_CACHE_DIR"


def cache_dir() -> Path:
    """Where parsed files are cached: ``$BAYESMOTION_CACHE_DIR``, else the XDG cache folder."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "bayesmotion"


def file_digest(path: Path | str) -> str:
    """The SHA-256 of the file's bytes, read in 1 MiB blocks: what a cached parse is keyed
    on, so an edited file is parsed again whatever its time stamp says."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def cache_key(path: Path | str, loader: str, options: dict[str, Any]) -> str:
    """The key of one parse: the file's digest, the loader and its options, and the cache
    format's version."""
    blob = json.dumps({"file": file_digest(path), "loader": loader, "options": options,
                       "version": CACHE_VERSION}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


#: A temporary file older than this in the cache is a write that was killed.
STALE_SECONDS = 3600.0


def _remove_stale_temporaries(folder: Path) -> None:
    """Remove the temporary files of killed writes (``.NAME.XXXX.tmp``, see
    :func:`bayesmotion.outputs.atomic.atomic_write`) so that the cache does not keep them."""
    if not folder.is_dir():
        return
    now = time.time()
    for leftover in folder.glob(".*.tmp*"):
        try:
            if now - leftover.stat().st_mtime > STALE_SECONDS:
                leftover.unlink()
        except OSError:
            pass                      # another process's, or already gone


def cached_arrays(path: Path | str, loader: str, options: dict[str, Any],
                  compute: Callable[[], dict[str, np.ndarray]], *,
                  enabled: bool = True,
                  check: Callable[[dict[str, np.ndarray]], None] | None = None
                  ) -> dict[str, np.ndarray]:
    """``compute()``'s arrays for ``path``, from the cache when an entry exists.

    ``check(arrays)`` raises ValueError for arrays that are not what ``compute`` makes
    (the right names, shapes and types): an entry that reads as an npz but holds anything
    else (a damaged disk, another program's file of the same name) is parsed again."""
    if not enabled:
        return compute()
    entry = cache_dir() / loader / f"{cache_key(path, loader, options)}.npz"
    if entry.is_file():
        try:
            arrays = load_npz(entry, "cache entry")
            if check is not None:
                check(arrays)
            log.debug("cache hit for %s (%s)", path, entry)
            return arrays
        except (DataError, ValueError, KeyError, TypeError) as exc:
            # A damaged entry is not the user's problem: parse again, and replace it.
            log.warning("cache entry %s is unusable (%s); parsing %s again", entry, exc, path)
    arrays = compute()
    _remove_stale_temporaries(entry.parent)
    try:
        write_npz(entry, arrays)
    except OSError as exc:  # a read-only or full disk must not stop the run
        log.warning("could not write the cache entry %s: %s", entry, exc)
    return arrays
