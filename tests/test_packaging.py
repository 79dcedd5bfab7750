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
    assert (target / "bayesmotion" / "configs" / "config.yaml").is_file()
    assert (target / "bayesmotion" / "configs" / "experiment" / "quick.yaml").is_file()
    # One namespace: nothing else at the top level but the distribution's metadata.
    assert sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info")) \
        == ["bayesmotion", "bin"]
    env = dict(os.environ, PYTHONPATH=str(target))
    where = subprocess.run(
        [sys.executable, "-c", "import bayesmotion, bayesmotion.configs, bayesmotion.plugins; "
                               "print(bayesmotion.__file__); print(bayesmotion.configs.__file__);"
                               "print(bayesmotion.plugins.__file__)"],
        capture_output=True, text=True, env=env, cwd=tmp_path)
    assert len(where.stdout.split()) == 3
    assert all(line.startswith(str(target)) for line in where.stdout.split()), where.stdout
    run_dir = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "experiment=quick",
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


def test_framework_and_plugins_folders_in_the_working_directory_change_nothing(tmp_path):
    """The names the repository's folders have (``framework``, ``plugins``) are not what is
    installed: a notebook started in a folder holding its own ``plugins/`` or ``framework/``
    package (here, ones that fail at import) sees every built-in plugin as usual."""
    for name in ("framework", "plugins"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"raise ImportError('the local {name}')\n")
        (tmp_path / name / "deepmimic.py").write_text("raise ImportError('shadowed')\n")
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    listed = subprocess.run([sys.executable, "-m", "bayesmotion", "plugins"], cwd=tmp_path,
                            capture_output=True, text=True, env=env, timeout=120)
    assert listed.returncode == 0, listed.stderr
    assert "broken" not in listed.stdout.lower(), listed.stdout
    for name in ("deepmimic", "pca_gaussian", "closed_form", "orthographic"):
        assert re.search(rf"^\S+\s+{name}\s+bayesmotion ", listed.stdout, flags=re.M), name
    run_dir = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "experiment=quick",
                           "analysis.figures=false", f"hydra.run.dir={run_dir}"], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads((run_dir / "results.json").read_text())["metrics"]
