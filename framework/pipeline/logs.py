"""The run's log: on the console, in the run directory, and its end in a failure record.

Hydra's own job logging would open ``JOB.log`` in the run directory before the run has
locked it, so a second run started into the same folder would write into the first one's
log. bayesmotion's job logging (``configs/hydra/job_logging/bayesmotion.yaml``) is the
console only; :func:`run_log` adds the file, ``run.log``, inside the run's staging folder,
so the log is committed with the run's other files, or discarded with them.

Every record is formatted by :class:`EscapingFormatter`, which escapes control
characters in the message: marker names and labels come from input files.
"""

from __future__ import annotations

import collections
import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

from bayesmotion.cli.console import printable

LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
RUN_LOG = "run.log"


class EscapingFormatter(logging.Formatter):
    """A formatter whose messages never carry control characters (a traceback keeps its
    newlines: it is the program's own text)."""

    def __init__(self, fmt: str | None = LOG_FORMAT, datefmt: str | None = None,
                 style: str = "%", **kwargs) -> None:
        super().__init__(fmt, datefmt, style, **kwargs)   # type: ignore[arg-type]

    def formatMessage(self, record: logging.LogRecord) -> str:  # noqa: N802 (logging's name)
        record.message = printable(record.message)
        return super().formatMessage(record)


class TailHandler(logging.Handler):
    """Keeps the last ``size`` formatted records, for a failure record."""

    def __init__(self, size: int = 40) -> None:
        super().__init__(logging.INFO)
        self.records: collections.deque[str] = collections.deque(maxlen=size)
        self.setFormatter(EscapingFormatter())

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.records.append(self.format(record))
        except Exception:       # logging must never fail the run
            self.handleError(record)

    def lines(self) -> list[str]:
        return list(self.records)


class StagingNames(logging.Filter):
    """Names a run's files where they will be: a message naming the staging folder (what
    every writer of the run is handed) names the run directory instead, which the staging
    folder becomes when the run is done. Without it the log would point into a folder
    that no longer exists."""

    def __init__(self, staging: Path) -> None:
        super().__init__()
        self.staging, self.final = str(staging), str(Path(staging).parent)

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if self.staging in message:
            record.msg, record.args = message.replace(self.staging, self.final), None
        return True


@contextlib.contextmanager
def staging_names(staging: Path) -> Iterator[StagingNames]:
    """:class:`StagingNames` on every handler of the root logger (the console's, the run
    log's) for the duration of the block."""
    names = StagingNames(staging)
    handlers = list(logging.getLogger().handlers)
    for handler in handlers:
        handler.addFilter(names)
    try:
        yield names
    finally:
        for handler in handlers:
            handler.removeFilter(names)


@contextlib.contextmanager
def _on_root(handler: logging.Handler) -> Iterator[logging.Handler]:
    """``handler`` on the root logger for the duration of the block, then closed."""
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        handler.close()


def log_tail(size: int = 40) -> contextlib.AbstractContextManager[TailHandler]:
    """Collect the last ``size`` log records of the block (root logger, INFO and up)."""
    return _on_root(TailHandler(size))  # type: ignore[return-value]


@contextlib.contextmanager
def run_log(folder: Path) -> Iterator[Path]:
    """Log to ``folder/run.log`` (INFO and up) for the duration of the block; ``folder``
    is a run's staging folder, and every message names the run directory instead
    (:class:`StagingNames`)."""
    path = Path(folder) / RUN_LOG
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setLevel(logging.INFO)
    handler.setFormatter(EscapingFormatter())
    with _on_root(handler), staging_names(folder):
        yield path


def configure_console(level: int = logging.INFO) -> None:
    """The console logging of a process that Hydra did not configure (a sweep job's own
    process): the same format as the run's, on stdout."""
    import sys

    root = logging.getLogger()
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(EscapingFormatter())
    root.addHandler(handler)
    root.setLevel(level)
