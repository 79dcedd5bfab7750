"""Sweeps as a user runs them: ``bayesmotion -m`` through the joblib launcher (and Ray,
where installed), failed jobs that do not stop the others, and ``bayesmotion collect``."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from bayesmotion.cli.main import main
from bayesmotion.outputs.atomic import write_json
from bayesmotion.outputs.run_directory import failure_record
from bayesmotion.pipeline import sweeps

from conftest import HELPER_PLUGINS

# The fastest real experiment: four clips, K = 20, no figures, no per-sequence files.
FAST = ["experiment=quick", "analysis.figures=false", "outputs.sequences=false"]
JOBLIB = ["hydra/launcher=joblib"]
BLAS_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


@dataclass
class SweepRun:
    returncode: int
    stdout: str
    stderr: str
    pid: int                # of the command, the process that launched the jobs


def run_sweep(args: list[str], sweep_dir: Path, *, plugins: str = "",
              timeout: float = 300) -> SweepRun:
    """``python -m bayesmotion -m ARGS hydra.sweep.dir=SWEEP_DIR`` in a clean environment
    (no BLAS thread variables, so the launcher's own choice is what is seen)."""
    env = {key: value for key, value in os.environ.items()
           if key not in BLAS_VARS and key != "HYDRA_FULL_ERROR"}
    if plugins:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(HELPER_PLUGINS), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        env["BAYESMOTION_PLUGINS"] = plugins
    command = [sys.executable, "-m", "bayesmotion", "-m", *args,
               f"hydra.sweep.dir={sweep_dir}"]
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env=env, cwd=sweep_dir.parent) as process:
        try:
            stdout, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            raise
    return SweepRun(process.returncode, stdout, stderr, process.pid)


def collect_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["bayesmotion"])
    code = main(["collect", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def assert_row_matches_results(row: dict[str, str], results: dict) -> None:
    """Every metric and timing cell is exactly the number in results.json, and every
    number of results.json's metrics (estimator level) and timings has its cell."""
    expected = {f"{estimator}.{key}": value
                for estimator, values in results["metrics"].items()
                for key, value in values.items() if not isinstance(value, dict)}
    expected.update({f"timings.{key}": value for key, value in results["timings"].items()})
    expected.update({f"tracks.{key}": value
                     for key, value in results.get("track_metrics", {}).items()})
    for column, value in expected.items():
        assert float(row[column]) == value, column
    for column, cell in row.items():
        if column.startswith(("timings.", "tracks.")) or column.split(".", 1)[0] in {
                "bayes", "likelihood_only", "mixture_mean"}:
            assert column in expected or cell == "", column


def test_joblib_sweep_runs_its_jobs_in_parallel_and_collects(tmp_path, monkeypatch, capsys):
    sweep = tmp_path / "sweep"
    done = run_sweep(JOBLIB + FAST + ["prior=pca_gaussian,gmm", "solver=closed_form,scipy"],
                     sweep)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    # joblib's default n_jobs=-1: one loky worker process per core.
    assert "Joblib.Parallel(n_jobs=-1" in output and "launching 4 jobs" in output, output
    assert (sweep / "multirun.yaml").is_file()
    combos = list(product(["pca_gaussian", "gmm"], ["closed_form", "scipy"]))
    for num, (prior, solver) in enumerate(combos):
        job = sweep / str(num)
        for name in ("results.json", "prior.npz", "estimates.npz", "report.md"):
            assert (job / name).is_file(), (job, name)
        assert not (job / sweeps.FAILURE_FILE).exists()
        overrides = OmegaConf.to_container(OmegaConf.load(job / ".hydra" / "overrides.yaml"))
        assert f"prior={prior}" in overrides and f"solver={solver}" in overrides
        results = json.loads((job / "results.json").read_text())
        assert results["plugins"]["prior"] == prior and results["plugins"]["solver"] == solver
        # Each job ran in a process of its own, not in the command's. No oversubscription:
        # loky gave each worker max(cores // n_jobs, 1) BLAS threads, and n_jobs=-1 means
        # n_jobs = cores, so one thread per job (the job's process inherits the worker's).
        log_text = (job / "run.log").read_text()
        line = re.search(r"job \d+: BLAS threads (.*) on (\d+) CPUs \(process (\d+)\)",
                         log_text)
        assert line, log_text
        assert int(line.group(3)) != done.pid
        counts = [int(pair.split("=")[1]) for pair in line.group(1).split(", ")]
        assert counts and all(count == 1 for count in counts), line.group(0)

    code, out, err = collect_cli(monkeypatch, capsys, str(sweep))
    assert code == 0, err
    rows = read_csv(sweep / "summary.csv")
    columns = list(rows[0])
    assert columns[:4] == ["job", "prior", "solver", "status"]
    assert "bayes.mpjpe_depth_aligned_mm" in columns and "timings.total_s" in columns
    assert columns.index("bayes.mpjpe_depth_aligned_mm") < columns.index("timings.fit_s")
    assert "experiment" not in columns          # the same in every job: not a column
    for num, ((prior, solver), row) in enumerate(zip(combos, rows)):
        assert (row["job"], row["prior"], row["solver"], row["status"]) == (
            str(num), prior, solver, "ok")
        assert_row_matches_results(row, json.loads((sweep / str(num) / "results.json")
                                                   .read_text()))
    assert rows[1]["likelihood_only.mpjpe_mm"] == ""   # scipy reports no likelihood-only
    lines = out.splitlines()
    assert lines[0].startswith("overrides of every job: experiment=quick")
    header = next(line for line in lines if line.startswith("| job |"))
    assert header.split(" | ")[:4] == ["| job", "prior", "solver", "status"]
    assert sum(1 for line in lines if re.match(r"\| \d \| ", line)) == 4
    assert "4 jobs, 0 failed" in err


def test_a_failing_job_does_not_stop_the_sweep(tmp_path, monkeypatch, capsys):
    """K=5000 is more than the quick experiment's data allow: that job fails with the
    user's error, the other runs; the command names the failed job and exits 1."""
    sweep = tmp_path / "sweep"
    done = run_sweep(JOBLIB + FAST + ["prior.n_components=5,5000"], sweep)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    assert "1 job(s) of the sweep" in done.stderr
    assert re.search(r"\n  1 \(.*prior\.n_components=5000\): config key "
                     r"'prior\.n_components': K=5000", done.stderr), done.stderr
    assert (sweep / "0" / "results.json").is_file()
    assert not (sweep / "0" / sweeps.FAILURE_FILE).exists()
    failed = sweep / "1"
    assert not (failed / "results.json").exists()
    record = json.loads((failed / sweeps.FAILURE_FILE).read_text())
    assert record["status"] == "failed"
    assert record["error_type"] == "bayesmotion.errors.ConfigError"
    assert record["user_error"] is True and "traceback" not in record
    assert "prior.n_components=5000" in record["overrides"] and record["job"] == 1
    assert "K=5000 is more than the training data allows" in record["error"]
    # The failure record is all that is left of the job: its log's end is inside it.
    assert [p.name for p in failed.iterdir()] == [sweeps.FAILURE_FILE]
    log_lines = [line for line in record["log_tail"] if "job 1 failed" in line]
    assert len(log_lines) == 1 and "ConfigError" in log_lines[0]

    code, out, err = collect_cli(monkeypatch, capsys, str(sweep), "--output",
                                 str(tmp_path / "table.csv"))
    assert code == 0, err
    rows = read_csv(tmp_path / "table.csv")
    assert [row["prior.n_components"] for row in rows] == ["5", "5000"]
    assert rows[0]["status"] == "ok"
    assert rows[1]["status"] == f"failed: {record['error']}"
    assert rows[1]["bayes.mpjpe_depth_aligned_mm"] == ""
    assert_row_matches_results(rows[0], json.loads((sweep / "0" / "results.json")
                                                   .read_text()))
    assert "| 1 | 5000 | failed: config key 'prior.n_components'" in out
    assert "2 jobs, 1 failed" in err
    # The table may replace a table it wrote, never a run's record or somebody's file.
    job_record = (sweep / "0" / "results.json").read_bytes()
    (tmp_path / "notes.csv").write_text("my,own\n")
    for target, why in ((sweep / "0" / "results.json", "the name of a run's own record"),
                        (tmp_path / "notes.csv", "is not a table bayesmotion collect wrote")):
        with pytest.raises(SystemExit) as refused:
            collect_cli(monkeypatch, capsys, str(sweep), "-o", str(target))
        assert refused.value.code == 2 and why in capsys.readouterr().err
    assert (sweep / "0" / "results.json").read_bytes() == job_record
    assert (tmp_path / "notes.csv").read_text() == "my,own\n"
    assert collect_cli(monkeypatch, capsys, str(sweep), "-o", str(tmp_path / "table.csv"))[0] == 0


def test_a_bug_in_one_job_is_recorded_with_its_traceback(tmp_path):
    """Hydra's default (sequential) launcher, and an exception that is not the user's:
    recorded with its traceback; rerun into the same folder, the fixed job clears it."""
    sweep = tmp_path / "sweep"
    done = run_sweep(FAST + ["solver=closed_form,crashing"], sweep, plugins="crashing_solver")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "RuntimeError: a deliberate bug in the crashing solver" in done.stderr
    assert (sweep / "0" / "results.json").is_file()
    record = json.loads((sweep / "1" / sweeps.FAILURE_FILE).read_text())
    assert record["error_type"] == "builtins.RuntimeError" and record["user_error"] is False
    assert "crashing_solver.py" in record["traceback"]

    again = run_sweep(FAST + ["seed=0,1"], sweep)
    assert again.returncode == 0, again.stdout + again.stderr
    assert not (sweep / "1" / sweeps.FAILURE_FILE).exists()
    assert (sweep / "1" / "results.json").is_file()


def test_a_job_whose_process_is_killed_is_recorded_and_the_others_finish(tmp_path, monkeypatch,
                                                                         capsys):
    """The middle job's process dies by SIGKILL (as the kernel's out-of-memory killer ends
    a process) in the joblib launcher's workers: the other two finish, the killed one
    leaves a failure record saying so, and the command exits 1 naming it."""
    sweep = tmp_path / "sweep"
    done = run_sweep(JOBLIB + FAST + ["solver=closed_form,killed,scipy"], sweep,
                     plugins="killed_solver")
    output = done.stdout + done.stderr
    assert done.returncode == 1, output
    assert "Traceback" not in output, output
    for num in (0, 2):
        assert (sweep / str(num) / "results.json").is_file(), output
    killed = sweep / "1"
    assert [p.name for p in killed.iterdir()] == [sweeps.FAILURE_FILE]
    record = json.loads((killed / sweeps.FAILURE_FILE).read_text())
    assert record["status"] == "killed" and "SIGKILL" in record["error"]
    assert "solver=killed" in record["overrides"] and record["job"] == 1
    # The job's own log up to its death is kept in the record.
    assert any("deepmimic: 4 clips" in line for line in record["log_tail"]), record["log_tail"]
    assert re.search(r"\n  1 \(.*solver=killed\): the job's process was killed by SIGKILL",
                     done.stderr), done.stderr
    code, out, _ = collect_cli(monkeypatch, capsys, str(sweep))
    assert code == 0
    assert "| 1 | killed | failed (killed): the job's process was killed by SIGKILL" in out


def test_a_sweep_into_a_job_folder_another_run_holds_stops_in_one_line(tmp_path):
    """A second sweep into the folder of one still running must not touch that run's job
    folders: the jobs whose folder is free run, the command names the others in one line
    and exits 2."""
    from bayesmotion.outputs.run_directory import RunDirectory

    sweep = tmp_path / "sweep"
    holder = RunDirectory(sweep / "0")
    holder.acquire()
    try:
        done = run_sweep(FAST + ["seed=0,1"], sweep)
        assert sorted(p.name for p in (sweep / "0").iterdir()) == [".bayesmotion-lock"]
    finally:
        holder.release()
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines == [f"bayesmotion: error: job folder(s) 0 of {sweep} are in use by another "
                     f"run; this sweep left them alone (wait for that run, or choose another "
                     f"hydra.sweep.dir)"], done.stderr
    assert (sweep / "1" / "results.json").is_file()


def test_failures_of_an_earlier_sweep_into_the_same_folder_are_not_reported(tmp_path):
    old, new = tmp_path / "5", tmp_path / "1"
    for job in (old, new):
        write_json(job / sweeps.FAILURE_FILE, failure_record(
            ValueError("bad"), overrides=[f"seed={job.name}"], job=int(job.name)))
    an_hour_ago = time.time() - 3600
    os.utime(old / sweeps.FAILURE_FILE, (an_hour_ago, an_hour_ago))
    callback = sweeps.SweepFailures()
    callback.started = time.time() - 60
    callback.on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    outcome = sweeps.last_outcome
    assert [f.job_dir.name for f in outcome.failed] == ["1"]
    assert outcome.failed[0].describe(tmp_path) == "1 (seed=1): ValueError: bad"
    callback.on_multirun_start(OmegaConf.create({}))
    assert sweeps.last_outcome is None


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from bayesmotion.config.schema import store_schema
    from bayesmotion.plugin_manager import discover

    store_schema()
    discover(os.environ).store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        return compose("config", overrides=overrides, return_hydra_config=True)


def test_the_joblib_launcher_and_the_failure_callback_compose():
    cfg = _compose(JOBLIB + ["hydra.launcher.n_jobs=3"] + FAST)
    assert cfg.hydra.launcher._target_.endswith("JoblibLauncher")
    assert cfg.hydra.launcher.n_jobs == 3
    assert cfg.hydra.callbacks.sweep_failures._target_ == \
        "bayesmotion.pipeline.sweeps.SweepFailures"


def test_the_ray_launcher_preset_composes_with_our_config():
    import hydra_plugins.hydra_ray_launcher  # noqa: F401  (the test extra installs it)
    cfg = _compose(["hydra/launcher=ray", "hydra.launcher.ray.init.address=ray://head:10001",
                    "+hydra.launcher.ray.remote.num_cpus=2"] + FAST)
    assert cfg.hydra.launcher._target_ == (
        "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher")
    assert cfg.hydra.launcher.ray.init.address == "ray://head:10001"
    assert cfg.hydra.launcher.ray.remote.num_cpus == 2
    assert cfg.prior.n_components == 20            # our own config composed alongside


@pytest.mark.slow
def test_a_local_ray_sweep(tmp_path):
    """Two tiny jobs on a Ray instance started for the sweep (about 20 s on 2 cores)."""
    import hydra_plugins.hydra_ray_launcher  # noqa: F401  (the test extra installs it)
    sweep = tmp_path / "sweep"
    done = run_sweep(["hydra/launcher=ray", "+hydra.launcher.ray.init.num_cpus=2",
                      "+hydra.launcher.ray.init.include_dashboard=false"]
                     + FAST + ["prior.n_components=5,5000"], sweep, timeout=180)
    assert done.returncode == 1, done.stdout + done.stderr
    assert (sweep / "0" / "results.json").is_file()
    assert json.loads((sweep / "1" / sweeps.FAILURE_FILE).read_text())["user_error"] is True
    assert "1 job(s) of the sweep" in done.stderr


def test_the_launchers_thread_count_is_applied_to_a_blas_library_already_started(
        monkeypatch):
    """As in a reused Ray worker: numpy's BLAS started with more threads than the
    launcher's variable, set later, allows."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2):
        monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
        if max(sweeps.blas_threads().values(), default=0) < 2:
            pytest.skip("this numpy's BLAS runs one thread only")
        sweeps.apply_launcher_threads(0)
        assert all(count == 1 for count in sweeps.blas_threads().values())
