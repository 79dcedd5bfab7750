"""The run directory as a transaction, in process: lock, staging, commit, failure record,
what killed runs leave, and the folders it refuses (framework.run_directory)."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from framework.errors import ConfigError
from framework.outputs import write_json, write_text
from framework.run_directory import (FAILURE_FILE, LOCK_NAME, RESULTS_FILE, RunDirectory,
                                     RunDirectoryError, Terminated, claim_new_directory,
                                     failure_record, transaction)


def finished(folder: Path, note: str = "old") -> Path:
    """A folder as a finished run leaves it."""
    with transaction(folder, failure_record) as staging:
        write_text(staging / "report.md", note)
        (staging / "figures").mkdir()
        write_text(staging / "figures" / "a.png", "png")
        write_json(staging / RESULTS_FILE, {"schema_version": 1,
                                             "bayesmotion_version": "test", "note": note})
    return folder


def names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_finished_run_replaces_the_previous_one_entirely(tmp_path):
    run = finished(tmp_path / "run")
    with transaction(run, failure_record) as staging:
        assert staging.parent == run and staging.name.startswith(".bayesmotion-staging-")
        assert (run / LOCK_NAME).is_file()
        write_json(staging / RESULTS_FILE, {"bayesmotion_version": "test", "note": "new"})
        write_text(staging / "other.txt", "new")
    assert names(run) == ["other.txt", RESULTS_FILE]          # report.md, figures/: gone
    assert json.loads((run / RESULTS_FILE).read_text())["note"] == "new"


@pytest.mark.parametrize("raised, status", [(ValueError("bad value"), "failed"),
                                            (KeyboardInterrupt(), "interrupted"),
                                            (Terminated("stopped"), "terminated")])
def test_a_failure_leaves_its_record_and_nothing_else(tmp_path, raised, status):
    run = finished(tmp_path / "run")
    with pytest.raises(type(raised)):
        with transaction(run, lambda exc: failure_record(exc, overrides=["seed=1"], job=3)
                         ) as staging:
            write_text(staging / "report.md", "half")
            write_json(staging / "prior.npz", {})
            raise raised
    assert names(run) == [FAILURE_FILE]
    record = json.loads((run / FAILURE_FILE).read_text())
    assert record["status"] == status and record["overrides"] == ["seed=1"]
    assert record["job"] == 3 and record["bayesmotion_version"]
    # A bug keeps its traceback; an interruption and the user's errors do not need one.
    assert ("traceback" in record) == (status == "failed")


def test_the_record_says_whether_the_user_can_fix_it(tmp_path):
    user = failure_record(ConfigError("fps", "must be in (0, 1000]"))
    assert user["user_error"] is True and "traceback" not in user
    assert user["error"] == "config key 'fps': must be in (0, 1000]"
    disk = failure_record(OSError(28, "No space left on device", "/x/prior.npz"))
    assert disk["user_error"] is True and disk["error"] == "/x/prior.npz: No space left on device"
    bug = failure_record(ZeroDivisionError("division by zero"))
    assert bug["user_error"] is False and "ZeroDivisionError" in bug["traceback"]


def test_a_second_writer_is_refused_and_touches_nothing(tmp_path):
    run = finished(tmp_path / "run")
    first = RunDirectory(run)
    first.acquire()
    try:
        before = sorted(p.name for p in run.rglob("*"))
        with pytest.raises(RunDirectoryError, match=rf"is in use by another run \(process "
                                                    rf"{os.getpid()} on "):
            RunDirectory(run).acquire()
        assert sorted(p.name for p in run.rglob("*")) == before
    finally:
        first.release()
    assert not (run / LOCK_NAME).exists()
    second = RunDirectory(run)                # free again once released
    second.acquire()
    second.release()


def test_a_stale_lock_file_from_a_killed_run_does_not_lock(tmp_path):
    run = finished(tmp_path / "run")
    (run / LOCK_NAME).write_text('{"pid": 999999, "host": "gone", "since": "then"}')
    (run / ".bayesmotion-staging-999999-abcd").mkdir()
    (run / ".bayesmotion-staging-999999-abcd" / "prior.npz").write_text("partial")
    (run / ".bayesmotion-previous-999999-abcd").mkdir()
    with transaction(run, failure_record) as staging:
        assert sorted(p.name for p in run.iterdir() if p.name.startswith(".")) == sorted(
            [LOCK_NAME, staging.name])
        write_json(staging / RESULTS_FILE, {"bayesmotion_version": "test"})
    assert names(run) == [RESULTS_FILE]


def test_somebody_elses_folder_is_refused_untouched(tmp_path):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "thesis.tex").write_text("years of work")
    (folder / "results.json").write_text('{"mine": true}')      # not bayesmotion's
    with pytest.raises(RunDirectoryError, match=r"holds files that are not a bayesmotion "
                                                r"run \(results.json, thesis.tex\)"):
        with transaction(folder, failure_record):
            pass
    assert names(folder) == ["results.json", "thesis.tex"]
    logs = tmp_path / "logs"                  # a log alone is not Hydra's record of a run
    logs.mkdir()
    (logs / "notes.log").write_text("mine")
    with pytest.raises(RunDirectoryError, match=r"\(notes.log\)"):
        with transaction(logs, failure_record):
            pass
    assert names(logs) == ["notes.log"]


def test_an_earlier_versions_run_folder_is_taken_over(tmp_path):
    """Before runs were staged, Hydra wrote .hydra/ and cli.log beside the outputs, and a
    failed run left those alone: both are runs' folders."""
    done = tmp_path / "done"
    (done / ".hydra").mkdir(parents=True)
    (done / "cli.log").write_text("log")
    (done / "results.json").write_text('{"schema_version": 1, "bayesmotion_version": "0.1"}')
    failed = tmp_path / "failed"
    (failed / ".hydra").mkdir(parents=True)
    (failed / "cli.log").write_text("log")
    for folder in (done, failed):
        with transaction(folder, failure_record) as staging:
            write_json(staging / RESULTS_FILE, {"bayesmotion_version": "test"})
        assert names(folder) == [RESULTS_FILE]


def test_a_file_where_the_folder_should_be_is_one_error(tmp_path):
    (tmp_path / "run").write_text("a file")
    with pytest.raises(RunDirectoryError, match="a file of that name exists"):
        RunDirectory(tmp_path / "run").acquire()
    with pytest.raises(RunDirectoryError, match="cannot be created"):
        RunDirectory(tmp_path / "run" / "inner").acquire()


@pytest.mark.parametrize("umask, file_mode, folder_mode", [(0o022, 0o644, 0o755),
                                                           (0o077, 0o600, 0o700)])
def test_committed_files_and_folders_follow_the_umask(tmp_path, umask, file_mode,
                                                      folder_mode):
    previous = os.umask(umask)
    try:
        run = finished(tmp_path / "run")
    finally:
        os.umask(previous)
    for path in [run, *run.rglob("*")]:
        want = folder_mode if path.is_dir() else file_mode
        assert stat.S_IMODE(path.stat().st_mode) == want, path


def test_default_folders_get_a_number_when_the_name_is_taken(tmp_path):
    base = str(tmp_path / "outputs" / "2026-12-15" / "10-00-00")
    first, second, third = (claim_new_directory(base) for _ in range(3))
    assert [Path(p).name for p in (first, second, third)] == ["10-00-00", "10-00-00-2",
                                                               "10-00-00-3"]
    assert all(Path(p).is_dir() for p in (first, second, third))


def test_a_record_that_cannot_be_written_does_not_hide_the_failure(tmp_path, monkeypatch):
    run = finished(tmp_path / "run")
    import framework.run_directory as module

    def full(path, data):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(module, "write_json", full)
    with pytest.raises(ValueError, match="the real problem"):
        with transaction(run, failure_record):
            raise ValueError("the real problem")
    assert names(run) == []                  # the old run is gone, and no half record
