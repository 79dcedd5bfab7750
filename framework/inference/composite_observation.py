"""Several observation models at once: their energies add (paper Eq. 7).

The experiment's ``observation`` plus every model under ``observations`` act as one model
whose observed values are the parts' values side by side. Linear parts stack into one
matrix, so the closed form stays exact for marker observations plus springs.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from bayesmotion.interfaces import Observation, ObservationBatch
from bayesmotion.segments.cutting import SegmentLayout, SegmentSet


class CompositeObservation(Observation):
    """The concatenation of observation models; capabilities are those all parts share.
    ``keys``: each part's place in the run's config (``observation``,
    ``observations.NAME``), handed to it as ``ObservationContext.config_key`` when bound."""

    name: ClassVar[str] = "composite"

    def __init__(self, parts: list[Observation], keys: list[str] | None = None) -> None:
        super().__init__(None)
        self.parts = parts
        if keys is not None and len(keys) != len(parts):
            raise ValueError(f"{len(keys)} config keys for {len(parts)} observation models")
        self.keys = keys
        self.capabilities = frozenset.intersection(*(frozenset(p.capabilities) for p in parts))
        self.name = "+".join(p.name for p in parts)

    def columns(self, layout: SegmentLayout) -> list[slice]:
        """Each part's columns of the observed values, in order."""
        sizes = [len(p.noise_std(layout)) for p in self.parts]
        edges = np.cumsum([0] + sizes)
        return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]

    @staticmethod
    def join(batches: list[ObservationBatch], parts: list[Observation],
              layout: SegmentLayout) -> ObservationBatch:
        noise = None
        if any(b.noise_std is not None for b in batches):
            noise = np.hstack([p.batch_noise_std(b, layout) for p, b in zip(parts, batches)])
        return ObservationBatch(np.hstack([b.values for b in batches]),
                                np.hstack([b.mask for b in batches]), noise)

    def check_options(self, key: str) -> None:
        for index, part in enumerate(self.parts):
            part.check_options(key if self.keys is None else self.keys[index])

    def bind(self, context) -> None:
        for index, part in enumerate(self.parts):
            part.bind(context if self.keys is None else
                      dataclasses.replace(context, config_key=self.keys[index]))

    def simulate(self, segments, layout, rng) -> ObservationBatch:
        return self.join([p.simulate(segments, layout, rng) for p in self.parts],
                          self.parts, layout)

    def observe(self, test: SegmentSet, rng, frames) -> ObservationBatch:
        return self.join([p.observe(test, rng, frames) for p in self.parts], self.parts,
                          test.layout)

    def part_batches(self, batch: ObservationBatch, layout: SegmentLayout):
        """Each part with its columns of ``batch``."""
        for part, columns in zip(self.parts, self.columns(layout)):
            yield part, ObservationBatch(
                batch.values[:, columns], batch.mask[:, columns],
                None if batch.noise_std is None else batch.noise_std[:, columns])

    def energy(self, segments, batch, layout) -> np.ndarray:
        """The parts' energies added (each part computes its own, however it does)."""
        return sum(part.energy(segments, rows, layout)
                   for part, rows in self.part_batches(batch, layout))

    def predict(self, segments, layout) -> np.ndarray:
        return np.hstack([p.predict(segments, layout) for p in self.parts])

    def noise_std(self, layout) -> np.ndarray:
        return np.concatenate([p.noise_std(layout) for p in self.parts])

    def matrix(self, layout) -> np.ndarray:
        return np.vstack([p.matrix(layout) for p in self.parts])

    def view_direction(self):
        return self.parts[0].view_direction()

    def unseen_offset(self) -> np.ndarray | None:
        return self.parts[0].unseen_offset()

    def clicked_pixels(self, sequence: str, frame: int) -> dict[str, tuple[float, float]]:
        """Every part's clicked points (a later part's point for a marker wins)."""
        points: dict[str, tuple[float, float]] = {}
        for part in self.parts:
            points.update(part.clicked_pixels(sequence, frame))
        return points
