"""The batched closed form against the matrix-multiply limit.

    python benchmarks/closed_form.py [--segments N] [--k K] [--precision float64|float32|both]

Fits the PCA prior on the embedded clips, draws N segments from it (chunk by chunk, so that
only the observations are ever held), observes them orthographically (every value seen, one
noise level: one gain for all), and times ``closed_form.solve`` against a bare numpy matmul
of the same shapes and type, ``(N, R) @ (R, K)``: the product the closed form cannot avoid.
Prints segments per second of both, the solver's working memory beyond its input and output
(tracemalloc), and, on the line with the word "limit", the ratio of the solver's throughput
to the matmul's.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from bayesmotion.interfaces import ObservationBatch
from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

DRAW_CHUNK = 50_000


def best_of(function, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def observed_draws(prior, observation, layout, n: int, dtype, rng) -> ObservationBatch:
    """N segments drawn from the prior and observed, without holding the segments."""
    n_values = observation.matrix(layout).shape[0]
    values = np.empty((n, n_values), dtype=dtype)
    for start in range(0, n, DRAW_CHUNK):
        stop = min(start + DRAW_CHUNK, n)
        segments = prior.decode(prior.sample(stop - start, rng))
        values[start:stop] = observation.simulate(segments, layout, rng).values
    return ObservationBatch(values, np.ones(values.shape, dtype=bool))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=1_000_000)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--chunk", type=int, default=ClosedFormConfig.chunk_segments)
    parser.add_argument("--precision", choices=["float64", "float32", "both"],
                        default="both")
    args = parser.parse_args()
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation(clips, [0.0, 90.0]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian",
                                               n_components=args.k)).fit(train.segments)
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    precisions = ["float64", "float32"] if args.precision == "both" else [args.precision]
    for precision in precisions:
        rng = np.random.default_rng(0)
        batch = observed_draws(prior, observation, train.layout, args.segments,
                               np.dtype(precision), rng)
        solver = ClosedFormSolver(ClosedFormConfig(
            plugin="closed_form", likelihood_only=False, precision=precision,
            chunk_segments=args.chunk))
        seconds = best_of(lambda: solver.solve(prior, observation, batch, train.layout),
                          args.repeat)
        gain = rng.standard_normal((batch.values.shape[1], args.k)).astype(precision)
        bare = best_of(lambda: batch.values @ gain, args.repeat)
        tracemalloc.start()
        solution = solver.solve(prior, observation, batch, train.layout)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        working = peak - solution.coeffs.nbytes
        n, r = batch.values.shape
        gib = batch.values.nbytes / 2**30
        print(f"{precision}: {n:,} segments, R = {r} values each ({gib:.2f} GiB), "
              f"K = {args.k}, chunks of {args.chunk}")
        print(f"  closed_form: {seconds:.3f} s, {n / seconds:,.0f} segments/s; working memory "
              f"beyond input and output {working / 2**20:.0f} MiB")
        print(f"  bare matmul ({n}, {r}) @ ({r}, {args.k}): {bare:.3f} s, "
              f"{n / bare:,.0f} segments/s")
        print(f"  limit: closed_form reaches {bare / seconds:.2f} of the bare matmul's "
              f"throughput ({precision})")
        batch = solution = None   # free the observations before the next precision


if __name__ == "__main__":
    main()
