"""The abstract interfaces of the plugin kinds: the one list of them is :data:`KINDS`."""

from bayesmotion.interfaces.base import Plugin, PluginConfig
from bayesmotion.interfaces.camera import Camera, FigureReference
from bayesmotion.interfaces.exporter import Exporter, MarkerTrack
from bayesmotion.interfaces.metric import Metric, MetricContext, joint_distance, segment_distance
from bayesmotion.interfaces.observation import Observation, ObservationBatch, ObservationContext
from bayesmotion.interfaces.prior import GaussianMixture, Prior
from bayesmotion.interfaces.renderer import Renderer, SensorGrid
from bayesmotion.interfaces.residual_loss import StudentT
from bayesmotion.interfaces.solver import ComponentAnswers, Solution, Solver
from bayesmotion.interfaces.source import Source

KINDS: dict[str, type[Plugin]] = {
    "source": Source,
    "prior": Prior,
    "observation": Observation,
    "renderer": Renderer,
    "camera": Camera,
    "solver": Solver,
    "metric": Metric,
    "exporter": Exporter,
}

#: The config groups that select one plugin each, and the kind each selects: every kind but
#: those chosen by lists (``metrics``, ``outputs.formats``) under its own name, and sources
#: and renderers in a second role (the test source, the renderer of the synthetic video).
CONFIG_GROUPS: dict[str, str] = {
    "source": "source", "test_source": "source", "prior": "prior",
    "observation": "observation", "solver": "solver", "renderer": "renderer",
    "video_renderer": "renderer", "camera": "camera",
    "recording_camera": "camera",
}

__all__ = ["CONFIG_GROUPS", "KINDS", "Camera", "ComponentAnswers", "Exporter", "FigureReference",
           "GaussianMixture", "MarkerTrack", "Metric",
           "MetricContext", "Observation", "ObservationBatch", "ObservationContext", "Plugin",
           "PluginConfig", "Prior", "Renderer", "SensorGrid", "Solution", "Solver", "Source",
           "StudentT",
           "joint_distance", "segment_distance"]
