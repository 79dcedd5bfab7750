"""The package works installed normally (not editable), and the README stays true."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from conftest import REPO


@pytest.mark.slow
def test_normal_install_finds_its_configs_and_runs(tmp_path):
    target = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--target", str(target), str(REPO)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (target / "framework" / "configs" / "config.yaml").is_file()
    assert (target / "framework" / "configs" / "experiment" / "quick.yaml").is_file()
    env = dict(os.environ, PYTHONPATH=str(target))
    where = subprocess.run(
        [sys.executable, "-c", "import framework, framework.configs, plugins; "
                               "print(framework.__file__); print(framework.configs.__file__)"],
        capture_output=True, text=True, env=env, cwd=tmp_path)
    assert all(line.startswith(str(target)) for line in where.stdout.split()), where.stdout
    run_dir = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "framework.cli", "experiment=quick",
                           "analysis.figures=false", f"hydra.run.dir={run_dir}"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads((run_dir / "results.json").read_text())["schema_version"] == 1


def quickstart_lines() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("## Quickstart", 1)[1]
    block = re.search(r"```[^\n]*\n(.*?)```", section, flags=re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_quickstart_has_two_lines_and_ci_runs_them_verbatim():
    lines = quickstart_lines()
    assert len(lines) == 2
    assert "bayesmotion" in lines[0] and "pip install" in lines[0]
    assert "pytest" in lines[1] and ".[test]" in lines[1]
    ci = (REPO / ".ci" / "run").read_text()
    for line in lines:
        assert line in ci
