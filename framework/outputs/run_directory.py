"""A run directory holds exactly one run: the last one that ended in it.

A run that finishes leaves its outputs (``results.json`` last); a run that fails, is
interrupted or killed leaves its failure record (``failure.json``) and nothing else: no
figures or arrays of its own, and nothing of the run the folder held before. Readers
(people, ``bayesmotion collect``, scripts) can therefore trust whatever they find.

How, in one folder (:class:`RunDirectory`):

* **Lock.** The folder is locked (an exclusive ``flock`` on ``.bayesmotion-lock`` inside
  it) for as long as a run works in it, so two runs never mix their files: a second one
  is refused with one line before it touches anything. The lock goes with the process
  that holds it, so a killed run never leaves the folder locked.
* **Staging.** The run writes into ``.bayesmotion-staging-*`` inside the folder. On
  success the previous run's entries are moved aside into ``.bayesmotion-previous-*``,
  the staged entries are renamed into place (the completion file, ``results.json``,
  last) and the old ones deleted; on failure the staged and the old entries are deleted
  and ``failure.json`` is written. A run killed mid-way leaves only these hidden work
  folders, which the next run to lock the folder removes first: later runs never keep a
  killed run's temporary files.
* **Nothing foreign.** A folder that holds files which are not a bayesmotion run (a
  project folder given as ``hydra.run.dir`` by mistake) is refused rather than replaced.

Default run and sweep folders are ``outputs/DATE/TIME`` and ``multirun/DATE/TIME``; two
commands started in the same second get ``TIME`` and ``TIME-2``
(:func:`claim_new_directory`, the config resolver ``bayesmotion.new_dir``).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import logging
import os
import secrets
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import bayesmotion
from bayesmotion.errors import BayesmotionError
from bayesmotion.outputs.atomic import write_json

try:                                    # POSIX; Windows has no flock
    import fcntl
except ImportError:                     # pragma: no cover - not on the supported systems
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

RESULTS_FILE = "results.json"
FAILURE_FILE = "failure.json"
WORK_PREFIX = ".bayesmotion-"
LOCK_NAME = WORK_PREFIX + "lock"
STAGING_PREFIX = WORK_PREFIX + "staging-"
PREVIOUS_PREFIX = WORK_PREFIX + "previous-"
#: What Hydra itself may write into a job's folder (its config copy and job log) when a
#: user turns those back on; they belong to the run, not to someone else.
HYDRA_ENTRIES = (".hydra",)
#: The resolver that gives each default run or sweep folder a name no other run has.
NEW_DIR_RESOLVER = "bayesmotion.new_dir"


class RunDirectoryError(BayesmotionError):
    """The run directory cannot be used: another run holds it, or it is not a run's."""


class Terminated(BaseException):
    """The process was asked to stop (SIGTERM): unwinds like KeyboardInterrupt, so that
    the run directory is left with a failure record rather than half-written."""


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM (``kill PID``, a batch system's time limit) into :class:`Terminated`
    for the block, so that a run it stops still leaves its failure record. Only the main
    thread can set signal handlers; elsewhere the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise Terminated(f"stopped by signal {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


_claimed: list[Path] = []


def _remove_unused_claims() -> None:
    """At exit: the folders :func:`claim_new_directory` made that no run used (a command
    that only printed its config, or failed before its run began) are removed again."""
    for folder in reversed(_claimed):
        with contextlib.suppress(OSError):
            folder.rmdir()          # only if still empty
    _claimed.clear()


def claim_new_directory(base: str) -> str:
    """``base``, or ``base-2``, ``base-3``, ... : the first that did not exist, created
    now (``mkdir`` is atomic), so that two commands started in the same second never
    share a folder. Folders it makes that stay empty are removed when the process ends."""
    root = Path(base)
    missing = [p for p in (root.parent, *root.parent.parents) if not p.exists()]
    root.parent.mkdir(parents=True, exist_ok=True)
    if not _claimed:
        atexit.register(_remove_unused_claims)
    _claimed.extend(reversed(missing))
    for number in range(1, 10_000):
        candidate = root if number == 1 else root.with_name(f"{root.name}-{number}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        _claimed.append(candidate)
        return str(candidate)
    raise RunDirectoryError(f"{root.parent}: more than 10000 runs started in one second "
                            f"under '{root.name}'; give hydra.run.dir explicitly")


def register_resolvers() -> None:
    """Register ``${bayesmotion.new_dir:BASE}`` with OmegaConf (cached, so that every
    reading of ``hydra.run.dir`` in one command, and every job of a sweep, gets the same
    folder), and ``${bayesmotion.required:KEY}`` (a preset's value the user must give)."""
    from omegaconf import OmegaConf

    from bayesmotion.config.checks import REQUIRED_RESOLVER, required_value

    if not OmegaConf.has_resolver(NEW_DIR_RESOLVER):
        OmegaConf.register_new_resolver(NEW_DIR_RESOLVER, claim_new_directory, use_cache=True)
    if not OmegaConf.has_resolver(REQUIRED_RESOLVER):
        OmegaConf.register_new_resolver(REQUIRED_RESOLVER, required_value)


def _sync_directory(path: Path) -> None:
    """Make the renames in ``path`` durable (best effort: some file systems refuse)."""
    try:
        descriptor = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _describes_a_run(path: Path) -> bool:
    """Whether ``path`` (a results.json or failure.json) was written by bayesmotion."""
    try:
        with open(path, encoding="utf-8") as stream:
            head = stream.read(1 << 16)
    except (OSError, UnicodeDecodeError):
        return False
    # Both files start with a flat object; a prefix is enough to recognise them without
    # parsing a results.json of megabytes.
    return '"bayesmotion_version"' in head or ('"status"' in head and '"error"' in head)


class RunDirectory:
    """One run's folder: lock it, stage the run's files, then commit them or fail.

    Use :func:`transaction`; the methods are the steps, in this order: :meth:`acquire`,
    :meth:`begin` (returns the staging folder to write into), :meth:`commit` or
    :meth:`fail`, :meth:`release`.
    """

    def __init__(self, path: Path | str, *, tolerated: Iterable[str] = ()) -> None:
        self.path = Path(path).absolute()
        self.tolerated = set(tolerated) | set(HYDRA_ENTRIES)
        self.staging: Path | None = None
        self._lock: int | None = None

    # -- the lock --------------------------------------------------------------------------

    def acquire(self) -> None:
        """Lock the folder (creating it); refuse with one line if another run holds it."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise RunDirectoryError(f"run directory {self.path}: a file of that name "
                                    f"exists; choose another hydra.run.dir") from None
        except OSError as exc:
            raise RunDirectoryError(f"run directory {self.path}: cannot be created "
                                    f"({exc.strerror or exc})") from None
        lock_path = self.path / LOCK_NAME
        while True:
            try:
                descriptor = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise RunDirectoryError(f"run directory {self.path}: cannot be written "
                                        f"({exc.strerror or exc})") from None
            try:
                if fcntl is not None:
                    fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = self._holder(descriptor)
                os.close(descriptor)
                raise RunDirectoryError(
                    f"run directory {self.path} is in use by another run ({holder}); wait "
                    f"for it to finish or choose another hydra.run.dir") from None
            # The holder before us may have removed the lock file as it released it: the
            # lock is then on a file nobody else will open; take the one at the path.
            try:
                same = os.stat(lock_path).st_ino == os.fstat(descriptor).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(descriptor)
        os.ftruncate(descriptor, 0)
        os.write(descriptor, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                         "since": time.strftime("%Y-%m-%d %H:%M:%S")}
                                        ).encode())
        self._lock = descriptor

    @staticmethod
    def _holder(descriptor: int) -> str:
        try:
            info = json.loads(os.pread(descriptor, 4096, 0) or b"{}")
            return f"process {int(info['pid'])} on {info['host']}, since {info['since']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "a process that is starting"

    def release(self) -> None:
        """Unlock: remove the lock file, then let go of it (in that order, see acquire)."""
        if self._lock is None:
            return
        with contextlib.suppress(OSError):
            (self.path / LOCK_NAME).unlink()
        os.close(self._lock)
        self._lock = None

    # -- staging, commit, failure ------------------------------------------------------

    def _entries(self) -> list[Path]:
        """The folder's entries that are runs' files (not the lock or work folders)."""
        return sorted(p for p in self.path.iterdir() if not p.name.startswith(WORK_PREFIX))

    def _check_is_a_run(self) -> None:
        entries = [p for p in self._entries() if p.name not in self.tolerated]
        if not entries:
            return
        # A run replaces its folder's contents: another run kept inside it (hydra.run.dir
        # of a folder in it) would go with them.
        nested = [p for p in entries if p.is_dir() and any(
            _describes_a_run(p / name) for name in (RESULTS_FILE, FAILURE_FILE))]
        if nested:
            raise RunDirectoryError(
                f"run directory {self.path} holds another run ({nested[0]}); a run replaces "
                f"its folder's contents, so move that run out or give hydra.run.dir another "
                f"folder")
        names = {p.name for p in entries}
        if any(name in names and _describes_a_run(self.path / name)
               for name in (RESULTS_FILE, FAILURE_FILE)):
            return
        if any(p.name.startswith(WORK_PREFIX) for p in self.path.iterdir()
               if p.name != LOCK_NAME):
            return                            # a run of ours was killed here
        if (self.path / ".hydra").is_dir() and all(p.suffix == ".log" for p in entries):
            return                            # Hydra's record and log of an earlier failed run
        listed = ", ".join(sorted(names)[:5]) + (", ..." if len(names) > 5 else "")
        raise RunDirectoryError(
            f"run directory {self.path} holds files that are not a bayesmotion run "
            f"({listed}); a run replaces its folder's contents, so give hydra.run.dir a "
            f"new or empty folder, or one an earlier run wrote")

    def begin(self) -> Path:
        """Check the folder, remove what killed runs left, and make the staging folder."""
        assert self._lock is not None, "acquire() first"
        self._check_is_a_run()
        for leftover in self.path.iterdir():
            if leftover.name.startswith(WORK_PREFIX) and leftover.name != LOCK_NAME:
                log.info("removing %s, left by a run that was killed", leftover)
                _remove(leftover)
        self.staging = self.path / f"{STAGING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
        self.staging.mkdir()
        return self.staging

    def _move_previous_aside(self) -> Path:
        previous = self.path / f"{PREVIOUS_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
        previous.mkdir()
        for entry in self._entries():
            os.replace(entry, previous / entry.name)
        return previous

    def commit(self, last: str = RESULTS_FILE) -> None:
        """Replace the folder's previous run by the staged one, ``last`` renamed last."""
        assert self.staging is not None, "begin() first"
        previous = self._move_previous_aside()
        staged = sorted(self.staging.iterdir(), key=lambda p: (p.name == last, p.name))
        for entry in staged:
            os.replace(entry, self.path / entry.name)
        _sync_directory(self.path)
        _remove(previous)
        _remove(self.staging)
        self.staging = None

    def fail(self, record: dict[str, Any]) -> Path | None:
        """Delete the staged and the previous run's entries and write ``failure.json``;
        None if even that cannot be written (a full disk)."""
        if self.staging is not None:
            _remove(self.staging)
            self.staging = None
        try:
            _remove(self._move_previous_aside())
            path = write_json(self.path / FAILURE_FILE, record)
            _sync_directory(self.path)
            return path
        except OSError as exc:
            log.error("could not write the failure record in %s: %s", self.path, exc)
            return None


def _message(exc: BaseException) -> str:
    from bayesmotion.cli.console import os_error_message

    if isinstance(exc, OSError):
        return os_error_message(exc)
    return str(exc) or type(exc).__name__


def is_locked(path: Path | str) -> bool:
    """Whether a run holds the folder ``path`` now (its lock file is locked)."""
    if fcntl is None:
        return (Path(path) / LOCK_NAME).exists()
    try:
        descriptor = os.open(Path(path) / LOCK_NAME, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(descriptor)             # closing also releases a lock just taken
    return False


def failure_status(exc: BaseException) -> str:
    """The status a failure record gives ``exc``: ``interrupted`` (Ctrl-C), ``terminated``
    (SIGTERM) or ``failed``."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    if isinstance(exc, Terminated):
        return "terminated"
    return "failed"


def failure_record(exc: BaseException | None, *, overrides: Iterable[str] = (),
                   job: int | str | None = None, status: str | None = None,
                   error: str | None = None, log_tail: list[str] | None = None
                   ) -> dict[str, Any]:
    """What ``failure.json`` says: the status, the error, whether the program foresaw it
    (a :class:`BayesmotionError`, whose message names what to fix, or the system's
    OSError: a full disk, a missing folder) or it is a bug (then with its traceback), the
    overrides and the job number, and the end of the run's log."""
    from bayesmotion.cli.console import is_foreseen

    user_error = exc is not None and is_foreseen(exc)
    record: dict[str, Any] = {
        "status": status or (failure_status(exc) if exc is not None else "failed"),
        "error": error or (_message(exc) if exc is not None else "unknown"),
        "error_type": (f"{type(exc).__module__}.{type(exc).__qualname__}"
                       if exc is not None else None),
        "user_error": user_error,
        "overrides": list(overrides),
        "job": job,
        "bayesmotion_version": bayesmotion.__version__,
        "ended": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if exc is not None and not user_error and not isinstance(
            exc, (KeyboardInterrupt, Terminated)):
        record["traceback"] = "".join(traceback.format_exception(exc))
    if log_tail:
        record["log_tail"] = log_tail
    return record


@contextlib.contextmanager
def transaction(path: Path | str, describe_failure: Callable[[BaseException], dict],
                *, completion: str = RESULTS_FILE, tolerated: Iterable[str] = ()
                ) -> Iterator[Path]:
    """Lock ``path``, yield the staging folder to write the run into, and commit it when
    the block ends normally; on any exception (Ctrl-C and SIGTERM too) leave only the
    failure record ``describe_failure(exc)`` and re-raise."""
    run = RunDirectory(path, tolerated=tolerated)
    run.acquire()
    try:
        staging = run.begin()
        try:
            yield staging
            run.commit(completion)
        except BaseException as exc:
            try:
                record = describe_failure(exc)
            except Exception:   # the record must never hide the failure it describes
                log.exception("could not describe the failure")
                record = failure_record(exc)
            run.fail(record)
            raise
    finally:
        run.release()


__all__ = ["FAILURE_FILE", "RESULTS_FILE", "RunDirectory", "RunDirectoryError",
           "Terminated", "claim_new_directory", "failure_record", "register_resolvers",
           "terminate_on_sigterm", "transaction"]
