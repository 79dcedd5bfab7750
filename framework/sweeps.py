"""What a sweep (``bayesmotion -m ...``) needs beyond a single run: job failures that do
not stop the other jobs, and the list of failed jobs once all have returned.

Why here and not in Hydra: Hydra's sweeper raises the first failed job's exception once
its batch has run, so one bad value (``prior.n_components=5000`` among others) ends the
command with a traceback, leaves no record in the failed job's directory, and skips every
later batch (``hydra.sweeper.max_batch_size``). So in a multirun the CLI catches a job's
exception itself, writes ``failure.json`` into the job's run directory (atomically, like
every output) and returns normally; :class:`SweepFailures`, a Hydra callback named in
``configs/config.yaml``, then finds this sweep's failure records in the parent process,
where the CLI turns them into a list of the failed jobs and a non-zero exit.

Threads: the joblib launcher runs jobs in loky worker processes, and loky sets
``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` (and the other BLAS
variables) to ``max(cores // n_jobs, 1)`` in each worker's environment before our code
imports numpy, so jobs do not oversubscribe the cores (README "Sweeps": on 2 cores, 23 s
for four jobs against 42 s with every job at 2 threads, 217 s while other processes used
the cores). Ray sets ``OMP_NUM_THREADS`` to a task's CPUs, but in a worker process it
reuses, the BLAS library may have started before that; so each job applies the launcher's
variable with threadpoolctl (:func:`apply_launcher_threads`, a no-op where it already
holds) and logs the BLAS thread count it runs with, which the tests check.
"""

from __future__ import annotations

import logging
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from framework.errors import BayesmotionError
from framework.outputs import write_json

log = logging.getLogger(__name__)

FAILURE_FILE = "failure.json"
RESULTS_FILE = "results.json"


def clear_failure(run_dir: Path) -> None:
    """Remove the failure record a previous sweep left in this job directory, so that a
    rerun into the same ``hydra.sweep.dir`` that now succeeds is not reported failed."""
    (Path(run_dir) / FAILURE_FILE).unlink(missing_ok=True)


def record_failure(run_dir: Path, exc: BaseException, overrides: list[str],
                   job: int | str | None = None) -> dict[str, Any]:
    """Write ``failure.json`` for a job that raised ``exc`` and log one line for it.

    A :class:`BayesmotionError` is the user's input: its message names what to fix, so
    the record holds the message only. Anything else is a bug, so its traceback goes into
    the record too (the log line stays one line; the record is where to look)."""
    record: dict[str, Any] = {
        "status": "failed",
        "error": str(exc) or type(exc).__name__,
        "error_type": f"{type(exc).__module__}.{type(exc).__qualname__}",
        "user_error": isinstance(exc, BayesmotionError),
        "overrides": list(overrides),
        "job": job,
    }
    if not isinstance(exc, BayesmotionError):
        record["traceback"] = "".join(traceback.format_exception(exc))
    path = write_json(Path(run_dir) / FAILURE_FILE, record)
    log.error("job %s failed (%s): %s: %s; see %s", job, " ".join(overrides) or "no overrides",
              type(exc).__name__, record["error"], path)
    return record


def blas_threads() -> dict[str, int]:
    """The thread count of each BLAS/OpenMP pool loaded in this process (e.g.
    ``{"openblas": 1}``), through threadpoolctl."""
    from threadpoolctl import threadpool_info

    threads: dict[str, int] = {}
    for pool in threadpool_info():
        name = pool.get("internal_api") or pool.get("user_api") or "unknown"
        threads[name] = max(threads.get(name, 0), int(pool.get("num_threads", 0)))
    return threads


def launcher_thread_limit() -> int | None:
    """The BLAS thread count the launcher chose for this job through the environment."""
    for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
        value = os.environ.get(name, "").strip()
        if value.isdigit() and int(value) > 0:
            return int(value)
    return None


def apply_launcher_threads(job: int | str | None) -> None:
    """Hold every BLAS pool of this process to the launcher's thread count (where one is
    set and a pool runs more), then log the counts the job runs with."""
    limit = launcher_thread_limit()
    if limit is not None and any(count > limit for count in blas_threads().values()):
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=limit)     # stays in force for the rest of the process
    threads = blas_threads()
    log.info("job %s: BLAS threads %s on %d CPUs (process %d)", job,
             ", ".join(f"{name}={count}" for name, count in sorted(threads.items())) or "none",
             len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else os.cpu_count() or 1, os.getpid())


@dataclass
class FailedJob:
    job_dir: Path
    record: dict[str, Any]

    def describe(self, sweep_dir: Path) -> str:
        try:
            where = str(self.job_dir.relative_to(sweep_dir))
        except ValueError:
            where = str(self.job_dir)
        overrides = " ".join(self.record.get("overrides") or [])
        error = str(self.record.get("error", "unknown error"))
        if not self.record.get("user_error", True):     # a bug: say which exception
            error = f"{str(self.record.get('error_type', '')).rsplit('.', 1)[-1]}: {error}"
        return f"{where} ({overrides}): {error}"


@dataclass
class SweepOutcome:
    sweep_dir: Path
    failed: list[FailedJob] = field(default_factory=list)


#: Set by :class:`SweepFailures` when a sweep ends, read by the CLI (same process).
last_outcome: SweepOutcome | None = None


def find_failures(sweep_dir: Path, since: float = 0.0) -> list[FailedJob]:
    """The failure records under ``sweep_dir`` written at or after ``since`` (a time.time()
    value; older ones belong to an earlier sweep into the same folder)."""
    import json

    failed = []
    for path in sorted(Path(sweep_dir).rglob(FAILURE_FILE)):
        try:
            if path.stat().st_mtime + 1.0 < since:   # 1 s: coarse file-system clocks
                continue
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            record = {"error": f"unreadable {FAILURE_FILE}: {exc}"}
        failed.append(FailedJob(path.parent, record if isinstance(record, dict) else {}))
    return failed


class SweepFailures(Callback):
    """Hydra callback (``hydra.callbacks.sweep_failures`` in ``configs/config.yaml``):
    after a sweep, records which of its jobs left a ``failure.json``.

    Runs in the process that launched the sweep, so it sees the jobs' directories when
    they are on a file system it shares with them (local joblib or Ray workers, a cluster
    with a shared disk). Hydra instantiates it once per command."""

    def __init__(self) -> None:
        self.started = 0.0

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        global last_outcome
        last_outcome = None
        self.started = time.time()

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        global last_outcome
        sweep_dir = Path(str(config.hydra.sweep.dir)).absolute()
        last_outcome = SweepOutcome(sweep_dir, find_failures(sweep_dir, self.started))
