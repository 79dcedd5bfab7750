"""The abstract interfaces of the five plugin kinds."""

from framework.interfaces.base import Plugin, PluginConfig
from framework.interfaces.observation import Observation, ObservationBatch, ObservationContext
from framework.interfaces.prior import GaussianMixture, Prior
from framework.interfaces.renderer import Renderer, SensorGrid
from framework.interfaces.solver import Solution, Solver
from framework.interfaces.source import Source

KINDS: dict[str, type[Plugin]] = {
    "source": Source,
    "prior": Prior,
    "observation": Observation,
    "renderer": Renderer,
    "solver": Solver,
}

__all__ = ["KINDS", "GaussianMixture", "Observation", "ObservationBatch",
           "ObservationContext", "SensorGrid", "Plugin",
           "PluginConfig", "Prior", "Renderer", "Solution", "Solver", "Source"]
