"""The experiment's config schema, as Hydra structured configs.

The dataclasses below are stored in Hydra's ConfigStore as ``experiment_schema``; the primary
config ``configs/config.yaml`` builds on it, so Hydra type-checks every value and rejects a
misspelt key with its own clear message. Each plugin group (``source``, ``prior``,
``observation``, ``renderer``, ``solver``) holds the selected plugin's own dataclass config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Optional

from omegaconf import MISSING

from bayesmotion.config.checks import items, number


class Normalization(str, Enum):
    """How training and test segments are normalised before the prior sees them.

    ``none``: world coordinates, the paper's choice. The prior then models where the figure
    is as well as how it moves, and its least observable mode is a rigid translation along
    the line of sight. ``center``: each segment's 3-D centroid (over frames and markers) is
    subtracted, which removes the rigid translation modes from the prior; the test truth is
    centred the same way, so the raw MPJPE no longer includes the global depth offset.
    """

    none = "none"
    center = "center"


class SplitMode(str, Enum):
    """``leave_one_out``: one fold per sequence, tested on it, trained on the others.
    ``named``: one fold, tested on the sequences in ``split.test``, trained on the rest."""

    leave_one_out = "leave_one_out"
    named = "named"


@dataclass
class SegmentsConfig:
    length: int = number(10, ge=2, le=1000)
    stride: int = number(5, ge=1, le=1000)
    # Test sequences get one more segment ending on their last frame where the stride does
    # not land there, so that the exported track has every frame (without it up to
    # stride - 1 final frames are left out). Off by default, which keeps the segments the
    # published numbers were measured on; on in the presets for a user's own files.
    cover_end: bool = False
    normalize: Normalization = Normalization.none
    # Training copies turned about the vertical axis; the paper added one turned by 90.
    augment_angles_deg: list[float] = number(default_factory=lambda: [0.0, 90.0], ge=-360,
                                             le=360, max_items=360)
    # null: the prior is fitted on the fold's training segments stacked. N: they are cut
    # and streamed to the prior's partial_fit N at a time, never all held (a prior that
    # declares 'partial_fit', such as pca_gaussian); N must exceed the prior's K.
    fit_chunk: Optional[int] = number(None, ge=1, le=10_000_000)


@dataclass
class SplitConfig:
    mode: SplitMode = SplitMode.leave_one_out
    test: list[str] = field(default_factory=list)


@dataclass
class MarkersConfig:
    # A marker set (`bayesmotion plugins` lists them): the markers every clip is mapped to.
    # null keeps each source's own points; a prior trained on one source and tested on
    # another needs a set both map to, such as `common`.
    set: Optional[str] = None
    # Rescale every clip's bones to the mean lengths of the fold's training clips (people
    # differ in size); off keeps each figure's own proportions.
    normalize_bones: bool = False


@dataclass
class AnalysisConfig:
    # How many of the modes the observation reduces least to report (paper Fig. 6).
    n_least_reduced: int = number(3, ge=0, le=1000)
    # The test sequence drawn in the figures; null takes the first fold's.
    sequence: Optional[str] = None
    n_prior_draws: int = number(3, ge=0, le=100)
    # Consecutive overlapping segments blended for the Fig. 5 comparison.
    n_figure_segments: int = number(3, ge=1, le=100)
    # The 3-D figures are seen from this many degrees off the camera's azimuth.
    view_offset_deg: float = number(60.0, ge=-360, le=360)
    # Draw the run's analysis figures (the prior's spectrum, modes and draws, the
    # reconstructions, the errors, the posterior's variance reduction). A test sequence's
    # own pictures (the video's strips, a keypoint fit's detections and reprojection) are
    # written with its track: outputs.sequences.
    figures: bool = True


class VideoSource(str, Enum):
    """Where an image observation's video comes from: ``rendered`` from the test truth by
    ``video_renderer``, or read from ``file`` (``video.path``)."""

    rendered = "rendered"
    file = "file"


@dataclass
class VideoConfig:
    # rendered: the test clips drawn by `video_renderer` (experiment=synthetic_video);
    # file: the user's video at `path` (experiment=video).
    source: VideoSource = VideoSource.rendered
    # A video file or a folder of images, for source=file.
    path: Optional[str] = None
    # The rendered video's size in pixels (a real video has its own).
    width: int = number(160, ge=16, le=4096)
    height: int = number(128, ge=16, le=4096)
    # The camera frames the test clip with this fraction of the image to spare per side.
    margin: float = number(0.1, ge=0, lt=0.5)
    # A real video's scale; null estimates it from the springs on frame 0 (units=pixels).
    pixels_per_metre: Optional[float] = number(None, gt=0, le=1e6)
    # The point of the image plane (camera-right, height; metres) at the image's centre;
    # null places the springs on frame 0 where the training figures stand (else (0, 1)).
    # With pixels_per_metre it fixes the camera: what the studio's replay command states.
    centre_m: Optional[list[float]] = number(None, ge=-1e6, le=1e6, max_items=2)
    # Write the video's frames as an MP4 beside the figures.
    write_mp4: bool = True
    # A user's video is read up to this many frames (the rest is left out, with a warning)
    # and refused if its frames would need more memory than max_gigabytes (as float64).
    max_frames: int = number(10_000, ge=1, le=1_000_000)
    max_gigabytes: float = number(4.0, gt=0, le=1024)


@dataclass
class SyntheticKeypointsConfig:
    # Draw every test clip's keypoints through `recording_camera` as a detector would,
    # write them as OpenPose JSON and read them back (experiment=keypoints).
    enabled: bool = False
    # Noise (pixels) of a keypoint detected with confidence 1, growing as 1 / confidence;
    # confidences are drawn in [0.6, 1].
    noise_px: float = number(1.5, ge=0, le=1e3)
    # Keypoints not found (written as 0, 0, 0) ...
    missing_fraction: float = number(0.05, ge=0, lt=1)
    # ... and thrown up to outlier_px away with a confidence in [0.05, 0.35].
    outlier_fraction: float = number(0.02, ge=0, lt=1)
    outlier_px: float = number(40.0, ge=0, le=1e4)


@dataclass
class ViewConsensusConfig:
    """Several calibrated views fused: a detection the other views outvote is dropped
    before the solve (Pose2Sim's rule: bayesmotion.imaging.triangulation)."""

    # The largest mean reprojection error (pixels) of the views kept for a keypoint;
    # null: every view's detections are used as they are.
    gate_px: Optional[float] = number(15.0, gt=0, le=1e6)
    # Detections less confident than this are neither judged nor used to judge.
    min_confidence: float = number(0.3, ge=0, le=1)


@dataclass
class KeypointsConfig:
    # A file or folder of 2-D keypoint detections; null: none (the keypoints observation
    # then simulates them from the test truth).
    path: Optional[str] = None
    # openpose (a folder of per-frame JSON), coco (keypoint results JSON), mediapipe
    # (JSON of 33 landmarks per frame), csv (frame,keypoint,x,y,confidence[,person]).
    format: str = "openpose"
    # The keypoint order: BODY_25, BODY_25B, COCO_18, COCO_17, MEDIAPIPE_33; null takes it
    # from the count where that is unambiguous (18, 17, 33).
    layout: Optional[str] = None
    # Which detected person to lift: largest (the largest on person_frame), nearest (the
    # one nearest person_point there), an index into that frame's people, or all (every
    # person there, each its own test sequence NAME_personI); then followed
    # frame to frame, forwards and backwards, by the nearest detection.
    person: str = "largest"
    person_point: Optional[list[float]] = number(None, ge=-1e6, le=1e6, max_items=2)
    # The frame the person is chosen on, by its number in the files (a file name's, an
    # image id, the CSV's frame); null: the first with anyone.
    person_frame: Optional[int] = number(None, ge=0, le=10_000_000)
    # The rate the detections were made at; null: the format's own, else the experiment's.
    fps: Optional[float] = number(None, gt=0, le=10_000)
    # Normalised coordinates (mediapipe) are turned into pixels with this size (width,
    # height); null: the camera's calibrated size.
    image_size: Optional[list[int]] = number(None, ge=1, le=1_000_000, max_items=2)
    max_frames: int = number(100_000, ge=1, le=10_000_000)
    # The files' confidences are divided by this (100 for percentages) and clipped to 1.
    confidence_scale: float = number(1.0, gt=0, le=100)
    synthetic: SyntheticKeypointsConfig = field(default_factory=SyntheticKeypointsConfig)
    consensus: ViewConsensusConfig = field(default_factory=ViewConsensusConfig)


class SequenceInference(str, Enum):
    """How a test sequence's segments are estimated: ``independent``, each alone (the
    paper's); ``blend_restart``: each solved again from its piece of its sequence's blended
    track, so that its neighbours choose which minimum of its own energy it ends in
    (bayesmotion.pipeline.blend_restart); or ``bone_signs``: what the observations fix
    kept, every bone at its training length, each bone's depth sign chosen over the whole
    sequence (bayesmotion.pipeline.sequence_inference)."""

    independent = "independent"
    blend_restart = "blend_restart"
    bone_signs = "bone_signs"


class MixtureChoice(str, Enum):
    """Where a mixture prior solved component by component on whole segments takes each
    segment's component from: ``along_sequence``, jointly over the sequence, overlapping
    segments agreeing on their shared frames (bayesmotion.inference.component_chain), or
    ``per_segment``, each segment's heaviest."""

    along_sequence = "along_sequence"
    per_segment = "per_segment"


class SequencePosteriorKind(str, Enum):
    """Which whole-sequence posterior the blended tracks carry
    (bayesmotion.inference.sequence_posterior): ``none``; ``blended``, each frame the
    mixture of the segments covering it; ``smoothed``, those frames given the whole clip
    (Kalman filter forward, Rauch-Tung-Striebel backward)."""

    none = "none"
    blended = "blended"
    smoothed = "smoothed"


@dataclass
class SequencesConfig:
    inference: SequenceInference = SequenceInference.independent
    # A mixture prior solved on whole segments (bone lengths): each segment's component
    # chosen along its sequence (along_sequence) or by its own evidence (per_segment).
    mixture: MixtureChoice = MixtureChoice.along_sequence
    # The posterior every blended track is exported with (sequences/NAME.npz
    # posterior_std; results.json sequences.NAME.posterior), where the segments have one.
    posterior: SequencePosteriorKind = SequencePosteriorKind.blended
    # Also export each frame's full covariance (T, 3M, 3M) over its marker coordinates:
    # (3M)^2 numbers a frame, so off unless asked for.
    export_covariance: bool = False
    # blend_restart: how many times every segment is solved again from the blended track.
    restart_rounds: int = number(1, ge=1, le=20)
    # bone_signs: how far the solver's own depth difference of a bone is trusted (metres);
    # null leaves the solver's depths out (the signs then come from the bone-vector prior
    # and time alone).
    estimate_std: Optional[float] = number(0.1, gt=0, le=1e3)
    # The training frames are turned to this many headings about the vertical for the
    # bone-vector prior (which must not care where the figure faces).
    azimuths: int = number(24, ge=1, le=360)
    # A bone's depth may change between frames by its training step times this: below 1
    # holds the signs together more firmly than the training frames' own steps would.
    step_std_scale: float = number(0.5, gt=0, le=1e3)
    # bone_signs: a frame that bends a knee or elbow (found by marker name) the other way
    # from the training frames' costs the log-odds of the training share; false leaves the
    # hinges out.
    hinges: bool = True


@dataclass
class OutputsConfig:
    # Blend every test sequence into one track and write it (sequences/NAME.EXT).
    sequences: bool = True
    # The exporters (plugins) every blended track is written with (sequences/NAME.EXT);
    # configs/config.yaml names the defaults, `bayesmotion plugins` lists those installed.
    formats: list[str] = items(list, max_items=16)
    # Options of the exporters, by name: `+outputs.format_options.bvh.scale=1.0`.
    format_options: dict[str, Any] = field(default_factory=dict)
    # Fit the cylinder figure (constant limb lengths) to each track (on in the video
    # experiments; about 1 s a clip on marker estimates, whose limbs stretch), for the
    # exporters that write it (bvh).
    figure_fit: bool = False


@dataclass
class ExperimentConfig:
    seed: int = number(0, ge=0, lt=2 ** 63)
    # BLAS threads of the run: 1 is fastest for a fold's small matrices (the default run
    # takes a third of the compute time); null leaves the library's count (all cores),
    # worth it only for batches of ~1e5 segments or more in one closed-form solve.
    blas_threads: Optional[int] = number(1, ge=1, le=1024)
    # Frames per second every source is resampled to (the paper worked at about 20).
    fps: float = number(20.0, gt=0, le=1000)
    # An npz file with `observations (N, R)` and optionally `mask (N, R)` to use instead of
    # simulated observations, for example the estimates.npz of an earlier run.
    observations_file: Optional[str] = None
    markers: MarkersConfig = field(default_factory=MarkersConfig)
    segments: SegmentsConfig = field(default_factory=SegmentsConfig)
    split: SplitConfig = field(default_factory=SplitConfig)
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    sequences: SequencesConfig = field(default_factory=SequencesConfig)
    source: Any = MISSING
    # A second source to test on: the prior is trained on every clip of `source` and
    # tested on every clip of `test_source` (split.test may pick some of them).
    test_source: Any = None
    # More motion capture every fold trains on (never tested on), by a name of your
    # choice: `+source@sources.cmu=bvh "sources.cmu.paths=[a.bvh,b.bvh]"`; with another
    # skeleton's clips, markers.set maps them to one figure and markers.normalize_bones
    # gives them one size.
    sources: dict[str, Any] = field(default_factory=dict)
    prior: Any = MISSING
    observation: Any = MISSING
    # More observation models whose energies add to `observation`'s (paper Eq. 7), by a
    # name of your choice: `+observation@observations.springs=springs
    # observations.springs.path=clicks.csv`.
    observations: dict[str, Any] = field(default_factory=dict)
    solver: Any = MISSING
    # The renderer an image observation predicts through (edge sensors: analytic_blur).
    renderer: Any = None
    # The renderer that draws the synthetic video from the truth (pyrender).
    video_renderer: Any = None
    video: VideoConfig = field(default_factory=VideoConfig)
    # The camera an observation of image points projects through (pinhole, weak
    # perspective, orthographic): `camera=pinhole camera.path=calib.toml camera.name=cam_01`.
    camera: Any = None
    # The camera synthetic detections are drawn through (keypoints.synthetic); the same
    # kind of plugin as `camera`, which may model it less exactly (weak perspective).
    recording_camera: Any = None
    # 2-D keypoint detections to lift (experiment=keypoints_file); they are the test
    # sequence.
    keypoints: KeypointsConfig = field(default_factory=KeypointsConfig)
    # The metrics (plugins) every estimator is scored with; the first is the run's headline
    # (its last line, the findings, the per-sequence figure). Defaults in config.yaml.
    metrics: list[str] = items(list, max_items=16)
    # Options of the metrics, by name: `+metric_options.NAME.OPTION=value`.
    metric_options: dict[str, Any] = field(default_factory=dict)
    # Observations (by their name under `observations`) left out in a second solve whose
    # estimate is reported as `without_NAME`, e.g. [springs]: what the springs bring.
    compare_without: list[str] = items(list, max_items=16)


def store_schema() -> None:
    """Store :class:`ExperimentConfig` in Hydra's ConfigStore as ``experiment_schema``."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="experiment_schema", node=ExperimentConfig)
