"""A test plugin: a solver that returns NaN coefficients (a diverged optimiser), to check
that the run names it and fails before anything is written."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import PluginConfig, Solution, Solver


@dataclass
class NanSolverConfig(PluginConfig):
    pass


class NanSolver(Solver):
    name: ClassVar[str] = "nan_solver"
    Config: ClassVar[type] = NanSolverConfig

    def solve(self, prior, observation, batch, layout):
        coeffs = np.zeros((len(batch), prior.n_components))
        coeffs[1:, 0] = np.nan
        return Solution(coeffs)


@hookimpl
def bayesmotion_plugins():
    return [NanSolver]
