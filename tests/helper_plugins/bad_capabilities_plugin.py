"""A test plugin whose ``capabilities`` is a string, not a set of strings (so "linear" would
read as the letters l, i, n, ...); it must be listed as broken."""

from dataclasses import dataclass
from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solver


@dataclass
class BadCapabilitiesConfig(PluginConfig):
    pass


class BadCapabilitiesSolver(Solver):
    name: ClassVar[str] = "bad_capabilities"
    Config: ClassVar[type] = BadCapabilitiesConfig
    capabilities = "linear"

    def solve(self, prior, observation, batch, layout):
        raise AssertionError("never used")


@hookimpl
def bayesmotion_plugins():
    return [BadCapabilitiesSolver]
