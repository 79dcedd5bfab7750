"""The code passes the linter the project configures (pyproject.toml ``[tool.ruff]``):
no undefined name or unused import, imports in order, lines within 99 characters."""

from __future__ import annotations

import subprocess
import sys

from conftest import REPO


def test_ruff_finds_nothing():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "framework", "plugins",
                           "tests", "benchmarks"], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
