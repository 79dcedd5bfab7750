"""``bayesmotion collect SWEEP_DIR``: one table of every job of a sweep.

A sweep (``bayesmotion -m ...``) leaves one run directory per job under its
``hydra.sweep.dir``, next to Hydra's ``multirun.yaml``; each job directory holds either the
job's finished run (``results.json``, docs/file-formats.md, and ``.hydra/overrides.yaml``, the
job's own overrides) or, when the job failed or its process died, its ``failure.json``
alone, which names the overrides too (:mod:`bayesmotion.outputs.run_directory`). Comparing
the jobs means opening every one of them, so this module reads them all into one
:class:`SweepTable`, one row per job:

* ``job``: the job directory, relative to the sweep directory (the rows' key);
* the swept overrides: every override key whose value is not the same in all jobs, in the
  order they were given (the overrides every job shares are kept in
  :attr:`SweepTable.constant`, shown above the markdown table, not as columns);
* ``status``: ``ok``, ``failed: MESSAGE`` (from failure.json; ``failed (killed): ...`` for a
  job whose process was killed) or ``missing: ...`` for a job that left neither (still
  running, or the whole sweep was killed);
* the metrics: for each estimator in results.json ``metrics`` (``bayes``,
  ``likelihood_only``, ...) its scalar numbers, as ``ESTIMATOR.KEY`` (the per-sequence
  breakdowns stay in each results.json), and ``track_metrics`` (the exported tracks scored
  each frame once) as ``tracks.KEY``;
* the timings: results.json ``timings``, as ``timings.KEY``.

The CSV keeps the exact numbers (Python's shortest round-trip repr); the markdown table
rounds them to five significant digits for reading. The csv module is enough for this, so
no data-frame library is needed.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bayesmotion.data.input_files import load_json, regular_file
from bayesmotion.errors import DataError
from bayesmotion.outputs.atomic import write_text
from bayesmotion.outputs.run_directory import FAILURE_FILE, RESULTS_FILE, WORK_PREFIX

log = logging.getLogger(__name__)

MULTIRUN_FILE = "multirun.yaml"
OVERRIDES_FILE = Path(".hydra") / "overrides.yaml"
STATUS = "status"
JOB = "job"
#: The columns of results.json ``track_metrics``: the exported tracks, each frame once.
TRACKS = "tracks"

Cell = str | int | float | bool | None


@dataclass
class SweepTable:
    """The collected sweep: ``columns`` in order, one dict per job in ``rows``."""

    sweep_dir: Path
    swept: list[str]                        # the override keys that differ across jobs
    constant: list[str]                     # the overrides every job shares, as given
    columns: list[str]
    rows: list[dict[str, Cell]] = field(default_factory=list)
    #: Job folders an earlier sweep into the same folder left (not tabulated).
    earlier: list[str] = field(default_factory=list)

    @property
    def n_failed(self) -> int:
        return sum(1 for row in self.rows if str(row.get(STATUS, "")).startswith("failed"))


def _job_sort_key(name: str) -> tuple:
    """Job folders sort by number (0, 1, ..., 10), not as text (0, 1, 10, 2)."""
    return tuple((0, int(part), "") if part.isascii() and part.isdigit() else (1, 0, part)
                 for part in re.split(r"[/\\]", name))


def _read_json(path: Path) -> dict[str, Any]:
    data = load_json(path, "JSON file")
    if not isinstance(data, dict):
        raise DataError(path, f"expected a JSON object, found {type(data).__name__}")
    return data


def _read_overrides(path: Path) -> list[str]:
    from omegaconf import OmegaConf

    regular_file(path, "overrides file")
    try:
        overrides = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as exc:  # yaml and omegaconf raise many types for a damaged file
        raise DataError(path, f"cannot be read as Hydra's overrides list: {exc}") from None
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise DataError(path, "expected a list of overrides such as 'prior=NAME'")
    return overrides


def split_override(override: str) -> tuple[str, str]:
    """``'prior.n_components=20'`` -> ``('prior.n_components', '20')``; a deletion such as
    ``'~key'`` has no value."""
    key, sep, value = override.partition("=")
    return key.strip(), value.strip() if sep else ""


def _is_job(folder: Path) -> bool:
    """A job's folder holds its finished run (with ``.hydra/overrides.yaml``), its
    failure record, or (still running, or killed) the lock and staging folder of a run."""
    return ((folder / OVERRIDES_FILE).is_file() or (folder / FAILURE_FILE).is_file()
            or any(p.name.startswith(WORK_PREFIX) for p in folder.iterdir()))


def find_jobs(sweep_dir: Path) -> list[Path]:
    """The job directories of a sweep (:func:`_is_job`), in job order."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.exists():
        raise DataError(sweep_dir, "no such directory")
    if not sweep_dir.is_dir():
        raise DataError(sweep_dir, "not a directory; give the folder of a sweep "
                                   "(bayesmotion -m ...), e.g. multirun/DATE/TIME")
    if not (sweep_dir / MULTIRUN_FILE).is_file():
        what = ("a single run's directory" if (sweep_dir / OVERRIDES_FILE).is_file()
                else "not a sweep directory")
        raise DataError(sweep_dir, f"{what} (no {MULTIRUN_FILE}); give the folder of a "
                                   f"sweep (bayesmotion -m ...), e.g. multirun/DATE/TIME")
    jobs = sorted((folder for folder in sweep_dir.rglob("*")
                   if folder.is_dir() and not folder.name.startswith(".") and _is_job(folder)
                   and not any(part.startswith(".")
                               for part in folder.relative_to(sweep_dir).parts)),
                  key=lambda job: _job_sort_key(job.relative_to(sweep_dir).as_posix()))
    if not jobs:
        raise DataError(sweep_dir, f"a sweep directory with no job directories (none has "
                                   f"{OVERRIDES_FILE.as_posix()} or {FAILURE_FILE}); did "
                                   f"the sweep start?")
    return jobs


def _scalars(data: Any, prefix: str) -> dict[str, Cell]:
    """The scalar entries (numbers, booleans, strings) of a dict, keys prefixed."""
    if not isinstance(data, dict):
        return {}
    return {f"{prefix}{key}": value for key, value in data.items()
            if isinstance(value, (int, float, str, bool)) or value is None}


def _failure_overrides(record: dict[str, Any], path: Path) -> list[str]:
    overrides = record.get("overrides", [])
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise DataError(path, "'overrides' should be a list of overrides such as 'prior=NAME'")
    return overrides


def _job_row(job_dir: Path) -> tuple[list[str], dict[str, Cell]]:
    failure, results = job_dir / FAILURE_FILE, job_dir / RESULTS_FILE
    row: dict[str, Cell] = {}
    overrides = (_read_overrides(job_dir / OVERRIDES_FILE)
                 if (job_dir / OVERRIDES_FILE).is_file() else [])
    if failure.is_file():           # a failed job leaves its failure record alone
        record = _read_json(failure)
        message = " ".join(str(record.get("error", "unknown error")).split())
        status = str(record.get("status", "failed"))
        row[STATUS] = f"failed: {message}" if status == "failed" else (
            f"failed ({status}): {message}")
        if "overrides" in record:   # the record names them: it has no .hydra beside it
            overrides = _failure_overrides(record, failure)
        return overrides, row
    if results.is_file():
        data = _read_json(results)
        if "schema_version" not in data:
            raise DataError(results, "not a bayesmotion results.json (no schema_version)")
        row[STATUS] = "ok"
        metrics = data.get("metrics") or {}
        if not isinstance(metrics, dict):
            raise DataError(results, f"'metrics' should be an object, found "
                                     f"{type(metrics).__name__}")
        for estimator, values in metrics.items():
            row.update(_scalars(values, f"{estimator}."))
        row.update(_scalars(data.get("track_metrics"), f"{TRACKS}."))
        row.update(_scalars(data.get("timings"), "timings."))
    else:
        row[STATUS] = (f"missing: no {RESULTS_FILE} or {FAILURE_FILE} (still running, "
                       f"or killed)")
    return overrides, row


def _from_an_earlier_sweep(job_dir: Path, started: float) -> bool:
    """Whether the job's record (results.json or failure.json) is older than the sweep
    (``started``: its multirun.yaml's time, which Hydra writes as a sweep starts): a job of
    an earlier sweep into the same folder that this one had fewer jobs than, or did not
    reach. A job still running has no record and is this sweep's."""
    times = [path.stat().st_mtime for path in (job_dir / RESULTS_FILE, job_dir / FAILURE_FILE)
             if path.is_file()]
    return bool(times) and max(times) + 1.0 < started       # 1 s: coarse clocks


def collect(sweep_dir: Path | str) -> SweepTable:
    """Read every job of the sweep in ``sweep_dir`` into one table (see the module doc);
    the folders an earlier sweep into the same folder left are listed apart."""
    sweep_dir = Path(sweep_dir)
    jobs = find_jobs(sweep_dir)
    started = (sweep_dir / MULTIRUN_FILE).stat().st_mtime
    earlier = [job for job in jobs if _from_an_earlier_sweep(job, started)]
    jobs = [job for job in jobs if job not in earlier]
    if not jobs:
        raise DataError(sweep_dir, f"every job folder is older than the sweep's "
                                   f"{MULTIRUN_FILE} (an earlier sweep's); has this one "
                                   f"run yet?")
    parsed = []
    for job_dir in jobs:
        given, row = _job_row(job_dir)
        parsed.append((job_dir, dict(split_override(o) for o in given), row))
        if job_dir == jobs[0]:
            first = given
    keys: list[str] = []
    for _, overrides, _ in parsed:
        keys += [key for key in overrides if key not in keys]
    swept = [key for key in keys
             if len({overrides.get(key) for _, overrides, _ in parsed}) > 1]
    constant = [o for o in first if split_override(o)[0] not in swept]
    result_columns: list[str] = []
    for _, _, row in parsed:
        result_columns += [c for c in row if c != STATUS and c not in result_columns]
    metric_columns = [c for c in result_columns if not c.startswith("timings.")]
    timing_columns = [c for c in result_columns if c.startswith("timings.")]
    columns = [JOB, *swept, STATUS, *metric_columns, *timing_columns]
    table = SweepTable(sweep_dir, swept, constant, columns,
                       earlier=[job.relative_to(sweep_dir).as_posix() for job in earlier])
    if earlier:
        log.info("%s: left out %d job folder(s) an earlier sweep into the same folder left "
                 "(older than its %s): %s", sweep_dir, len(earlier), MULTIRUN_FILE,
                 ", ".join(table.earlier))
    for job_dir, overrides, row in parsed:
        table.rows.append({JOB: job_dir.relative_to(sweep_dir).as_posix(),
                           **{key: overrides.get(key) for key in swept}, **row})
    log.info("collected %d jobs of %s (%d failed)", len(table.rows), sweep_dir,
             table.n_failed)
    return table


def _csv_cell(value: Cell) -> str:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def csv_text(table: SweepTable) -> str:
    """The sweep table as CSV text, one row per job, empty cells where a job has no value."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(table.columns)
    for row in table.rows:
        writer.writerow([_csv_cell(row.get(column)) for column in table.columns])
    return buffer.getvalue()


def output_problem(path: Path) -> str | None:
    """Why ``path`` may not be (over)written with a sweep's table, if it may not: a run's
    own record, or a file other than a table this command wrote (nothing a user or a run
    wrote is replaced by a summary)."""
    if path.name in (RESULTS_FILE, FAILURE_FILE):
        return "is the name of a run's own record; choose another file (FILE.csv)"
    if path.is_dir():
        return "is a folder; give a file (FILE.csv)"
    if path.exists():
        try:
            with path.open(encoding="utf-8") as stream:
                header = stream.readline()
        except (OSError, UnicodeDecodeError):
            header = ""
        if not header.startswith(f"{JOB},"):
            return ("exists and is not a table bayesmotion collect wrote; it is left as it "
                    "is: choose another file")
    return None


def write_csv(table: SweepTable, path: Path | str) -> Path:
    """Write the table as CSV, atomically (a reader never sees half a file)."""
    path = write_text(path, csv_text(table))
    log.info("wrote %s", path)
    return path


def _markdown_cell(value: Cell) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        text = f"{value:.5g}" if math.isfinite(value) else str(value)
    else:
        text = str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(table: SweepTable) -> str:
    """The table as GitHub markdown, the shared overrides in a line above it."""
    lines = []
    if table.constant:
        lines.append("overrides of every job: " + " ".join(table.constant))
        lines.append("")
    lines.append("| " + " | ".join(table.columns) + " |")
    lines.append("|" + "|".join(" --- " for _ in table.columns) + "|")
    for row in table.rows:
        lines.append("| " + " | ".join(_markdown_cell(row.get(column))
                                       for column in table.columns) + " |")
    return "\n".join(lines)


__all__ = ["SweepTable", "collect", "csv_text", "find_jobs", "markdown_table", "write_csv"]
