"""What a sweep (``bayesmotion -m ...``) needs beyond a single run: jobs that fail or die
without stopping the others, and the list of failed jobs once all have returned.

Why here and not in Hydra: Hydra's sweeper raises the first failed job's exception once
its batch has run, so one bad value (``prior.n_components=5000`` among others) ends the
command with a traceback and skips every later batch; and a job whose process is killed
(out of memory, ``kill -9``) takes the launcher's worker with it (joblib then cancels the
whole sweep). So each job (:func:`run_job`) locks its run directory in the launcher's
process, as a single run does, and computes in a process of its own
(``python -m bayesmotion.pipeline.job_process``): whatever happens to that process, the launcher's
side writes the job's ``failure.json`` (atomically; a killed job's record says which
signal) and returns normally. The price is one Python start per job, about a second.
:class:`SweepFailures`, a Hydra callback named in ``configs/config.yaml``, then finds the
sweep's failure records in the parent process, where the CLI turns them into a list of
the failed jobs and a non-zero exit.

Threads: the joblib launcher runs jobs in loky worker processes, and loky sets
``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` (and the other BLAS
variables) to ``max(cores // n_jobs, 1)`` in each worker's environment, which a job's own
process inherits before it imports numpy, so jobs do not oversubscribe the cores
(``benchmarks/sweep_joblib.py`` measures what that is worth). Ray sets ``OMP_NUM_THREADS``
to a task's CPUs. Each job applies the launcher's variable with threadpoolctl as well
(:func:`apply_launcher_threads`, a no-op where it already holds) and logs the BLAS thread
count it runs with, which the tests check.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from bayesmotion.outputs.run_directory import (
    FAILURE_FILE,
    RESULTS_FILE,
    WORK_PREFIX,
    RunDirectoryError,
    Terminated,
    failure_record,
    is_locked,
    transaction,
)
from bayesmotion.pipeline.logs import RUN_LOG, log_tail

log = logging.getLogger(__name__)

#: Where a job's own process writes its failure record inside the staging folder.
JOB_FAILURE = WORK_PREFIX + "job-failure.json"


class JobFailed(Exception):
    """A sweep job's own process failed or died; ``record`` is its failure record."""

    def __init__(self, record: dict[str, Any]) -> None:
        super().__init__(record.get("error", "the job failed"))
        self.record = record


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _outcome_of(returncode: int, staging: Path) -> dict[str, Any] | None:
    """The failure record of a job process that ended with ``returncode``, or None."""
    written = staging / JOB_FAILURE
    if written.is_file():
        try:
            return json.loads(written.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            return failure_record(None, error=f"the job's failure record is unreadable: {exc}")
    if returncode < 0:
        name = _signal_name(-returncode)
        why = (" (the system kills the largest process this way when memory runs out)"
               if name == "SIGKILL" else "")
        return failure_record(None, status="killed",
                              error=f"the job's process was killed by {name}{why}")
    if returncode != 0:
        return failure_record(None, error=f"the job's process exited with status "
                                          f"{returncode} without a failure record")
    if not (staging / RESULTS_FILE).is_file():
        return failure_record(None, error="the job's process ended without writing "
                                          "results.json")
    return None


def _run_in_own_process(cfg: Any, staging: Path, job: int | str | None) -> dict:
    """Compute the job ``cfg`` into ``staging`` in a new Python process; its results."""
    import copy

    from omegaconf import OmegaConf

    cfg = copy.deepcopy(cfg)
    OmegaConf.resolve(cfg)          # ${hydra:...} and ${now:...} resolve here, not there
    payload = pickle.dumps({"cfg": cfg, "job": job})
    command = [sys.executable, "-m", "bayesmotion.pipeline.job_process", str(staging)]
    done = subprocess.run(command, input=payload, check=False)
    record = _outcome_of(done.returncode, staging)
    if record is not None:
        raise JobFailed(record)
    return json.loads((staging / RESULTS_FILE).read_text(encoding="utf-8"))


def _last_lines(path: Path, count: int = 40) -> list[str]:
    try:
        with open(path, encoding="utf-8", errors="replace") as stream:
            return [line.rstrip("\n") for line in collections.deque(stream, maxlen=count)]
    except OSError:
        return []


def run_job(cfg: Any, registry: Any, run_dir: Path, hydra_cfg: Any,
            setup: Callable[[contextlib.ExitStack], Callable[[Path], None]]) -> dict | None:
    """One job of a sweep: lock and stage its run directory here, compute in a process of
    its own, commit. A failure, or the death of that process, leaves ``failure.json`` and
    returns None, so that the launcher goes on with the other jobs; a job folder another
    run holds is left alone (and reported at the end); Ctrl-C and SIGTERM stop the sweep."""
    from bayesmotion.pipeline.runner import run_complete

    job = hydra_cfg.job.get("num")
    overrides = list(hydra_cfg.overrides.task)
    folder: list[Path] = []
    try:
        with log_tail() as tail, contextlib.ExitStack() as stack:
            def describe(exc: BaseException) -> dict:
                # The job's own process logged into the staged run.log, which goes with
                # the failed run: its end is kept in the record.
                lines = _last_lines(folder[0] / RUN_LOG) if folder else tail.lines()
                if isinstance(exc, JobFailed):
                    record = dict(exc.record)
                    record.update(overrides=overrides, job=job)
                    record["log_tail"] = lines or record.get("log_tail") or []
                    return record
                return failure_record(exc, overrides=overrides, job=job, log_tail=lines)

            with transaction(run_dir, describe) as staging:
                folder.append(staging)
                setup(stack)(staging)
                results = _run_in_own_process(cfg, staging, job)
    except (KeyboardInterrupt, Terminated):
        raise
    except RunDirectoryError as exc:
        # Another run holds the job's folder (or it is somebody else's): this sweep must
        # not touch it and has no record to leave there; SweepFailures finds the folder
        # still locked when the sweep ends, and the command says so.
        log.error("job %s did not run: %s", job, exc)
        return None
    except BaseException as exc:  # noqa: BLE001 - recorded; the sweep goes on
        error = exc.record.get("error") if isinstance(exc, JobFailed) else exc
        log.error("job %s failed (%s): %s; see %s", job,
                  " ".join(overrides) or "no overrides", error, Path(run_dir) / FAILURE_FILE)
        return None
    run_complete(registry, run_dir, results)
    return results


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
        if value.isascii() and value.isdigit() and int(value) > 0:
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
        error_type = self.record.get("error_type")
        if not self.record.get("user_error", True) and error_type:   # a bug: which exception
            error = f"{str(error_type).rsplit('.', 1)[-1]}: {error}"
        return f"{where} ({overrides}): {error}"


@dataclass
class SweepOutcome:
    sweep_dir: Path
    failed: list[FailedJob] = field(default_factory=list)
    #: Job folders another run held when the sweep ended: this sweep left them alone.
    busy: list[Path] = field(default_factory=list)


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
        busy = sorted(folder for folder in sweep_dir.iterdir()
                      if folder.is_dir() and is_locked(folder)) if sweep_dir.is_dir() else []
        last_outcome = SweepOutcome(sweep_dir, find_failures(sweep_dir, self.started), busy)
