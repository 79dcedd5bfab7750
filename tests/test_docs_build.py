"""The documentation builds strictly, and the release files build and pass twine's check."""

from __future__ import annotations

import subprocess
import sys
import tarfile
import zipfile

import pytest

from conftest import REPO

pytestmark = pytest.mark.slow


def test_the_documentation_builds_strictly(tmp_path):
    """Every page, every link between pages, every API page from the docstrings: a warning
    is an error (mkdocs.yml sets strict)."""
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--site-dir", str(tmp_path / "site")], cwd=REPO,
                          capture_output=True, text=True, timeout=600,
                          env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stdout + done.stderr
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "per_segment" in api and "bayesmotion_marker_namings" in api
    assert (tmp_path / "site" / "architecture" / "index.html").is_file()


def test_the_release_files_build_and_pass_twine(tmp_path):
    """``python -m build`` makes the wheel and sdist that ``pip install bayesmotion`` will
    get; they hold the one namespace (configs and plugins inside it) and pass
    ``twine check --strict``; the version is pyproject.toml's, the one place it is set."""
    import tomllib

    done = subprocess.run([sys.executable, "-m", "build", "--outdir", str(tmp_path), str(REPO)],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    wheel, = tmp_path.glob(f"bayesmotion-{version}-py3-none-any.whl")
    sdist, = tmp_path.glob(f"bayesmotion-{version}.tar.gz")
    checked = subprocess.run([sys.executable, "-m", "twine", "check", "--strict",
                              str(wheel), str(sdist)], capture_output=True, text=True,
                             timeout=300)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    names = zipfile.ZipFile(wheel).namelist()
    assert {name.split("/")[0] for name in names} == {"bayesmotion",
                                                      f"bayesmotion-{version}.dist-info"}
    for path in ("bayesmotion/configs/config.yaml", "bayesmotion/configs/experiment/quick.yaml",
                 "bayesmotion/plugins/mpjpe.py", "bayesmotion/pipeline/runner.py"):
        assert path in names, path
    with tarfile.open(sdist) as archive:
        members = archive.getnames()
    assert f"bayesmotion-{version}/README.md" in members
    assert f"bayesmotion-{version}/configs/config.yaml" in members
