"""The ``pyrender`` renderer: it draws where the project's ImageCamera says, at the radius it
is given, over the background it is given, and fails with one clear line without OpenGL.

Drawing needs OpenGL (headless: EGL on Mesa's software renderer); where it cannot start, the
drawing tests are skipped with the renderer's own message and the rest still run.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

from bayesmotion.errors import ConfigError, DataError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.plugins.pyrender_renderer import (
    PyrenderConfig,
    PyrenderRenderer,
    bayesmotion_plugins,
)
from bayesmotion.plugins.pyrender_renderer.renderer import stick_matrices

from conftest import REPO, opengl_problem, require

# Found, not imported: importing pyrender loads OpenGL, which must come after the plugin
# has chosen the headless platform.
if importlib.util.find_spec("pyrender") is None:
    pytest.skip("pyrender is not installed", allow_module_level=True)

WIDTH, HEIGHT, SCALE = 160, 128, 50.0


@pytest.fixture(scope="module")
def opengl():
    problem = opengl_problem()
    require(problem is None, f"no OpenGL: {problem}")


def renderer(**options) -> PyrenderRenderer:
    return PyrenderRenderer(PyrenderConfig(plugin="pyrender", **options))


def flat(**options) -> PyrenderRenderer:
    """Unlit white figure on black: the image is the figure's coverage of each pixel."""
    return renderer(ambient=1.0, light_intensity=0.0, **options)


def camera(azimuth: float = 0.0) -> ImageCamera:
    return ImageCamera(azimuth, WIDTH, HEIGHT, SCALE, (0.0, 1.0))


def centroid(image: np.ndarray) -> np.ndarray:
    rows, columns = np.mgrid[:image.shape[0], :image.shape[1]]
    return np.array([(image * columns).sum(), (image * rows).sum()]) / image.sum()


def dot(point) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
    """A one-frame "figure" that is only a sphere at ``point``: a zero-length stick is not
    drawn, its joint spheres are."""
    return np.array([[point, point]], dtype=np.float64), ((0, 1),)


def distance_to_segment(shape, a, b) -> np.ndarray:
    """Pixel distance of every pixel centre of an image ``shape`` to the segment a-b."""
    rows, columns = np.mgrid[:shape[0], :shape[1]]
    p = np.stack([columns, rows], axis=-1).astype(float)
    ab = b - a
    s = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)


# -- the camera ----------------------------------------------------------------------------

@pytest.mark.parametrize("azimuth", [0.0, 90.0])
@pytest.mark.parametrize("point", [(0.0, 0.0, 1.0), (0.7, -0.4, 1.6), (-0.9, 0.5, 0.3)])
def test_a_sphere_lands_where_the_image_camera_projects_it(opengl, azimuth, point):
    cam = camera(azimuth)
    markers, sticks = dot(point)
    image = flat(radius=0.05)._draw(markers, sticks, cam, None)[0][0]
    assert image.sum() > 10                     # about pi * 2.5^2 pixels of coverage
    assert np.allclose(centroid(image), cam.to_pixels(np.array(point)), atol=1.0)


@pytest.mark.parametrize("azimuth", [0.0, 90.0])
def test_the_image_is_not_mirrored(opengl, azimuth):
    cam = camera(azimuth)
    right, _, up = cam.axes
    centre = np.array([0.0, 0.0, 1.0])
    draw = flat(radius=0.05)
    at = {}
    for name, point in {"centre": centre, "right": centre + 0.6 * right,
                        "up": centre + 0.6 * up}.items():
        markers, sticks = dot(point)
        at[name] = centroid(draw.render(markers, sticks, cam)[0])
    assert at["right"][0] > at["centre"][0] + 20          # right is to larger columns
    assert at["up"][1] < at["centre"][1] - 20             # up is to smaller rows


# -- the figure ----------------------------------------------------------------------------

def test_a_stick_is_drawn_between_its_projected_ends_and_nowhere_else(opengl):
    cam = camera(30.0)
    markers = np.array([[[-0.6, 0.2, 0.5], [0.5, -0.3, 1.5]]])
    image = renderer(radius=0.03, background_level=0.2).render(markers, ((0, 1),), cam)[0]
    a, b = cam.to_pixels(markers[0])
    for s in np.linspace(0.0, 1.0, 21):
        column, row = np.rint(a + s * (b - a)).astype(int)
        assert image[row, column] > 0.6, (s, image[row, column])
    far = distance_to_segment(image.shape, a, b) > 0.03 * SCALE + 2.0
    assert np.all(image[far] == 0.2)


@pytest.mark.parametrize("radius", [0.03, 0.08])
def test_the_drawn_radius_is_radius_times_pixels_per_metre(opengl, radius):
    cam = camera(0.0)
    markers = np.array([[[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]]])     # along the image rows
    image = flat(radius=radius, joint_radius=0.0).render(markers, ((0, 1),), cam)[0]
    widths = image[:, 40:120].sum(axis=0)                        # coverage down each column
    assert np.allclose(widths, 2 * radius * SCALE, atol=1.5), widths


def test_stick_radius_overrides_radius_by_marker_names(opengl):
    cam = camera(0.0)
    markers = np.array([[[-1.0, 0.0, 1.5], [1.0, 0.0, 1.5], [-1.0, 0.0, 0.5],
                         [1.0, 0.0, 0.5]]])
    sticks = ((0, 1), (2, 3))
    draw = flat(radius=0.02, joint_radius=0.0, stick_radius={"rknee-lknee": 0.08})
    image = draw.render(markers, sticks, cam, marker_names=("a", "b", "lknee", "rknee"))[0]
    top, bottom = cam.to_pixels(markers[0, [0, 2]])[:, 1].round().astype(int)
    column = image[:, 80]
    assert abs(column[top - 10:top + 10].sum() - 0.02 * 2 * SCALE) < 1.5
    assert abs(column[bottom - 10:bottom + 10].sum() - 0.08 * 2 * SCALE) < 1.5
    # Without names, the keys are marker indices.
    by_index = flat(radius=0.02, joint_radius=0.0, stick_radius={"2-3": 0.08})
    assert np.array_equal(by_index.render(markers, sticks, cam)[0], image)


def test_sticks_with_a_nan_end_and_nan_markers_are_not_drawn(opengl):
    cam = camera(0.0)
    markers = np.array([[[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.0, 0.2]]])
    draw = renderer(radius=0.03)
    whole = draw.render(markers, ((0, 1), (1, 2)), cam)[0]
    hidden = markers.copy()
    hidden[0, 2] = np.nan
    without = draw.render(hidden, ((0, 1), (1, 2)), cam)[0]
    assert np.array_equal(without, draw.render(markers, ((0, 1),), cam)[0])
    assert not np.array_equal(without, whole)
    nothing = draw.render(np.full((2, 3, 3), np.nan), ((0, 1), (1, 2)), cam)
    assert np.all(nothing == 0.0)


def test_the_figure_is_shaded_white_and_figure_level_sets_its_grey(opengl):
    cam = camera(0.0)
    markers = np.array([[[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]]])
    white = renderer(radius=0.1).render(markers, ((0, 1),), cam)[0]
    centre_row = int(round(cam.to_pixels(markers[0, 0])[1]))
    profile = white[centre_row - 5:centre_row + 6, 80]
    assert profile[5] > 0.97                                # facing the light: white
    assert profile[5] > profile[1] and profile[5] > profile[-2]  # darker toward the rim
    half = renderer(radius=0.1, figure_level=0.5, background_level=1.0)
    grey = half.render(markers, ((0, 1),), cam)[0]
    assert grey[centre_row, 80] == pytest.approx(0.5 * white[centre_row, 80], abs=0.01)
    assert grey[5, 5] == 1.0


# -- backgrounds ---------------------------------------------------------------------------

def stick_frames(n: int = 3) -> np.ndarray:
    return np.repeat(np.array([[[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0]]]), n, axis=0)


def test_noise_background_is_reproducible_with_its_seed_and_leaves_the_figure(opengl):
    cam = camera(0.0)
    markers = stick_frames()
    noisy = renderer(background="noise", background_level=0.3, noise_std=0.05, seed=4)
    first = noisy.render(markers, ((0, 1),), cam)
    assert np.array_equal(first, noisy.render(markers, ((0, 1),), cam))
    other = renderer(background="noise", background_level=0.3, noise_std=0.05, seed=5)
    assert not np.array_equal(first, other.render(markers, ((0, 1),), cam))
    assert not np.array_equal(first[0], first[1])                # new noise every frame
    corner = first[:, :20, :20]
    assert corner.mean() == pytest.approx(0.3, abs=0.01)
    assert corner.std() == pytest.approx(0.05, abs=0.01)
    plain = renderer(background_level=0.3).render(markers, ((0, 1),), cam)
    row = int(round(cam.to_pixels(markers[0, 0])[1]))
    assert np.array_equal(first[:, row, 60:100], plain[:, row, 60:100])  # covered: no noise


def test_texture_background_is_read_from_an_image_file(opengl, tmp_path):
    import cv2

    texture = np.tile(np.linspace(0, 255, WIDTH).round().astype(np.uint8), (HEIGHT, 1))
    path = tmp_path / "wall.png"
    cv2.imwrite(str(path), texture)
    cam = camera(0.0)
    markers = stick_frames(2)
    images = renderer(background="texture", texture_path=str(path)).render(
        markers, ((0, 1),), cam)
    a, b = cam.to_pixels(markers[0])
    far = distance_to_segment(images.shape[1:], a, b) > 0.04 * SCALE + 2.0
    assert np.allclose(images[0][far], (texture / 255.0)[far])
    assert np.array_equal(images[0], images[1])


def test_a_missing_or_unreadable_texture_is_a_clear_error(tmp_path):
    markers, sticks = stick_frames(1), ((0, 1),)
    missing = tmp_path / "nope.png"
    with pytest.raises(ConfigError, match="renderer.texture_path") as error:
        renderer(background="texture", texture_path=str(missing)).render(
            markers, sticks, camera())
    assert str(missing) in str(error.value)
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    with pytest.raises(DataError, match="broken.png"):
        renderer(background="texture", texture_path=str(broken)).render(
            markers, sticks, camera())


# -- a real clip ---------------------------------------------------------------------------

def test_twenty_frames_of_a_deepmimic_clip(opengl):
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    clip = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    markers = clip.markers[:20]
    cam = ImageCamera.framing(clip.markers, 45.0, WIDTH, HEIGHT)
    draw = renderer()
    images = draw.render(markers, clip.sticks, cam, marker_names=clip.marker_names)
    assert images.shape == (20, HEIGHT, WIDTH) and images.dtype == np.float64
    assert images.min() >= 0.0 and images.max() <= 1.0
    assert np.all(images.max(axis=(1, 2)) > 0.9)                 # the figure in every frame
    assert not np.array_equal(images[0], images[10])             # and it moves
    # Every marker's pixel is on the figure (framing keeps them inside the image).
    u, v = np.rint(cam.to_pixels(markers)).astype(int).transpose(2, 0, 1)
    assert np.all(images[np.arange(20)[:, None], v, u] > 0.3)
    rgb = draw.render_rgb(markers[:2], clip.sticks, cam)
    assert rgb.shape == (2, HEIGHT, WIDTH, 3) and rgb.dtype == np.uint8
    grey = np.rint(draw.render(markers[:2], clip.sticks, cam) * 255).astype(np.uint8)
    assert np.array_equal(rgb, np.repeat(grey[..., None], 3, axis=-1))
    # The camera's distance follows the frames drawn, which moves OpenGL's rounding only.
    assert np.abs(grey / 255.0 - images[:2]).max() <= 1.5 / 255


# -- configuration, plugin, failure --------------------------------------------------------

@pytest.mark.parametrize("options, key", [
    ({"radius": -0.1}, "renderer.radius"),
    ({"radius": float("nan")}, "renderer.radius"),
    ({"joint_radius": -1.0}, "renderer.joint_radius"),
    ({"stick_radius": {"0-1": 0.0}}, "renderer.stick_radius.0-1"),
    ({"stick_radius": {"0-7": 0.1}}, "renderer.stick_radius"),
    ({"background": "fog"}, "renderer.background"),
    ({"background": "texture"}, "renderer.texture_path"),
    ({"background_level": 1.5}, "renderer.background_level"),
    ({"figure_level": -0.1}, "renderer.figure_level"),
    ({"noise_std": -1.0}, "renderer.noise_std"),
    ({"ambient": -0.5}, "renderer.ambient"),
    ({"light_intensity": float("inf")}, "renderer.light_intensity"),
    ({"sections": 2}, "renderer.sections"),
])
def test_bad_configs_name_their_key(options, key):
    with pytest.raises(ConfigError) as error:
        renderer(**options).render(stick_frames(1), ((0, 1),), camera())
    assert error.value.key == key


def test_the_plugin_is_declared_and_its_config_is_a_hydra_schema():
    from omegaconf import OmegaConf

    assert bayesmotion_plugins() == [PyrenderRenderer]
    assert PyrenderRenderer.name == "pyrender" and PyrenderRenderer.kind == "renderer"
    assert PyrenderRenderer.capabilities == frozenset({"images"})
    schema = OmegaConf.structured(PyrenderConfig(plugin="pyrender"))
    assert schema.radius == 0.04 and schema.joint_radius is None
    merged = OmegaConf.merge(schema, {"stick_radius": {"lknee-lankle": 0.05}})
    assert merged.stick_radius["lknee-lankle"] == 0.05


def test_discovering_the_plugin_loads_no_opengl():
    code = ("import sys, bayesmotion.plugins.pyrender_renderer; "
            "print(sorted(m for m in ('OpenGL', 'pyrender', 'trimesh') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_stick_matrices_turn_the_unit_cylinder_onto_each_stick():
    rng = np.random.default_rng(0)
    starts, ends = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    ends[4] = starts[4]                                      # zero length
    ends[5, 1] = np.nan                                      # a NaN end
    radii = rng.uniform(0.01, 0.1, 6)
    matrices, drawn = stick_matrices(starts, ends, radii)
    assert drawn.tolist() == [True] * 4 + [False, False]
    for m, a, b, r in zip(matrices[:4], starts, ends, radii):
        assert np.allclose(m[:3, :3] @ [0, 0, -0.5] + m[:3, 3], a)
        assert np.allclose(m[:3, :3] @ [0, 0, 0.5] + m[:3, 3], b)
        assert np.allclose(np.linalg.norm(m[:3, :2], axis=0), r)
        assert np.allclose(m[:3, :2].T @ (b - a), 0.0)       # the cross-section is normal
        assert np.linalg.det(m[:3, :3]) > 0                   # a rotation, not a mirror


FAIL_SCRIPT = """
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.errors import PluginError
from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer
import numpy as np
try:
    PyrenderRenderer().render(np.zeros((1, 2, 3)), ((0, 1),), ImageCamera())
except PluginError as error:
    print(error)
"""


@pytest.mark.parametrize("env, platform", [
    ({"PYOPENGL_PLATFORM": "nonexistent"}, "PYOPENGL_PLATFORM=nonexistent"),
    ({"PYOPENGL_PLATFORM": "egl", "EGL_DEVICE_ID": "99"}, "EGL device 99"),
])
def test_without_opengl_the_error_is_one_clear_line(env, platform):
    done = subprocess.run([sys.executable, "-c", FAIL_SCRIPT], capture_output=True, text=True,
                          cwd=REPO, timeout=120, env={**os.environ, **env})
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1, done.stdout
    message = lines[0]
    assert "OpenGL could not be initialised" in message and platform in message
    assert "libegl1" in message and "PYOPENGL_PLATFORM=osmesa" in message
    assert "Traceback" not in done.stdout + done.stderr
