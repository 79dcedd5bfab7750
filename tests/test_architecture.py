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


def _builtin_names() -> set[str]:
    """The names of the plugins and marker sets this distribution registers, but those of
    exporters named as their file format (``npz``: the framework reads npz files too)."""
    from bayesmotion.plugin_manager import discover

    registry = discover({"BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD": "1"})
    return {info.name for info in registry
            if not (info.kind == "exporter" and info.cls.extension == f".{info.name}")
            } | set(registry.marker_sets)


def _strings(path: Path) -> list[tuple[int, str]]:
    """The string constants of a module that are not docstrings, with their lines."""
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                       ast.AsyncFunctionDef))
                  and node.body and isinstance(node.body[0], ast.Expr)
                  and isinstance(node.body[0].value, ast.Constant)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            and id(node) not in docstrings]


def test_the_framework_names_no_built_in_plugin():
    """The built-ins are ordinary plugins: no framework code selects, tests for or hints
    at one by name (defaults live in configs/config.yaml, hints list what is installed)."""
    import re

    # "common": a word too ordinary to police; "springs": the paper's word for the user's
    # point constraints, which the interactive session and the studio are about (they find
    # the model that holds them by what it can do, never by its name).
    names = _builtin_names() - {"common", "springs"}
    assert {"pca_gaussian", "closed_form", "pyrender", "mpjpe", "bvh", "deepmimic"} <= names
    word = re.compile(r"(?<![\w.])(" + "|".join(sorted(names)) + r")(?![\w])")
    found = [f"{path.relative_to(REPO)}:{line}: {text!r}"
             for path in sorted(FRAMEWORK.rglob("*.py")) for line, text in _strings(path)
             if word.search(text)]
    assert found == []
