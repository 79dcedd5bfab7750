"""What every plugin has: a kind, a name, a dataclass config, and declared capabilities."""

from __future__ import annotations

import dataclasses
from abc import ABC
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

from omegaconf import MISSING


@dataclass
class PluginConfig:
    """Base of every plugin's config dataclass.

    ``plugin`` names the plugin that the config group option selects; the framework fills it
    in when it stores the dataclass in Hydra's ConfigStore, so a YAML preset that extends a
    plugin's schema selects that plugin. Subclasses add the plugin's own options as typed
    fields with defaults: Hydra then type-checks every override and rejects unknown keys.
    """

    plugin: str = MISSING


class Plugin(ABC):
    """Base of every plugin class.

    Class attributes a plugin sets:
        kind: the plugin kind (set by the interface: "source", "prior", ...).
        name: the name users select it by (``prior=NAME``), unique within its kind.
        Config: the dataclass of its options, a subclass of :class:`PluginConfig`.
        capabilities: what it offers to the other plugins (for example ``"linear"``).
        requires: per other kind, the capabilities it needs from the plugin of that kind.
            ``{"observation": frozenset({"linear"})}`` makes the framework refuse any
            observation model that does not declare ``"linear"`` before any work is done.
        refuses: per other kind, capabilities it cannot work with: ``{"prior":
            frozenset({"nonlinear_decode"})}`` refuses a prior whose decode is not linear.

    Instances follow scikit-learn's conventions: the constructor only stores the config;
    learnt state gets a trailing underscore and appears in ``fit``.
    """

    kind: ClassVar[str]
    name: ClassVar[str]
    Config: ClassVar[type[PluginConfig]] = PluginConfig
    capabilities: ClassVar[frozenset[str]] = frozenset()
    requires: ClassVar[Mapping[str, frozenset[str]]] = {}
    refuses: ClassVar[Mapping[str, frozenset[str]]] = {}

    def __init__(self, config: Any = None) -> None:
        if config is None:
            config = self.Config(plugin=self.name)
        if dataclasses.is_dataclass(config):
            # Every number finite and within its field's declared bounds, whoever built
            # the config (a run checks the whole config first, under its own keys).
            from bayesmotion.config.checks import check_values

            check_values(config, self.kind)
        self.config = config

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"
