"""A test plugin: a perspective (pinhole) camera, an observation model that is not linear.

Used to check that the framework refuses combinations a plugin cannot serve (the closed
form needs a linear observation) before any work, naming both plugins.
"""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bayesmotion.hookspecs import hookimpl
from bayesmotion.interfaces import Observation, ObservationBatch, PluginConfig


@dataclass
class PerspectiveConfig(PluginConfig):
    distance: float = 5.0
    noise_std: float = 0.005


class PerspectiveObservation(Observation):
    name: ClassVar[str] = "perspective"
    Config: ClassVar[type] = PerspectiveConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"gaussian_noise"})

    def predict(self, segments, layout):
        frames = layout.unflatten(segments)
        scale = self.config.distance / (self.config.distance + frames[..., 1])
        image = np.stack([frames[..., 0] * scale, frames[..., 2] * scale], axis=-1)
        return image.reshape(image.shape[0], -1)

    def noise_std(self, layout):
        return np.full(layout.n_frames * layout.n_markers * 2, self.config.noise_std)

    def simulate(self, segments, layout, rng):
        clean = self.predict(segments, layout)
        values = clean + rng.standard_normal(clean.shape) * self.noise_std(layout)
        return ObservationBatch(values, np.ones(values.shape, dtype=bool))


@hookimpl
def bayesmotion_plugins():
    return [PerspectiveObservation]
