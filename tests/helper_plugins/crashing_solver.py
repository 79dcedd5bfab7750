"""A test plugin: a solver with a bug, raising an exception that is not the user's fault.

Used to check that in a sweep such a job leaves failure.json with its traceback while the
other jobs go on (tests/test_sweeps.py).
"""

from dataclasses import dataclass
from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solver


@dataclass
class CrashingConfig(PluginConfig):
    message: str = "a deliberate bug in the crashing solver"


class CrashingSolver(Solver):
    name: ClassVar[str] = "crashing"
    Config: ClassVar[type] = CrashingConfig
    capabilities: ClassVar[frozenset[str]] = frozenset()

    def solve(self, prior, observation, batch, layout):
        raise RuntimeError(self.config.message)


@hookimpl
def bayesmotion_plugins():
    return [CrashingSolver]
