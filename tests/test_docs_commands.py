"""Every command the README and the docs show runs as printed, and the numbers they quote
are those of the runs they describe.

A command is a ``$ `` line of a ``console`` block. Each page's commands run in a fresh
working folder beside a ``shared`` folder that is this repository's ``../shared`` (so
``../shared/data/cmu/*.bvh`` is what a reader of this checkout has), through bash as a
reader's shell would run them. A command that reads what an earlier one made (its
``hydra.run.dir``, ``hydra.sweep.dir`` or converted file's folder) runs after it; the others
run two at a time, since every run computes on one BLAS thread. A command another page
prints as the user guide does, and that stands alone, runs once, in the user guide's test.
The reader's own files the docs name (``clicks.csv``, a video ``my_walk.mp4`` and its
clicks ``my_clicks.csv``) are made in the working folder first, as a reader would bring
them, and the checkout's ``examples/`` is there as in the repository's root. A line that cannot run
anywhere but on the reader's own machines says so at its end,
``# (template: WHAT IS NEEDED)``.

``bayesmotion studio`` serves its page until stopped: such a command runs as printed until it
prints its address (the browser it would open is ``true`` here, through ``$BROWSER``), its
page is fetched, and it is stopped; one at a time on each port.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import threading
import time
import urllib.request
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import REPO, SHARED_DATA, user_video

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
GUIDE = REPO / "docs" / "user-guide.md"
TEMPLATE = re.compile(r"#\s*\(template: ([^)]+)\)\s*$")


def commands(page: Path) -> list[str]:
    """The ``$`` lines of the page's ``console`` blocks, in order."""
    found = []
    for block in re.findall(r"```console\n(.*?)```", page.read_text(), flags=re.S):
        found += [line.strip()[2:] for line in block.splitlines()
                  if line.strip().startswith("$ ")]
    return found


def test_every_page_with_commands_is_found_and_templates_say_what_they_need():
    counted = {page.name: len(commands(page)) for page in PAGES}
    assert counted["README.md"] >= 6 and counted["user-guide.md"] >= 20, counted
    templates = [c for page in PAGES for c in commands(page) if "(template" in c]
    assert all(TEMPLATE.search(c) for c in templates), templates
    assert len(templates) <= 1, templates        # everything else runs as printed


def _readers_files(work: Path) -> None:
    """What the docs' commands read from the reader: springs in metres on the default data
    (``clicks.csv``), and a video with the points clicked on its first frame in pixels."""
    from bayesmotion.imaging.camera import camera_axes
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    user_video(work, walk)                       # my_walk.mp4 and its clicks.csv, in pixels
    (work / "clicks.csv").rename(work / "my_clicks.csv")
    right, _, up = camera_axes(0.0)
    rows = ["sequence,frame,marker,x,z"]
    for name in ("left_hand", "right_hand", "left_ankle", "right_ankle"):
        point = walk.markers[0, walk.marker_names.index(name)]
        rows.append(f"walk,0,{name},{point @ right:.4f},{point @ up:.4f}")
    (work / "clicks.csv").write_text("\n".join(rows) + "\n")


def _sandbox(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    work = tmp_path / "work"
    work.mkdir()
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "data").symlink_to(SHARED_DATA, target_is_directory=True)
    # The checkout's examples, which a reader runs from the repository's root.
    (work / "examples").symlink_to(REPO / "examples", target_is_directory=True)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["BAYESMOTION_CACHE_DIR"] = str(tmp_path / "cache")
    env.pop("HYDRA_FULL_ERROR", None)
    return work, env


def is_studio(command: str) -> bool:
    return shlex.split(command, comments=True)[:2] == ["bayesmotion", "studio"]


def studio_folder(words: list[str]) -> str:
    """Where ``bayesmotion studio WORDS`` keeps its session (its --output, else
    outputs/studio/NAME: the video's stem, or the synthetic walk)."""
    if "--output" in words:
        return words[words.index("--output") + 1]
    paths = [w for w in words[2:] if "=" not in w and not w.startswith("--")
             and words[words.index(w) - 1] not in ("--port", "--host", "--sequence")]
    return f"outputs/studio/{Path(paths[0]).stem if paths else 'walk'}"


STUDIO_ADDRESS = re.compile(r"open (http://\S+)")
STUDIO_PORTS: dict[str, threading.Lock] = {}        # one studio per port at a time


def studio_port(command: str) -> str:
    words = shlex.split(command, comments=True)
    return words[words.index("--port") + 1] if "--port" in words else "8080"


def run_studio(command: str, work: Path, env: dict) -> subprocess.CompletedProcess:
    """Run a studio command until it serves its page; stop it; exit 0 if the page came."""
    env = {**env, "BROWSER": "true"}
    with STUDIO_PORTS.setdefault(studio_port(command), threading.Lock()):
        server = subprocess.Popen(["bash", "-c", f"exec {command}"], cwd=work, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines, page = [], None
        try:
            deadline = time.monotonic() + 300
            for line in server.stdout:
                lines.append(line)
                match = STUDIO_ADDRESS.search(line)
                if match:
                    while page is None and time.monotonic() < deadline:
                        try:
                            with urllib.request.urlopen(match.group(1), timeout=10) as reply:
                                page = reply.status
                        except OSError:
                            time.sleep(0.3)
                    break
                if time.monotonic() > deadline:
                    break
        finally:
            server.terminate()
            server.wait(timeout=30)
    return subprocess.CompletedProcess(command, 0 if page == 200 else 1, "".join(lines),
                                       "".join(lines))


def made_by(command: str) -> set[str]:
    """The folders a command makes that a later one may read."""
    words = shlex.split(command, comments=True)
    made = {w.split("=", 1)[1] for w in words
            if w.startswith(("hydra.run.dir=", "hydra.sweep.dir="))}
    if words[:2] == ["bayesmotion", "studio"]:
        made.add(studio_folder(words))
    if words[:2] == ["bayesmotion-data", "convert"] and len(words) > 3:
        made.add(str(Path(words[3]).parent))
    return made - {"", "."}


def reads(command: str, folder: str) -> bool:
    """Whether ``command`` names ``folder`` (or a path in it) other than as its own output."""
    return any(re.search(rf"(^|[\s=\[,]){re.escape(folder)}(/|[\s\],]|$)", word)
               for word in shlex.split(command, comments=True)) and folder not in made_by(command)


def test_dependencies_between_commands_are_found():
    made = made_by("bayesmotion hydra.run.dir=my_run")
    assert made == {"my_run"}
    assert reads("bayesmotion observations_file=my_run/estimates.npz", "my_run")
    assert not reads("bayesmotion hydra.run.dir=my_run_2", "my_run")
    assert made_by("bayesmotion-data convert in.bvh lab/a.c3d --markers common") == {"lab"}
    assert reads('bayesmotion source=c3d "source.paths=[lab/]"', "lab")
    assert reads("bayesmotion collect multirun/models  # one table", "multirun/models")
    assert made_by("bayesmotion studio my_walk.mp4 a.path=b.csv --port 8081") == \
        {"outputs/studio/my_walk"}
    assert made_by("bayesmotion studio") == {"outputs/studio/walk"}
    assert made_by("bayesmotion studio --output there run_1") == {"there"}
    assert reads("bayesmotion x.path=outputs/studio/my_walk/springs.csv",
                 "outputs/studio/my_walk")


@pytest.mark.slow
@pytest.mark.needs_cmu
@pytest.mark.needs_opengl
@pytest.mark.parametrize("page", [p for p in PAGES if commands(p)], ids=lambda p: p.name)
def test_every_command_of_the_page_runs_as_printed(page, tmp_path):
    work, env = _sandbox(tmp_path)
    if any(name in command for command in commands(page)
           for name in ("clicks.csv", "my_walk.mp4")):
        _readers_files(work)
    runnable = [c for c in commands(page) if not TEMPLATE.search(c)]
    # A command the user guide prints too, standing alone (it makes nothing a later one
    # reads and reads nothing an earlier one made), runs once: in the user guide's test.
    elsewhere = set() if page.name == "user-guide.md" else set(commands(GUIDE))
    made_here = set().union(*(made_by(c) for c in runnable))
    once = [c for c in runnable if c in elsewhere and not made_by(c)
            and not any(reads(c, folder) for folder in made_here)]

    def run(command: str, after: list[Future]) -> subprocess.CompletedProcess:
        for earlier in after:
            earlier.result()
        if is_studio(command):
            return run_studio(command, work, env)
        return subprocess.run(["bash", "-c", command], cwd=work, env=env,
                              capture_output=True, text=True, timeout=600)

    producers: dict[str, list[Future]] = {}
    started = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        for command in runnable:
            if command in once:
                continue
            after = [f for folder, fs in producers.items() if reads(command, folder) for f in fs]
            future = pool.submit(run, command, after)
            for folder in made_by(command):
                producers.setdefault(folder, []).append(future)
            started.append((command, future))
    for command, future in started:
        done = future.result()
        assert done.returncode == 0, (f"{page.name}: `{command}` exited {done.returncode}:\n"
                                      f"{done.stderr[-3000:]}")
    assert len(started) + len(once) == len(runnable) and started


def _default_run(tmp_path: Path) -> dict:
    work, env = _sandbox(tmp_path)
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "hydra.run.dir=default"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads((work / "default" / "results.json").read_text())


@pytest.mark.slow
def test_the_default_run_table_quotes_the_default_run(tmp_path):
    """The user guide's table of the default run, cell by cell, against a fresh run."""
    results = _default_run(tmp_path)
    text = (REPO / "docs" / "user-guide.md").read_text()
    table = text.split("## What the default run shows", 1)[1].split("\n\n", 3)[2]
    rows = {cells[0]: cells[1] for cells in (
        [c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:])}
    findings, metrics = results["findings"], results["metrics"]
    first = findings["least_reduced_modes_first_fold"][0]
    low, high = findings["log10_volume_ratio_range"]
    expected = {
        "modes whose variance the view reduces below a tenth of the prior's (median over "
        "folds)": f"{findings['median_fraction_of_modes_reduced_below_tenth']:.0%}",
        "log10 of the posterior-to-prior volume ratio (the paper: -14)":
            f"{findings['log10_volume_ratio_mean']:.1f} (from {low:.1f} to {high:.1f})",
        "least-reduced mode of the first fold":
            f"mode {first['mode']}, keeps {first['reduction']:.1%} of its variance, "
            f"{first['rigid_depth_share']:.0%} a rigid translation along the line of sight",
        "direction the view leaves most uncertain (top eigenvector of Q)":
            f"{findings['most_uncertain_axis_rigid_depth_share_mean']:.0%} a rigid depth "
            f"translation, posterior std {1000 * findings['most_uncertain_axis_std_m_mean']:.0f} "
            f"mm a marker",
        "depth-aligned MPJPE, Bayesian (Eq. 5)":
            f"{metrics['bayes']['mpjpe_depth_aligned_mm']:.0f} mm",
        "depth-aligned MPJPE, likelihood only (Fig. 5c)":
            f"{metrics['likelihood_only']['mpjpe_depth_aligned_mm']:.0f} mm",
        "raw MPJPE, Bayesian / likelihood only":
            f"{metrics['bayes']['mpjpe_mm']:.0f} mm / "
            f"{metrics['likelihood_only']['mpjpe_mm']:.0f} mm",
    }
    assert rows == expected


def test_every_key_of_results_json_is_described(cli):
    """The file formats page's row for results.json names every top-level key a run
    writes (a quick run with its sequences, so ``sequences`` and ``track_metrics`` too)."""
    done = cli(["experiment=quick", "analysis.figures=false"])
    assert done.returncode == 0, done.output
    keys = json.loads((done.run_dir / "results.json").read_text())
    row = next(line for line in (REPO / "docs" / "file-formats.md").read_text().splitlines()
               if line.startswith("| `results.json` |"))
    missing = [key for key in keys if f"`{key}`" not in row]
    assert not missing, missing
