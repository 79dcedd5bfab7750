"""Observation ``edge_sensors``: the paper's image term of Eq. 7.

The observed values are edge-sensor responses of video frames (:mod:`.pipeline`: gradient
magnitude over local contrast, blurred, sampled on a sensor grid), ``R = L * rows * columns``
per segment, frame-major. The prediction ``f(x)`` comes from the experiment's renderer
(``renderer=analytic_blur``: the sticks blurred in closed form, with a Jacobian and a CasADi
form), seen by the fold's :class:`~bayesmotion.imaging.camera.ImageCamera`.

Why a per-frame normalisation (``normalize=frame_mean``, the default): the image pipeline's
responses and the stick model's differ by a gain that depends on the image (contrast, how
many edges a limb makes: a drawn cylinder has two outlines, a stick one line). Dividing each
frame's responses by their mean removes that gain from both sides without calibration on the
truth, and is what makes a real video usable at all; ``none`` keeps raw responses times
``gain``.

Frames come through :meth:`bind` (rendered from the truth by ``video_renderer``, or read from
``video.path``); without frames, :meth:`observe` simulates from the model itself (its
prediction plus noise), which is what the plugin matrix tests use.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import numpy as np

from bayesmotion.config.checks import number
from bayesmotion.errors import ConfigError, ObservationError
from bayesmotion.hookspecs import hookimpl
from bayesmotion.imaging.camera import ImageCamera, camera_axes
from bayesmotion.inference.forms import (
    renderer_casadi_responses,
    renderer_responses_and_jacobian,
    renderer_responses_jacobian,
)
from bayesmotion.interfaces import (
    Observation,
    ObservationBatch,
    ObservationContext,
    PluginConfig,
    SensorGrid,
)
from bayesmotion.plugins.edge_sensors.pipeline import PipelineOptions, sensor_responses
from bayesmotion.segments.cutting import SegmentLayout, SegmentSet

log = logging.getLogger(__name__)

#: Added to a frame's mean response before dividing: a frame with no visible stick.
MEAN_FLOOR = 1e-9


class Normalization(str, Enum):
    """``frame_mean``: each frame's responses divided by their mean; ``none``: raw."""

    frame_mean = "frame_mean"
    none = "none"


@dataclass
class EdgeSensorsConfig(PluginConfig):
    # The sensor grid (paper: 10 x 8).
    grid_columns: int = number(10, ge=1, le=1000)
    grid_rows: int = number(8, ge=1, le=1000)
    # The image pipeline: final blur and local-contrast blur (pixels), contrast floor.
    blur_px: float = number(8.0, gt=0, le=1000)
    contrast_blur_px: float = number(32.0, gt=0, le=1000)
    contrast_floor: float = number(0.05, ge=0, le=1e6)
    # Standard deviation of a (normalised) response: how far the image's responses may lie
    # from the stick model's (s_R of Eq. 7). Measured: pyrender frames of the DeepMimic
    # clips against the analytic prediction at the true poses leave 0.56 to 0.87 RMS.
    noise_std: float = number(0.7, ge=1e-9, le=1e6)
    normalize: Normalization = Normalization.frame_mean
    # Multiplies the raw responses when normalize=none.
    gain: float = number(1.0, gt=0, le=1e9)
    # The camera's azimuth about the vertical (as the orthographic observation's).
    azimuth_deg: float = number(0.0, ge=-360, le=360)


class EdgeSensorsObservation(Observation):
    """Edge-sensor responses of video frames, predicted by a renderer (paper section 4)."""

    name: ClassVar[str] = "edge_sensors"
    Config: ClassVar[type] = EdgeSensorsConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gaussian_noise", "gradient", "casadi", "images"})
    requires: ClassVar[dict] = {"renderer": frozenset({"sensors"})}

    def __init__(self, config: EdgeSensorsConfig | None = None) -> None:
        super().__init__(config)
        self.context_ = ObservationContext()
        self._last: tuple | None = None      # (key, raw responses, Jacobian blocks or None)

    # ---------------------------------------------------------------- configuration
    @property
    def grid(self) -> SensorGrid:
        cfg = self.config
        return SensorGrid(int(cfg.grid_columns), int(cfg.grid_rows))

    def _options(self) -> PipelineOptions:
        cfg = self.config       # its numbers are in range (their declared bounds)
        return PipelineOptions(float(cfg.blur_px), float(cfg.contrast_blur_px),
                               float(cfg.contrast_floor))

    def _normalization(self) -> Normalization:
        try:
            return Normalization(self.config.normalize)
        except ValueError:
            raise ConfigError("observation.normalize",
                              f"unknown '{self.config.normalize}'; choose from "
                              f"{', '.join(n.value for n in Normalization)}") from None

    def bind(self, context: ObservationContext) -> None:
        self.context_ = context
        self._last = None

    @property
    def renderer(self):
        renderer = self.context_.renderer
        if renderer is None:
            raise ConfigError("renderer", "observation 'edge_sensors' predicts through a "
                                          "renderer with 'sensors'; select one with "
                                          "renderer=analytic_blur")
        return renderer

    def camera(self, segments: np.ndarray | None = None,
               layout: SegmentLayout | None = None) -> ImageCamera:
        """The bound camera; unbound, one framing ``segments`` (and kept from then on)."""
        if self.context_.camera is None:
            if segments is None:
                raise ObservationError("observation 'edge_sensors' has no camera yet: bind "
                                       "one, or simulate segments first")
            markers = layout.unflatten(np.asarray(segments)).reshape(-1, layout.n_markers, 3)
            self.context_.camera = ImageCamera.framing(markers, self.config.azimuth_deg,
                                                       160, 128)
        return self.context_.camera

    def view_direction(self) -> np.ndarray:
        if self.context_.camera is not None:
            return self.context_.camera.view_direction
        return camera_axes(self.config.azimuth_deg)[1]

    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        self._options()
        return np.full(layout.n_frames * self.grid.size, float(self.config.noise_std))

    # ---------------------------------------------------------------- normalisation
    def normalized(self, responses: np.ndarray) -> np.ndarray:
        """Per-frame normalisation of responses ``(..., S)``."""
        if self._normalization() is Normalization.none:
            return responses * float(self.config.gain)
        return responses / (responses.mean(axis=-1, keepdims=True) + MEAN_FLOOR)

    # ---------------------------------------------------------------- prediction
    def _frames(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        return layout.unflatten(np.atleast_2d(segments)).reshape(-1, layout.n_markers, 3)

    def _rendered(self, segments: np.ndarray, layout: SegmentLayout,
                  jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Raw responses ``(F, S)`` of every frame of ``segments`` and, when asked, their
        Jacobian blocks ``(F, S, M * 3)``. The last result is kept: an iterative solver asks
        for the energy, then the gradient, at the same point."""
        segments = np.ascontiguousarray(np.atleast_2d(segments), dtype=np.float64)
        key = (segments.shape, segments.tobytes(), layout)
        same = self._last is not None and self._last[0] == key
        if same and (not jacobian or self._last[2] is not None):
            return self._last[1], self._last[2]
        frames = self._frames(segments, layout)
        camera, grid = self.camera(segments, layout), self.grid
        if not jacobian:
            raw, blocks = self.renderer.responses(frames, layout.sticks, camera, grid), None
        elif same:   # the responses are known: only the Jacobian is missing
            raw = self._last[1]
            blocks = renderer_responses_jacobian(self.renderer, frames, layout.sticks, camera,
                                                 grid)
        else:
            raw, blocks = renderer_responses_and_jacobian(self.renderer, frames, layout.sticks,
                                                          camera, grid)
        self._last = (key, raw, blocks)
        return raw, blocks

    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        segments = np.atleast_2d(segments)
        raw, _ = self._rendered(segments, layout, jacobian=False)
        return self.normalized(raw).reshape(len(segments), -1)

    def _frame_jacobians(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """``(F, S, M * 3)``: each frame's normalised responses by its markers."""
        raw, blocks = self._rendered(segments, layout, jacobian=True)
        if self._normalization() is Normalization.none:
            return blocks * float(self.config.gain)
        mean = raw.mean(axis=1, keepdims=True) + MEAN_FLOOR                     # (F, 1)
        return (blocks - (raw / mean)[:, :, None] * blocks.mean(axis=1, keepdims=True)) \
            / mean[:, :, None]

    def frame_jacobians(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """``(N, L, S, M * 3)``: the diagonal blocks of :meth:`jacobian`, each frame's
        sensors by that frame's markers (what a Gauss-Newton solver works with)."""
        segments = np.atleast_2d(segments)
        blocks = self._frame_jacobians(segments, layout)
        return blocks.reshape(len(segments), layout.n_frames, self.grid.size, -1)

    def energy_gradient(self, segments: np.ndarray, batch: ObservationBatch,
                        layout: SegmentLayout) -> np.ndarray:
        """``dE/dx (N, D)`` frame by frame, without the block-diagonal Jacobian."""
        segments = np.atleast_2d(segments)
        blocks = self._frame_jacobians(segments, layout)   # renders the responses as well
        scaled = self.weighted_residuals(segments, batch, layout) / self.batch_noise_std(
            batch, layout)
        per_frame = np.einsum("fs,fsd->fd", scaled.reshape(len(blocks), -1), blocks)
        return per_frame.reshape(len(segments), layout.dim)

    def jacobian(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """``(N, L * S, D)``, block diagonal over frames (a frame's responses depend on its
        own markers only), through the normalisation by the quotient rule."""
        segments = np.atleast_2d(segments)
        grid = self.grid
        blocks = self._frame_jacobians(segments, layout)
        n, length, s, per_frame = len(segments), layout.n_frames, grid.size, layout.n_markers * 3
        blocks = blocks.reshape(n, length, s, per_frame)
        out = np.zeros((n, length * s, layout.dim))
        for f in range(length):
            out[:, f * s:(f + 1) * s, f * per_frame:(f + 1) * per_frame] = blocks[:, f]
        return out

    def _casadi_frame(self, layout: SegmentLayout):
        """One frame's normalised responses as a CasADi Function of its ``M * 3`` marker
        coordinates, built once per camera and layout.

        It is an MX Function around an SX one, so a solver's graph holds one call per
        frame instead of the frame's whole expression inlined (an erf per stick and
        sensor): derivatives are then generated once, for the Function, not per frame.
        Calling it with SX symbols fails, which tells ``casadi_ipopt`` to build in MX.
        """
        import casadi

        camera, grid = self.camera(), self.grid
        key = (camera, grid, layout, self._normalization(), float(self.config.gain))
        if getattr(self, "_casadi_key", None) != key:
            per_frame = layout.n_markers * 3
            markers = casadi.SX.sym("markers", per_frame)
            raw = renderer_casadi_responses(self.renderer, markers, layout.sticks, camera, grid)
            if self._normalization() is Normalization.none:
                out = raw * float(self.config.gain)
            else:
                out = raw / (casadi.sum1(raw) / grid.size + MEAN_FLOOR)
            inner = casadi.Function("edge_frame_sx", [markers], [out])
            outer_in = casadi.MX.sym("markers", per_frame)
            self._casadi_fn = casadi.Function("edge_frame", [outer_in], [inner(outer_in)])
            self._casadi_key = key
        return self._casadi_fn

    def casadi_predict(self, segment, layout: SegmentLayout):
        import casadi

        if isinstance(segment, casadi.SX):
            raise TypeError("edge_sensors' CasADi form calls a Function per frame: build "
                            "the problem in MX")
        frame = self._casadi_frame(layout)
        per_frame = layout.n_markers * 3
        return casadi.vertcat(*(frame(segment[f * per_frame:(f + 1) * per_frame])
                                for f in range(layout.n_frames)))

    # ---------------------------------------------------------------- observing
    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        """The model's own responses plus Gaussian noise (no image involved)."""
        clean = self.predict(segments, layout)
        values = clean + rng.standard_normal(clean.shape) * self.noise_std(layout)
        return ObservationBatch(values, np.isfinite(values))

    def frame_responses(self, frames: np.ndarray, what: str = "frames") -> np.ndarray:
        """Normalised responses ``(T, S)`` of grey frames ``(T, H, W)`` by the pipeline."""
        return self.normalized(sensor_responses(frames, self.grid, self._options(), what))

    def observe(self, test: SegmentSet, rng: np.random.Generator,
                frames: dict[str, int]) -> ObservationBatch:
        """Responses of the bound video frames, cut like the test segments; without
        frames, simulated from the model."""
        video = self.context_.frames
        if not video:
            log.info("edge_sensors: no video frames bound; simulating from the model")
            return self.simulate(test.segments, test.layout, rng)
        layout = test.layout
        per_sequence = {}
        for name in dict.fromkeys(test.sequence):
            if name not in video:
                raise ObservationError(f"edge_sensors: no video frames for test sequence "
                                       f"'{name}' (frames are given for "
                                       f"{', '.join(video)})")
            per_sequence[name] = self.frame_responses(video[name], f"video of '{name}'")
        values = np.empty((len(test), layout.n_frames * self.grid.size))
        for row, (name, start) in enumerate(zip(test.sequence, test.start)):
            responses = per_sequence[name][start:start + layout.n_frames]
            if len(responses) < layout.n_frames:
                raise ObservationError(
                    f"edge_sensors: the video of '{name}' has {len(per_sequence[name])} "
                    f"frames, but a segment needs frames {start} to "
                    f"{start + layout.n_frames - 1}")
            values[row] = responses.ravel()
        return ObservationBatch(values, np.isfinite(values))


@hookimpl
def bayesmotion_plugins() -> list[type]:
    return [EdgeSensorsObservation]
