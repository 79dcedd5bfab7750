"""``bayesmotion collect``: the table of a sweep, and one clear line for what is not one.

The sweeps here are folders laid out as Hydra and the runner leave them (multirun.yaml,
each job's .hydra/overrides.yaml and results.json or failure.json), so every case runs in
milliseconds; tests/test_sweeps.py collects real sweeps.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from bayesmotion.cli.collect import collect, markdown_table
from bayesmotion.cli.main import main
from bayesmotion.errors import DataError


def results(bayes: float, total: float) -> dict:
    return {"schema_version": 1,
            "metrics": {"bayes": {"mpjpe_mm": bayes * 3, "mpjpe_depth_aligned_mm": bayes,
                                  "per_sequence": {"walk": {"mpjpe_mm": 1.0}}}},
            "track_metrics": {"mpjpe_mm": bayes * 2, "frames": 40},
            "timings": {"fit_s": total / 2, "total_s": total, "segments_solved": 17}}


def make_job(sweep: Path, name: str, overrides: list[str], *, results_data: dict | None = None,
             failure: dict | None = None) -> Path:
    job = sweep / name
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    if results_data is not None:
        (job / "results.json").write_text(json.dumps(results_data))
    if failure is not None:
        (job / "failure.json").write_text(json.dumps(failure))
    return job


@pytest.fixture
def sweep(tmp_path) -> Path:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    return sweep


def run_collect(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["bayesmotion"])
    code = main(["collect", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_swept_keys_become_columns_and_jobs_sort_by_number(sweep, monkeypatch, capsys):
    for num in (0, 1, 2, 10):
        make_job(sweep, str(num), ["experiment=quick", f"seed={num}", "prior=gmm"],
                 results_data=results(100.0 + num, 0.5 + num))
    make_job(sweep, "11", ["experiment=quick", "seed=11", "prior=gmm"],
             failure={"status": "failed", "error": "config key 'x': bad | worse\nsecond line"})
    make_job(sweep, "12", ["experiment=quick", "seed=12", "prior=gmm"])     # killed
    code, out, err = run_collect(monkeypatch, capsys, str(sweep))
    assert code == 0, err
    with open(sweep / "summary.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == ["job", "seed", "status", "bayes.mpjpe_mm",
                             "bayes.mpjpe_depth_aligned_mm", "tracks.mpjpe_mm",
                             "tracks.frames", "timings.fit_s", "timings.total_s",
                             "timings.segments_solved"]
    assert [row["job"] for row in rows] == ["0", "1", "2", "10", "11", "12"]
    assert float(rows[3]["bayes.mpjpe_depth_aligned_mm"]) == 110.0
    assert float(rows[3]["timings.total_s"]) == 10.5
    assert float(rows[3]["tracks.mpjpe_mm"]) == 220.0 and rows[3]["tracks.frames"] == "40"
    assert rows[4]["status"] == "failed: config key 'x': bad | worse second line"
    assert rows[4]["timings.total_s"] == ""
    assert rows[5]["status"].startswith("missing: no results.json or failure.json")
    assert out.splitlines()[0] == "overrides of every job: experiment=quick prior=gmm"
    assert "| 11 | 11 | failed: config key 'x': bad \\| worse second line |" in out
    assert "6 jobs, 1 failed" in err


def test_exact_numbers_in_the_csv_rounded_ones_in_markdown(sweep):
    value = 305.41438947041627
    make_job(sweep, "0", ["seed=0"], results_data=results(value, 1.0))
    make_job(sweep, "1", ["seed=1"], results_data=results(1 / 3, 1.0))
    table = collect(sweep)
    assert table.rows[0]["bayes.mpjpe_depth_aligned_mm"] == value
    assert "| 0 | 0 | ok | 916.24 | 305.41 |" in markdown_table(table)


def test_a_failure_record_wins_over_an_older_results_file(sweep):
    make_job(sweep, "0", ["seed=0"], results_data=results(1.0, 1.0))
    make_job(sweep, "1", ["seed=1"], results_data=results(1.0, 1.0),
             failure={"status": "failed", "error": "boom"})
    assert [row["status"] for row in collect(sweep).rows] == ["ok", "failed: boom"]


def test_a_job_that_differs_by_a_missing_override_shows_it_empty(sweep):
    make_job(sweep, "0", ["seed=0"], results_data=results(1.0, 1.0))
    make_job(sweep, "1", ["seed=0", "+solver.tolerance=1e-6"], results_data=results(1.0, 1.0))
    table = collect(sweep)
    assert table.swept == ["+solver.tolerance"] and table.constant == ["seed=0"]
    assert [row["+solver.tolerance"] for row in table.rows] == [None, "1e-6"]


def test_output_goes_where_asked_and_is_written_atomically(sweep, tmp_path, monkeypatch,
                                                           capsys):
    make_job(sweep, "0", ["seed=0"], results_data=results(1.0, 1.0))
    target = tmp_path / "tables" / "mine.csv"
    code, _, err = run_collect(monkeypatch, capsys, str(sweep), "--output", str(target))
    assert code == 0, err
    assert target.read_text().startswith("job,status,bayes.mpjpe_mm")
    assert not (sweep / "summary.csv").exists()
    assert [p.name for p in target.parent.iterdir()] == ["mine.csv"]   # no temporary left


@pytest.mark.parametrize("case, fragments", [
    ("missing", ["no such directory"]),
    ("file", ["not a directory"]),
    ("run_dir", ["a single run's directory (no multirun.yaml)"]),
    ("plain_dir", ["not a sweep directory (no multirun.yaml)"]),
    ("no_jobs", ["a sweep directory with no job directories"]),
    ("corrupt_results", ["3/results.json, line 1: not valid JSON"]),
    ("not_results", ["3/results.json: not a bayesmotion results.json (no schema_version)"]),
    ("array_results", ["3/results.json: expected a JSON object, found list"]),
    ("corrupt_failure", ["3/failure.json, line 1: not valid JSON"]),
    ("corrupt_overrides", ["3/.hydra/overrides.yaml: expected a list of overrides"]),
])
def test_bad_input_is_one_clear_line(case, fragments, sweep, tmp_path, monkeypatch, capsys):
    target = sweep
    if case == "missing":
        target = tmp_path / "nowhere"
    elif case == "file":
        target = sweep / "multirun.yaml"
    elif case in ("run_dir", "plain_dir"):
        target = tmp_path / case
        target.mkdir()
        if case == "run_dir":
            make_job(tmp_path, f"{case}/inner", ["seed=0"])
            target = target / "inner"
    elif case != "no_jobs":
        make_job(sweep, "0", ["seed=0"], results_data=results(1.0, 1.0))
        job = make_job(sweep, "3", ["seed=3"])
        if case == "corrupt_results":
            (job / "results.json").write_text('{"schema_version": 1, "metrics": {')
        elif case == "not_results":
            (job / "results.json").write_text('{"metrics": {}}')
        elif case == "array_results":
            (job / "results.json").write_text("[1, 2]")
        elif case == "corrupt_failure":
            (job / "failure.json").write_text("{not json")
        elif case == "corrupt_overrides":
            (job / ".hydra" / "overrides.yaml").write_text("seed: 3\n")
    code, out, err = run_collect(monkeypatch, capsys, str(target))
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("bayesmotion collect: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    assert not (sweep / "summary.csv").exists()
    with pytest.raises(DataError):
        collect(target)


def test_the_jobs_an_earlier_sweep_left_in_the_folder_are_left_out_and_said(
        sweep, monkeypatch, capsys):
    import os
    import time

    for num in (0, 1, 2, 3):       # the first sweep: four jobs, the last one failed
        make_job(sweep, str(num), ["experiment=quick", f"seed={num}"],
                 **({"failure": {"error": "bad", "status": "failed"}} if num == 3 else
                    {"results_data": results(100.0 + num, 1.0)}))
    an_hour_ago = time.time() - 3600
    for job in sweep.iterdir():
        for record in job.glob("*.json"):
            os.utime(record, (an_hour_ago, an_hour_ago))
    with pytest.raises(DataError, match="every job folder is older than the sweep's "
                                        "multirun.yaml"):
        collect(sweep)
    for num in (0, 1):             # the second sweep into the folder: two jobs, both fine
        (sweep / str(num) / "results.json").write_text(json.dumps(results(50.0 + num, 1.0)))
    table = collect(sweep)
    assert [row["job"] for row in table.rows] == ["0", "1"] and table.n_failed == 0
    assert [row["bayes.mpjpe_depth_aligned_mm"] for row in table.rows] == [50.0, 51.0]
    assert table.earlier == ["2", "3"]
    code, _, err = run_collect(monkeypatch, capsys, str(sweep))
    assert code == 0 and "2 jobs, 0 failed; left out 2 job folder(s) of an earlier sweep " \
        "into this folder (2, 3)" in err
