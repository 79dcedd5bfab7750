"""The abstract interfaces of the plugin kinds: the one list of them is :data:`KINDS`."""

from bayesmotion.interfaces.base import Plugin, PluginConfig
from bayesmotion.interfaces.exporter import Exporter, MarkerTrack
from bayesmotion.interfaces.metric import Metric, MetricContext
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
    "metric": Metric,
    "exporter": Exporter,
}

__all__ = ["KINDS", "Exporter", "GaussianMixture", "MarkerTrack", "Metric", "MetricContext",
           "Observation", "ObservationBatch",
           "ObservationContext", "SensorGrid", "Plugin",
           "PluginConfig", "Prior", "Renderer", "Solution", "Solver", "Source"]
