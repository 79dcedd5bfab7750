"""A test plugin whose config dataclass OmegaConf cannot store (a field of a type it does
not know), as a third party may write by mistake; it must be listed as broken while every
other plugin and every run go on."""

from dataclasses import dataclass, field
from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solver


class Tolerances:
    """Not a type OmegaConf can hold in a config."""


@dataclass
class UnstorableConfig(PluginConfig):
    tolerances: Tolerances = field(default_factory=Tolerances)


class UnstorableSolver(Solver):
    name: ClassVar[str] = "unstorable"
    Config: ClassVar[type] = UnstorableConfig

    def solve(self, prior, observation, batch, layout):
        raise AssertionError("never used")


@hookimpl
def bayesmotion_plugins():
    return [UnstorableSolver]
