"""A sweep job's own process: ``python -m bayesmotion.pipeline.job_process STAGING`` (internal).

:func:`bayesmotion.pipeline.sweeps.run_job` starts it with the job's composed config (pickled, on
stdin) and the staging folder of the job's locked run directory. It computes the run into
that folder (:func:`bayesmotion.pipeline.runner.write_run`) and exits 0; on a failure it writes the
failure record to ``STAGING/.bayesmotion-job-failure.json`` first and exits non-zero. If it
is killed, the launcher's side writes the record instead.
"""

from __future__ import annotations

import logging
import pickle
import sys
from pathlib import Path

from bayesmotion.cli import console
from bayesmotion.outputs.atomic import write_json
from bayesmotion.outputs.run_directory import failure_record, terminate_on_sigterm
from bayesmotion.pipeline.logs import (
    RUN_LOG,
    EscapingFormatter,
    configure_console,
    log_tail,
    staging_names,
)

log = logging.getLogger("bayesmotion.pipeline.job_process")


def main(argv: list[str] | None = None) -> int:
    """One sweep job in its own process: the config from stdin, computed into the staging
    folder ``argv[0]``; a failure leaves its record there. Returns the exit status."""
    from bayesmotion.pipeline.sweeps import JOB_FAILURE, apply_launcher_threads

    args = sys.argv[1:] if argv is None else argv
    staging = Path(args[0])
    payload = pickle.load(sys.stdin.buffer)
    cfg, job = payload["cfg"], payload["job"]
    configure_console()
    handler = logging.FileHandler(staging / RUN_LOG, encoding="utf-8")   # appends
    handler.setFormatter(EscapingFormatter())
    logging.getLogger().addHandler(handler)
    with log_tail() as tail, terminate_on_sigterm(), staging_names(staging):
        try:
            from bayesmotion.pipeline.runner import write_run
            from bayesmotion.plugin_manager import discover

            apply_launcher_threads(job)
            write_run(cfg, discover(), staging)
            return 0
        except BaseException as exc:  # noqa: BLE001 - every failure goes into the record
            if not isinstance(exc, Exception):
                status = console.EXIT_INTERRUPTED
            else:
                status = console.EXIT_USAGE if console.is_foreseen(exc) else console.EXIT_BUG
            log.error("job %s failed: %s: %s", job, type(exc).__name__, exc)
            write_json(staging / JOB_FAILURE, failure_record(exc, job=job,
                                                             log_tail=tail.lines()))
            return status
        finally:
            handler.close()


if __name__ == "__main__":
    sys.exit(main())
