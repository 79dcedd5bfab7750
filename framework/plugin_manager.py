"""Plugin discovery: entry points -> pluggy -> a registry of plugin classes by kind and name.

Discovery never lets one broken plugin take the others down: a module that fails to import
(or calls ``sys.exit``, or raises KeyboardInterrupt, at import), a hook that raises, a class
that does not follow the interface (a name that is not an identifier, ``capabilities`` that
are not a set of strings, ``requires`` that is not a mapping of kinds to such sets, a
``Config`` that is not a dataclass OmegaConf can store or that cannot be built with its
defaults) is recorded as a :class:`BrokenPlugin` (name, distribution, reason), left out of
the registry, and reported by ``bayesmotion plugins``. Everything the rest of the program
reads of a plugin class is checked here, once, so no later phase meets a broken one.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import logging
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import pluggy

from bayesmotion import hookspecs
from bayesmotion.capabilities import Vocabulary
from bayesmotion.data.marker_selection import MarkerNaming, MarkerSet
from bayesmotion.errors import ConfigError, PluginError
from bayesmotion.interfaces import CONFIG_GROUPS, KINDS, Plugin, PluginConfig

log = logging.getLogger(__name__)

ENV_VAR = "BAYESMOTION_PLUGINS"
#: Set (to anything) to load no other distribution's entry points: only bayesmotion's own
#: built-ins and the BAYESMOTION_PLUGINS modules (as pytest's PYTEST_DISABLE_PLUGIN_AUTOLOAD;
#: the project's tests use it so that their verdict does not depend on what is installed).
AUTOLOAD_VAR = "BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD"
OWN_DISTRIBUTION = "bayesmotion"
LOCAL_DISTRIBUTION = "$BAYESMOTION_PLUGINS"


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
        self._namings: list[tuple[Any, str]] = []
        self.vocabulary = Vocabulary()

    def add_capability(self, word: Any, distribution: str) -> None:
        """Add one capability word to the vocabulary; a bad one is recorded as broken."""
        problem = self.vocabulary.add(word)
        if problem:
            self.broken.append(BrokenPlugin(str(getattr(word, "name", word)), distribution,
                                            problem))

    def add_marker_set(self, marker_set: Any, distribution: str) -> None:
        """Register one marker set; an invalid or duplicate one is recorded as broken."""
        label = str(getattr(marker_set, "name", marker_set))
        if not isinstance(marker_set, MarkerSet):
            problem = f"{marker_set!r} is not a bayesmotion.data.marker_selection.MarkerSet"
        elif marker_set.name in self.marker_sets:
            problem = (f"marker set '{marker_set.name}' is already provided by "
                       f"{self.marker_sets[marker_set.name][1]}")
        else:
            self.marker_sets[marker_set.name] = (marker_set, distribution)
            return
        self.broken.append(BrokenPlugin(label, distribution, problem))

    def add_marker_naming(self, naming: Any, distribution: str) -> None:
        """Keep one naming until every set is known (:meth:`attach_namings`)."""
        self._namings.append((naming, distribution))

    def attach_namings(self) -> None:
        """Attach the namings plugins gave for marker sets, in discovery order; one for an
        unknown set, a duplicate or an incomplete one is recorded as broken."""
        for naming, distribution in self._namings:
            label = str(getattr(naming, "name", naming))
            if not isinstance(naming, MarkerNaming):
                problem = f"{naming!r} is not a bayesmotion.MarkerNaming"
            elif naming.marker_set not in self.marker_sets:
                problem = (f"naming '{naming.name}' is for marker set '{naming.marker_set}', "
                           f"which no installed plugin provides")
            else:
                marker_set, owner = self.marker_sets[naming.marker_set]
                try:
                    self.marker_sets[naming.marker_set] = (marker_set.with_naming(naming), owner)
                    continue
                except ValueError as exc:
                    problem = str(exc)
            self.broken.append(BrokenPlugin(label, distribution, problem))
        self._namings.clear()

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
        problem = _class_problem(cls) or self.vocabulary.problem(cls)
        if problem is None and cls.name in self._plugins[cls.kind]:
            other = self._plugins[cls.kind][cls.name]
            problem = (f"{cls.kind} name '{cls.name}' is already provided by "
                       f"{other.distribution} ({other.module})")
        if problem is None and cls.kind == "exporter":
            problem = self._extension_problem(cls)
        if problem is not None:
            self.broken.append(BrokenPlugin(str(label), distribution, problem))
            log.debug("plugin %s from %s is broken: %s", label, distribution, problem)
            return
        self._plugins[cls.kind][cls.name] = PluginInfo(
            cls.kind, cls.name, cls, distribution, module or cls.__module__)

    def _extension_problem(self, cls: type) -> str | None:
        """Why an exporter's file extension cannot be its own: not lower case with its
        dot, or one another exporter writes (a file's extension chooses its exporter)."""
        extension = getattr(cls, "extension", None)
        if not isinstance(extension, str) or not re.fullmatch(r"\.[a-z0-9]+(\.[a-z0-9]+)*",
                                                              extension):
            return (f"exporter extension {extension!r} is not a lower-case file extension "
                    f"with its dot, such as '.trc'")
        for other in self._plugins["exporter"].values():
            if other.cls.extension == extension:
                return (f"exporter extension '{extension}' is already written by exporter "
                        f"'{other.name}' from {other.distribution}")
        return None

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

    def providing(self, kind: str, capability: str) -> str:
        """The installed plugins of ``kind`` that declare ``capability``, for a hint in an
        error message (``"edge_sensors"``, ``"none is installed"``)."""
        names = [name for name in self.names(kind)
                 if capability in self._plugins[kind][name].cls.capabilities]
        return ", ".join(names) or "none is installed"

    def __iter__(self) -> Iterator[PluginInfo]:
        for kind in KINDS:
            for name in sorted(self._plugins[kind]):
                yield self._plugins[kind][name]

    def store_configs(self) -> None:
        """Store every plugin's config dataclass in Hydra's ConfigStore under each config
        group that selects its kind (:data:`~bayesmotion.interfaces.CONFIG_GROUPS`)."""
        from hydra.core.config_store import ConfigStore
        from omegaconf import OmegaConf

        store = ConfigStore.instance()
        for info in self:
            node = OmegaConf.structured(info.cls.Config)
            node.plugin = info.name
            for group, kind in CONFIG_GROUPS.items():
                if kind == info.kind:
                    store.store(group=group, name=info.name, node=node,
                                provider=info.distribution)


def new_manager() -> pluggy.PluginManager:
    """A pluggy manager that knows bayesmotion's hook specifications and no plugin yet."""
    manager = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    manager.add_hookspecs(hookspecs)
    return manager


def _is_string_set(value: Any) -> bool:
    return isinstance(value, (set, frozenset)) and all(isinstance(v, str) for v in value)


def _config_problem(cls: Any) -> str | None:
    """Why OmegaConf cannot store ``cls.Config`` (Hydra's ConfigStore needs it), or its
    defaults cannot be built or lie outside their own declared bounds, or None."""
    from omegaconf import OmegaConf

    from bayesmotion.config.checks import check_values

    try:
        check_values(cls.Config(plugin=cls.name), cls.kind)
        OmegaConf.structured(cls.Config)
    except Exception as exc:    # noqa: BLE001 - any reason makes the plugin unusable
        first = " ".join(str(exc).split("\n")[0].split())
        return f"{cls.__name__}.Config cannot be used as a config: {type(exc).__name__}: {first}"
    return None


def _class_problem(cls: Any) -> str | None:
    """Why ``cls`` is not a usable plugin class, or None."""
    if not isinstance(cls, type) or not issubclass(cls, Plugin):
        return f"{cls!r} is not a subclass of bayesmotion.interfaces.Plugin"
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
    if not _is_string_set(getattr(cls, "capabilities", None)):
        return (f"{cls.__name__}.capabilities must be a set of strings, got "
                f"{cls.capabilities!r}")
    requires = getattr(cls, "requires", None)
    if not isinstance(requires, Mapping) or not all(
            kind in KINDS and _is_string_set(caps) for kind, caps in requires.items()):
        return (f"{cls.__name__}.requires must map plugin kinds ({', '.join(KINDS)}) to "
                f"sets of strings, got {requires!r}")
    refuses = getattr(cls, "refuses", None)
    if not isinstance(refuses, Mapping) or not all(
            kind in KINDS and _is_string_set(caps) for kind, caps in refuses.items()):
        return (f"{cls.__name__}.refuses must map plugin kinds ({', '.join(KINDS)}) to "
                f"sets of strings, got {refuses!r}")
    return _config_problem(cls)


def _distribution_of(entry_point: importlib.metadata.EntryPoint) -> str:
    dist = getattr(entry_point, "dist", None)
    if dist is None:
        return "unknown distribution"
    return f"{dist.metadata['Name']} {dist.version}"


def _entry_point_modules(registry: PluginRegistry, own_only: bool = False
                         ) -> Iterable[tuple[str, str, Any]]:
    """(name, distribution, module) of every loadable ``bayesmotion`` entry point (only
    bayesmotion's own with ``own_only``)."""
    seen: set[tuple[str, str]] = set()
    for entry_point in importlib.metadata.entry_points(group=hookspecs.ENTRY_POINT_GROUP):
        distribution = _distribution_of(entry_point)
        if own_only and distribution.split(" ")[0] != OWN_DISTRIBUTION:
            continue
        if (entry_point.name, entry_point.value) in seen:
            continue  # the same distribution found twice on sys.path
        seen.add((entry_point.name, entry_point.value))
        module = _guarded(registry, entry_point.name, distribution, "import",
                          entry_point.load)
        if module is not None:
            yield entry_point.name, distribution, module


def _environment_modules(registry: PluginRegistry,
                         value: str | None) -> Iterable[tuple[str, str, Any]]:
    for module_name in filter(None, (part.strip() for part in (value or "").split(","))):
        module = _guarded(registry, module_name, LOCAL_DISTRIBUTION, "import",
                          lambda name=module_name: importlib.import_module(name))
        if module is not None:
            yield module_name, LOCAL_DISTRIBUTION, module


def discover(environment: dict[str, str] | None = None) -> PluginRegistry:
    """Find every plugin: the ``bayesmotion`` entry points (only bayesmotion's own where
    ``BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD`` is set), then ``BAYESMOTION_PLUGINS``."""
    environment = os.environ if environment is None else environment
    registry = PluginRegistry()
    own_only = bool(environment.get(AUTOLOAD_VAR))
    sources = list(_entry_point_modules(registry, own_only)) + list(
        _environment_modules(registry, environment.get(ENV_VAR)))
    loaded: list[tuple[str, str, Any]] = []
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
        loaded.append((name, distribution, module))
        for word in _call_hook(registry, module, name, distribution,
                               "bayesmotion_capabilities") or []:
            registry.add_capability(word, distribution)
    # Every module's words are known before any class is checked against the vocabulary.
    for name, distribution, module in loaded:
        classes = _call_hook(registry, module, name, distribution, "bayesmotion_plugins")
        for cls in classes or []:
            registry.add(cls, distribution, getattr(module, "__name__", name))
        for marker_set in _call_hook(registry, module, name, distribution,
                                     "bayesmotion_marker_sets") or []:
            registry.add_marker_set(marker_set, distribution)
        for naming in _call_hook(registry, module, name, distribution,
                                 "bayesmotion_marker_namings") or []:
            registry.add_marker_naming(naming, distribution)
    registry.attach_namings()
    return registry


def _call_hook(registry: PluginRegistry, module: Any, name: str, distribution: str,
               hook: str) -> list | None:
    """Call one module's implementation of a discovery hook; a failure marks it broken."""
    impl = getattr(module, hook, None)
    if impl is None:
        return None
    return _guarded(registry, name, distribution, f"{hook}()", lambda: list(impl() or []))


class _Interrupt:
    """Tells a real Ctrl-C during discovery from a plugin that raises KeyboardInterrupt
    itself: while installed, SIGINT sets ``pressed`` before Python raises."""

    def __init__(self) -> None:
        self.pressed = False
        self._previous: Any = None

    def __enter__(self) -> "_Interrupt":
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            def pressed(signum: int, frame: Any) -> None:
                self.pressed = True
                raise KeyboardInterrupt

            self._previous = signal.signal(signal.SIGINT, pressed)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            import signal

            signal.signal(signal.SIGINT, self._previous)


def _guarded(registry: PluginRegistry, name: str, distribution: str, step: str,
             call: Any) -> Any:
    """``call()``, or None with the plugin recorded as broken if it raises anything:
    an exception, ``sys.exit`` or a KeyboardInterrupt of its own making (a real Ctrl-C
    still stops the program)."""
    with _Interrupt() as interrupt:
        try:
            return call()
        except BaseException as exc:  # noqa: BLE001 - a plugin must not end the program
            if isinstance(exc, KeyboardInterrupt) and interrupt.pressed:
                raise
            what = (f"called sys.exit({exc.code!r})" if isinstance(exc, SystemExit)
                    else f"{type(exc).__name__}: {exc}" if str(exc)
                    else f"raised {type(exc).__name__}")
            reason = f"{what} at {step}" if step == "import" else f"{step} {what}"
            registry.broken.append(BrokenPlugin(name, distribution, reason))
            log.debug("plugin %s (%s) is broken: %s", name, distribution, reason)
            return None
