"""The analytic stick model explains pyrender's drawings of the same poses: edge-sensor
responses of pyrender frames (the image pipeline) against the analytic_blur prediction, on
real motion. The goal is a correlation of at least 0.9 (measured 0.93 to 0.98 per clip);
below 0.8 the image term of Eq. 7 would be mostly model error, so the test fails there."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import ObservationContext
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer
from bayesmotion.segments.cutting import cut_segments

pytestmark = pytest.mark.needs_opengl
CLIPS = ["walk", "backflip", "punch", "crawl"]


@pytest.fixture(scope="module")
def clips():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=CLIPS)).load(20.0)


@pytest.mark.parametrize("azimuth", [0.0, 60.0])
def test_pyrender_responses_correlate_with_the_analytic_prediction(clips, azimuth):
    observation = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors",
                                                           azimuth_deg=azimuth))
    analytic = AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0))
    correlations = {}
    for clip in clips:
        camera = ImageCamera.framing(clip.markers, azimuth, 160, 128)
        frames = PyrenderRenderer().render(clip.markers, clip.sticks, camera)
        observation.bind(ObservationContext(renderer=analytic, camera=camera,
                                            frames={clip.name: frames}))
        test = cut_segments([clip], 10, 5)
        observed = observation.observe(test, np.random.default_rng(0),
                                       {clip.name: clip.n_frames}).values
        predicted = observation.predict(test.segments, test.layout)
        correlations[clip.name] = np.corrcoef(observed.ravel(), predicted.ravel())[0, 1]
    assert min(correlations.values()) > 0.8, correlations
    assert np.mean(list(correlations.values())) > 0.9, correlations


def test_a_wrong_pose_correlates_less(clips):
    """The agreement is about the pose: the prediction of another clip's frames fits the
    video worse than the prediction of its own."""
    walk, backflip = clips[0], clips[1]
    camera = ImageCamera.framing(walk.markers, 0.0, 160, 128)
    analytic = AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0))
    frames = PyrenderRenderer().render(walk.markers[:10], walk.sticks, camera)
    observation = EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors"))
    observation.bind(ObservationContext(renderer=analytic, camera=camera))
    observed = observation.frame_responses(frames).ravel()
    own = analytic.responses(walk.markers[:10], walk.sticks, camera, observation.grid)
    other = analytic.responses(backflip.markers[:10] - backflip.markers[:10].mean((0, 1))
                               + walk.markers[:10].mean((0, 1)), walk.sticks, camera,
                               observation.grid)
    c_own = np.corrcoef(observed, observation.normalized(own).ravel())[0, 1]
    c_other = np.corrcoef(observed, observation.normalized(other).ravel())[0, 1]
    assert c_own > c_other + 0.2
