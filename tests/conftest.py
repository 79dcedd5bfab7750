"""Shared fixtures: running the ``bayesmotion`` command as a user would, and what a test
needs from the machine.

Two things a machine may lack: the real CMU motion capture in ``../shared/data`` (or
``$BAYESMOTION_TEST_DATA``), and OpenGL. A test that needs one is marked ``needs_cmu`` or
``needs_opengl``; where it is missing the test is skipped with the reason, except under CI
(``$CI`` set, as ``.ci/run`` and CI services set it), where both must be there and a
missing one fails the test: a skip there would hide a feature that no longer works.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

# The suite's verdict must not depend on what else is installed: only bayesmotion's own
# plugins, and those a test names in BAYESMOTION_PLUGINS, are loaded (subprocesses
# inherit it); the README plugin's tests turn it off to find their installed plugin.
os.environ["BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD"] = "1"
os.environ.pop("BAYESMOTION_PLUGINS", None)

REPO = Path(__file__).resolve().parents[1]
HELPER_PLUGINS = Path(__file__).resolve().parent / "helper_plugins"
SHARED_DATA = Path(os.environ.get("BAYESMOTION_TEST_DATA") or REPO.parent / "shared" / "data")
CMU = SHARED_DATA / "cmu"
IN_CI = bool(os.environ.get("CI"))


def require(available: bool, what: str) -> None:
    """Skip the test for want of ``what``; under CI, fail it."""
    if available:
        return
    if IN_CI:
        pytest.fail(f"{what}, which CI must have", pytrace=False)
    pytest.skip(what)


def cmu_file(name: str) -> Path:
    """``../shared/data/cmu/NAME``, or the test is skipped (failed under CI)."""
    path = CMU / name
    require(path.is_file(), f"the CMU test data is not here: {path} (see "
                            f"shared/data/README.md)")
    return path


_opengl: list[str | None] = []


def opengl_problem() -> str | None:
    """Why OpenGL cannot render offscreen here (the pyrender renderer's own message), or
    None; asked once per session."""
    if not _opengl:
        from bayesmotion.errors import PluginError
        from bayesmotion.plugins.pyrender_renderer import gl

        try:
            gl.offscreen_renderer(16, 16)
            _opengl.append(None)
        except PluginError as error:
            _opengl.append(str(error))
    return _opengl[0]


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "needs_cmu: reads the CMU files in ../shared/data")
    config.addinivalue_line("markers", "needs_opengl: renders with OpenGL (pyrender)")


def pytest_runtest_setup(item) -> None:
    if item.get_closest_marker("needs_cmu"):
        require(CMU.is_dir(), f"the CMU test data is not here: {CMU} (see "
                              f"shared/data/README.md)")
    if item.get_closest_marker("needs_opengl"):
        problem = opengl_problem()
        require(problem is None, f"no OpenGL: {problem}")


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str
    run_dir: Path

    @property
    def output(self) -> str:
        return self.stdout + self.stderr


def run_cli(args: list[str], run_dir: Path, *, plugins: str = "",
            extra_path: list[Path] = (), timeout: float = 300,
            third_party: bool = False) -> CliResult:
    """Run ``python -m bayesmotion ARGS`` with its Hydra run directory at ``run_dir``;
    ``third_party`` loads installed distributions' plugins too."""
    env = dict(os.environ)
    env.pop("HYDRA_FULL_ERROR", None)
    if third_party:
        env.pop("BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD", None)
    paths = [str(p) for p in extra_path] + ([str(HELPER_PLUGINS)] if plugins else [])
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
    if plugins:
        env["BAYESMOTION_PLUGINS"] = plugins
    command = [sys.executable, "-m", "bayesmotion", *args]
    if args[:1] != ["plugins"]:
        command.append(f"hydra.run.dir={run_dir}")
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=timeout,
                          cwd=run_dir.parent)
    return CliResult(done.returncode, done.stdout, done.stderr, run_dir)


@pytest.fixture
def cli(tmp_path):
    """Call as ``cli(["prior=gmm"], plugins="module")``; each call gets a fresh run dir."""
    counter = iter(range(1000))

    def call(args, **kwargs):
        return run_cli(list(args), tmp_path / f"run{next(counter)}", **kwargs)

    return call


def user_video(tmp_path, walk):
    """The walk clip as a user's MP4 (``my_walk.mp4``, drawn by pyrender), and springs in
    pixels on its first frame for every marker (``clicks.csv``, where a user would click
    them), 2 px apart from the truth at most: what a user brings to ``experiment=video``."""
    import numpy as np

    from bayesmotion.imaging.camera import ImageCamera
    from bayesmotion.imaging.video_files import write_video
    from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer

    camera = ImageCamera.framing(walk.markers, 0.0, 160, 128)
    frames = PyrenderRenderer().render(walk.markers, walk.sticks, camera)
    video = write_video(tmp_path / "my_walk.mp4", frames, 20.0)
    pixels = camera.to_pixels(walk.markers[0])
    rng = np.random.default_rng(0)
    rows = ["sequence,frame,marker,x,z"] + [
        f"my_walk,0,{name},{u + rng.uniform(-1, 1):.2f},{v + rng.uniform(-1, 1):.2f}"
        for name, (u, v) in zip(walk.marker_names, pixels)]
    clicks = tmp_path / "clicks.csv"
    clicks.write_text("\n".join(rows) + "\n")
    return video, clicks
