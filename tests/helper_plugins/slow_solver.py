"""A test plugin: a solver that signals it has started (touches the file named by
``BAYESMOTION_TEST_STARTED``) and then takes a minute, so that a test can interrupt,
terminate or kill a run in the middle of its work."""

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solver


@dataclass
class SlowConfig(PluginConfig):
    seconds: float = 60.0


class SlowSolver(Solver):
    name: ClassVar[str] = "slow"
    Config: ClassVar[type] = SlowConfig

    def solve(self, prior, observation, batch, layout):
        Path(os.environ["BAYESMOTION_TEST_STARTED"]).touch()
        time.sleep(self.config.seconds)
        raise AssertionError("the test should have stopped this run")


@hookimpl
def bayesmotion_plugins():
    return [SlowSolver]
