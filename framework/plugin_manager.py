"""Plugin discovery: entry points -> pluggy -> a registry of plugin classes by kind and name.

Discovery never lets one broken plugin take the others down: a module that fails to import,
a hook that raises, or a class that does not follow the interface is recorded as a
:class:`BrokenPlugin` (name, distribution, reason) and reported by ``bayesmotion plugins``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import logging
import os
from dataclasses import dataclass
from typing import Any, Iterable, Iterator

import pluggy

from framework import hookspecs
from framework.errors import ConfigError, PluginError
from framework.interfaces import KINDS, Plugin, PluginConfig
from framework.markersets import MarkerSet

log = logging.getLogger(__name__)

ENV_VAR = "BAYESMOTION_PLUGINS"
LOCAL_DISTRIBUTION = "(BAYESMOTION_PLUGINS)"


@dataclass(frozen=True)
class PluginInfo:
    """A discovered plugin class and where it came from."""

    kind: str
    name: str
    cls: type[Plugin]
    distribution: str
    module: str

    @property
    def capabilities(self) -> frozenset[str]:
        return frozenset(self.cls.capabilities)


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin that could not be loaded, and why."""

    name: str
    distribution: str
    reason: str


class PluginRegistry:
    """The discovered plugins by kind and name, the broken ones, and the pluggy manager."""

    def __init__(self, manager: pluggy.PluginManager | None = None) -> None:
        self.manager = manager or new_manager()
        self._plugins: dict[str, dict[str, PluginInfo]] = {kind: {} for kind in KINDS}
        self.broken: list[BrokenPlugin] = []
        self.marker_sets: dict[str, tuple[MarkerSet, str]] = {}   # name -> (set, distribution)

    def add_marker_set(self, marker_set: Any, distribution: str) -> None:
        """Register one marker set; an invalid or duplicate one is recorded as broken."""
        label = str(getattr(marker_set, "name", marker_set))
        if not isinstance(marker_set, MarkerSet):
            problem = f"{marker_set!r} is not a framework.markersets.MarkerSet"
        elif marker_set.name in self.marker_sets:
            problem = (f"marker set '{marker_set.name}' is already provided by "
                       f"{self.marker_sets[marker_set.name][1]}")
        else:
            self.marker_sets[marker_set.name] = (marker_set, distribution)
            return
        self.broken.append(BrokenPlugin(label, distribution, problem))

    def marker_set(self, name: str) -> MarkerSet:
        """The marker set called ``name``; an unknown name lists the available ones."""
        try:
            return self.marker_sets[name][0]
        except KeyError:
            available = ", ".join(sorted(self.marker_sets)) or "none installed"
            raise ConfigError("markers.set", f"unknown marker set '{name}'; available: "
                                             f"{available}") from None

    def add(self, cls: type, distribution: str, module: str = "") -> None:
        """Register one plugin class; an invalid or duplicate one is recorded as broken."""
        label = getattr(cls, "name", getattr(cls, "__name__", repr(cls)))
        problem = _class_problem(cls)
        if problem is None and cls.name in self._plugins[cls.kind]:
            other = self._plugins[cls.kind][cls.name]
            problem = (f"{cls.kind} name '{cls.name}' is already provided by "
                       f"{other.distribution} ({other.module})")
        if problem is not None:
            self.broken.append(BrokenPlugin(str(label), distribution, problem))
            log.warning("plugin %s from %s is broken: %s", label, distribution, problem)
            return
        self._plugins[cls.kind][cls.name] = PluginInfo(
            cls.kind, cls.name, cls, distribution, module or cls.__module__)

    def get(self, kind: str, name: str) -> type[Plugin]:
        """The plugin class of ``kind`` called ``name``; unknown names list the available."""
        if kind not in self._plugins:
            raise PluginError(f"unknown plugin kind '{kind}'; kinds: {', '.join(KINDS)}")
        try:
            return self._plugins[kind][name].cls
        except KeyError:
            available = ", ".join(sorted(self._plugins[kind])) or "none installed"
            hint = ""
            broken = [b for b in self.broken if b.name == name]
            if broken:
                hint = f" ('{name}' is installed but broken: {broken[0].reason})"
            raise PluginError(
                f"unknown {kind} plugin '{name}'{hint}; available {kind} plugins: "
                f"{available}") from None

    def info(self, kind: str, name: str) -> PluginInfo:
        self.get(kind, name)
        return self._plugins[kind][name]

    def names(self, kind: str) -> list[str]:
        return sorted(self._plugins[kind])

    def __iter__(self) -> Iterator[PluginInfo]:
        for kind in KINDS:
            for name in sorted(self._plugins[kind]):
                yield self._plugins[kind][name]

    def store_configs(self) -> None:
        """Store every plugin's config dataclass in Hydra's ConfigStore under its kind."""
        from hydra.core.config_store import ConfigStore
        from omegaconf import OmegaConf

        store = ConfigStore.instance()
        for info in self:
            node = OmegaConf.structured(info.cls.Config)
            node.plugin = info.name
            store.store(group=info.kind, name=info.name, node=node,
                        provider=info.distribution)
            for alias in ALIASES.get(info.kind, ()):   # the same plugin in another role
                store.store(group=alias, name=info.name, node=node,
                            provider=info.distribution)


#: Config groups that select a plugin of another kind: any source can also be the test
#: source, any renderer the one that draws the synthetic video.
ALIASES: dict[str, tuple[str, ...]] = {"source": ("test_source",),
                                       "renderer": ("video_renderer",)}


def new_manager() -> pluggy.PluginManager:
    manager = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    manager.add_hookspecs(hookspecs)
    return manager


def _class_problem(cls: Any) -> str | None:
    """Why ``cls`` is not a usable plugin class, or None."""
    if not isinstance(cls, type) or not issubclass(cls, Plugin):
        return f"{cls!r} is not a subclass of framework.interfaces.Plugin"
    kind = getattr(cls, "kind", None)
    if kind not in KINDS or not issubclass(cls, KINDS[kind]):
        return (f"{cls.__name__} does not derive from one of the interfaces "
                f"{', '.join(k.__name__ for k in KINDS.values())}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        return f"{cls.__name__}.name must be an identifier string, got {name!r}"
    config = getattr(cls, "Config", None)
    if not (isinstance(config, type) and dataclasses.is_dataclass(config)
            and issubclass(config, PluginConfig)):
        return f"{cls.__name__}.Config must be a dataclass derived from PluginConfig"
    if getattr(cls, "__abstractmethods__", None):
        return (f"{cls.__name__} does not implement "
                f"{', '.join(sorted(cls.__abstractmethods__))}")
    return None


def _distribution_of(entry_point: importlib.metadata.EntryPoint) -> str:
    dist = getattr(entry_point, "dist", None)
    if dist is None:
        return "unknown distribution"
    return f"{dist.metadata['Name']} {dist.version}"


def _entry_point_modules(registry: PluginRegistry) -> Iterable[tuple[str, str, Any]]:
    """(name, distribution, module) of every loadable ``bayesmotion`` entry point."""
    seen: set[tuple[str, str]] = set()
    for entry_point in importlib.metadata.entry_points(group=hookspecs.ENTRY_POINT_GROUP):
        distribution = _distribution_of(entry_point)
        if (entry_point.name, entry_point.value) in seen:
            continue  # the same distribution found twice on sys.path
        seen.add((entry_point.name, entry_point.value))
        try:
            module = entry_point.load()
        except Exception as exc:  # any import failure must not take the others down
            registry.broken.append(BrokenPlugin(entry_point.name, distribution,
                                                f"{type(exc).__name__}: {exc}"))
            log.warning("plugin %s (%s) failed to load: %s", entry_point.name, distribution, exc)
            continue
        yield entry_point.name, distribution, module


def _environment_modules(registry: PluginRegistry,
                         value: str | None) -> Iterable[tuple[str, str, Any]]:
    for module_name in filter(None, (part.strip() for part in (value or "").split(","))):
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:
            registry.broken.append(BrokenPlugin(module_name, LOCAL_DISTRIBUTION,
                                                f"{type(exc).__name__}: {exc}"))
            continue
        yield module_name, LOCAL_DISTRIBUTION, module


def discover(environment: dict[str, str] | None = None) -> PluginRegistry:
    """Find every plugin: the ``bayesmotion`` entry points, then ``BAYESMOTION_PLUGINS``."""
    environment = os.environ if environment is None else environment
    registry = PluginRegistry()
    sources = list(_entry_point_modules(registry)) + list(
        _environment_modules(registry, environment.get(ENV_VAR)))
    for name, distribution, module in sources:
        if registry.manager.is_registered(module):
            continue
        try:
            registry.manager.register(module, name=name)
            registry.manager.check_pending()
        except Exception as exc:  # pluggy's validation of hook names and signatures
            if registry.manager.is_registered(module):
                registry.manager.unregister(module)
            registry.broken.append(BrokenPlugin(name, distribution,
                                                f"{type(exc).__name__}: {exc}"))
            continue
        classes = _call_hook(registry, module, name, distribution, "bayesmotion_plugins")
        for cls in classes or []:
            registry.add(cls, distribution, getattr(module, "__name__", name))
        for marker_set in _call_hook(registry, module, name, distribution,
                                     "bayesmotion_marker_sets") or []:
            registry.add_marker_set(marker_set, distribution)
    return registry


def _call_hook(registry: PluginRegistry, module: Any, name: str, distribution: str,
               hook: str) -> list | None:
    """Call one module's implementation of a discovery hook; a failure marks it broken."""
    impl = getattr(module, hook, None)
    if impl is None:
        return None
    try:
        return list(impl() or [])
    except Exception as exc:
        registry.broken.append(BrokenPlugin(name, distribution,
                                            f"{hook}() raised {type(exc).__name__}: {exc}"))
        return None
