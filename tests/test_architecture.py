"""The house rules, checked on the source: plugins stand alone, the framework names none.

Each test reads the code (``ast``), so that a rule broken anywhere fails here with the file
and line, rather than waiting for the coupling to bite.
"""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import REPO

PLUGINS = REPO / "plugins"
FRAMEWORK = REPO / "framework"


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every module ``path`` imports, with its line."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
    return found


def _plugin_package(path: Path) -> str:
    """The plugin a file belongs to: its package (``bvh``) or module (``gmm``)."""
    relative = path.relative_to(PLUGINS)
    return relative.parts[0].removesuffix(".py")


def test_no_plugin_imports_another():
    """A built-in is an ordinary plugin: what two of them share lives in the framework
    (the PCA basis, the projection, the marker namings), not in one of them."""
    crossings = []
    for path in sorted(PLUGINS.rglob("*.py")):
        own = _plugin_package(path)
        for line, module in _imports(path):
            parts = module.split(".")
            if parts[:2] == ["bayesmotion", "plugins"] and len(parts) > 2 and parts[2] != own:
                crossings.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert crossings == []


def test_the_framework_imports_no_plugin():
    imports = [f"{path.relative_to(REPO)}:{line} imports {module}"
               for path in sorted(FRAMEWORK.rglob("*.py"))
               for line, module in _imports(path)
               if module.split(".")[:2] == ["bayesmotion", "plugins"]]
    assert imports == []
