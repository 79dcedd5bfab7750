"""The batched closed form against the matrix-multiply limit.

    python benchmarks/closed_form.py [--segments N] [--k K]

Fits the PCA prior on the embedded clips, draws N segments from it, observes them
orthographically (every value seen, one noise level: one gain for all), and times
``closed_form.solve`` against a bare numpy matmul of the same shapes, ``(N, R) @ (R, K)``:
the product the closed form cannot avoid. Prints segments per second of both and, on the
line with the word "limit", the ratio of the solver's throughput to the matmul's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from framework.segments import augment_by_rotation, cut_segments
from plugins.closed_form import ClosedFormConfig, ClosedFormSolver
from plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from plugins.orthographic import OrthographicConfig, OrthographicObservation
from plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior


def best_of(function, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=100_000)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation(clips, [0.0, 90.0]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian",
                                               n_components=args.k)).fit(train.segments)
    rng = np.random.default_rng(0)
    segments = prior.decode(prior.sample(args.segments, rng))
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    batch = observation.simulate(segments, train.layout, rng)
    del segments
    solver = ClosedFormSolver(ClosedFormConfig(plugin="closed_form", likelihood_only=False))
    seconds = best_of(lambda: solver.solve(prior, observation, batch, train.layout),
                      args.repeat)
    gain = rng.standard_normal((batch.values.shape[1], args.k))
    bare = best_of(lambda: batch.values @ gain, args.repeat)
    n, r = batch.values.shape
    print(f"{n} segments, R = {r} values each, K = {args.k}")
    print(f"closed_form: {seconds:.3f} s, {n / seconds:,.0f} segments/s")
    print(f"bare matmul ({n}, {r}) @ ({r}, {args.k}): {bare:.3f} s, {n / bare:,.0f} segments/s")
    print(f"limit: closed_form reaches {bare / seconds:.2f} of the bare matmul's throughput")


if __name__ == "__main__":
    main()
