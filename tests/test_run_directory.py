"""The run directory as a transaction, in process: lock, staging, commit, failure record,
what killed runs leave, and the folders it refuses (bayesmotion.outputs.run_directory)."""

from __future__ import annotations

import json
import os
import stat
import time
from pathlib import Path

import pytest

from bayesmotion.errors import ConfigError
from bayesmotion.outputs.atomic import write_json, write_text
from bayesmotion.outputs.run_directory import (
    FAILURE_FILE,
    LOCK_NAME,
    RESULTS_FILE,
    RunDirectory,
    RunDirectoryError,
    Terminated,
    claim_new_directory,
    failure_record,
    transaction,
)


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


def test_a_run_kept_inside_another_is_not_replaced_with_it(tmp_path):
    outer = finished(tmp_path / "run")
    inner = finished(outer / "inner", "inner")         # hydra.run.dir=run/inner
    for failing in (False, True):
        with pytest.raises(RunDirectoryError, match=r"holds another run \(.*inner\); a run "
                                                    r"replaces its folder's contents"):
            with transaction(outer, failure_record):
                if failing:
                    raise ValueError("never reached")
        assert names(outer) == ["figures", "inner", "report.md", RESULTS_FILE]
        assert json.loads((inner / RESULTS_FILE).read_text())["note"] == "inner"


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
    import bayesmotion.outputs.run_directory as module

    def full(path, data):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(module, "write_json", full)
    with pytest.raises(ValueError, match="the real problem"):
        with transaction(run, failure_record):
            raise ValueError("the real problem")
    assert names(run) == []                  # the old run is gone, and no half record


def test_results_json_is_renamed_into_place_last(tmp_path, monkeypatch):
    """A reader that sees results.json sees every other output of the run too."""
    import bayesmotion.outputs.run_directory as module

    run = finished(tmp_path / "run")
    renamed = []
    replace = os.replace

    def recording(source, target):
        if Path(source).parent.name.startswith(".bayesmotion-staging-"):   # staged -> run
            renamed.append(Path(target).name)
        replace(source, target)

    with transaction(run, failure_record) as staging:
        for name in ("a.npz", "results.json", "z.md"):
            write_text(staging / name, name)
        monkeypatch.setattr(module.os, "replace", recording)
    assert renamed[-1] == RESULTS_FILE and sorted(renamed) == ["a.npz", RESULTS_FILE, "z.md"]


def test_a_lock_file_replaced_while_it_is_taken_is_taken_again(tmp_path, monkeypatch):
    """Between opening the lock file and locking it, the run that held it may remove it
    and another may create a new one: the lock must end up on the file at the path."""
    import bayesmotion.outputs.run_directory as module

    run = tmp_path / "run"
    run.mkdir()
    opened = []
    real_open = os.open

    def racing_open(path, flags, *mode):
        descriptor = real_open(path, flags, *mode)
        if Path(path).name == LOCK_NAME and not opened:
            opened.append(descriptor)
            os.unlink(path)                       # the previous holder lets go ...
            keep = real_open(path, os.O_RDWR | os.O_CREAT, 0o666)   # ... a newcomer makes one
            opened.append(keep)
        return descriptor

    monkeypatch.setattr(module.os, "open", racing_open)
    directory = RunDirectory(run)
    directory.acquire()
    try:
        assert os.fstat(directory._lock).st_ino == os.stat(run / LOCK_NAME).st_ino
    finally:
        directory.release()
        for descriptor in opened[1:]:
            os.close(descriptor)


def test_a_lock_file_removed_while_it_is_taken_is_made_again(tmp_path, monkeypatch):
    import bayesmotion.outputs.run_directory as module

    run = tmp_path / "run"
    run.mkdir()
    calls = []
    real_open = os.open

    def vanishing_open(path, flags, *mode):
        descriptor = real_open(path, flags, *mode)
        if Path(path).name == LOCK_NAME and not calls:
            calls.append(path)
            os.unlink(path)
        return descriptor

    monkeypatch.setattr(module.os, "open", vanishing_open)
    directory = RunDirectory(run)
    directory.acquire()
    try:
        assert (run / LOCK_NAME).is_file()
        assert os.fstat(directory._lock).st_ino == os.stat(run / LOCK_NAME).st_ino
    finally:
        directory.release()


def test_the_busy_message_names_the_holder_even_after_a_longer_stale_lock(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_NAME).write_text('{"pid": 1, "host": "' + "x" * 500 + '", "since": "then"}')
    first = RunDirectory(run)
    first.acquire()
    try:
        with pytest.raises(RunDirectoryError, match=rf"\(process {os.getpid()} on "):
            RunDirectory(run).acquire()
        (run / LOCK_NAME).write_text("garbage")          # unreadable while held
        with pytest.raises(RunDirectoryError, match=r"\(a process that is starting\)"):
            RunDirectory(run).acquire()
    finally:
        first.release()


def test_missing_parents_of_the_folder_are_made(tmp_path):
    folder = tmp_path / "a" / "b" / "run"
    with transaction(folder, failure_record) as staging:
        write_json(staging / RESULTS_FILE, {"bayesmotion_version": "test"})
    assert names(folder) == [RESULTS_FILE]


def test_a_symlinked_leftover_is_removed_without_touching_what_it_points_to(tmp_path):
    run = finished(tmp_path / "run")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious.txt").write_text("keep")
    (run / ".bayesmotion-staging-1-link").symlink_to(elsewhere, target_is_directory=True)
    with transaction(run, failure_record) as staging:
        write_json(staging / RESULTS_FILE, {"bayesmotion_version": "test"})
    assert not (run / ".bayesmotion-staging-1-link").exists()
    assert (elsewhere / "precious.txt").read_text() == "keep"


@pytest.mark.parametrize("name, content", [
    ("failure.json", '{"status": "ok"}'),                     # no "error": not a record
    ("results.json", b'\xff\xfe{"bayesmotion_version": 1}'),   # not text
    ("results.json", '{"schema": 1}'),
])
def test_a_results_or_failure_file_that_is_not_ours_is_not_taken_for_a_run(tmp_path, name,
                                                                          content):
    folder = tmp_path / "folder"
    folder.mkdir()
    path = folder / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(RunDirectoryError, match=f"not a bayesmotion run \\({name}\\)"):
        with transaction(folder, failure_record):
            pass
    assert path.read_bytes() == (content if isinstance(content, bytes) else content.encode())


def test_a_description_that_fails_still_leaves_a_record(tmp_path):
    run = finished(tmp_path / "run")

    def broken(exc):
        raise RuntimeError("the describer has a bug")

    with pytest.raises(ValueError, match="the real problem"):
        with transaction(run, broken):
            raise ValueError("the real problem")
    record = json.loads((run / FAILURE_FILE).read_text())
    assert record["error"] == "the real problem" and record["status"] == "failed"


def test_a_record_without_an_exception_and_with_a_log():
    record = failure_record(None, status="killed", error="killed by SIGKILL",
                            log_tail=["line 1", "line 2"])
    assert (record["status"], record["error"], record["error_type"]) == (
        "killed", "killed by SIGKILL", None)
    assert record["user_error"] is False and record["log_tail"] == ["line 1", "line 2"]
    assert "log_tail" not in failure_record(ValueError("x"))


def test_sigterm_unwinds_the_main_thread_only(tmp_path):
    import signal
    import threading

    from bayesmotion.outputs.run_directory import terminate_on_sigterm

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated, match="stopped by signal SIGTERM"):
        with terminate_on_sigterm():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert signal.getsignal(signal.SIGTERM) is before
    seen = []

    def elsewhere():
        with terminate_on_sigterm():          # not the main thread: nothing is installed
            seen.append(signal.getsignal(signal.SIGTERM))

    thread = threading.Thread(target=elsewhere)
    thread.start()
    thread.join()
    assert seen == [before]


def test_unused_default_folders_are_removed_and_used_ones_kept(tmp_path):
    from bayesmotion.outputs.run_directory import _remove_unused_claims

    unused = Path(claim_new_directory(str(tmp_path / "out" / "day" / "time")))
    used = Path(claim_new_directory(str(tmp_path / "out" / "day" / "time")))
    (used / "results.json").write_text("{}")
    _remove_unused_claims()
    assert not unused.exists() and used.is_dir()
    lonely = Path(claim_new_directory(str(tmp_path / "new" / "day" / "time")))
    _remove_unused_claims()
    assert not lonely.exists() and not (tmp_path / "new").exists()


def test_the_folder_resolver_gives_one_folder_per_config(tmp_path):
    from omegaconf import OmegaConf

    from bayesmotion.outputs.run_directory import register_resolvers

    register_resolvers()
    register_resolvers()                                   # twice is harmless
    cfg = OmegaConf.create({"dir": "${bayesmotion.new_dir:" + str(tmp_path / "r") + "}"})
    assert cfg.dir == cfg.dir == str(tmp_path / "r")       # read twice, claimed once
    other = OmegaConf.create({"dir": "${bayesmotion.new_dir:" + str(tmp_path / "r") + "}"})
    assert other.dir == str(tmp_path / "r-2")


def test_the_log_names_a_runs_files_where_they_will_be(tmp_path, capsys):
    """Every writer of a run is handed the staging folder; a log line naming a file there
    names it in the run directory instead (where it is once the run is done), in run.log
    and on the console alike."""
    import logging

    from bayesmotion.pipeline.logs import EscapingFormatter, run_log

    run_dir = tmp_path / "run"
    staging = run_dir / ".bayesmotion-staging-1-abc"
    staging.mkdir(parents=True)
    console = logging.StreamHandler()
    console.setFormatter(EscapingFormatter("%(message)s"))
    root = logging.getLogger()
    root.addHandler(console)
    level = root.level
    root.setLevel(logging.INFO)
    try:
        with run_log(staging) as path:
            logging.getLogger("some.plugin").info("wrote %s: 3 frames",
                                                  staging / "sequences" / "walk.bvh")
        logging.getLogger("some.plugin").info("after the run: %s", staging)
    finally:
        root.removeHandler(console)
        root.setLevel(level)
    expected = f"wrote {run_dir / 'sequences' / 'walk.bvh'}: 3 frames"
    assert expected in path.read_text() and "staging" not in path.read_text()
    printed = capsys.readouterr().err
    assert expected in printed
    assert f"after the run: {staging}" in printed       # only the run's own block
