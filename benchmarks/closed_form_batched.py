"""Batched closed form against a per-segment solve of Eq. 5, on the same 10,000 segments.

The segments are real: the embedded DeepMimic clips cut into 10-frame segments and turned
about the vertical axis in 1-degree steps until there are enough. A PCA prior (K = 50) is
fitted on them, every segment is observed orthographically with 5 mm noise, and the
posterior means are computed twice in this process: by the ``closed_form`` solver (one gain
matrix for the whole batch, one matrix product) and by Eq. 5 as printed, one segment at a
time (an R x R solve each). Both results are checked to agree before the times are printed.

    python benchmarks/closed_form_batched.py [--segments 10000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def real_segments(count: int):
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    per_turn = len(cut_segments(clips, 10, 5))
    angles = list(range(int(np.ceil(count / per_turn))))
    segments = cut_segments(augment_by_rotation(clips, angles), 10, 5)
    return segments.segments[:count], segments.layout


def per_segment_eq5(prior, projection, noise_var, values):
    """Eq. 5 as printed, one segment at a time: an R x R solve per segment.

    The matrices that do not depend on the segment (``A``, ``Lam A^T`` and the innovation
    ``A Lam A^T + sigma^2 I``) are built once, so the loop is as cheap as a per-segment
    solve can be; only the solve and the products with the segment's data repeat.
    """
    lam = np.diag(prior.variances_)
    a = projection @ prior.basis_
    lam_at = lam @ a.T
    innovation = a @ lam_at + np.diag(noise_var)
    offset = projection @ prior.mean_
    out = np.empty((len(values), prior.n_components))
    for i, y in enumerate(values):
        out[i] = lam_at @ np.linalg.solve(innovation, y - offset)
    return out


def best_of(repeat: int, function):
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--segments", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    segments, layout = real_segments(args.segments)
    rng = np.random.default_rng(0)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=50))
    prior.fit(segments, rng)
    observation = OrthographicObservation(OrthographicConfig(plugin="orthographic"))
    batch = observation.simulate(segments, layout, rng)
    solver = ClosedFormSolver(ClosedFormConfig(plugin="closed_form", likelihood_only=False))
    projection = observation.matrix(layout)
    noise_var = observation.noise_std(layout) ** 2

    batched_s, solution = best_of(args.repeat, lambda: solver.solve(prior, observation,
                                                                    batch, layout))
    loop_s, looped = best_of(1, lambda: per_segment_eq5(prior, projection, noise_var,
                                                        batch.values))
    error = np.abs(solution.coeffs - looped).max() / np.abs(looped).max()
    assert error < 1e-8, f"batched and per-segment results differ by {error:.2e}"

    n = len(segments)
    print(f"segments: {n}, D = {layout.dim}, R = {projection.shape[0]}, "
          f"K = {prior.n_components}, form: {solution.info['forms']}")
    print(f"batched closed form:   {batched_s:9.4f} s  ({n / batched_s:12.0f} segments/s)")
    print(f"per-segment Eq. 5:     {loop_s:9.4f} s  ({n / loop_s:12.0f} segments/s)")
    print(f"max relative difference: {error:.1e}")
    print(f"speed-up ratio (per-segment / batched): {loop_s / batched_s:.0f}x")


if __name__ == "__main__":
    main()
