"""The abstract interfaces of the five plugin kinds."""

from bayesmotion.interfaces.base import Plugin, PluginConfig
from bayesmotion.interfaces.observation import Observation, ObservationBatch, ObservationContext
from bayesmotion.interfaces.prior import GaussianMixture, Prior
from bayesmotion.interfaces.renderer import Renderer, SensorGrid
from bayesmotion.interfaces.solver import Solution, Solver
from bayesmotion.interfaces.source import Source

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
