"""Observations ``keypoints_2d`` and ``keypoints_2d_affine``: a 2-D pose detector's keypoints seen
through a camera.

Each detected keypoint is a point of the figure, a fixed linear combination of the prior's
markers (:mod:`bayesmotion.keypoints.marker_map`: a detector's knee is the mocap knee,
BODY_25B's upper neck lies a quarter of the way from the neck to the head top), projected
by the experiment's camera (``camera=NAME``) into pixels. The
detections' confidences set each value's noise, ``sigma = std_px / confidence **
confidence_power``, and keypoints below ``min_confidence`` are missing: the energy is the
confidence-weighted reprojection error, which every iterative solver minimises through the
camera's Jacobian (OpenCV's, for a calibrated pinhole camera with lens distortion).

``keypoints_2d_affine`` is the same observation for an affine camera (orthographic, weak
perspective): the values are the pixels minus the camera's offset, ``y = P x + e`` with a
constant ``P``, and the closed form's posterior is exact.

The detections come from the experiment (``keypoints.path``: read, one person chosen and
followed); without a file the keypoints are simulated from the test truth through the same
camera, with ``std_px`` noise and ``missing_fraction`` of them dropped.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, ClassVar, Optional

import numpy as np

from bayesmotion import (
    ConfigError,
    FigureReference,
    Observation,
    ObservationBatch,
    ObservationError,
    PluginConfig,
    SegmentLayout,
    SegmentSet,
    StudentT,
    hookimpl,
    number,
    option,
)
from bayesmotion.keypoints.layouts import skeleton_limbs
from bayesmotion.keypoints.marker_map import KEYPOINT_MARKERS, keypoint_weights
from bayesmotion.keypoints.tracking import check_person_options

log = logging.getLogger(__name__)

class KeypointNoise(str, Enum):
    """The detector's error distribution: ``gaussian`` (independent, the paper's), or
    ``student_t`` (heavy tails over each keypoint's two coordinates: a keypoint far off,
    as detectors' mistakes are, costs the logarithm of its distance; iterative solvers)."""

    gaussian = "gaussian"
    student_t = "student_t"


@dataclass
class KeypointsConfig(PluginConfig):
    # The noise (pixels) of a keypoint detected with confidence 1 ...
    std_px: float = number(3.0, gt=0, le=1e4)
    # ... growing as confidence ** -confidence_power for less certain ones.
    confidence_power: float = number(1.0, ge=0, le=10)
    # gaussian or student_t (heavy tails: a keypoint tens of pixels off is discounted, as
    # a triangulation drops the views that disagree), with noise_dof degrees of freedom
    # (small: heavier tails; large: the Gaussian).
    noise: KeypointNoise = KeypointNoise.gaussian
    noise_dof: float = number(3.0, gt=0, le=1e6)
    # Keypoints detected with less confidence are missing.
    min_confidence: float = number(0.3, ge=0, le=1)
    # Without detections (simulated from the truth): the fraction of keypoints dropped.
    missing_fraction: float = number(0.0, ge=0, lt=1)
    # Another view of the same recording (several cameras fused: one observation per
    # camera, `+observation@observations.NAME=keypoints_2d`): its detections (read as
    # keypoints.format and keypoints.layout say), the camera of camera.path they were seen
    # by, and the person to follow in them. Null: the experiment's own (keypoints.path,
    # camera).
    path: Optional[str] = None
    camera_name: Optional[str] = None
    person: str = "largest"
    person_point: Optional[list[float]] = number(None, ge=-1e6, le=1e6, max_items=2)
    person_frame: Optional[int] = number(None, ge=0, le=10_000_000)


class KeypointsObservation(Observation):
    """The pixels of the mapped keypoints, frame by frame: ``R = L * J * 2`` values ordered
    frame, keypoint, (column, row)."""

    name: ClassVar[str] = "keypoints_2d"
    Config: ClassVar[type] = KeypointsConfig
    capabilities: ClassVar[frozenset[str]] = frozenset({"gaussian_noise", "gradient",
                                                        "casadi", "linearised"})

    def __init__(self, config=None) -> None:
        super().__init__(config)
        self.camera: Any = None
        self.tracks: dict[str, Any] = {}
        self._reference: np.ndarray | None = None
        self._marker_names: tuple[str, ...] | None = None
        self._maps: dict[tuple, tuple[np.ndarray, tuple[str, ...]]] = {}

    # -- what the experiment gives: the camera, the detections, typical figures ----------
    def check_options(self, key: str) -> None:
        """A further view's own detections (``path``) and person, judged before the training
        data loads; the experiment's own view is judged under ``keypoints.*``."""
        if not self.config.path:
            return
        check_person_options(self.config.person, self.config.person_point, key)
        if self.config.person == "all":
            raise ConfigError(f"{key}.person", "a further view follows one person: the views "
                                               "of one person are fused, so choose which "
                                               "(keypoints.person=all lifts every person "
                                               "from one view)")
        if not Path(self.config.path).exists():
            raise ConfigError(f"{key}.path", f"{self.config.path}: no such file or folder")

    def bind(self, context) -> None:
        if context.camera_model is None:
            raise ConfigError("camera", f"observation '{self.name}' projects through a "
                                        f"camera: choose one with camera=NAME (pinhole, "
                                        f"weak_perspective, orthographic)")
        self.camera = context.camera_model
        self.tracks = dict(context.keypoints or {})
        if self.config.path:
            if not self.tracks or context.read_keypoints is None:
                raise ConfigError("observations", f"a second view (path "
                                                  f"{self.config.path}) adds to the "
                                                  f"detections of keypoints.path")
            if context.camera_named is None:
                raise ConfigError("camera", "a second view needs the experiment's camera "
                                            "read from a calibration file (camera.path)")
            key = context.config_key or "observation"
            self.camera = context.camera_named(self.config.camera_name,
                                               key=f"{key}.camera_name")
            self.tracks = context.read_keypoints(self.config.path, self.config.person,
                                                 self.config.person_point, self.camera,
                                                 self.config.person_frame, key=key)
        self._reference = context.reference_markers
        self._fit_camera(context.marker_names)

    def _figure_reference(self, pixels: np.ndarray | None = None,
                          names: tuple[str, ...] | None = None) -> FigureReference | None:
        """The detections (confident keypoints; ``pixels (T, J, 2)`` of ``names`` where
        given, else the first track's) and the training figures' same points."""
        if self._reference is None or self._marker_names is None:
            return None
        if pixels is None:
            if not self.tracks:
                return None
            track = next(iter(self.tracks.values()))
            _, names = self.keypoint_map(track.layout.names, self._marker_names)
            index = [track.layout.index(n) for n in names]
            pixels = np.where(self._seen(track.confidence[:, index])[..., None],
                              track.pixels[:, index], np.nan)
        weights, _ = self.keypoint_map(names, self._marker_names)
        points = np.einsum("jm,fmk->fjk", weights, self._reference)
        limbs = tuple((names.index(a), names.index(b)) for a, b in skeleton_limbs(
            names, "neck" if "neck" in names else "upper_neck",
            "mid_hip" if "mid_hip" in names else None))
        return FigureReference(pixels, points, limbs)

    def _fit_camera(self, marker_names: tuple[str, ...] | None) -> None:
        self._marker_names = marker_names
        reference = self._figure_reference()
        if reference is not None:
            self.camera.fit(reference)

    def linearised(self, batch: ObservationBatch, layout: SegmentLayout
                   ) -> tuple[Observation, ObservationBatch]:
        """The weak-perspective stand-in: the camera's image axes at the scale and offset
        the detections show (:func:`~bayesmotion.imaging.weak_perspective.
        fit_weak_perspective`), lens distortion left out; the same noise."""
        from bayesmotion.imaging.weak_perspective import NoScaleSeen, fit_weak_perspective

        camera = self._camera()
        axes = camera.image_axes()
        _, names = self._map(layout)
        pixels = np.where(batch.mask, batch.values, np.nan).reshape(-1, len(names), 2)
        reference = self._figure_reference(pixels, names)
        if axes is None or reference is None:
            raise ConfigError("camera", f"camera '{camera.name}' has no weak-perspective "
                                        f"approximation (image_axes), or the observation "
                                        f"was not bound to training figures")
        try:
            scale, offset = fit_weak_perspective(axes, reference)
        except NoScaleSeen:
            # The perspective camera has no scale to give: what is missing is detections.
            raise ObservationError(
                f"observation '{self.name}': no frame has both ends of a long limb detected "
                f"(the start's weak-perspective stand-in needs one to fix its scale); "
                f"detect more keypoints, or lower observation.min_confidence "
                f"({self.config.min_confidence:g})") from None
        # Linear and Gaussian, as a stand-in is used (closed-form starts, bone_signs).
        stand_in = AffineKeypointsObservation(
            dataclasses.replace(self.config, noise=KeypointNoise.gaussian))
        stand_in.camera = _FixedAffine(scale * np.asarray(axes), offset, camera)
        stand_in.tracks, stand_in._maps = self.tracks, self._maps
        shift = np.tile(offset, batch.values.shape[1] // 2)
        values = np.where(batch.mask, batch.values - shift, np.nan)
        return stand_in, ObservationBatch(values, batch.mask, batch.noise_std)

    def keypoint_map(self, keypoints: tuple[str, ...], markers: tuple[str, ...]
                     ) -> tuple[np.ndarray, tuple[str, ...]]:
        """``W (J', M)`` and the J' keypoint names used: keypoint = W @ markers."""
        key = (keypoints, markers)
        if key not in self._maps:
            weights, used = keypoint_weights(keypoints, markers)
            if not used:
                raise ConfigError("markers.set", f"no keypoint of the detections matches the "
                                                 f"prior's markers ({', '.join(markers)}); "
                                                 f"use markers.set=common")
            self._maps[key] = (weights, used)
        return self._maps[key]

    def _layout_keypoints(self) -> tuple[str, ...]:
        if self.tracks:
            return next(iter(self.tracks.values())).layout.names
        return tuple(KEYPOINT_MARKERS)

    def _map(self, layout: SegmentLayout) -> tuple[np.ndarray, tuple[str, ...]]:
        return self.keypoint_map(self._layout_keypoints(), tuple(layout.marker_names))

    def _seen(self, confidence: np.ndarray) -> np.ndarray:
        return (confidence >= self.config.min_confidence) & (confidence > 0)

    def _std(self, confidence: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return self.config.std_px / np.maximum(confidence, 1e-6) ** \
                self.config.confidence_power

    def _noise(self) -> KeypointNoise:
        return option(KeypointNoise, self.config.noise, "observation.noise")

    def _camera(self):
        if self.camera is None:
            raise ConfigError("camera", f"observation '{self.name}' is bound to a camera "
                                        f"before it predicts (camera=NAME)")
        return self.camera

    # -- the model ------------------------------------------------------------------------
    def _points(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        weights, _ = self._map(layout)
        frames = layout.unflatten(np.asarray(segments, dtype=np.float64))     # (N, L, M, 3)
        return np.einsum("jm,nlmk->nljk", weights, frames)

    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        pixels = self._camera().project(self._points(segments, layout))       # (N, L, J, 2)
        return pixels.reshape(len(pixels), -1)

    def frame_jacobians(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        weights, _ = self._map(layout)
        jac = self._camera().project_jacobian(self._points(segments, layout))  # N L J 2 3
        n, length, j = jac.shape[:3]
        blocks = np.einsum("nljck,jm->nljcmk", jac, weights)
        return blocks.reshape(n, length, j * 2, layout.n_markers * 3)

    def jacobian(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        frames = self.frame_jacobians(segments, layout)                      # (N, L, S, M3)
        n, length, rows, width = frames.shape
        out = np.zeros((n, length, rows, length, width))
        for f in range(length):
            out[:, f, :, f] = frames[:, f]
        return out.reshape(n, length * rows, length * width)

    def casadi_predict(self, segment: Any, layout: SegmentLayout) -> Any:
        import casadi

        weights, _ = self._map(layout)
        camera = self._camera()
        m = layout.n_markers
        pieces = []
        for f in range(layout.n_frames):
            frame = casadi.reshape(segment[f * m * 3:(f + 1) * m * 3], 3, m)   # (3, M)
            for row in weights:
                pieces.append(camera.casadi_project(frame @ casadi.DM(row)))
        return casadi.vertcat(*pieces)

    def residual_loss(self) -> StudentT | None:
        """Student-t over each keypoint's two whitened pixel residuals (``noise=student_t``),
        else None: Gaussian."""
        if self._noise() is KeypointNoise.gaussian:
            return None
        return StudentT(float(self.config.noise_dof), group=2)

    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        _, names = self._map(layout)
        return np.full(layout.n_frames * len(names) * 2, float(self.config.std_px))

    def view_direction(self) -> np.ndarray | None:
        return None if self.camera is None else self._camera().view_direction()

    def unseen_offset(self) -> np.ndarray | None:
        """An affine camera cannot see depth; a perspective one sees it in the figure's
        size, so overlapping segments are blended where they are."""
        if self.camera is not None and "affine" in self.camera.capabilities:
            return self.view_direction()
        return None

    # -- observations -----------------------------------------------------------------------
    def observe(self, test: SegmentSet, rng: np.random.Generator,
                frames: dict[str, int]) -> ObservationBatch:
        missing = sorted(set(test.sequence) - set(self.tracks))
        if self.tracks and missing:
            raise ConfigError("keypoints.path", f"no detections of sequence(s) {missing}")
        if not self.tracks:
            return self.simulate(test.segments, test.layout, rng)
        layout = test.layout
        _, names = self._map(layout)
        n, length = len(test), layout.n_frames
        values = np.full((n, length, len(names), 2), np.nan)
        confidence = np.zeros((n, length, len(names)))
        for row, (sequence, start) in enumerate(zip(test.sequence, test.start)):
            track = self.tracks[sequence]
            index = [track.layout.index(k) for k in names]
            span = slice(int(start), int(start) + length)
            values[row] = track.pixels[span][:, index]
            confidence[row] = track.confidence[span][:, index]
        seen = self._seen(confidence) & np.isfinite(values).all(axis=-1)
        values = self._observed_values(values)
        std = np.repeat(self._std(np.where(seen, confidence, 1.0)), 2, axis=-1)
        mask = np.repeat(seen, 2, axis=-1).reshape(n, -1)
        values = np.where(mask, values.reshape(n, -1), np.nan)
        return ObservationBatch(values, mask, std.reshape(n, -1))

    def _observed_values(self, pixels: np.ndarray) -> np.ndarray:
        """The pixels as this model's values (the affine variant takes the offset off)."""
        return pixels

    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        clean = self.predict(segments, layout)
        values = clean + rng.standard_normal(clean.shape) * self.config.std_px
        seen = rng.random((len(values), values.shape[1] // 2)) >= self.config.missing_fraction
        mask = np.repeat(seen, 2, axis=1) & np.isfinite(clean)
        return ObservationBatch(np.where(mask, values, np.nan), mask)


class AffineKeypointsObservation(KeypointsObservation):
    """Keypoints through an affine camera: ``y = P x + e``, the pixels less the offset."""

    name: ClassVar[str] = "keypoints_2d_affine"
    capabilities: ClassVar[frozenset[str]] = frozenset({"linear", "gaussian_noise",
                                                        "gradient", "casadi"})

    def bind(self, context) -> None:
        if self._noise() is not KeypointNoise.gaussian:
            raise ConfigError("observation.noise", f"observation '{self.name}' is the linear "
                                                   f"Gaussian model (closed form); heavy-tailed "
                                                   f"noise needs observation=keypoints_2d and "
                                                   f"an iterative solver")
        camera = context.camera_model
        if camera is not None and "affine" not in camera.capabilities:
            raise ConfigError("camera", f"observation '{self.name}' needs an affine camera "
                                        f"(weak_perspective, orthographic); '{camera.name}' is "
                                        f"not: use observation=keypoints_2d with an iterative "
                                        f"solver")
        super().bind(context)

    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        return self._camera().affine()

    def matrix(self, layout: SegmentLayout) -> np.ndarray:
        weights, _ = self._map(layout)
        a, _ = self._affine()
        return np.kron(np.eye(layout.n_frames), np.kron(weights, a))

    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        return np.asarray(segments, dtype=np.float64) @ self.matrix(layout).T

    def _observed_values(self, pixels: np.ndarray) -> np.ndarray:
        return pixels - self._affine()[1]

    def pixels(self, values: np.ndarray) -> np.ndarray:
        """This model's values back in pixels."""
        return values + np.tile(self._affine()[1], values.shape[-1] // 2)


class _FixedAffine:
    """An affine camera ``A x + b`` standing in for ``camera`` (its linear stand-in)."""

    capabilities = frozenset({"affine"})

    def __init__(self, matrix: np.ndarray, offset: np.ndarray, camera: Any) -> None:
        self.matrix, self.offset, self.name = matrix, offset, f"weak perspective of {camera.name}"
        self._view = camera.view_direction()

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        return self.matrix, self.offset

    def view_direction(self) -> np.ndarray:
        return self._view


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [KeypointsObservation, AffineKeypointsObservation]
