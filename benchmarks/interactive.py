"""Interactive time: frames per second of the edge-sensor estimate for every iterative solver,
and the latency of re-solving after one spring moves.

    python benchmarks/interactive.py [--clip walk] [--solvers scipy casadi_ipopt gauss_newton]
                                     [--resolve-frames 100] [--moves 15]

Everything in one process on the same data, side by side. The held-out clip is drawn by
pyrender, turned into edge-sensor responses, and observed together with springs every 5
frames drawn from the truth (1 cm); the prior is the PCA Gaussian with K = 20 fitted on the
other clips (plus copies turned by 90 degrees); the prediction is analytic_blur. Each solver
runs with its defaults (casadi_ipopt without constraints: the same Eq. 7 as the others).
Printed: seconds, video frames per second, depth-aligned MPJPE, and the ratios to scipy.

Then an interactive session (:class:`bayesmotion.pipeline.session.Session`) on a clip of
``--resolve-frames`` frames (the held-out clip repeated) with gauss_newton: the whole clip is
solved once, then one spring is moved on one frame ``--moves`` times; printed: the median and
largest seconds from the move to the re-blended track, and how many segments were re-solved.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesmotion import Session
from bayesmotion.data.clip import Clip
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import ObservationContext
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer
from bayesmotion.plugins.springs import Spring, SpringsConfig, SpringsObservation
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def depth_aligned_mm(estimate: np.ndarray, truth: np.ndarray, view: np.ndarray) -> float:
    """MPJPE after removing each segment's (or frame block's) mean offset along the view."""
    error = estimate - truth
    offset = np.nanmean(error @ view, axis=(-2, -1), keepdims=True)
    return float(1e3 * np.nanmean(np.linalg.norm(error - offset[..., None] * view, axis=-1)))


def setup(clips: list[Clip], clip: Clip, k: int):
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != clip.name],
                                             [0.0, 90.0]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=k)).fit(
        train.segments)
    camera = ImageCamera.framing(clip.markers, 0.0, 160, 128)
    frames = PyrenderRenderer().render(clip.markers, clip.sticks, camera)
    edges = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors"))
    renderer = AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0))
    edges.bind(ObservationContext(renderer=renderer, camera=camera,
                                  frames={clip.name: frames}))
    return train, prior, edges


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", default="walk")
    parser.add_argument("--solvers", nargs="*",
                        default=["scipy", "casadi_ipopt", "gauss_newton"])
    parser.add_argument("--resolve-frames", type=int, default=100)
    parser.add_argument("--moves", type=int, default=15)
    args = parser.parse_args()
    registry = discover()
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    clip = next(c for c in clips if c.name == args.clip)
    train, prior, edges = setup(clips, clip, 20)
    test = cut_segments([clip], 10, 5)
    layout = test.layout
    springs = SpringsObservation(SpringsConfig(plugin="springs", every_n_frames=5))
    both = CompositeObservation([edges, springs])
    batch = both.observe(test, np.random.default_rng(1), {clip.name: clip.n_frames})
    view = edges.view_direction()
    print(f"'{clip.name}': {clip.n_frames} frames, {len(test)} segments, K = 20, edge "
          f"sensors 10 x 8 + springs every 5 frames")
    reference = None
    for name in args.solvers:
        cls = registry.get("solver", name)
        options = {"constraints": []} if name == "casadi_ipopt" else {}
        solver = cls(cls.Config(plugin=name, **options))
        solver.prepare(train.segments, layout)
        started = time.perf_counter()
        solution = solver.solve(prior, both, batch, layout)
        seconds = time.perf_counter() - started
        estimate = (solution.segments if solution.segments is not None
                    else prior.decode(solution.coeffs))
        error = depth_aligned_mm(layout.unflatten(estimate), layout.unflatten(test.segments),
                                 view)
        fps = clip.n_frames / seconds
        if reference is None:
            reference = (fps, error)
        print(f"  {name:13s} {seconds:7.2f} s  {fps:7.1f} frames/s  depth-aligned MPJPE "
              f"{error:6.1f} mm   x{fps / reference[0]:6.1f} the frames/s of "
              f"{args.solvers[0]}, {error - reference[1]:+5.1f} mm")

    # -- re-solving after one spring moves, on a longer clip
    repeats = -(-args.resolve_frames // clip.n_frames)
    long_clip = Clip(f"{clip.name}_x{repeats}",
                     np.concatenate([clip.markers] * repeats)[:args.resolve_frames],
                     clip.fps, clip.marker_names, clip.sticks)
    _, _, long_edges = setup(clips, long_clip, 20)
    rng = np.random.default_rng(2)
    truth = long_clip.markers
    plane = springs.matrix(layout)[:2, :3]
    drawn = [Spring(long_clip.name, t, long_clip.marker_names[m],
                    *(plane @ truth[t, m] + rng.normal(0, 0.01, 2)), 0.01, 0)
             for t in range(0, long_clip.n_frames, 5) for m in range(len(clip.marker_names))]
    solver = registry.get("solver", "gauss_newton")(
        registry.get("solver", "gauss_newton").Config(plugin="gauss_newton"))
    solver.prepare(train.segments, layout)
    session = Session(prior, long_edges, SpringsObservation(SpringsConfig(plugin="springs")),
                      solver, long_clip, drawn)
    started = time.perf_counter()
    session.solve_all()
    first = time.perf_counter() - started
    latencies, resolved = [], []
    hand = long_clip.marker_names.index("left_hand")
    for move in range(args.moves):
        frame = int(rng.integers(0, long_clip.n_frames))
        x, z = plane @ truth[frame, hand] + rng.normal(0, 0.02, 2)
        started = time.perf_counter()
        update = session.update_springs(
            [Spring(long_clip.name, frame, "left_hand", float(x), float(z), 0.01, 0)])
        latencies.append(time.perf_counter() - started)
        resolved.append(len(update.segments))
    print(f"session on {long_clip.n_frames} frames ({len(session.segments)} segments) with "
          f"gauss_newton: first solve {first:.2f} s; one spring moved, {args.moves} times: "
          f"median {np.median(latencies):.3f} s, largest {np.max(latencies):.3f} s, "
          f"{np.mean(resolved):.1f} segments re-solved each")


if __name__ == "__main__":
    main()
