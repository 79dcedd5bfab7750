"""Shared fixtures: running the ``bayesmotion`` command as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HELPER_PLUGINS = Path(__file__).resolve().parent / "helper_plugins"
SHARED_DATA = REPO.parent / "shared" / "data"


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
            extra_path: list[Path] = (), timeout: float = 300) -> CliResult:
    """Run ``python -m framework.cli ARGS`` with its Hydra run directory at ``run_dir``."""
    env = dict(os.environ)
    env.pop("HYDRA_FULL_ERROR", None)
    paths = [str(p) for p in extra_path] + ([str(HELPER_PLUGINS)] if plugins else [])
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
    if plugins:
        env["BAYESMOTION_PLUGINS"] = plugins
    command = [sys.executable, "-m", "framework.cli", *args]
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
