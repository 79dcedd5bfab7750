"""The ``analytic_blur`` renderer: Gaussian-blurred sticks in closed form.

Every tolerance comes from the math: closed forms that hold to rounding, a quadrature whose
error bound follows from the grid spacing, central differences whose truncation and rounding
errors are far below the relative 1e-6 asked of the Jacobian.
"""

from __future__ import annotations

import math
import os

import casadi
import numpy as np
import pytest

from bayesmotion.errors import ConfigError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import SensorGrid
from bayesmotion.plugin_manager import _class_problem
from bayesmotion.plugins.analytic_blur import (
    AnalyticBlurConfig,
    AnalyticBlurRenderer,
    bayesmotion_plugins,
    model,
)

SIGMA = 4.0
STRENGTH = 1.7
# A small synthetic figure in pixels: a chain, a branch and a closed triangle.
FIGURE_PX = np.array([[40.0, 30.0], [52.0, 47.0], [70.0, 52.0], [66.0, 80.0],
                      [30.0, 60.0], [45.0, 90.0]])
FIGURE_STICKS = ((0, 1), (1, 2), (2, 3), (1, 4), (4, 5), (5, 3))


def renderer(**options: float) -> AnalyticBlurRenderer:
    return AnalyticBlurRenderer(AnalyticBlurConfig(plugin="analytic_blur", **options))


def gauss_1d(x: np.ndarray, sigma: float) -> np.ndarray:
    return np.exp(-x ** 2 / (2 * sigma ** 2)) / (math.sqrt(2 * math.pi) * sigma)


def points_at_pixels(camera: ImageCamera, pixels: np.ndarray, depth: float = 0.3) -> np.ndarray:
    """World points ``(..., 3)`` that ``camera`` puts at ``pixels (..., 2)``: the inverse
    of the camera's affine map on the image plane, at some depth."""
    right, view, up = camera.axes
    u, v = pixels[..., 0], pixels[..., 1]
    x = camera.centre[0] + (u - (camera.width - 1) / 2) / camera.pixels_per_metre
    z = camera.centre[1] - (v - (camera.height - 1) / 2) / camera.pixels_per_metre
    return x[..., None] * right + z[..., None] * up + depth * view


def figure_frames(n_frames: int = 3, seed: int = 0) -> np.ndarray:
    """``(T, M, 2)`` pixels: the synthetic figure jittered per frame."""
    rng = np.random.default_rng(seed)
    return FIGURE_PX + rng.normal(0.0, 3.0, (n_frames,) + FIGURE_PX.shape)


def central_differences(fun, x: np.ndarray, step: float) -> np.ndarray:
    """``d fun / d x`` by central differences: ``(T, S) + x.shape[1:]`` for ``x (T, ...)``,
    every frame perturbed at once (a frame's responses depend on its own coordinates only)."""
    base = fun(x)
    out = np.zeros(base.shape + x.shape[1:])
    for index in np.ndindex(*x.shape[1:]):
        plus, minus = x.copy(), x.copy()
        plus[(slice(None),) + index] += step
        minus[(slice(None),) + index] -= step
        out[(slice(None), slice(None)) + index] = (fun(plus) - fun(minus)) / (2 * step)
    return out


@pytest.fixture(scope="module")
def clip():
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    return next(c for c in clips if c.name == "walk")


# (a) the profile across a long stick ------------------------------------------------------

@pytest.mark.parametrize("sigma", [1.0, 4.0, 9.5])
def test_long_stick_profile_is_the_1d_gaussian(sigma: float) -> None:
    """Far from both ends (1e4 px, erfc(1e4 / (sqrt2 sigma)) = 0 in doubles) the along-stick
    factor is exactly 1, leaving s * exp(-h^2 / 2 sigma^2) / (sqrt(2 pi) sigma)."""
    h = np.array([0.0, 0.3, 1.0, 2.5, 7.0, 15.0]) * sigma
    pixels = np.array([[[-1e4, 20.0], [1e4, 20.0]]])
    centres = np.stack([np.full_like(h, 3.0), 20.0 + h], axis=1)
    got = model.stick_responses(pixels, [(0, 1)], centres, sigma, STRENGTH)[0]
    want = STRENGTH * gauss_1d(h, sigma)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    above = np.stack([np.full_like(h, 3.0), 20.0 - h], axis=1)
    np.testing.assert_allclose(
        model.stick_responses(pixels, [(0, 1)], above, sigma, STRENGTH)[0], want,
        rtol=1e-12, atol=0)


def test_along_factor_at_an_end_is_one_half() -> None:
    """Level with an end of a long stick the along-stick factor is erf(0) + erf(inf) = 1/2."""
    pixels = np.array([[[10.0, 10.0], [1e4, 10.0]]])
    centres = np.array([[10.0, 10.0 + 3.0]])
    got = model.stick_responses(pixels, [(0, 1)], centres, SIGMA, STRENGTH)[0, 0]
    assert got == pytest.approx(0.5 * STRENGTH * gauss_1d(3.0, SIGMA), rel=1e-12)


# (b) total mass ----------------------------------------------------------------------------

def test_response_integrates_to_strength_times_length() -> None:
    """Sum over a uniform grid of spacing dx, times dx^2. The blurred segment is smooth, so by
    Poisson summation the grid sum differs from the integral only by aliases at
    frequency 1 / dx, each damped by the Gaussian's transform exp(-2 pi^2 sigma^2 / dx^2)
    (times the segment's transform, at most its length); the domain reaches 12 sigma past
    the stick, so the mass outside is below exp(-72). What remains is rounding."""
    sigma, dx = 1.5, 0.75
    p0, p1 = np.array([5.0, 8.0]), np.array([31.0, 23.0])
    length = float(np.hypot(*(p1 - p0)))
    margin = 12 * sigma
    u = np.arange(p0[0] - margin, p1[0] + margin, dx)
    v = np.arange(p0[1] - margin, p1[1] + margin, dx)
    uu, vv = np.meshgrid(u, v)
    centres = np.stack([uu.ravel(), vv.ravel()], axis=1)
    r = model.stick_responses(np.array([[p0, p1]]), [(0, 1)], centres, sigma, STRENGTH)
    total = r.sum() * dx * dx
    alias = 4 * STRENGTH * length * math.exp(-2 * math.pi ** 2 * sigma ** 2 / dx ** 2)
    tail = 4 * STRENGTH * length * math.exp(-margin ** 2 / (2 * sigma ** 2))
    rounding = 1e-13 * STRENGTH * length * math.sqrt(len(centres))
    assert abs(total - STRENGTH * length) <= alias + tail + rounding


# (c) the analytic Jacobian against central differences ----------------------------------

def _assert_jacobian_close(analytic: np.ndarray, numeric: np.ndarray) -> None:
    """Relative 1e-6 of each frame's largest entry. With step eps, central differences err
    by ~eps^2 |r'''| / 6 ~ eps^2 / sigma^2 relative, plus rounding ~1e-16 / eps: both far
    below 1e-6 for the steps used."""
    assert np.all(np.isfinite(analytic))
    for frame_a, frame_n in zip(analytic, numeric):
        scale = np.abs(frame_n).max()
        assert scale > 0
        np.testing.assert_allclose(frame_a, frame_n, rtol=0, atol=1e-6 * scale)


def test_pixel_jacobian_matches_central_differences() -> None:
    pixels = figure_frames(3)
    centres = SensorGrid(10, 8).centres(ImageCamera(width=100, height=110))

    def fun(p: np.ndarray) -> np.ndarray:
        return model.stick_responses(p, FIGURE_STICKS, centres, SIGMA, STRENGTH)

    analytic = model.stick_responses_jacobian(pixels, FIGURE_STICKS, centres, SIGMA, STRENGTH)
    assert analytic.shape == (3, len(centres), len(FIGURE_PX), 2)
    _assert_jacobian_close(analytic, central_differences(fun, pixels, 1e-5))


@pytest.mark.parametrize("azimuth", [0.0, 37.5, 120.0])
def test_jacobian_in_metres_matches_central_differences(azimuth: float) -> None:
    camera = ImageCamera(azimuth_deg=azimuth, width=100, height=110, pixels_per_metre=40.0)
    grid = SensorGrid(10, 8)
    markers = points_at_pixels(camera, figure_frames(2, seed=1))
    blur = renderer(blur_px=3.0, edge_strength=STRENGTH)

    def fun(x: np.ndarray) -> np.ndarray:
        return blur.responses(x, FIGURE_STICKS, camera, grid)

    analytic = blur.responses_jacobian(markers, FIGURE_STICKS, camera, grid)
    assert analytic.shape == (2, grid.size, len(FIGURE_PX) * 3)
    numeric = central_differences(fun, markers, 2.5e-7).reshape(analytic.shape)
    _assert_jacobian_close(analytic, numeric)
    # Depth is invisible to an orthographic camera.
    depth = analytic.reshape(2, grid.size, -1, 3) @ camera.view_direction
    assert np.abs(depth).max() <= 1e-12 * np.abs(analytic).max()


def test_real_frame_jacobian_matches_central_differences(clip) -> None:
    camera = ImageCamera.framing(clip.markers, 30.0, 160, 128)
    grid = SensorGrid()
    frame = clip.markers[5:6]
    blur = renderer()

    def fun(x: np.ndarray) -> np.ndarray:
        return blur.responses(x, clip.sticks, camera, grid)

    analytic = blur.responses_jacobian(frame, clip.sticks, camera, grid)
    numeric = central_differences(fun, frame, 1e-6).reshape(analytic.shape)
    _assert_jacobian_close(analytic, numeric)


# (d) CasADi -------------------------------------------------------------------------------

@pytest.mark.parametrize("symbol", [casadi.SX, casadi.MX])
def test_casadi_form_and_its_jacobian_equal_numpy(symbol) -> None:
    camera = ImageCamera(azimuth_deg=25.0, width=100, height=110, pixels_per_metre=40.0)
    grid = SensorGrid(10, 8)
    frames = points_at_pixels(camera, figure_frames(2, seed=2))
    blur = renderer(blur_px=3.0, edge_strength=STRENGTH)
    x = symbol.sym("x", frames.shape[1] * 3)
    expr = blur.casadi_responses(x, FIGURE_STICKS, camera, grid)
    assert expr.shape == (grid.size, 1)
    fun = casadi.Function("f", [x], [expr, casadi.jacobian(expr, x)])
    values = blur.responses(frames, FIGURE_STICKS, camera, grid)
    jacobian = blur.responses_jacobian(frames, FIGURE_STICKS, camera, grid)
    for t, frame in enumerate(frames):
        got, got_jac = fun(frame.ravel())
        np.testing.assert_allclose(np.asarray(got).ravel(), values[t], rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(got_jac), jacobian[t], rtol=0,
                                   atol=1e-10 * np.abs(jacobian[t]).max())


def test_casadi_model_takes_either_pixel_layout() -> None:
    """``(M * 2, 1)`` (u, v per marker) and ``(M, 2)`` give the same expression values."""
    pixels = FIGURE_PX
    centres = SensorGrid(10, 8).centres(ImageCamera(width=100, height=110))
    want = model.stick_responses(pixels[None], FIGURE_STICKS, centres, SIGMA, STRENGTH)[0]
    flat = casadi.SX.sym("p", pixels.size)
    matrix = casadi.SX.sym("q", *pixels.shape)
    for sym, value in ((flat, pixels.ravel()), (matrix, pixels)):
        expr = model.stick_responses_casadi(sym, FIGURE_STICKS, centres, SIGMA, STRENGTH)
        got = casadi.Function("f", [sym], [expr])(value)
        np.testing.assert_allclose(np.asarray(got).ravel(), want, rtol=0, atol=1e-12)


# (e) symmetries ---------------------------------------------------------------------------

def test_swapping_stick_ends_changes_nothing() -> None:
    pixels = figure_frames(2, seed=3)
    centres = SensorGrid(10, 8).centres(ImageCamera(width=100, height=110))
    swapped = tuple((j, i) for i, j in FIGURE_STICKS)
    args = (centres, SIGMA, STRENGTH)
    np.testing.assert_allclose(model.stick_responses(pixels, swapped, *args),
                               model.stick_responses(pixels, FIGURE_STICKS, *args),
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(model.stick_responses_jacobian(pixels, swapped, *args),
                               model.stick_responses_jacobian(pixels, FIGURE_STICKS, *args),
                               rtol=0, atol=1e-14)


@pytest.mark.parametrize("azimuth", [0.0, 60.0])
def test_translation_by_sensor_spacings_shifts_the_map(azimuth: float) -> None:
    """The closed form has no image border: moving every marker k sensor spacings along
    image-right moves the response map k columns, wherever both columns are on the grid."""
    camera = ImageCamera(azimuth_deg=azimuth, width=160, height=128, pixels_per_metre=50.0)
    grid = SensorGrid(10, 8)
    markers = points_at_pixels(camera, figure_frames(2, seed=4))
    right = camera.axes[0]
    spacing_m = camera.width / grid.columns / camera.pixels_per_metre
    blur = renderer()
    before = blur.responses(markers, FIGURE_STICKS, camera, grid).reshape(2, 8, 10)
    for k in (1, 3):
        moved = markers + k * spacing_m * right
        after = blur.responses(moved, FIGURE_STICKS, camera, grid).reshape(2, 8, 10)
        np.testing.assert_allclose(after[:, :, k:], before[:, :, :-k], rtol=0, atol=1e-12)


# (f) zero and short sticks ----------------------------------------------------------------

def test_zero_length_stick_is_finite_and_contributes_nothing() -> None:
    pixels = figure_frames(2, seed=5)
    pixels[:, 2] = pixels[:, 1]                   # stick (1, 2) has zero length
    centres = SensorGrid(10, 8).centres(ImageCamera(width=100, height=110))
    args = (centres, SIGMA, STRENGTH)
    others = tuple(s for s in FIGURE_STICKS if s != (1, 2))
    r = model.stick_responses(pixels, FIGURE_STICKS, *args)
    np.testing.assert_allclose(r, model.stick_responses(pixels, others, *args), rtol=0,
                               atol=1e-15)
    jac = model.stick_responses_jacobian(pixels, FIGURE_STICKS, *args)
    assert np.all(np.isfinite(jac))
    alone = model.stick_responses_jacobian(pixels, [(1, 2)], *args)
    assert np.all(alone == 0)                      # the symmetric derivative of a cone
    only = np.zeros((1, 2, 2))
    assert np.all(np.isfinite(model.stick_responses_jacobian(only, [(0, 1)], *args)))


@pytest.mark.parametrize("length", [1e-9, 1e-6, 1e-3])
def test_short_stick_tends_to_the_point_limit(length: float) -> None:
    """As l -> 0: r -> s l G(q - m) with m the midpoint (the midpoint rule: error
    O(l^2 / sigma^2) relative, below l^2 here), and dr/dp1 -> s G(q - p0) d (error
    O(l |q - p0| / sigma^2), below l relative to the largest entry here)."""
    p0 = np.array([20.0, 30.0])
    pixels = np.array([[p0, p0 + length * np.array([0.6, 0.8])]])
    # The stick as stored (p0 + l d rounds to the ulp of 30; the difference is exact).
    e = pixels[0, 1] - pixels[0, 0]
    length = float(np.hypot(*e))
    d = e / length
    centres = np.array([[22.0, 27.0], [20.0, 30.0], [15.0, 36.0], [27.0, 31.0]])

    def gauss_2d(w: np.ndarray) -> np.ndarray:
        return gauss_1d(w[:, 0], SIGMA) * gauss_1d(w[:, 1], SIGMA)

    r = model.stick_responses(pixels, [(0, 1)], centres, SIGMA, STRENGTH)[0]
    midpoint = STRENGTH * length * gauss_2d(centres - p0 - 0.5 * e)
    np.testing.assert_allclose(r, midpoint, rtol=length ** 2 + 1e-12)
    jac = model.stick_responses_jacobian(pixels, [(0, 1)], centres, SIGMA, STRENGTH)[0]
    g2 = gauss_2d(centres - p0)
    np.testing.assert_allclose(jac[:, 1], STRENGTH * g2[:, None] * d,
                               rtol=0, atol=(length + 1e-12) * STRENGTH * g2.max())


def test_short_stick_jacobian_matches_central_differences() -> None:
    """A stick shorter than the quadrature threshold, differentiated with a step much
    smaller than its length (the cone at zero length is not crossed)."""
    pixels = np.array([[[20.0, 30.0], [20.006, 30.008]], [[40.0, 41.0], [40.1, 40.95]]])
    centres = SensorGrid(10, 8).centres(ImageCamera(width=60, height=70))

    def fun(p: np.ndarray) -> np.ndarray:
        return model.stick_responses(p, [(0, 1)], centres, SIGMA, STRENGTH)

    analytic = model.stick_responses_jacobian(pixels, [(0, 1)], centres, SIGMA, STRENGTH)
    _assert_jacobian_close(analytic, central_differences(fun, pixels, 1e-7))


@pytest.mark.parametrize("scaled_length", [0.01, model._SHORT, 0.2])
def test_quadrature_equals_the_erf_form(scaled_length: float) -> None:
    """E / l by Gauss-Legendre (short sticks) against the erfc difference divided by l.
    Six nodes over a scaled width <= 0.2 err below 1e-16 relative; the erfc difference
    cancels to ~2e-16 / (width f(a/c)) relative, below 1e-11 for |a| <= 2c."""
    c = math.sqrt(2) * SIGMA
    length = np.array([[scaled_length * c]])
    a = np.linspace(-2 * c, 2 * c + length[0, 0], 41)[None]
    quad = model._quadrature_over_l(a, length, c)
    erf_form = model._half_erf_difference((a - length) / c, a / c) / length
    np.testing.assert_allclose(quad, erf_form, rtol=1e-11)


# (g) images -------------------------------------------------------------------------------

def test_render_is_normalised_and_peaks_on_a_long_stick() -> None:
    camera = ImageCamera(width=64, height=48, pixels_per_metre=20.0)
    blur = renderer(blur_px=2.0, edge_strength=3.0)
    ends = points_at_pixels(camera, np.array([[-500.0, 20.0], [600.0, 20.0]]))
    image = blur.render(ends, ((0, 1),), camera)
    assert image.shape == (1, 48, 64)
    assert image.min() >= 0 and image.max() <= 1
    # On the line, far from the ends, one stick reaches its own peak.
    np.testing.assert_allclose(image[0, 20], 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(image[0, 23], math.exp(-9 / 8), rtol=1e-12)


def test_responses_are_the_image_at_the_sensors() -> None:
    """W / columns and H / rows odd put every sensor on a pixel centre: there the responses
    are the unclipped image times the peak s / (sqrt(2 pi) sigma)."""
    camera = ImageCamera(width=50, height=40, pixels_per_metre=0.5)
    grid = SensorGrid(10, 8)
    centres = grid.centres(camera)
    assert np.all(centres == np.round(centres))
    blur = renderer(blur_px=2.5, edge_strength=STRENGTH)
    markers = points_at_pixels(camera, figure_frames(2, seed=6) * 0.45)
    images = blur.render(markers, FIGURE_STICKS, camera)
    responses = blur.responses(markers, FIGURE_STICKS, camera, grid)
    sampled = images[:, centres[:, 1].astype(int), centres[:, 0].astype(int)]
    peak = STRENGTH / (math.sqrt(2 * math.pi) * 2.5)
    assert blur.peak == pytest.approx(peak, rel=1e-15)
    assert responses.max() > 0.2 * peak
    np.testing.assert_allclose(sampled * peak, np.minimum(responses, peak), rtol=0,
                               atol=1e-14)


def test_real_frame_renders_and_predicts(clip) -> None:
    camera = ImageCamera.framing(clip.markers, 90.0, 80, 64)
    blur = renderer(blur_px=2.0)
    images = blur.render(clip.markers[:2], clip.sticks, camera)
    assert images.shape == (2, 64, 80)
    assert images.min() >= 0 and images.max() <= 1 and images.max() > 0.9
    responses = blur.responses(clip.markers, clip.sticks, camera, SensorGrid())
    assert responses.shape == (len(clip.markers), 80)
    assert np.all(np.isfinite(responses)) and np.all(responses >= 0)
    # A single frame (M, 3) is the one-frame batch.
    np.testing.assert_array_equal(blur.responses(clip.markers[0], clip.sticks, camera,
                                                 SensorGrid()), responses[:1])


def test_missing_marker_removes_its_sticks(clip) -> None:
    camera = ImageCamera.framing(clip.markers, 10.0, 160, 128)
    grid = SensorGrid()
    blur = renderer()
    hand = clip.marker_names.index("left_hand")
    frames = clip.markers[:3].copy()
    frames[1, hand] = np.nan
    kept = tuple(s for s in clip.sticks if hand not in s)
    got = blur.responses(frames, clip.sticks, camera, grid)
    np.testing.assert_allclose(got[1], blur.responses(frames[1], kept, camera, grid)[0],
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got[[0, 2]],
                                  blur.responses(frames[[0, 2]], clip.sticks, camera, grid))
    jac = blur.responses_jacobian(frames, clip.sticks, camera, grid)
    assert np.all(np.isfinite(jac))
    assert np.all(jac[1, :, hand * 3:hand * 3 + 3] == 0)
    image = blur.render(frames[1], clip.sticks, camera)
    assert np.all(np.isfinite(image))


# (h) bad input ----------------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [("blur_px", 0.0), ("blur_px", -1.0),
                                        ("blur_px", math.nan), ("blur_px", math.inf),
                                        ("edge_strength", 0.0), ("edge_strength", math.nan)])
def test_bad_config_names_its_key(key: str, value: float) -> None:
    with pytest.raises(ConfigError) as err:
        renderer(**{key: value})
    assert err.value.key == f"renderer.{key}"


@pytest.mark.parametrize("markers, sticks, match", [
    (np.zeros((1, 3, 2)), ((0, 1),), "markers must be"),
    (np.zeros(3), ((0, 1),), "markers must be"),
    (np.zeros((2, 1, 3, 3)), ((0, 1),), "markers must be"),
    (np.zeros((1, 3, 3)), ((0, 3),), "out of range"),
    (np.zeros((1, 3, 3)), ((-1, 2),), "out of range"),
    (np.zeros((1, 3, 3)), ((0, 1, 2),), "pairs"),
    (np.zeros((1, 3, 3)), ((0, 1.5),), "integer"),
])
def test_bad_shapes_raise_value_error(markers, sticks, match: str) -> None:
    blur = renderer()
    camera, grid = ImageCamera(), SensorGrid()
    for call in (lambda: blur.responses(markers, sticks, camera, grid),
                 lambda: blur.responses_jacobian(markers, sticks, camera, grid),
                 lambda: blur.render(markers, sticks, camera)):
        with pytest.raises(ValueError, match=match):
            call()


def test_casadi_markers_of_wrong_size_raise() -> None:
    with pytest.raises(ValueError, match=r"M\*3"):
        renderer().casadi_responses(casadi.SX.sym("x", 7), ((0, 1),), ImageCamera(),
                                    SensorGrid())
    with pytest.raises(ValueError, match="out of range"):
        renderer().casadi_responses(casadi.SX.sym("x", 6), ((0, 2),), ImageCamera(),
                                    SensorGrid())


# the plugin -------------------------------------------------------------------------------

def test_plugin_class_is_registered_and_usable() -> None:
    assert bayesmotion_plugins() == [AnalyticBlurRenderer]
    assert _class_problem(AnalyticBlurRenderer) is None
    assert AnalyticBlurRenderer.name == "analytic_blur"
    assert AnalyticBlurRenderer.capabilities == {"sensors", "images", "gradient", "casadi"}
    default = AnalyticBlurRenderer()
    assert default.config.blur_px == 8.0 and default.config.edge_strength == 1.0


def test_plugin_manager_loads_it_and_hydra_types_its_config() -> None:
    """Through the real discovery (as a local module until its entry point is declared)."""
    from omegaconf import OmegaConf
    from omegaconf.errors import ValidationError

    from bayesmotion.plugin_manager import discover

    registry = discover({**os.environ, "BAYESMOTION_PLUGINS": "bayesmotion.plugins.analytic_blur"})
    assert registry.broken == []
    assert registry.get("renderer", "analytic_blur") is AnalyticBlurRenderer
    node = OmegaConf.structured(AnalyticBlurConfig)
    assert node.blur_px == 8.0 and node.edge_strength == 1.0
    with pytest.raises(ValidationError):
        node.blur_px = "wide"


def test_no_sticks_give_zero() -> None:
    blur = renderer()
    camera, grid = ImageCamera(), SensorGrid()
    markers = np.zeros((2, 3, 3))
    assert np.all(blur.responses(markers, (), camera, grid) == 0)
    assert blur.responses_jacobian(markers, (), camera, grid).shape == (2, 80, 9)


def test_responses_come_with_the_jacobian_in_one_pass() -> None:
    # The fused pass sums the very terms stick_responses sums, in another grouping: equal
    # to rounding (1e-12 of the largest response).
    pixels = figure_frames(4)
    pixels[2, 1] = np.nan                         # a stick with a missing end adds nothing
    centres = SensorGrid(10, 8).centres(ImageCamera(width=100, height=110))
    responses, jacobian = model.stick_responses_and_jacobian(pixels, FIGURE_STICKS, centres,
                                                             SIGMA, STRENGTH)
    alone = model.stick_responses(pixels, FIGURE_STICKS, centres, SIGMA, STRENGTH)
    np.testing.assert_allclose(responses, alone, rtol=0, atol=1e-12 * np.abs(alone).max())
    np.testing.assert_array_equal(jacobian, model.stick_responses_jacobian(
        pixels, FIGURE_STICKS, centres, SIGMA, STRENGTH))
