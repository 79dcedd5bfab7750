"""An interactive session from Python: estimate a clip from its video, then correct one frame.

    python examples/interactive_session.py [--clip walk] [--frame 12] [--marker left_hand]

The clip is held out of the prior (the other embedded DeepMimic clips, K = 20), drawn by
pyrender and observed through edge sensors, with springs on every marker of every 5th
frame. The session solves every segment with gauss_newton, then "clicks" the marker at its
true position on one frame, as a user correcting the figure would: only the segments that
contain that frame are solved again, from their last solution. Printed: the segments
re-solved, the frames that moved, the seconds, and the error of the marker on that frame
before and after.
"""

from __future__ import annotations

import argparse

import numpy as np

from bayesmotion import Session
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import ObservationContext
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.gauss_newton import GaussNewtonConfig, GaussNewtonSolver
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer
from bayesmotion.plugins.springs import Spring, SpringsConfig, SpringsObservation
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", default="walk")
    parser.add_argument("--frame", type=int, default=12)
    parser.add_argument("--marker", default="left_hand")
    args = parser.parse_args()

    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    clip = next(c for c in clips if c.name == args.clip)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != clip.name],
                                             [0.0, 90.0]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=20))
    prior.fit(train.segments)

    # The video and its edge sensors, predicted by the analytic renderer.
    camera = ImageCamera.framing(clip.markers, 0.0, 160, 128)
    video = PyrenderRenderer().render(clip.markers, clip.sticks, camera)
    edges = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors"))
    edges.bind(ObservationContext(
        renderer=AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0)),
        camera=camera, frames={clip.name: video}))

    # Springs (image-plane metres: x across, z up) on every marker of every 5th frame.
    rng = np.random.default_rng(0)
    springs = [Spring(clip.name, t, name, *(clip.markers[t, m, [0, 2]]
                                            + rng.normal(0, 0.01, 2)), 0.01, 0)
               for t in range(0, clip.n_frames, 5) for m, name in enumerate(clip.marker_names)]
    solver = GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton"))
    solver.prepare(train.segments, cut_segments([clip], 10, 5).layout)
    session = Session(prior, edges, SpringsObservation(SpringsConfig(plugin="springs")),
                      solver, clip, springs)
    session.solve_all()

    m = clip.marker_names.index(args.marker)
    truth = clip.markers[args.frame, m]

    def image_error_mm() -> float:       # in the image plane, where the click is made
        return float(1e3 * np.linalg.norm((session.track[args.frame, m] - truth)[[0, 2]]))

    before = image_error_mm()
    update = session.update_springs([Spring(clip.name, args.frame, args.marker,
                                            float(truth[0]), float(truth[2]), 0.005, 0)])
    print(f"{clip.name}: {clip.n_frames} frames, {len(session.segments)} segments solved "
          f"with gauss_newton")
    print(f"spring on {args.marker} at frame {args.frame}: re-solved segments starting at "
          f"frames {session.segments.start[update.segments].tolist()} in "
          f"{update.seconds:.3f} s; {len(update.frames)} frames moved")
    print(f"{args.marker} at frame {args.frame}, image-plane error: {before:.1f} mm before, "
          f"{image_error_mm():.1f} mm after")


if __name__ == "__main__":
    main()
