"""Observation ``edge_sensors``: the image pipeline, the prediction through the analytic
renderer (its Jacobian and CasADi form through the per-frame normalisation), observing bound
video frames, and the bad inputs."""

from __future__ import annotations

import casadi
import numpy as np
import pytest

from bayesmotion.errors import ConfigError, ObservationError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.inference.numerics import numerical_jacobian
from bayesmotion.interfaces import ObservationContext, SensorGrid
from bayesmotion.plugins.analytic_blur import AnalyticBlurConfig, AnalyticBlurRenderer
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.edge_sensors import EdgeSensorsConfig, EdgeSensorsObservation
from bayesmotion.plugins.edge_sensors.pipeline import PipelineOptions, sensor_responses
from bayesmotion.segments.cutting import cut_segments


@pytest.fixture(scope="module")
def walk():
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)
    return clips[0]


def observation(**options) -> EdgeSensorsObservation:
    return EdgeSensorsObservation(EdgeSensorsConfig(plugin="edge_sensors", **options))


def bound(walk, **options) -> EdgeSensorsObservation:
    obs = observation(**options)
    camera = ImageCamera.framing(walk.markers, 0.0, 160, 128)
    renderer = AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", blur_px=8.0))
    obs.bind(ObservationContext(renderer=renderer, camera=camera))
    return obs


# -- the pipeline ----------------------------------------------------------------------------

def bar_frame(column: int, level: float = 1.0) -> np.ndarray:
    frame = np.zeros((128, 160))
    frame[20:110, column:column + 6] = level
    return frame


def test_a_bar_lights_the_sensors_over_it():
    responses = sensor_responses(bar_frame(72), SensorGrid(), PipelineOptions()).reshape(8, 10)
    # Sensors sit at columns 7.5 + 16 j: the bar (72-77) is under sensor column 4.
    assert np.all(responses.argmax(axis=1)[1:7] == 4)
    assert responses[:, 0].max() == pytest.approx(0.0, abs=1e-9)
    assert responses[3, 4] > 0.5


def test_contrast_normalisation_removes_the_images_contrast():
    options = PipelineOptions()
    strong = sensor_responses(bar_frame(40, 1.0), SensorGrid(), options)
    faint = sensor_responses(bar_frame(40, 0.2), SensorGrid(), options)
    np.testing.assert_allclose(faint, strong, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("frames, message", [
    (np.zeros((0, 128, 160)), "zero size"),
    (np.zeros((2, 0, 160)), "zero size"),
    (np.zeros((2, 6, 160)), "smaller than the sensor grid"),
    (np.zeros((2, 128, 9)), "smaller than the sensor grid"),
    (np.zeros((2, 2, 128, 160)), "expected grey frames"),
    (np.full((1, 128, 160), np.nan), "NaN"),
])
def test_bad_frames_are_refused(frames, message):
    with pytest.raises(ObservationError, match=message):
        sensor_responses(frames, SensorGrid(), PipelineOptions())


# -- the prediction --------------------------------------------------------------------------

@pytest.mark.parametrize("normalize", ["frame_mean", "none"])
def test_jacobian_is_the_derivative_of_the_prediction(walk, normalize):
    obs = bound(walk, normalize=normalize, gain=2.0)
    segments = cut_segments([walk], 10, 5)
    x = segments.segments[:2]
    analytic = obs.jacobian(x, segments.layout)
    numeric = numerical_jacobian(lambda s: obs.predict(s, segments.layout), x)
    scale = np.abs(numeric).max()
    assert np.abs(analytic - numeric).max() < 1e-6 * scale


def test_casadi_form_is_the_prediction(walk):
    obs = bound(walk)
    segments = cut_segments([walk], 10, 5)
    layout = segments.layout
    symbol = casadi.MX.sym("x", layout.dim)
    predict = casadi.Function("f", [symbol], [obs.casadi_predict(symbol, layout)])
    for row in segments.segments[:2]:
        np.testing.assert_allclose(np.asarray(predict(row)).ravel(),
                                   obs.predict(row[None], layout)[0], rtol=1e-10, atol=1e-12)


def test_normalised_responses_have_unit_mean_per_frame(walk):
    obs = bound(walk)
    segments = cut_segments([walk], 10, 5)
    values = obs.predict(segments.segments, segments.layout).reshape(len(segments), 10, 80)
    np.testing.assert_allclose(values.mean(axis=-1), 1.0, rtol=1e-6)


def test_a_missing_renderer_names_the_config_group(walk):
    segments = cut_segments([walk], 10, 5)
    with pytest.raises(ConfigError, match="renderer=analytic_blur"):
        observation().predict(segments.segments[:1], segments.layout)


@pytest.mark.parametrize("key, value", [("blur_px", 0.0), ("noise_std", -1.0),
                                        ("grid_columns", 0), ("contrast_floor", -0.1)])
def test_bad_options_name_the_key(walk, key, value):
    segments = cut_segments([walk], 10, 5)
    with pytest.raises(ConfigError, match=f"observation.{key}"):
        bound(walk, **{key: value}).noise_std(segments.layout)


# -- observing video frames ------------------------------------------------------------------

def test_observed_rows_are_the_frames_responses_cut_like_the_segments(walk):
    obs = bound(walk)
    segments = cut_segments([walk], 10, 5)
    rng = np.random.default_rng(0)
    frames = rng.random((walk.n_frames, 128, 160))
    obs.bind(ObservationContext(renderer=obs.context_.renderer, camera=obs.context_.camera,
                                frames={walk.name: frames}))
    batch = obs.observe(segments, rng, {walk.name: walk.n_frames})
    per_frame = obs.frame_responses(frames)
    for row, start in enumerate(segments.start):
        np.testing.assert_array_equal(batch.values[row], per_frame[start:start + 10].ravel())


def test_a_video_that_is_too_short_or_missing_is_refused(walk):
    obs = bound(walk)
    segments = cut_segments([walk], 10, 5)
    rng = np.random.default_rng(0)
    context = obs.context_
    obs.bind(ObservationContext(context.renderer, context.camera,
                                {walk.name: np.zeros((walk.n_frames - 3, 128, 160))}))
    with pytest.raises(ObservationError, match="frames"):
        obs.observe(segments, rng, {walk.name: walk.n_frames})
    obs.bind(ObservationContext(context.renderer, context.camera, {"other": np.zeros((5, 8, 10))}))
    with pytest.raises(ObservationError, match="no video frames for test sequence 'walk'"):
        obs.observe(segments, rng, {walk.name: walk.n_frames})


def test_an_energy_and_gradient_step_renders_once(walk):
    """An iterative solver's step (gradient, then energy, at one point) costs one fused
    render: responses and Jacobian together, nothing rendered twice."""
    from unittest import mock

    from bayesmotion.interfaces import ObservationBatch

    obs = bound(walk)
    segments = cut_segments([walk], 10, 5)
    x = segments.segments[:1]
    batch = ObservationBatch(obs.predict(x, segments.layout) * 1.01,
                             np.ones((1, obs.predict(x, segments.layout).shape[1]), bool))
    renderer = obs.renderer
    calls = {name: mock.patch.object(renderer, name, wraps=getattr(renderer, name))
             for name in ("responses", "responses_jacobian", "responses_and_jacobian")}
    spies = {name: patch.start() for name, patch in calls.items()}
    try:
        moved = x + 1e-3
        gradient = obs.energy_gradient(moved, batch, segments.layout)
        energy = obs.energy(moved, batch, segments.layout)
    finally:
        for patch in calls.values():
            patch.stop()
    assert spies["responses_and_jacobian"].call_count == 1
    assert spies["responses"].call_count == 0
    assert spies["responses_jacobian"].call_count == 0
    assert np.isfinite(energy).all() and np.abs(gradient).max() > 0
