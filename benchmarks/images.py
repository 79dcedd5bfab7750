"""Images: pyrender frames per second, the analytic prediction's cost, the pyrender-against-
analytic agreement, and seconds per segment of the edge-sensor solve.

    python benchmarks/images.py [--clip walk] [--segments 4]

Everything in one process on the same clip, side by side: pyrender at two image sizes, the
analytic_blur responses and Jacobian per frame, the correlation of the edge sensors of
pyrender frames with the analytic prediction at the true poses, and the scipy solver on the
edge-sensor energy with and without springs (K = 20, prior fitted on the other clips).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import ObservationContext
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer
from bayesmotion.plugins.scipy_solver import ScipyConfig, ScipySolver
from bayesmotion.plugins.springs import SpringsConfig, SpringsObservation
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def timed(function, repeat: int = 3) -> tuple[float, object]:
    best, result = np.inf, None
    for _ in range(repeat):
        started = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - started)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", default="walk")
    parser.add_argument("--segments", type=int, default=4)
    args = parser.parse_args()
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    clip = next(c for c in clips if c.name == args.clip)
    markers = np.concatenate([clip.markers] * max(1, 200 // clip.n_frames))[:200]

    print(f"pyrender, {len(markers)} frames of '{clip.name}':")
    renderer = PyrenderRenderer()
    for width, height in ((160, 128), (320, 240)):
        camera = ImageCamera.framing(markers, 0.0, width, height)
        renderer.render(markers[:2], clip.sticks, camera)          # warm the context
        seconds, _ = timed(lambda: renderer.render(markers, clip.sticks, camera), 2)
        print(f"  {width}x{height}: {len(markers) / seconds:.0f} frames/s")

    analytic = AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0))
    observation = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors"))
    camera = ImageCamera.framing(clip.markers, 0.0, 160, 128)
    grid = observation.grid
    seconds, _ = timed(lambda: analytic.responses(markers, clip.sticks, camera, grid))
    jac_seconds, _ = timed(lambda: analytic.responses_jacobian(markers, clip.sticks, camera,
                                                               grid))
    print(f"analytic_blur, {grid.columns}x{grid.rows} sensors: responses "
          f"{1e3 * seconds / len(markers):.3f} ms/frame, Jacobian "
          f"{1e3 * jac_seconds / len(markers):.3f} ms/frame")

    frames = renderer.render(clip.markers, clip.sticks, camera)
    observation.bind(ObservationContext(renderer=analytic, camera=camera,
                                        frames={clip.name: frames}))
    test = cut_segments([clip], 10, 5)
    test = test.select(np.arange(min(args.segments, len(test))))
    batch = observation.observe(test, np.random.default_rng(0), {clip.name: clip.n_frames})
    predicted = observation.predict(test.segments, test.layout)
    print(f"pyrender edge sensors against the analytic prediction at the truth: correlation "
          f"{np.corrcoef(batch.values.ravel(), predicted.ravel())[0, 1]:.3f}")

    train = cut_segments(augment_by_rotation([c for c in clips if c.name != clip.name],
                                             [0.0, 90.0]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=20)).fit(
        train.segments)
    springs = SpringsObservation(SpringsConfig(plugin="springs", every_n_frames=5))
    rng = np.random.default_rng(1)
    spring_batch = springs.observe(test, rng, {clip.name: clip.n_frames})
    both = CompositeObservation([observation, springs])
    joined = both._join([batch, spring_batch], both.parts, test.layout)
    solver = ScipySolver(ScipyConfig(plugin="scipy"))
    for label, model, rows in (("edge sensors", observation, batch),
                               ("edge sensors + springs", both, joined)):
        started = time.perf_counter()
        solution = solver.solve(prior, model, rows, test.layout)
        seconds = time.perf_counter() - started
        error = np.linalg.norm(test.layout.unflatten(prior.decode(solution.coeffs)
                                                     - test.segments), axis=-1).mean()
        print(f"scipy on {label}: {seconds / len(test):.2f} s/segment "
              f"({solution.info['starts_per_segment']:.1f} starts, "
              f"{solution.info['iterations']} iterations), raw MPJPE {1e3 * error:.0f} mm")


if __name__ == "__main__":
    main()
