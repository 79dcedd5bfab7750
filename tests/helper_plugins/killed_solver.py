"""A test plugin: a solver whose process dies while it solves (SIGKILL, as the kernel's
out-of-memory killer ends a process), to check that a sweep records that job as killed
and finishes the others (tests/test_sweeps.py)."""

import os
import signal
from dataclasses import dataclass
from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solver


@dataclass
class KilledConfig(PluginConfig):
    pass


class KilledSolver(Solver):
    name: ClassVar[str] = "killed"
    Config: ClassVar[type] = KilledConfig

    def solve(self, prior, observation, batch, layout):
        os.kill(os.getpid(), signal.SIGKILL)


@hookimpl
def bayesmotion_plugins():
    return [KilledSolver]
