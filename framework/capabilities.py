"""Capability checks: refuse an impossible plugin combination before any work is done."""

from __future__ import annotations

from typing import Mapping

from bayesmotion.errors import CapabilityError
from bayesmotion.interfaces import Plugin


def combination_problems(selected: Mapping[str, type[Plugin]]) -> list[str]:
    """Every unmet requirement among the selected plugins (kind -> class), as sentences.

    A plugin's ``requires`` maps another kind to the capabilities it needs from the plugin
    selected for that kind. Each problem names both plugins and the missing capabilities.
    """
    problems = []
    for kind, cls in selected.items():
        for other_kind, needed in cls.requires.items():
            other = selected.get(other_kind)
            if other is None:
                problems.append(f"{kind} '{cls.name}' needs a {other_kind} plugin with "
                                f"{_listing(needed)}, but no {other_kind} is selected")
                continue
            missing = frozenset(needed) - frozenset(other.capabilities)
            if missing:
                offered = _listing(other.capabilities) if other.capabilities else "none"
                problems.append(
                    f"{kind} '{cls.name}' cannot work with {other_kind} '{other.name}': "
                    f"it needs {_listing(missing)}, which '{other.name}' does not declare "
                    f"(it declares: {offered})")
    return problems


def check_combination(selected: Mapping[str, type[Plugin]]) -> None:
    """Raise :class:`CapabilityError` naming every unmet requirement, if there is one."""
    problems = combination_problems(selected)
    if problems:
        raise CapabilityError("impossible plugin combination: " + "; ".join(problems))


def _listing(capabilities: frozenset[str] | set[str]) -> str:
    names = sorted(capabilities)
    return ", ".join(f"'{name}'" for name in names)


def fitting_renderer(registry, observation: type[Plugin]) -> str | None:
    """The first installed renderer (by name) with what ``observation`` needs of one, or
    None where it needs none (or none fits: the check then names what is missing)."""
    needed = frozenset(observation.requires.get("renderer", ()))
    if not needed:
        return None
    for name in registry.names("renderer"):
        if needed <= frozenset(registry.get("renderer", name).capabilities):
            return name
    return None


def compatibility_matrix(registry) -> list[tuple[str, str, str, list[str]]]:
    """Every (prior, observation, solver) combination of the installed plugins, with the
    reasons it is refused (an empty list: it runs). An observation that predicts through a
    renderer is checked with the first installed renderer that fits it
    (:func:`fitting_renderer`)."""
    rows = []
    for prior in registry.names("prior"):
        for observation in registry.names("observation"):
            observation_cls = registry.get("observation", observation)
            renderer = fitting_renderer(registry, observation_cls)
            for solver in registry.names("solver"):
                selected = {"prior": registry.get("prior", prior),
                            "observation": observation_cls,
                            "solver": registry.get("solver", solver)}
                if renderer is not None:
                    selected["renderer"] = registry.get("renderer", renderer)
                rows.append((prior, observation, solver, combination_problems(selected)))
    return rows
