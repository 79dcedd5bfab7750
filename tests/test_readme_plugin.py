"""The plugin guide's example packages (docs/plugins.md), each installed as a real
distribution and used in a run: a prior, and a metric."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO

pytestmark = pytest.mark.slow


GUIDE = REPO / "docs" / "plugins.md"


def example_packages() -> list[tuple[str, str]]:
    """The ``toml`` and ``python`` blocks of the guide's "Writing a plugin" section, one
    pair per example package, in order."""
    text = GUIDE.read_text()
    section = text.split("## Writing a plugin", 1)[1].split("\n## ", 1)[0]
    toml = re.findall(r"```toml\n(.*?)```", section, flags=re.S)
    python = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(toml) == len(python) == 2, "two example packages expected"
    return list(zip(toml, python))


def readme_blocks() -> tuple[str, str]:
    """The first example: the prior."""
    return example_packages()[0]


def _install(blocks: tuple[str, str], tmp_path_factory, dist_glob: str) -> Path:
    """pip-install one example package into a folder of its own; return that folder."""
    toml_text, python_text = blocks
    meta = tomllib.loads(toml_text)
    package = tmp_path_factory.mktemp("example_package")
    (package / "pyproject.toml").write_text(toml_text)
    (module,) = meta["tool"]["setuptools"]["py-modules"]
    (package / f"{module}.py").write_text(python_text)
    target = tmp_path_factory.mktemp("example_site")
    command = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
               "--target", str(target), str(package)]
    if all(importlib.util.find_spec(name) for name in ("setuptools", "wheel")):
        command.insert(4, "--no-build-isolation")   # no download when the backend is here
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert list(target.glob(dist_glob))
    return target


@pytest.fixture(scope="module")
def installed_example(tmp_path_factory) -> Path:
    return _install(example_packages()[0], tmp_path_factory,
                    "bayesmotion_independent_prior-*.dist-info")


@pytest.fixture(scope="module")
def installed_metric(tmp_path_factory) -> Path:
    return _install(example_packages()[1], tmp_path_factory, "bayesmotion_pck-*.dist-info")


def test_example_is_discovered_through_its_entry_point(cli, installed_example):
    result = cli(["plugins"], extra_path=[installed_example], third_party=True)
    assert result.returncode == 0, result.output
    line = next(l for l in result.stdout.splitlines()
                if l.split()[:2] == ["prior", "independent_gaussian"])
    assert "bayesmotion-independent-prior 0.1.0" in line
    assert "gaussian" in line
    assert "broken" not in result.stdout


def test_example_prior_is_used_in_a_run(cli, installed_example):
    result = cli(["source.clips=[walk,run,jump,kick]", "prior=independent_gaussian"],
                 extra_path=[installed_example], third_party=True)
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    assert results["plugins"]["prior"] == "independent_gaussian"
    dim = results["data"]["dimension"]
    assert results["prior"]["n_components"] == dim       # the identity basis
    prior = np.load(result.run_dir / "prior.npz")
    estimates = np.load(result.run_dir / "estimates.npz")
    # Under orthography an independent prior learns nothing about depth from the image:
    # every depth coordinate of the estimate is the prior mean's.
    frames = estimates["estimate"].reshape(len(estimates["estimate"]), -1, 3)
    for fold in range(len(prior["mean"])):
        rows = estimates["fold"] == fold
        mean_depth = prior["mean"][fold].reshape(-1, 3)[:, 1]
        np.testing.assert_allclose(frames[rows][..., 1], np.broadcast_to(
            mean_depth, frames[rows][..., 1].shape), atol=1e-9)


@pytest.mark.parametrize("index", [0, 1])
def test_the_examples_import_only_the_public_api(index):
    """Plugin authors import from ``bayesmotion`` alone: the subpackages may change."""
    import ast

    _, python_text = example_packages()[index]
    modules = {node.module for node in ast.walk(ast.parse(python_text))
               if isinstance(node, ast.ImportFrom)}
    modules |= {alias.name for node in ast.walk(ast.parse(python_text))
                if isinstance(node, ast.Import) for alias in node.names}
    ours = {m for m in modules if m.split(".")[0] == "bayesmotion"}
    assert ours == {"bayesmotion"}, ours


def test_the_example_metric_is_used_in_a_run_and_scores_what_it_says(cli, installed_metric):
    """3D PCK beside the MPJPE for every estimator, with its option applied: recomputed
    here from the run's own estimates and truth."""
    result = cli(["experiment=quick", "analysis.figures=false", "outputs.sequences=false",
                  "metrics=[mpjpe_depth_aligned,pck]", "+metric_options.pck.threshold_mm=300"],
                 extra_path=[installed_metric], third_party=True)
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    assert [d["key"] for d in results["metric_definitions"]] == ["mpjpe_depth_aligned_mm",
                                                                  "pck"]
    assert results["config"]["metric_options"] == {"pck": {"threshold_mm": 300}}
    estimates = np.load(result.run_dir / "estimates.npz")
    distance = np.linalg.norm((estimates["estimate"] - estimates["truth"]).reshape(
        len(estimates["estimate"]), -1, 3), axis=-1) * 1000.0
    expected = np.mean((distance <= 300).mean(axis=1))
    assert results["metrics"]["bayes"]["pck"] == pytest.approx(expected, rel=1e-12)
    assert 0 < expected < 1                      # the threshold matters on this run
    assert "3D PCK" in (result.run_dir / "report.md").read_text()
