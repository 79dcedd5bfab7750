"""Renderer ``pyrender``: the stick figure drawn as lit cylinders by OpenGL (paper section 4's
cylinder model), seen by the project's orthographic
:class:`~bayesmotion.imaging.camera.ImageCamera`.

What it is for: synthetic "video" of motion capture with a real renderer's look (shading,
occlusion, anti-aliased edges, a background to ignore), which the edge-sensor observation
turns into sensor responses with the same pipeline it applies to real footage.

How a frame is made. The figure is two instanced meshes: a unit cylinder posed once per
stick (each pose scales it to the stick's radius and length and turns its axis onto the
stick) and a unit sphere posed once per joint, so a frame costs two draws and one read-back
whatever the number of sticks. One scene (camera and light) serves every frame of a call,
and one OpenGL context every call of an image size. The camera is pyrender's orthographic
camera with ``xmag = (W / 2) / pixels_per_metre`` (and ``ymag`` likewise), turned like the
ImageCamera and centred on its ``centre``, so a world point lands on the pixel
:meth:`ImageCamera.to_pixels` gives. The figure is drawn white over a transparent
background; the alpha that OpenGL's multisampling leaves is the figure's coverage of each
pixel, which composites the figure over the background (plain, noise or an image) without
lighting the background and with anti-aliased edges.

Images are reproducible for the same input. The camera is placed along the line of sight a
metre in front of the frames drawn, so the same frame drawn within a different sequence can
differ by OpenGL's rounding (one grey level at a few edge pixels).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Optional

import numpy as np

from bayesmotion.config.checks import check_values, number
from bayesmotion.errors import ConfigError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import PluginConfig, Renderer
from bayesmotion.plugins.pyrender_renderer import gl
from bayesmotion.progress import progress

log = logging.getLogger(__name__)

BACKGROUNDS = ("plain", "noise", "texture")
#: pyrender's metallic-roughness shader gives a white, rough, non-metal surface facing a
#: directional light of intensity I the linear brightness I * (1 - 0.04)^2 / pi (diffuse
#: albedo and Fresnel term at its minimum roughness 0.04); this turns ``light_intensity``
#: into pyrender's intensity so that 1.0 means "full white where the surface faces it".
LIGHT_SCALE = math.pi / 0.96 ** 2
#: Sticks shorter than this (metres) are not drawn: they have no direction.
MIN_LENGTH = 1e-9


@dataclass
class PyrenderConfig(PluginConfig):
    """Options of the ``pyrender`` renderer.

    Attributes:
        radius: cylinder radius of every stick, metres.
        stick_radius: per-stick radii overriding ``radius``, keyed ``"A-B"`` by the names
            of the stick's two markers (either order); without marker names (see
            :meth:`PyrenderRenderer.render`) the names are the marker indices, ``"0-1"``.
        joint_radius: radius of the sphere drawn at every marker that ends a stick (rounds
            the joints); None is ``radius``, 0 draws none.
        background: "plain" (``background_level``), "noise" (Gaussian grey noise around
            ``background_level``, ``noise_std``, new in every frame, reproducible with
            ``seed``) or "texture" (the image ``texture_path``, stretched to the frame).
        background_level: grey of the plain background and mean of the noise, in [0, 1].
        noise_std: standard deviation of the noise background, grey levels.
        seed: seed of the noise background.
        texture_path: image file of the texture background (any format OpenCV reads;
            converted to grey).
        light_intensity: brightness a light from the camera adds to a surface facing it,
            as a fraction of white (linear, before pyrender's gamma 2.2 encoding).
        ambient: brightness every surface gets, as a fraction of white. With
            ``ambient + light_intensity = 1`` a surface facing the camera is exactly
            ``figure_level``; ``ambient = 1, light_intensity = 0`` gives a flat silhouette.
        figure_level: grey of the (lit) figure, in [0, 1]: 1 draws a white figure, 0 a
            black one (use a bright background then).
        sections: sides of each cylinder's polygon (its outline is within
            ``1 - cos(pi / sections)`` of a true circle: 1.9% at 16, under a tenth of a
            pixel for 4 cm at 100 pixels per metre); more sections cost frame rate under
            software OpenGL. The joint spheres' detail follows their size in pixels.
    """

    radius: float = number(0.04, gt=0, le=10)
    stick_radius: dict[str, float] = number(default_factory=dict, gt=0, le=10)
    joint_radius: Optional[float] = number(None, ge=0, le=10)
    background: str = "plain"
    background_level: float = number(0.0, ge=0, le=1)
    noise_std: float = number(0.1, ge=0, le=10)
    seed: int = number(0, ge=0, lt=2 ** 63)
    texture_path: Optional[str] = None
    light_intensity: float = number(0.7, ge=0, le=10)
    ambient: float = number(0.3, ge=0, le=10)
    figure_level: float = number(1.0, ge=0, le=1)
    sections: int = number(16, ge=3, le=256)


def check_config(cfg: PyrenderConfig) -> None:
    """Refuse values that cannot draw a figure, naming the key (``renderer.KEY``); the
    numbers are checked against their declared bounds (:func:`check_values`) first."""
    check_values(cfg, "renderer")
    if cfg.background not in BACKGROUNDS:
        raise ConfigError("renderer.background", f"must be one of {', '.join(BACKGROUNDS)}, "
                                                 f"got {cfg.background!r}")
    if cfg.background == "texture":
        if not cfg.texture_path:
            raise ConfigError("renderer.texture_path", "is needed by "
                                                       "renderer.background=texture")
        if not Path(cfg.texture_path).is_file():
            raise ConfigError("renderer.texture_path",
                              f"no such image file '{cfg.texture_path}'")


def stick_radii(cfg: PyrenderConfig, sticks: tuple[tuple[int, int], ...],
                names: tuple[str, ...]) -> np.ndarray:
    """The radius ``(S,)`` of every stick: ``stick_radius["A-B"]`` (or ``"B-A"``) where
    given, else ``radius``; a key that names no stick is an error (a misspelt name would
    otherwise be silently ignored)."""
    overrides = {str(k): float(v) for k, v in dict(cfg.stick_radius).items()}
    radii, used = [], set()
    for a, b in sticks:
        for key in (f"{names[a]}-{names[b]}", f"{names[b]}-{names[a]}"):
            if key in overrides:
                radii.append(overrides[key])
                used.add(key)
                break
        else:
            radii.append(float(cfg.radius))
    unknown = sorted(set(overrides) - used)
    if unknown:
        known = ", ".join(f"{names[a]}-{names[b]}" for a, b in sticks)
        raise ConfigError("renderer.stick_radius", f"no stick {', '.join(unknown)}; the "
                                                   f"sticks are {known}")
    return np.array(radii, dtype=np.float64)


def stick_matrices(starts: np.ndarray, ends: np.ndarray,
                   radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(S, 4, 4)`` that turn a unit cylinder (radius 1, height 1, axis +z, centred
    at the origin) into each stick from ``starts (S, 3)`` to ``ends (S, 3)`` with ``radii
    (S,)``, and ``drawn (S,)``: False for a stick with a NaN end or of zero length (its pose
    is the identity, unused)."""
    axis = ends - starts
    length = np.linalg.norm(axis, axis=1)
    drawn = np.all(np.isfinite(axis), axis=1) & (length > MIN_LENGTH)
    z = np.where(drawn[:, None], axis / np.where(drawn, length, 1.0)[:, None], [0, 0, 1])
    # Any unit vector not parallel to the axis makes the other two columns.
    helper = np.where((np.abs(z[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    matrices = np.tile(np.eye(4), (len(axis), 1, 1))
    scale = np.stack([radii, radii, np.where(drawn, length, 1.0)], axis=1)
    matrices[:, :3, :3] = np.stack([x, y, z], axis=2) * scale[:, None, :]
    matrices[:, :3, 3] = np.where(drawn[:, None], (starts + ends) / 2.0, 0.0)
    matrices[~drawn] = np.eye(4)
    return matrices, drawn


def unit_cylinder(sections: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(positions (V, 3), normals (V, 3), faces (F, 3))`` of a closed cylinder of radius 1
    and height 1 along +z, centred at the origin, faces wound counter-clockwise seen from
    outside. The side and the caps have their own vertices, so the side's normals stay
    radial to its ends (a mesh that shares the rim, as trimesh's does, darkens the side
    toward both ends once its normals are interpolated)."""
    angle = 2.0 * np.pi * np.arange(sections) / sections
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(sections)], axis=1)
    bottom, top = ring + [0.0, 0.0, -0.5], ring + [0.0, 0.0, 0.5]
    k = np.arange(sections)
    k1 = (k + 1) % sections
    n = sections
    side = np.concatenate([np.stack([k, k1, n + k1], 1), np.stack([k, n + k1, n + k], 1)])
    # Caps: a centre vertex and a ring each, after the side's 2n vertices.
    b0, t0 = 2 * n, 3 * n + 1
    bottom_cap = np.stack([np.full(n, b0), b0 + 1 + k1, b0 + 1 + k], 1)
    top_cap = np.stack([np.full(n, t0), t0 + 1 + k, t0 + 1 + k1], 1)
    positions = np.concatenate([bottom, top, [[0.0, 0.0, -0.5]], bottom, [[0.0, 0.0, 0.5]],
                                top])
    normals = np.concatenate([ring, ring, np.tile([0.0, 0.0, -1.0], (n + 1, 1)),
                              np.tile([0.0, 0.0, 1.0], (n + 1, 1))])
    faces = np.concatenate([side, bottom_cap, top_cap])
    return positions, normals, faces


#: How far inside a true circle an icosphere's outline can fall, per subdivision level, as
#: a fraction of its radius (its flattest face's centre; measured on trimesh's icospheres).
ICOSPHERE_DEFICIT = {1: 0.066, 2: 0.018, 3: 0.0046, 4: 0.0012}
#: The largest outline error, in pixels, the sphere detail is chosen for.
OUTLINE_TOLERANCE_PX = 0.25


def sphere_subdivisions(radius_px: float) -> int:
    """The coarsest icosphere whose outline stays within :data:`OUTLINE_TOLERANCE_PX` of a
    circle of ``radius_px`` pixels (the finest, 4, beyond 200 pixels). Software OpenGL
    (Mesa's llvmpipe) spends its time in pyrender's vertex shader, so the vertex count is
    the frame rate: each level has four times the vertices of the one before."""
    for level, deficit in ICOSPHERE_DEFICIT.items():
        if deficit * radius_px <= OUTLINE_TOLERANCE_PX:
            return level
    return max(ICOSPHERE_DEFICIT)


def unit_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(positions, normals, faces)`` of an icosphere of radius 1 (42 vertices at 1
    subdivision, 162 at 2, 642 at 3, 2562 at 4)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    positions = np.asarray(sphere.vertices, dtype=np.float64)
    return positions, positions / np.linalg.norm(positions, axis=1, keepdims=True), \
        np.asarray(sphere.faces, dtype=np.int64)


def camera_pose(camera: ImageCamera, depth: float) -> np.ndarray:
    """The pose of pyrender's camera (it looks along its -z with +y up) for ``camera``:
    columns right, up, minus the view direction; placed at the image centre, ``depth``
    metres along the view direction."""
    right, view, up = camera.axes
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = right, up, -view
    pose[:3, 3] = camera.centre[0] * right + camera.centre[1] * up + depth * view
    return pose


class PyrenderRenderer(Renderer):
    """Draws frames ``(T, M, 3)`` as lit cylinders by OpenGL (pyrender, offscreen)."""

    name: ClassVar[str] = "pyrender"
    Config: ClassVar[type] = PyrenderConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"images"})

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self._geometry: dict[tuple[int, int], tuple[tuple[np.ndarray, ...], ...]] = {}
        self._texture: tuple[tuple[str, int, int], np.ndarray] | None = None

    # -- the figure ---------------------------------------------------------------------

    def _unit_geometry(self, joint_radius_px: float
                       ) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """The unit cylinder and sphere as arrays, made once per level of detail."""
        key = (int(self.config.sections), sphere_subdivisions(joint_radius_px))
        if key not in self._geometry:
            self._geometry[key] = (unit_cylinder(key[0]), unit_sphere(key[1]))
        return self._geometry[key]

    def _scene(self, camera: ImageCamera, near_depth: float, far_depth: float):
        """A scene with the camera and a light from the camera; the figure is added per
        frame."""
        import pyrender

        cfg = self.config
        ambient = float(cfg.ambient)
        scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0],
                               ambient_light=[ambient, ambient, ambient])
        # The camera sits 1 m in front of the nearest surface; depth is linear under an
        # orthographic projection, so the range costs no precision.
        reach = self._largest_radius() + 1.0
        lens = pyrender.OrthographicCamera(
            xmag=(camera.width / 2.0) / camera.pixels_per_metre,
            ymag=(camera.height / 2.0) / camera.pixels_per_metre,
            znear=reach / 2.0, zfar=(far_depth - near_depth) + 2.0 * reach)
        pose = camera_pose(camera, near_depth - reach)
        scene.add(lens, pose=pose)
        light = pyrender.DirectionalLight(color=[1.0, 1.0, 1.0],
                                          intensity=float(cfg.light_intensity) * LIGHT_SCALE)
        scene.add(light, pose=pose)
        return scene

    def _largest_radius(self) -> float:
        cfg = self.config
        values = [float(cfg.radius), *(float(v) for v in dict(cfg.stick_radius).values())]
        if cfg.joint_radius is not None:
            values.append(float(cfg.joint_radius))
        return max(values)

    # -- the background -----------------------------------------------------------------

    def _backgrounds(self, n_frames: int, camera: ImageCamera) -> np.ndarray:
        """``(T, H, W)`` background grey, or ``(1, H, W)`` when it is the same every frame."""
        cfg = self.config
        shape = (camera.height, camera.width)
        if cfg.background == "plain":
            return np.full((1, *shape), float(cfg.background_level))
        if cfg.background == "noise":
            rng = np.random.default_rng(int(cfg.seed))
            noise = rng.standard_normal((n_frames, *shape)) * float(cfg.noise_std)
            return np.clip(float(cfg.background_level) + noise, 0.0, 1.0)
        return self._texture_image(camera)[None]

    def _texture_image(self, camera: ImageCamera) -> np.ndarray:
        """The texture file as grey, stretched to the image; read once per file and size."""
        key = (str(self.config.texture_path), camera.width, camera.height)
        if self._texture is None or self._texture[0] != key:
            import cv2

            from bayesmotion.imaging.video_files import read_image

            image = read_image(self.config.texture_path)
            resized = cv2.resize(image, (camera.width, camera.height),
                                 interpolation=cv2.INTER_AREA)
            self._texture = (key, np.clip(resized, 0.0, 1.0))
        return self._texture[1]

    # -- drawing ------------------------------------------------------------------------

    def render(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
               camera: ImageCamera, *,
               marker_names: tuple[str, ...] | None = None) -> np.ndarray:
        """Grey images ``(T, H, W)`` float64 in [0, 1] of frames ``markers (T, M, 3)``
        (metres, z up), each stick ``(a, b)`` a cylinder from marker a to marker b, seen by
        ``camera``. Sticks with a NaN end and markers that are NaN are not drawn.
        ``marker_names`` (M names) resolve the keys of ``stick_radius``; without them the
        keys are marker indices ("0-1")."""
        coverage, shade, backgrounds = self._draw(markers, sticks, camera, marker_names)
        level = float(self.config.figure_level)
        images = level * shade + backgrounds * (1.0 - coverage)
        return np.clip(images, 0.0, 1.0)

    def render_rgb(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
                   camera: ImageCamera, *,
                   marker_names: tuple[str, ...] | None = None) -> np.ndarray:
        """The frames of :meth:`render` as ``(T, H, W, 3)`` uint8 RGB (grey in all three
        channels), ready for :func:`bayesmotion.imaging.video_files.write_video` or an image
        viewer."""
        images = self.render(markers, sticks, camera, marker_names=marker_names)
        grey = np.rint(images * 255.0).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=-1)

    def _draw(self, markers: np.ndarray, sticks: tuple[tuple[int, int], ...],
              camera: ImageCamera, marker_names: tuple[str, ...] | None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per frame: the figure's coverage (alpha) and premultiplied white shade, both
        ``(T, H, W)`` in [0, 1], and the backgrounds."""
        cfg = self.config
        check_config(cfg)
        markers = np.asarray(markers, dtype=np.float64)
        if markers.ndim != 3 or markers.shape[2] != 3:
            raise ValueError(f"markers must be (T, M, 3), got shape {markers.shape}")
        n_frames, n_markers = markers.shape[:2]
        sticks = tuple((int(a), int(b)) for a, b in sticks)
        bad = [s for s in sticks if not (0 <= s[0] < n_markers and 0 <= s[1] < n_markers)]
        if bad:
            raise ValueError(f"sticks {bad} name markers outside 0..{n_markers - 1}")
        names = (tuple(str(n) for n in marker_names) if marker_names is not None
                 else tuple(str(i) for i in range(n_markers)))
        if len(names) != n_markers:
            raise ValueError(f"{len(names)} marker names for {n_markers} markers")
        radii = stick_radii(cfg, sticks, names)
        joint_radius = float(cfg.radius if cfg.joint_radius is None else cfg.joint_radius)
        joints = np.array(sorted({i for s in sticks for i in s}) if joint_radius > 0 else [],
                          dtype=np.int64)
        backgrounds = self._backgrounds(n_frames, camera)
        coverage = np.zeros((n_frames, camera.height, camera.width))
        shade = np.zeros_like(coverage)
        if n_frames == 0:
            return coverage, shade, backgrounds[:0]

        depth = markers @ camera.view_direction
        depth = depth[np.isfinite(depth)]
        near, far = (float(depth.min()), float(depth.max())) if depth.size else (0.0, 0.0)
        started = time.perf_counter()
        offscreen = gl.offscreen_renderer(camera.width, camera.height)
        scene = self._scene(camera, near, far)
        figure = _Figure(scene, self._unit_geometry(joint_radius * camera.pixels_per_metre))
        index = np.array(sticks, dtype=np.int64).reshape(-1, 2)
        import pyrender

        for t in progress(range(n_frames), desc="pyrender", unit="frame"):
            frame = markers[t]
            matrices, drawn = stick_matrices(frame[index[:, 0]], frame[index[:, 1]], radii)
            points = frame[joints]
            points = points[np.all(np.isfinite(points), axis=1)]
            spheres = np.tile(np.diag([joint_radius, joint_radius, joint_radius, 1.0]),
                              (len(points), 1, 1))
            spheres[:, :3, 3] = points
            figure.pose(matrices[drawn], spheres)
            try:
                colour, _ = offscreen.render(scene, flags=pyrender.RenderFlags.RGBA)
            except Exception as error:  # pyrender's draw: shader or context failures
                raise gl.opengl_error(error, "used to draw") from error
            coverage[t] = colour[..., 3] / 255.0
            shade[t] = colour[..., 0] / 255.0
        figure.clear()
        elapsed = time.perf_counter() - started
        log.debug("pyrender drew %d frames of %dx%d in %.2f s (%.0f frames/s)", n_frames,
                  camera.width, camera.height, elapsed, n_frames / max(elapsed, 1e-9))
        return coverage, shade, backgrounds


class _Figure:
    """The figure's nodes in a scene: one instanced mesh of every stick's cylinder and one of
    every joint's sphere, replaced each frame.

    Why instanced: pyrender binds the material, the lights and a dozen uniforms again for
    every node it draws (measured: about a millisecond of CPU per node under Mesa's
    software OpenGL), so 35 nodes (17 sticks, 18 joints) held a DeepMimic clip to about
    10 frames per second at 160x128; two instanced draws per frame give about 70.
    pyrender uploads instance poses only when a mesh enters the OpenGL context, so a
    frame's poses come as new meshes (sharing the geometry arrays; pyrender frees the old
    meshes' buffers when they have left the scene).
    """

    def __init__(self, scene: Any, geometry: tuple[tuple[np.ndarray, ...], ...]) -> None:
        import pyrender

        self.scene = scene
        self.geometry = [(p.astype(np.float32), n.astype(np.float32), f.astype(np.uint32))
                         for p, n, f in geometry]
        # Floats: pyrender reads integer colours as 0..255.
        self.material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0)
        self.nodes: list[Any] = []

    def pose(self, *instances: np.ndarray) -> None:
        """Show one instance of each geometry per pose in ``instances`` (``(N, 4, 4)`` per
        geometry: cylinders, then spheres)."""
        import pyrender

        self.clear()
        for (positions, normals, faces), poses in zip(self.geometry, instances):
            if len(poses):
                primitive = pyrender.Primitive(positions=positions, normals=normals,
                                               indices=faces, material=self.material,
                                               poses=poses)
                self.nodes.append(self.scene.add(pyrender.Mesh([primitive])))

    def clear(self) -> None:
        for node in self.nodes:
            self.scene.remove_node(node)
        self.nodes.clear()
