"""Every fault a hostile user can cause at the command line (issue 11), as a user meets it:
the exit status, the one line on stderr, and the run directory afterwards: nothing new
(no figure, array or temporary file of the failed run) and nothing stale (nothing of the
finished run the folder held before).

Each case reruns into a copy of one finished run's directory, so "nothing stale" is
tested every time: after a failure the folder holds ``failure.json`` alone; after a
refusal that must not touch the folder (a second writer, a folder of someone else's
files, a config Hydra refuses), it is exactly as it was.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from conftest import HELPER_PLUGINS

NO_FIGURES = ["analysis.figures=false"]
FAST = ["experiment=quick", *NO_FIGURES]
BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: FRAME_TIME
0 0 0 0 0 0 0 0 0
1 0 0 0 0 0 10 0 0
"""


def environment(plugins: str = "") -> dict[str, str]:
    env = dict(os.environ)
    env.pop("HYDRA_FULL_ERROR", None)
    if plugins:
        env["PYTHONPATH"] = os.pathsep.join([str(HELPER_PLUGINS), env.get("PYTHONPATH", "")])
        env["BAYESMOTION_PLUGINS"] = plugins
    return env


def bayesmotion(args: list[str], *, cwd: Path, plugins: str = "",
                limits: dict[int, int] | None = None, module: str = "bayesmotion",
                timeout: float = 300) -> subprocess.CompletedProcess:
    def limit() -> None:
        for kind, value in (limits or {}).items():
            resource.setrlimit(kind, (value, value))

    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True,
                          text=True, env=environment(plugins), cwd=cwd, timeout=timeout,
                          preexec_fn=limit if limits else None)


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every entry under ``folder`` with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """One finished quick run, copied into each case's run directory."""
    folder = tmp_path_factory.mktemp("finished") / "run"
    done = bayesmotion(FAST + [f"hydra.run.dir={folder}"], cwd=folder.parent)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (folder / "results.json").is_file() and (folder / "prior.npz").is_file()
    return folder


# -- the inputs the cases are made of ------------------------------------------------------

def bvh_file(tmp: Path, frame_time: str = "0.05") -> Path:
    path = tmp / "two_frames.bvh"
    path.write_text(BVH.replace("FRAME_TIME", frame_time))
    return path


def observations_like(finished: Path) -> np.ndarray:
    with np.load(finished / "estimates.npz") as saved:
        return saved["observations"].copy()


def fifo(tmp: Path, name: str) -> Path:
    path = tmp / name
    os.mkfifo(path)
    return path


def springs_json(tmp: Path, body: str) -> Path:
    path = tmp / "springs.json"
    path.write_text(body)
    return path


def extreme_gif(tmp: Path) -> Path:
    """Two frames shown 10 ms and 655.35 s (GIF's longest delay): at a constant rate that
    is 65,536 frames, tens of GB as float64 frames before the cap."""
    from PIL import Image

    path = tmp / "extreme.gif"
    frames = [Image.new("L", (400, 400), 0), Image.new("L", (400, 400), 255)]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=[10, 655350],
                   loop=0)
    assert path.stat().st_size < 2000
    return path


def all_gaps_c3d(tmp: Path) -> Path:
    from bayesmotion.outputs.track_export import write_markers

    path = tmp / "gaps.c3d"
    write_markers(path, np.full((30, 3, 3), np.nan), ["a", "b", "c"], 20.0)
    return path


SPRINGS = ["+observation@observations.springs=springs"]


@dataclass
class Fault:
    """One fault: the overrides (``{tmp}`` and ``{run}`` are filled in, after ``make``
    has made the case's files in ``tmp``), the fragment of the one error line, the exit
    status, what the run directory must be afterwards (``failure``: failure.json alone,
    with ``status``; ``untouched``: as before; ``absent``: never made)."""

    id: str
    args: list[str]
    message: str
    returncode: int = 2
    after: str = "failure"
    status: str = "failed"
    plugins: str = ""
    make: Callable[[Path, Path], None] | None = None
    limits: dict[int, int] = field(default_factory=dict)
    run_dir: str = "{run}"
    base: list[str] = field(default_factory=lambda: list(FAST))


def _npy_as_npz(tmp: Path, finished: Path) -> None:
    with open(tmp / "observations.npz", "wb") as stream:
        np.save(stream, observations_like(finished))


def _truncated_npz(tmp: Path, finished: Path) -> None:
    np.savez(tmp / "whole.npz", observations=observations_like(finished))
    data = (tmp / "whole.npz").read_bytes()
    (tmp / "observations.npz").write_bytes(data[:len(data) // 2])


def _huge_observations(tmp: Path, finished: Path) -> None:
    values = observations_like(finished)
    values[3] = 1e300
    np.savez(tmp / "observations.npz", observations=values)


def _nan_observations(tmp: Path, finished: Path) -> None:
    values = observations_like(finished)
    values[1, 7] = np.nan
    np.savez(tmp / "observations.npz", observations=values)


def _a_file_in_the_way(tmp: Path, finished: Path) -> None:
    (tmp / "a_file").write_text("not a folder")


FAULTS = [
    # A config that is checked once the run has its folder: the failure record remains.
    Fault("k_beyond_the_data", ["prior.n_components=5000"], "K=5000 is more than the training"),
    Fault("plus_key_typo", ["+prior.n_componets=30"],
          "config key 'prior.n_componets': no such key in the options of prior "
          "'pca_gaussian'; did you mean prior.n_components?"),
    Fault("plus_key_typo_top_level", ["+segments.lenght=4"],
          "config key 'segments.lenght': no such key in 'segments'; did you mean "
          "segments.length?"),
    Fault("fps_infinite", ["fps=inf"], "config key 'fps': must be a finite number, got inf"),
    Fault("fps_huge", ["fps=1e7"], "config key 'fps': must be in (0, 1000], got 10000000.0"),
    Fault("seed_negative", ["seed=-1"], "config key 'seed': must be in [0, "),
    Fault("azimuth_nan", ["observation.azimuth_deg=nan"],
          "config key 'observation.azimuth_deg': must be a finite number, got nan"),
    Fault("trim_nan", ["source=bvh", "source.paths=[{tmp}/two_frames.bvh]",
                       "source.trim_start_s=nan"],
          "config key 'source.trim_start_s': must be a finite number",
          make=lambda tmp, finished: bvh_file(tmp), base=NO_FIGURES),
    Fault("springs_std_tiny", SPRINGS + ["observations.springs.every_n_frames=5",
                                         "observations.springs.std=1e-300"],
          "config key 'observations.springs.std': must be in [1e-09, 1e+06], got 1e-300"),
    Fault("a_thousand_starts",
          ["solver=scipy", "solver.starts=[" + ",".join(["closed_form"] * 1000) + "]"],
          "config key 'solver.starts': holds 1000 items, more than the 16 it may hold"),
    Fault("video_width_huge", ["video.width=1000000"],
          "config key 'video.width': must be in [16, 4096], got 1000000"),
    # Metrics and exporters are plugins named in lists: checked before any work.
    Fault("unknown_metric", ["metrics=[mpjpe,pck]"],
          "config key 'metrics': unknown metric plugin 'pck'; available metric plugins: "
          "acceleration_error, mpjpe, mpjpe_depth_aligned, mpjpe_root_aligned, mpjve, "
          "n_mpjpe, pa_mpjpe"),
    Fault("no_metric", ["metrics=[]"], "config key 'metrics': name at least one metric"),
    Fault("metric_twice", ["metrics=[mpjpe,mpjpe]"],
          "config key 'metrics': names mpjpe more than once"),
    Fault("unknown_format", ["outputs.formats=[npz,fbx]"],
          "config key 'outputs.formats': unknown exporter plugin 'fbx'; available exporter "
          "plugins: bvh, c3d, csv, npz, trc"),
    Fault("bvh_without_a_fitted_figure", ["outputs.formats=[bvh]"],
          "config key 'outputs.formats': exporter 'bvh' writes the fitted figure: set "
          "outputs.figure_fit=true, or leave 'bvh' out"),
    Fault("format_option_typo", ["outputs.formats=[npz,bvh]", "outputs.figure_fit=true",
                                 "+outputs.format_options.bvh.scle=1"],
          "config key 'outputs.format_options.bvh.scle': no such key in the options of "
          "exporter 'bvh'; did you mean outputs.format_options.bvh.scale?"),
    Fault("format_option_out_of_range", ["outputs.formats=[npz,bvh]",
                                         "outputs.figure_fit=true",
                                         "+outputs.format_options.bvh.scale=0"],
          "config key 'outputs.format_options.bvh.scale': must be in (0, 1000], got 0"),
    Fault("options_for_an_unselected_format", ["+outputs.format_options.bvh.scale=1"],
          "config key 'outputs.format_options.bvh': options for exporter 'bvh', which "
          "outputs.formats does not name (npz, csv, c3d)"),
    # Hydra refuses these while composing the config: no run starts, nothing is touched.
    Fault("key_typo", ["prior.n_componets=30"],
          "config key 'prior.n_componets': no such key in 'prior'; did you mean "
          "prior.n_components?", after="untouched"),
    Fault("unknown_option", ["prior=gmmm"],
          "config key 'prior': no option 'gmmm'; did you mean prior=gmm? (available: "
          "bone_directions, gmm, pca_gaussian)", after="untouched"),
    Fault("value_of_the_wrong_type", ["fps=fast"], "config key 'fps': Value 'fast'",
          after="untouched"),
    Fault("bad_override_syntax", ["prior.n_components=[1,"], "cannot be parsed as an override",
          after="untouched"),
    Fault("override_nested_deep", ["split.test=" + "[" * 3000 + "]" * 3000],
          "config key 'overrides': nested too deeply to parse", after="untouched"),
    # Input files.
    Fault("npy_renamed_npz", ["observations_file={tmp}/observations.npz"],
          "observations.npz: is a single .npy array, not an .npz archive", make=_npy_as_npz),
    Fault("truncated_npz", ["observations_file={tmp}/observations.npz"],
          "observations.npz: is not an .npz archive", make=_truncated_npz),
    Fault("fifo_observations", ["observations_file={tmp}/observations.npz"],
          "observations.npz: is a FIFO, not a regular observations file",
          make=lambda tmp, finished: fifo(tmp, "observations.npz")),
    Fault("nan_observations", ["observations_file={tmp}/observations.npz"],
          "1 observed value(s) are NaN or infinite (first at segment 1, row 7)",
          make=_nan_observations),
    Fault("observations_of_1e300", ["observations_file={tmp}/observations.npz"],
          "the metrics of estimate 'bayes' are not finite (mpjpe_depth_aligned_mm): the "
          "estimates reach ",
          make=_huge_observations),
    Fault("springs_fifo", SPRINGS + ["observations.springs.path={tmp}/springs.csv"],
          "springs.csv: is a FIFO, not a regular springs file",
          make=lambda tmp, finished: fifo(tmp, "springs.csv")),
    Fault("springs_json_beyond_float", SPRINGS + ["observations.springs.path={tmp}/springs.json"],
          "springs.json, line 2: the number 1e400 is beyond the range of floats",
          make=lambda tmp, finished: springs_json(
              tmp, '[{"sequence": "walk", "frame": 0, "marker": "head",\n"x": 1e400, '
                   '"z": 0}]')),
    Fault("springs_json_nested_deep", SPRINGS + ["observations.springs.path={tmp}/springs.json"],
          "springs.json: nested too deeply to read",
          make=lambda tmp, finished: springs_json(tmp, "[" * 100_000 + "]" * 100_000)),
    Fault("source_all_gaps", ["source=c3d", "source.paths=[{tmp}/gaps.c3d]"],
          "gaps.c3d: every marker is missing in every frame",
          make=lambda tmp, finished: all_gaps_c3d(tmp), base=NO_FIGURES),
    Fault("resampled_frames_beyond_the_cap", ["source=bvh", "source.paths=[{tmp}/two_frames.bvh]"],
          "two_frames.bvh: 2 frames at 1e-05 fps would become 2e+06 frames at 20 fps",
          make=lambda tmp, finished: bvh_file(tmp, "100000"), base=NO_FIGURES),
    Fault("gif_with_extreme_delays", ["experiment=video", "video.path={tmp}/extreme.gif",
                                      "video.max_gigabytes=0.5"],
          "extreme.gif: 10000 frames of 400x400 pixels would need 11.9 GiB as float64, more "
          "than the 0.5 GiB allowed (video.max_gigabytes)",
          make=lambda tmp, finished: extreme_gif(tmp),
          limits={resource.RLIMIT_AS: 6 << 30}),
    # Plugins whose numbers go wrong: named, and nothing is written.
    Fault("solver_returns_nan", ["solver=nan_solver"],
          "solver 'nan_solver': coeffs: NaN or infinite values for 5 of 6 segments (first: "
          "sequence 'jump', frame 5", plugins="nan_solver"),
    Fault("prior_fits_nan", ["prior=nan_prior"],
          "prior 'nan_prior' fitted for fold 1: mean_: 540 of 540 values are NaN",
          plugins="nan_prior"),
    # The machine: a full disk (writes beyond a size limit fail as they would on one), a
    # run folder that cannot be made, a second writer, somebody else's folder.
    Fault("full_disk", [], "prior.npz: File too large",
          limits={resource.RLIMIT_FSIZE: 100_000}),
    Fault("unwritable_run_dir", [], "a_file/run: Not a directory: a folder on the way is a "
                                    "file; choose another hydra.run.dir", after="absent",
          make=_a_file_in_the_way, run_dir="{tmp}/a_file/run"),
    Fault("second_writer", [], "is in use by another run", after="untouched"),
    Fault("somebody_elses_folder", [], "holds files that are not a bayesmotion run "
                                       "(notes.txt)", after="untouched"),
]


@pytest.mark.parametrize("fault", FAULTS, ids=[f.id for f in FAULTS])
def test_a_fault_is_one_line_and_leaves_only_its_record(fault, finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    if fault.id == "somebody_elses_folder":
        shutil.rmtree(run)
        run.mkdir()
        (run / "notes.txt").write_text("my notes")
    if fault.make is not None:
        fault.make(tmp_path, finished_run)
    run_dir = Path(fault.run_dir.format(run=run, tmp=tmp_path))
    args = [a.format(tmp=tmp_path, run=run) for a in fault.args]
    before = snapshot(run)
    holder = None
    if fault.id == "second_writer":
        from bayesmotion.outputs.run_directory import RunDirectory

        holder = RunDirectory(run)
        holder.acquire()
        before = snapshot(run)
    try:
        done = bayesmotion(fault.base + args + [f"hydra.run.dir={run_dir}"], cwd=tmp_path,
                           plugins=fault.plugins, limits=fault.limits)
    finally:
        if holder is not None:
            holder.release()
            before.pop(".bayesmotion-lock")
    output = done.stdout + done.stderr
    assert done.returncode == fault.returncode, output
    assert "Traceback" not in output, output
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("bayesmotion: error: "), lines
    assert fault.message in lines[0], lines[0]
    if fault.after == "untouched":
        assert snapshot(run) == before
    elif fault.after == "absent":
        assert not run_dir.exists()
        assert snapshot(run) == before
    else:
        assert [p.name for p in run.iterdir()] == ["failure.json"], output
        record = json.loads((run / "failure.json").read_text())
        assert record["status"] == fault.status
        assert record["error"] in lines[0]
        assert record["user_error"] is True and "traceback" not in record


def start_a_slow_run(run: Path, tmp_path: Path, output: int) -> subprocess.Popen:
    """A run into ``run`` whose solver takes a minute, once it is inside that solver."""
    started = tmp_path / "started"
    env = environment("slow_solver")
    env["BAYESMOTION_TEST_STARTED"] = str(started)
    process = subprocess.Popen([sys.executable, "-m", "bayesmotion", *FAST, "solver=slow",
                                f"hydra.run.dir={run}"], env=env, cwd=tmp_path,
                               stdout=output, stderr=output, text=True)
    deadline = time.monotonic() + 120
    while not started.exists():
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.05)
    return process


@pytest.mark.parametrize("stop, returncode, status, line", [
    (signal.SIGINT, 130, "interrupted", "bayesmotion: error: interrupted"),
    (signal.SIGTERM, 143, "terminated", "bayesmotion: error: terminated"),
])
def test_a_stopped_run_leaves_its_record_alone(stop, returncode, status, line,
                                               finished_run, tmp_path):
    """Ctrl-C or SIGTERM in the middle of the work: the staged files go, the previous run
    goes, the record says how the run ended."""
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    process = start_a_slow_run(run, tmp_path, subprocess.PIPE)
    assert any(p.name.startswith(".bayesmotion-staging-") for p in run.iterdir())
    process.send_signal(stop)
    try:
        stdout, stderr = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        stdout, stderr = process.communicate()
        pytest.fail(f"the run went on for a minute after {stop.name}:\n{stdout}{stderr}")
    assert process.returncode == returncode, stdout + stderr
    assert stderr.strip().splitlines() == [line], stderr
    assert [p.name for p in run.iterdir()] == ["failure.json"]
    assert json.loads((run / "failure.json").read_text())["status"] == status


def test_a_killed_run_leaves_nothing_a_later_run_keeps(finished_run, tmp_path):
    """SIGKILL cannot be caught: the staging folder and the lock file stay; the next run
    into the folder removes them and holds only its own files."""
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    process = start_a_slow_run(run, tmp_path, subprocess.DEVNULL)
    process.kill()
    process.wait(timeout=60)
    left = sorted(p.name for p in run.iterdir() if p.name.startswith(".bayesmotion-"))
    assert left[0] == ".bayesmotion-lock" and left[1].startswith(".bayesmotion-staging-")
    again = bayesmotion(FAST + ["seed=7", f"hydra.run.dir={run}"], cwd=tmp_path)
    assert again.returncode == 0, again.stdout + again.stderr
    assert not [p for p in run.iterdir() if p.name.startswith(".")
                and p.name != ".hydra"], list(run.iterdir())
    assert "seed=7" in (run / ".hydra" / "overrides.yaml").read_text()
    assert json.loads((run / "results.json").read_text())["config"]["seed"] == 7


def test_a_bug_prints_its_traceback_and_where_to_report_it(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    done = bayesmotion(FAST + ["solver=crashing", f"hydra.run.dir={run}"], cwd=tmp_path,
                       plugins="crashing_solver")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "Traceback (most recent call last)" in done.stderr
    assert "RuntimeError: a deliberate bug in the crashing solver" in done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        "bayesmotion: internal error: the error was raised in plugin 'crashing' from "
        "$BAYESMOTION_PLUGINS: please report it to that plugin's authors, with the "
        "command line and the traceback above")
    assert [p.name for p in run.iterdir()] == ["failure.json"]
    record = json.loads((run / "failure.json").read_text())
    assert record["user_error"] is False and "crashing_solver.py" in record["traceback"]


@pytest.mark.parametrize("run_dir", [
    [],                                                  # outputs/DATE/TIME, as a user runs
    ["hydra.run.dir=${bayesmotion.new_dir:outputs/day/time}"],   # the same name for both
])
def test_two_commands_at_once_get_folders_of_their_own(run_dir, tmp_path):
    """The default folder is outputs/DATE/TIME; a second command started within the same
    second gets TIME-2 (the second case forces the same name), and neither sees the
    other's files."""
    commands = [subprocess.Popen([sys.executable, "-m", "bayesmotion", *FAST,
                                  f"seed={seed}", *run_dir], cwd=tmp_path, env=environment(),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                for seed in (1, 2)]
    for command in commands:
        out, err = command.communicate(timeout=300)
        assert command.returncode == 0, out + err
    runs = sorted((tmp_path / "outputs").glob("*/*"))
    if run_dir:
        assert [r.name for r in runs] == ["time", "time-2"]
    seeds = sorted(json.loads((r / "results.json").read_text())["config"]["seed"]
                   for r in runs)
    assert seeds == [1, 2], runs
    for run in runs:
        assert sorted(p.name for p in run.iterdir() if p.is_file()) == [
            "estimates.npz", "prior.npz", "report.md", "results.json", "run.log"]


# -- the other commands: bayesmotion-data and bayesmotion collect -------------------------

@dataclass
class CommandFault:
    id: str
    module: str
    args: list[str]
    message: str
    make: Callable[[Path], None] | None = None
    limits: dict[int, int] = field(default_factory=dict)


def _sweep_with_results(tmp: Path, text: str) -> None:
    job = tmp / "sweep" / "0"
    (job / ".hydra").mkdir(parents=True)
    (tmp / "sweep" / "multirun.yaml").write_text("hydra: {}\n")
    (job / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    (job / "results.json").write_text(text)


DATA = "bayesmotion.cli.data"
COMMAND_FAULTS = [
    CommandFault("convert_into_a_file", DATA, ["convert", "{tmp}/two_frames.bvh",
                                               "{tmp}/a_file/out.npz"],
                 "a_file/out.npz: Not a directory",
                 make=lambda tmp: (bvh_file(tmp), _a_file_in_the_way(tmp, tmp))),
    CommandFault("convert_onto_a_fifo", DATA, ["convert", "{tmp}/two_frames.bvh",
                                               "{tmp}/out.npz"],
                 "out.npz: exists and is not a regular file, so it is not replaced",
                 make=lambda tmp: (bvh_file(tmp), fifo(tmp, "out.npz"))),
    CommandFault("convert_on_a_full_disk", DATA, ["convert", "{tmp}/two_frames.bvh",
                                                  "{tmp}/out.csv"],
                 "out.csv: File too large", make=lambda tmp: bvh_file(tmp),
                 limits={resource.RLIMIT_FSIZE: 100}),
    CommandFault("info_on_a_fifo", DATA, ["info", "{tmp}/motion.bvh"],
                 "motion.bvh: is a FIFO, not a regular motion file",
                 make=lambda tmp: fifo(tmp, "motion.bvh")),
    CommandFault("convert_at_an_absurd_rate", DATA, ["convert", "{tmp}/two_frames.bvh",
                                                     "{tmp}/out.npz", "--fps", "inf"],
                 "config key '--fps': must be in (0, 1000], got inf",
                 make=lambda tmp: bvh_file(tmp)),
    CommandFault("collect_into_a_file", "bayesmotion", ["collect", "{tmp}/sweep",
                                                          "--output", "{tmp}/a_file/t.csv"],
                 "a_file/t.csv: Not a directory",
                 make=lambda tmp: (_sweep_with_results(tmp, json.dumps(
                     {"schema_version": 1, "metrics": {}, "timings": {}})),
                     _a_file_in_the_way(tmp, tmp))),
    CommandFault("collect_a_number_beyond_float", "bayesmotion", ["collect", "{tmp}/sweep"],
                 "results.json, line 1: the number 1e400 is beyond the range of floats",
                 make=lambda tmp: _sweep_with_results(
                     tmp, '{"schema_version": 1, "metrics": {"bayes": {"mpjpe_mm": 1e400}}}')),
    CommandFault("collect_nested_deep", "bayesmotion", ["collect", "{tmp}/sweep"],
                 "results.json: nested too deeply to read",
                 make=lambda tmp: _sweep_with_results(tmp, "[" * 100_000 + "]" * 100_000)),
    CommandFault("collect_nan", "bayesmotion", ["collect", "{tmp}/sweep"],
                 "results.json, line 1: 'NaN' is not a JSON number",
                 make=lambda tmp: _sweep_with_results(
                     tmp, '{"schema_version": 1, "metrics": {"bayes": {"mpjpe_mm": NaN}}}')),
]


@pytest.mark.parametrize("fault", COMMAND_FAULTS, ids=[f.id for f in COMMAND_FAULTS])
def test_the_other_commands_fail_in_one_line_and_write_nothing(fault, tmp_path):
    if fault.make is not None:
        fault.make(tmp_path)
    before = snapshot(tmp_path)
    done = bayesmotion([a.format(tmp=tmp_path) for a in fault.args], cwd=tmp_path,
                       module=fault.module, limits=fault.limits)
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert "Traceback" not in output, output
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and fault.message in lines[0], done.stderr
    assert snapshot(tmp_path) == before            # no output, no temporary file


# -- what the files look like: permissions, and text from input files -----------------------

@pytest.mark.parametrize("umask, file_mode, folder_mode", [(0o022, 0o644, 0o755),
                                                           (0o077, 0o600, 0o700),
                                                           (0o002, 0o664, 0o775)])
def test_outputs_follow_the_users_umask(umask, file_mode, folder_mode, tmp_path):
    run = tmp_path / "run"
    cache = tmp_path / "cache"
    bvh = bvh_file(tmp_path)
    env = environment()
    env["BAYESMOTION_CACHE_DIR"] = str(cache)
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "source=bvh",
                           f"source.paths=[{bvh}]", "test_source=bvh",
                           f"test_source.paths=[{bvh}]", "segments.length=2",
                           "segments.stride=1", "prior.n_components=1", "analysis.figures=false",
                           f"hydra.run.dir={run}"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, preexec_fn=lambda: os.umask(umask))
    assert done.returncode == 0, done.stdout + done.stderr
    made = [p for p in [run, *run.rglob("*"), *cache.rglob("*")]]
    assert any(p.suffix == ".npz" for p in cache.rglob("*"))
    for path in made:
        want = folder_mode if path.is_dir() else file_mode
        assert path.stat().st_mode & 0o777 == want, (path, oct(path.stat().st_mode))


def test_control_characters_from_files_are_escaped(tmp_path):
    """A C3D marker labelled with an escape sequence (clear the screen) and a Unicode line
    separator: `bayesmotion-data info` prints it escaped, and an error naming one stays
    one line."""
    from bayesmotion.outputs.track_export import write_markers

    c3d = tmp_path / "odd.c3d"
    write_markers(c3d, np.ones((5, 2, 3)), ["he\x1b[2Jad", "toe"], 20.0)
    done = bayesmotion(["info", str(c3d)], cwd=tmp_path, module=DATA)
    assert done.returncode == 0, done.stderr
    assert "\x1b" not in done.stdout and "he\\x1b[2Jad" in done.stdout
    springs = tmp_path / "springs.csv"
    springs.write_text("sequence,frame,marker,x,z\nwalk,0,he\x1bad\u2028x,0.1,0.2\n")
    done = bayesmotion(FAST + ["+observation@observations.springs=springs",
                               f"observations.springs.path={springs}",
                               f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "\x1b" not in done.stdout + done.stderr and "\u2028" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "he\\x1bad\\u2028x" in lines[0], done.stderr


def test_a_damaged_cache_entry_is_parsed_again_not_trusted(tmp_path):
    """A cache entry that reads as an npz but holds something else (a valid header, bad
    content: positions of the wrong shape, names of another file) is not the user's input:
    the run parses the file again, replaces the entry, and says so in its log."""
    bvh = bvh_file(tmp_path)
    cache = tmp_path / "cache"
    env_args = ["source=bvh", f"source.paths=[{bvh}]", "test_source=bvh",
                f"test_source.paths=[{bvh}]", "segments.length=2", "segments.stride=1",
                "prior.n_components=1", "analysis.figures=false"]

    def run(folder: str) -> subprocess.CompletedProcess:
        env = environment()
        env["BAYESMOTION_CACHE_DIR"] = str(cache)
        return subprocess.run([sys.executable, "-m", "bayesmotion", *env_args,
                               f"hydra.run.dir={tmp_path / folder}"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)

    first = run("first")
    assert first.returncode == 0, first.stdout + first.stderr
    (entry,) = cache.rglob("*.npz")
    with np.load(entry) as good:
        arrays = {name: good[name] for name in good.files}
    np.savez(entry, **{**arrays, "positions": np.zeros((2, 7))})     # wrong shape
    again = run("again")
    assert again.returncode == 0, again.stdout + again.stderr
    assert "cache entry" in again.stdout and "is unusable" in again.stdout
    assert "Traceback" not in again.stdout + again.stderr and again.stderr == ""
    with np.load(entry) as repaired:
        np.testing.assert_array_equal(repaired["positions"], arrays["positions"])
    first_results = json.loads((tmp_path / "first" / "results.json").read_text())
    again_results = json.loads((tmp_path / "again" / "results.json").read_text())
    assert again_results["metrics"] == first_results["metrics"]
