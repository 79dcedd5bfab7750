"""Observation plugins: how 3-D motion turns into what a camera sees."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from bayesmotion.errors import ObservationError
from bayesmotion.interfaces.base import Plugin
from bayesmotion.interfaces.residual_loss import StudentT
from bayesmotion.segments.cutting import SegmentLayout, SegmentSet


@dataclass(frozen=True)
class ObservationBatch:
    """Observations of N segments, R values each.

    ``values (N, R)``: the observed numbers, NaN where nothing was observed (float64, or
    float32 when given so);
    ``mask (N, R)``: True where a value was observed. Solvers use only masked-in values.
    ``noise_std (N, R)``: optional per-value standard deviations (user springs each carry
    their own); None means the model's :meth:`Observation.noise_std` for every segment.
    """

    values: np.ndarray
    mask: np.ndarray
    noise_std: np.ndarray | None = None

    def __post_init__(self) -> None:
        values = np.asarray(self.values)
        # float32 stays float32 (half the memory, for solvers that compute in it); any
        # other type becomes float64.
        values = values if values.dtype == np.float32 else values.astype(np.float64, copy=False)
        mask = np.asarray(self.mask, dtype=bool)
        if values.ndim != 2 or mask.shape != values.shape:
            raise ObservationError(
                f"observations must be (N, R) with a mask of the same shape, got values "
                f"{values.shape} and mask {mask.shape}")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "mask", mask)
        if self.noise_std is not None:
            noise = np.asarray(self.noise_std, dtype=np.float64)
            if noise.shape != values.shape:
                raise ObservationError(f"noise_std has shape {noise.shape}, the observations "
                                       f"{values.shape}")
            object.__setattr__(self, "noise_std", noise)

    def select(self, rows: np.ndarray | slice) -> "ObservationBatch":
        return ObservationBatch(self.values[rows], self.mask[rows],
                                None if self.noise_std is None else self.noise_std[rows])

    def __len__(self) -> int:
        return int(self.values.shape[0])

    def validate(self, source: str = "observations") -> None:
        """Refuse NaN or infinite values where the mask claims an observation."""
        bad = self.mask & ~np.isfinite(self.values)
        if bad.any():
            segment, row = (int(i) for i in np.argwhere(bad)[0])
            raise ObservationError(
                f"{source}: {int(bad.sum())} observed value(s) are NaN or infinite (first at "
                f"segment {segment}, row {row}); mark missing values in the mask instead")


@dataclass
class ObservationContext:
    """What an experiment gives an observation model beyond the segments, before it
    observes a fold (:meth:`Observation.bind`).

    ``renderer``: the experiment's renderer plugin (``renderer=NAME``), for models that
    predict through one (edge sensors). ``camera``: the image camera of the fold's video
    (:class:`bayesmotion.imaging.camera.ImageCamera`). ``frames``: per test sequence, its video
    frames ``(T, H, W)`` grey in [0, 1], rendered from the truth or read from the user's video.
    The rest serves observations of image points (2-D keypoints), below.
    """

    renderer: Any = None
    camera: Any = None
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    #: The experiment's camera plugin (``camera=NAME``), for models of image points.
    camera_model: Any = None
    #: Per test sequence, one person's 2-D keypoint detections
    #: (:class:`bayesmotion.keypoints.tracking.KeypointTrack`, ``keypoints.path``).
    keypoints: dict[str, Any] = field(default_factory=dict)
    #: Frames of the fold's training clips ``(F, M, 3)``, what a camera with free
    #: parameters is fitted against (typical figures), and their marker names.
    reference_markers: np.ndarray | None = None
    marker_names: tuple[str, ...] | None = None
    #: For a model of a second view: ``camera_named(name, key=...)`` makes the experiment's
    #: camera plugin for another camera of its calibration file (``camera.path``; a name
    #: it does not hold is refused under ``key``), and
    #: ``read_keypoints(path, person, point, camera, frame, key=...)`` reads, follows and
    #: resamples detections as the experiment's own (``keypoints.*``), to the test
    #: sequence's length; its errors name ``key``'s person, person_point, person_frame.
    camera_named: Any = None
    read_keypoints: Any = None
    #: Where the model's own options sit in the run's config (``observation``,
    #: ``observations.NAME``), for its errors to name; None where it was made otherwise.
    config_key: str | None = None


class Observation(Plugin):
    """Simulates observations of segments and scores segments against observations.

    Capabilities an observation model may declare: ``"linear"`` (``y = P x + e`` with a
    constant matrix from :meth:`matrix`), ``"gaussian_noise"`` (independent Gaussian noise of
    standard deviation :meth:`noise_std` per row), ``"images"`` (it observes video frames,
    given through :meth:`bind`), and the forms some solvers use: ``"gradient"`` (an analytic
    ``jacobian``) and ``"casadi"`` (``casadi_predict``), the protocols of
    :mod:`bayesmotion.inference.forms`, which this interface does not carry.
    """

    kind: ClassVar[str] = "observation"

    def check_options(self, key: str) -> None:
        """Refuse, before any data is loaded, what this model's own options cannot be: a
        file of its own that is not there, a choice that is no choice. ``key`` is where the
        options sit in the run's config (``observation``, ``observations.NAME``), for the
        one :class:`~bayesmotion.errors.ConfigError` or
        :class:`~bayesmotion.errors.DataError` to name. What needs the data (how many
        people a frame holds) waits for :meth:`bind`. No-op by default."""

    def bind(self, context: ObservationContext) -> None:
        """Take what the experiment provides (renderer, camera, video frames) before a fold
        is observed; models that need none of it ignore it (the default)."""

    @abstractmethod
    def simulate(self, segments: np.ndarray, layout: SegmentLayout,
                 rng: np.random.Generator) -> ObservationBatch:
        """Observations of true segments ``(N, D)``, noise and missing values included."""

    def observe(self, test: SegmentSet, rng: np.random.Generator,
                frames: dict[str, int]) -> ObservationBatch:
        """The observations of an experiment's test segments.

        ``frames`` gives each test sequence's length. By default the observations are
        simulated from the true segments; a model with observations of its own (a user's
        springs file) overrides this and places them by ``test.sequence`` and ``test.start``.
        """
        return self.simulate(test.segments, test.layout, rng)

    @abstractmethod
    def predict(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        """Noise-free observations ``(N, R)`` of segments: the model's ``f(x)``."""

    @abstractmethod
    def noise_std(self, layout: SegmentLayout) -> np.ndarray:
        """Standard deviation of the noise of each of the R observed values, ``(R,)``."""

    def matrix(self, layout: SegmentLayout) -> np.ndarray:
        """``P (R, D)`` with ``predict(x) = x @ P.T``, for models declaring ``"linear"``."""
        raise NotImplementedError(f"observation '{self.name}' is not linear")

    def view_direction(self) -> np.ndarray | None:
        """The unit 3-vector along the camera's line of sight, if the model has one."""
        return None

    def unseen_offset(self) -> np.ndarray | None:
        """The direction along which moving the whole figure leaves the observations
        unchanged (an orthographic camera's line of sight), along which overlapping
        segments are aligned when blended; None where every offset shows (a perspective
        camera sees depth in the figure's size). The default: :meth:`view_direction`,
        or the project's default line of sight (+y) for a model without one."""
        view = self.view_direction()
        return np.array([0.0, 1.0, 0.0]) if view is None else view

    def clicked_pixels(self, sequence: str, frame: int) -> dict[str, tuple[float, float]]:
        """Image points ``marker -> (u, v)`` in pixels that the user placed on ``frame`` of
        ``sequence``: what a real video's camera (scale and position) is fitted to. Models
        holding such points (springs given in pixels) return them; the default has none."""
        return {}

    # -- the energy of paper Eq. 7: what iterative solvers minimise --------------------------

    def batch_noise_std(self, batch: ObservationBatch, layout: SegmentLayout) -> np.ndarray:
        """``(N, R)`` standard deviations: the batch's own, else the model's for every row."""
        if batch.noise_std is not None:
            return batch.noise_std
        return np.broadcast_to(self.noise_std(layout), batch.values.shape)

    def weighted_residuals(self, segments: np.ndarray, batch: ObservationBatch,
                           layout: SegmentLayout) -> np.ndarray:
        """``(f(x) - y) / sigma`` per observed value, 0 where nothing was observed."""
        residual = self.predict(segments, layout) - np.where(batch.mask, batch.values, 0.0)
        return np.where(batch.mask, residual / self.batch_noise_std(batch, layout), 0.0)

    def residual_loss(self) -> StudentT | None:
        """The likelihood's tails: None for Gaussian noise (the paper's), or a
        :class:`~bayesmotion.interfaces.residual_loss.StudentT` over groups of whitened
        residuals, which every solver that takes Gauss-Newton terms (and :meth:`energy`)
        honours; a solver that cannot (a closed form, a symbolic objective of squares)
        refuses such a model."""
        return None

    def energy(self, segments: np.ndarray, batch: ObservationBatch,
               layout: SegmentLayout) -> np.ndarray:
        """Negative log likelihood up to a constant, per segment: ``|(f(x) - y)/sigma|^2 / 2``
        for Gaussian noise, the summed ``rho`` of :meth:`residual_loss` otherwise."""
        whitened = self.weighted_residuals(segments, batch, layout)
        loss = self.residual_loss()
        if loss is not None:
            return loss.energy(whitened)
        return 0.5 * np.sum(whitened ** 2, axis=1)
