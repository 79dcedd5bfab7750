"""Seconds per segment of each iterative solver, against the closed form, same segments.

A PCA prior (K = 50) is fitted on 14 DeepMimic clips (plus copies turned by 90 degrees)
and the held-out clip's segments are observed orthographically with 5 mm noise; every
installed solver solves the same batch in this process:

    python benchmarks/iterative_solvers.py [--test jump] [--solvers scipy casadi_ipopt]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--test", default="jump")
    parser.add_argument("--solvers", nargs="*", default=None)
    args = parser.parse_args()
    registry = discover()
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != args.test],
                                             [0.0, 90.0]), 10, 5)
    test = cut_segments([c for c in clips if c.name == args.test], 10, 5)
    layout = test.layout
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=50))
    prior.fit(train.segments, np.random.default_rng(0))
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    batch = observation.observe(test, np.random.default_rng(1), {args.test: 0})
    names = args.solvers or registry.names("solver")
    reference = None
    print(f"{len(test)} segments of '{args.test}', D = {layout.dim}, K = 50")
    for name in names:
        cls = registry.get("solver", name)
        solver = cls(cls.Config(plugin=name))
        solver.prepare(train.segments, layout)
        seconds = float("inf")
        for _ in range(2):       # the first call also pays for imports and warm-up
            start = time.perf_counter()
            solution = solver.solve(prior, observation, batch, layout)
            seconds = min(seconds, time.perf_counter() - start)
        if reference is None:
            reference = solution.coeffs
        difference = np.abs(solution.coeffs - reference).max() / np.abs(reference).max()
        print(f"{name:14s} {seconds / len(test):9.4f} s per segment  "
              f"({seconds:7.2f} s in all; relative difference to {names[0]}: "
              f"{difference:.1e})")


if __name__ == "__main__":
    main()
