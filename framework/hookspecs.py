"""Every extension point of bayesmotion, in one place.

A plugin is a Python module (or any object) that implements some of the hooks below,
marked with :data:`hookimpl`. bayesmotion finds plugin modules through the entry-point group
``bayesmotion`` of any installed distribution (its own built-ins included), and through the
environment variable ``BAYESMOTION_PLUGINS`` (comma-separated module names, for plugins that
are not packaged yet). A minimal plugin module::

    from bayesmotion.hookspecs import hookimpl

    @hookimpl
    def bayesmotion_plugins():
        return [MyPrior]

and in its distribution's ``pyproject.toml``::

    [project.entry-points.bayesmotion]
    my_prior = "my_package.my_module"

Hook names start with ``bayesmotion_`` so a typo in an implementation is reported by
pluggy's validation rather than silently ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pluggy

PROJECT_NAME = "bayesmotion"
ENTRY_POINT_GROUP = "bayesmotion"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def bayesmotion_plugins() -> list[type]:
    """Return the plugin classes this module provides.

    Each class subclasses one of the interfaces in :mod:`bayesmotion.interfaces` (``Source``,
    ``Prior``, ``Observation``, ``Renderer``, ``Solver``), sets a ``name`` unique within its
    kind, a ``Config`` dataclass derived from ``PluginConfig``, and its ``capabilities`` and
    ``requires``. The framework stores each ``Config`` in Hydra's ConfigStore under the
    kind's group (``prior/NAME``), so ``prior=NAME prior.option=value`` works on the command
    line and is type-checked by Hydra.

    Called once, at discovery, before the config is composed.
    """


@hookspec
def bayesmotion_marker_sets() -> list:
    """Return the marker sets (:class:`bayesmotion.data.marker_selection.MarkerSet`) this
    module provides.

    A marker set names the markers an experiment uses and where each comes from in the
    points of a source, under one or more namings; ``markers.set=NAME`` selects one. Names
    must be unique across all plugins.
    """


@hookspec
def bayesmotion_capabilities() -> list:
    """Return capability words (:class:`bayesmotion.Capability`: kind, name, meaning) this
    module's plugins declare or require beyond the built-in vocabulary.

    Every word a plugin declares in ``capabilities`` or names in ``requires`` must be in the
    vocabulary, so that a misspelt one is an error instead of a requirement that silently
    never matches. Words are collected from every module before any plugin class is
    checked; the same word with another meaning is refused.
    """


@hookspec
def bayesmotion_marker_namings() -> list:
    """Return namings (:class:`bayesmotion.MarkerNaming`) for marker sets that any plugin
    provides: how this module's points map to that set's markers.

    A source plugin adds its format's naming to a shared set this way (``common``, the
    markers every skeleton maps to) instead of the set's plugin knowing every format. They
    are attached once every plugin is discovered, in discovery order after the set's own; a
    naming for a set no plugin provides, or one that leaves a marker without an origin, is
    listed as broken.
    """


@hookspec
def bayesmotion_run_complete(run_dir: Path, results: dict[str, Any], state: Any) -> None:
    """Called after a run has written its outputs into ``run_dir``.

    ``results`` is the content of ``results.json``; ``state`` the run's typed state
    (:class:`bayesmotion.pipeline.state.RunState`: the plugins, the clips, every fold's
    prior, observations, solution and estimates), or None for a sweep job, which computed
    in a process of its own. A plugin may add files of its own to ``run_dir`` (an export,
    a notification); it must not change the files already there. An implementation takes
    the arguments it needs, by name.
    """
