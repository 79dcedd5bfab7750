"""What a studio session needs, built from the same Hydra configs the runs use.

PATH decides the experiment: nothing is the synthetic walk (``experiment=studio_walk``),
a video file or a folder of images is ``experiment=video video.path=PATH``, and a finished
run's directory is that run's own overrides (``.hydra/overrides.yaml``) composed again; the
user's overrides come last. The run's pieces then do what they do in a run (check the
config, select the plugins, load the clips, fit the prior on the fold's training clips and
let the solver learn from them, bind the video's context), for the one test sequence the
studio edits.

The studio needs an observation model that holds springs (``set_springs``, and the editor's
methods of :class:`SpringEditor`): the experiment's first such model under ``observations``
is the one the user's clicks go to. A real video without springs on frame 0 and without
``video.pixels_per_metre`` has no scale yet: the studio then places the training figures'
median height over 60 % of the image height at its centre (:func:`guessed_camera`), which
the user corrects by dragging, or by picking the person to track.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError, DataError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import (
    Exporter,
    Metric,
    Observation,
    ObservationContext,
    Prior,
    Renderer,
    Solver,
)
from bayesmotion.pipeline.session import SpringModel
from bayesmotion.plugin_manager import PluginRegistry, discover

log = logging.getLogger(__name__)

#: Where the studio keeps a session's springs and exports, under the output folder.
SPRINGS_FILE = "springs.csv"
#: Beside the springs: the video (its resolved path and frame count) the session is of.
SESSION_FILE = "session.json"


def _resolved(path: str) -> str:
    """A video's path as sessions record it (absolute, links resolved), so that one video
    is recognised however it was named."""
    return str(Path(path).resolve()) if path and Path(path).exists() else path


#: The overrides that fix a real video's camera (no fitting): what a replay states.
CAMERA_KEYS = ("video.pixels_per_metre", "video.centre_m")


def states_camera(override: str) -> bool:
    """Whether the command-line ``override`` sets one of :data:`CAMERA_KEYS`."""
    return override.startswith(tuple(f"{key}=" for key in CAMERA_KEYS))


def camera_overrides(camera: ImageCamera) -> list[str]:
    """``video.pixels_per_metre=...`` and ``video.centre_m=[...]`` for ``camera``, exact
    to the last bit (``repr``) so that a replay rebuilds the very camera."""
    return [f"video.pixels_per_metre={float(camera.pixels_per_metre)!r}",
            f"video.centre_m=[{float(camera.centre[0])!r},{float(camera.centre[1])!r}]"]


def session_record(clip: Clip, camera: ImageCamera | None = None) -> dict[str, Any]:
    """What ``session.json`` holds: which video (or synthetic sequence) a session is of,
    and the camera a user's video is seen through (``camera``), which a reopened session
    takes."""
    record: dict[str, Any] = {"source": _resolved(str(clip.origin)), "sequence": clip.name,
                              "frames": int(clip.n_frames)}
    if camera is not None:
        record["camera"] = camera_overrides(camera)
    return record


def load_session_source(path: Path) -> dict[str, Any] | None:
    """The session record at ``path``; None where it cannot be read (then not judged)."""
    import json

    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def default_session_folder(name: str, video: str | None) -> Path:
    """``outputs/studio/NAME``, or, where that holds the session of another video of the
    same name (``video``, a user's), the first of ``NAME_2``, ``NAME_3``, ... that is this
    video's or free: two videos named alike keep their springs apart."""
    base = Path("outputs") / "studio" / name
    if video is None:
        return base
    current = _resolved(video)
    for index in range(1, 10_000):
        folder = base if index == 1 else base.with_name(f"{name}_{index}")
        recorded = load_session_source(folder / SESSION_FILE)
        if recorded is None or recorded.get("source") == current:
            if index > 1:
                log.info("studio: %s holds another video's session; this one's is %s", base,
                         folder)
            return folder
    raise ConfigError("--output", f"{base}_2 to _9999 all hold other videos' sessions; give "
                                  f"this one a folder (--output DIR)")


def check_session_source(recorded: dict[str, Any] | None, folder: Path, clip: Clip) -> None:
    """Refuse to resume the session ``recorded`` in ``folder`` for a video other than the
    one it was made on (two videos of one name share ``outputs/studio/NAME``)."""
    if recorded is None:
        return
    current = _resolved(str(clip.origin))
    if recorded.get("source") != current:
        raise ConfigError("--output", f"{folder} holds the session of {recorded.get('source')}"
                                      f", not of {current}; give this one a folder of its "
                                      f"own (--output DIR)")


#: A guessed camera puts the figure's height over this fraction of the image height.
GUESSED_HEIGHT_FRACTION = 0.6


@runtime_checkable
class SpringEditor(SpringModel, Protocol):
    """A springs model the studio can edit: springs made from a click in pixels, drawn at
    their pixels, the model's own initial springs, and saved as the file it reads."""

    def spring_from_pixels(self, sequence: str, frame: int, marker: str, u: float, v: float,
                           std_px: float) -> Any: ...

    def pixels_of(self, spring: Any) -> tuple[float, float]: ...

    def initial_springs(self, clip: Clip, rng: np.random.Generator) -> list: ...

    def save_springs(self, path: Path | str, springs: list) -> Path: ...


@dataclass
class StudioSource:
    """Everything a studio session is made of, built once.

    ``clip`` the sequence edited (markers: the truth, NaN for a real video), ``frames`` its
    video ``(T, H, W[, 3])``; ``train_clips`` the prior's (for the camera of a picked
    person); ``image_model`` and ``springs_model`` the two observation models, unbound;
    ``springs_key`` where the springs model sits in the config (``observations.LABEL``),
    ``initial_springs`` the springs it starts with (its file's, or drawn from the truth);
    ``replay`` the command line that runs the saved springs as a batch run; for a user's
    video (``camera_in_replay``) the session's camera is added to it as it is when the
    command is shown (:meth:`replay_command`), since the studio may have guessed it, moved
    it to a picked person, or fitted it to frame-0 springs moved since.
    """

    clip: Clip
    frames: np.ndarray
    camera: ImageCamera
    train_clips: list[Clip]
    prior: Prior
    image_model: Observation
    springs_model: SpringEditor
    springs_key: str
    solver: Solver
    renderer: Renderer | None
    video_renderer: Renderer | None
    metric: Metric | None
    exporters: list[Exporter]
    segment_length: int
    stride: int
    cover_end: bool
    fps: float
    spring_std_px: float
    output_dir: Path
    replay: str
    initial_springs: list = field(default_factory=list)
    seed: int = 0
    camera_in_replay: bool = False

    def replay_command(self, camera: ImageCamera) -> str:
        """``replay``, with ``camera`` stated where it is a user's video's."""
        if not self.camera_in_replay:
            return self.replay
        return f"{self.replay} {' '.join(camera_overrides(camera))}"

    def context(self, camera: ImageCamera, start: int = 0, stop: int | None = None
                ) -> ObservationContext:
        """The video's context for frames ``start:stop`` seen through ``camera``."""
        return ObservationContext(renderer=self.renderer, camera=camera,
                                  frames={self.clip.name: self.frames[start:stop]})


def experiment_overrides(path: str | None) -> tuple[list[str], str]:
    """The overrides that open PATH, and what PATH is (``synthetic``, ``video`` or
    ``run``)."""
    if path is None:
        return ["experiment=studio_walk"], "synthetic"
    target = Path(path)
    if not target.exists():
        raise DataError(target, "no such video, folder of images or run directory")
    if target.is_dir() and (target / ".hydra" / "overrides.yaml").is_file():
        from omegaconf import OmegaConf

        try:
            recorded = OmegaConf.to_container(OmegaConf.load(target / ".hydra" /
                                                             "overrides.yaml"))
        except Exception as exc:  # noqa: BLE001 - any unreadable record is the same error
            raise DataError(target / ".hydra" / "overrides.yaml",
                            f"not a readable run record ({exc})") from None
        if not isinstance(recorded, list) or not all(isinstance(o, str) for o in recorded):
            raise DataError(target / ".hydra" / "overrides.yaml",
                            "expected a list of overrides")
        # the run's own folder options (hydra.run.dir=...) are not the experiment's
        return [o for o in recorded if not o.lstrip("+~").startswith("hydra.")], "run"
    if target.is_dir() and (target / "results.json").is_file():
        raise DataError(target, "a run directory without its .hydra/overrides.yaml: the "
                                "studio cannot tell which experiment it was")
    return ["experiment=video", f"video.path={_quoted(str(target))}"], "video"


def _quoted(value: str) -> str:
    """A path as a Hydra override value (quoted when it holds characters Hydra parses)."""
    if all(c.isalnum() or c in "/._-" for c in value):
        return value
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


def compose(overrides: list[str], registry: PluginRegistry):
    """The experiment's config composed as ``bayesmotion OVERRIDES`` would compose it."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from bayesmotion.config.checks import group_options, hydra_error
    from bayesmotion.config.schema import store_schema
    from bayesmotion.outputs.run_directory import register_resolvers

    register_resolvers()
    store_schema()
    registry.store_configs()
    try:
        with initialize_config_module("bayesmotion.configs", version_base="1.3"):
            return hydra_compose("config", overrides=list(overrides))
    except (HydraException, OmegaConfBaseException) as exc:
        raise hydra_error(exc, group_options(registry),
                          {b.name: b.reason for b in registry.broken}) from None


def springs_entry(plugins: dict) -> str:
    """The config key (``observations.LABEL``) of the first springs model the studio can
    edit."""
    for key, selected in plugins.items():
        if key.startswith("observations.") and issubclass(selected.cls, SpringEditor):
            return key
    raise ConfigError("observations", "the studio places springs: the experiment needs an "
                                      "observation model that holds them under "
                                      "`observations` (experiment=synthetic_video and "
                                      "experiment=video have one)")


def guessed_camera(frames: np.ndarray, azimuth_deg: float, train_clips: list[Clip]
                   ) -> ImageCamera:
    """A first camera for a video without a scale: the training figures' median height
    over :data:`GUESSED_HEIGHT_FRACTION` of the image, their centroid at its centre."""
    height, width = frames.shape[1:3]
    right, _, up = ImageCamera(azimuth_deg).axes
    points = np.concatenate([c.markers for c in train_clips])            # (F, M, 3)
    figure_heights = np.nanmax(points @ up, axis=1) - np.nanmin(points @ up, axis=1)
    scale = GUESSED_HEIGHT_FRACTION * height / float(np.nanmedian(figure_heights))
    flat = points.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    centre = (float(np.mean(flat @ right)), float(np.mean(flat @ up)))
    return ImageCamera(azimuth_deg, width, height, scale, centre)


def camera_on_person(camera: ImageCamera, pixel: tuple[float, float],
                     train_clips: list[Clip]) -> ImageCamera:
    """``camera`` moved in its image plane so that the training figures' mean centroid
    lands on ``pixel``: the prior's figure starts on the person clicked."""
    right, _, up = camera.axes
    flat = np.concatenate([c.markers for c in train_clips]).reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    x, z = float(np.mean(flat @ right)), float(np.mean(flat @ up))
    u, v = pixel
    centre = (x - (u - (camera.width - 1) / 2.0) / camera.pixels_per_metre,
              z + (v - (camera.height - 1) / 2.0) / camera.pixels_per_metre)
    return ImageCamera(camera.azimuth_deg, camera.width, camera.height,
                       camera.pixels_per_metre, centre)


def load_source(path: str | None = None, overrides: list[str] | None = None,
                output_dir: Path | str | None = None, sequence: str | None = None,
                registry: PluginRegistry | None = None) -> StudioSource:
    """Build a studio session's pieces for PATH (see the module's docstring)."""
    from bayesmotion.pipeline.fold_step import fit_prior, fold_context
    from bayesmotion.pipeline.inputs import load_inputs, test_segments
    from bayesmotion.pipeline.runner import fold_models
    from bayesmotion.pipeline.selection import (
        check_config,
        check_run_options,
        listed_plugins,
        select_plugins,
    )
    from bayesmotion.pipeline.video_input import azimuth_of, real_context

    registry = registry or discover()
    base, kind = experiment_overrides(path)
    user = list(overrides or [])
    first = check_config(compose(base + user, registry), registry)
    key = springs_entry(select_plugins(first, registry))
    name_hint = sequence or (Path(path).stem if kind == "video" else None)
    folder = Path(output_dir) if output_dir is not None else default_session_folder(
        name_hint or _first_test_name(first), path if kind == "video" else None)
    saved = folder / SPRINGS_FILE
    extra = []
    if saved.is_file():
        # The saved session wins over the file it started from: that file's springs are in
        # it, and so are the corrections made since, which reading the file again would
        # overwrite.
        given = [o for o in user if o.startswith(f"{key}.path=")]
        if given:
            log.warning("studio: resuming the session saved in %s; %s is not read again "
                        "(the session began from it). To begin anew from it, give --output "
                        "another folder", saved, given[-1].split("=", 1)[1])
            user = [o for o in user if not o.startswith(f"{key}.path=")]
        else:
            log.info("studio: resuming the springs saved in %s", saved)
        extra.append(f"{key}.path={_quoted(str(saved))}")
    recorded = load_session_source(folder / SESSION_FILE) if saved.is_file() else None
    if recorded is not None and kind == "video" and not any(states_camera(o) for o in user):
        camera_words = recorded.get("camera")
        if isinstance(camera_words, list) and all(isinstance(w, str) and states_camera(w)
                                                  for w in camera_words):
            log.info("studio: the session's camera, as it was left: %s",
                     " ".join(camera_words))
            extra += camera_words
    raw = compose(base + user + extra, registry)
    cfg = check_config(raw, registry)
    if cfg.segments.normalize.value != "none":
        raise ConfigError("segments.normalize", "the studio edits the figure where it stands "
                                                "in the video: segments must not be "
                                                "normalised (segments.normalize=none)")
    plugins = select_plugins(cfg, registry)
    check_run_options(cfg, plugins, registry)
    models = fold_models(cfg, plugins, registry)
    if not models.observes_images:
        raise ConfigError("observation", f"the studio edits a video: observation "
                                         f"'{models.observation.name}' does not observe "
                                         f"images ({registry.providing('observation', 'images')}"
                                         f" do)")
    inputs = load_inputs(cfg, plugins, registry, models.observes_images,
                         models.observation.name)
    tests = test_segments(inputs, cfg)
    fold, test = _fold_of(tests, sequence)
    name = sequence or str(test.sequence[0])
    train_clips, test_clips = inputs.fold_clips(fold)
    clip = next(c for c in test_clips if c.name == name)
    check_session_source(recorded, folder, clip)
    prior = models.prior.make()
    fit_prior(prior, models.solver, train_clips,
              [float(a) for a in cfg.segments.augment_angles_deg], cfg.segments,
              test.layout, np.random.default_rng(int(cfg.seed)))
    parts = list(getattr(models.observation, "parts", [models.observation]))
    springs_model = plugins[key].make()
    image_models = [p for p in parts if "images" in p.capabilities]
    springs_model.bind(ObservationContext(renderer=models.renderer))
    if inputs.video_frames is not None:
        azimuth = azimuth_of(models.observation)
        if springs_model.clicked_pixels(clip.name, 0) or cfg.video.pixels_per_metre:
            camera = real_context(springs_model, clip, inputs.video_frames, cfg.video,
                                  models.renderer, train_clips).camera
        else:
            camera = guessed_camera(inputs.video_frames, azimuth, train_clips)
            log.info("studio: no springs on frame 0 and no video.pixels_per_metre; a first "
                     "camera of %.1f pixels per metre is guessed", camera.pixels_per_metre)
        frames = inputs.video_frames
    else:
        context = fold_context(fold, models, inputs, cfg, train_clips, [clip])
        camera, frames = context.camera, context.frames[clip.name]
    metrics = listed_plugins(cfg, registry, "metric", "metrics", "metric_options")
    exporters = listed_plugins(cfg, registry, "exporter", "outputs.formats",
                               "outputs.format_options")
    std = getattr(springs_model.config, "std", 2.0)
    if getattr(springs_model.config, "units", "pixels") != "pixels":
        std = float(std) * camera.pixels_per_metre
    springs_model.bind(ObservationContext(renderer=models.renderer, camera=camera,
                                          frames={clip.name: frames}))
    initial = springs_model.initial_springs(clip, np.random.default_rng(int(cfg.seed)))
    real_video = inputs.video_frames is not None
    # the session's camera is added when the command is shown
    stated = [o for o in user if not (real_video and states_camera(o))]
    replay = " ".join(["bayesmotion", *base, *stated,
                       f"{key}.path={_quoted(str(saved))}"])
    return StudioSource(
        clip=clip, frames=np.asarray(frames), camera=camera, train_clips=train_clips,
        prior=prior, image_model=image_models[0], springs_model=springs_model,
        springs_key=key, solver=models.solver, renderer=models.renderer,
        video_renderer=models.video_renderer,
        metric=metrics[0].make() if metrics else None,
        exporters=[e.make() for e in exporters], segment_length=int(cfg.segments.length),
        stride=int(cfg.segments.stride), cover_end=bool(cfg.segments.cover_end),
        fps=float(cfg.fps), spring_std_px=float(std),
        output_dir=folder, replay=replay, initial_springs=initial, seed=int(cfg.seed),
        camera_in_replay=real_video)


def _first_test_name(cfg: Any) -> str:
    tests = list(cfg.split.test or [])
    if tests:
        return str(tests[0])
    if cfg.video.path:
        return Path(str(cfg.video.path)).stem
    return "session"


def _fold_of(tests: list, sequence: str | None):
    if sequence is None:
        return tests[0]
    for fold, test in tests:
        if sequence in set(str(s) for s in test.sequence):
            return fold, test
    names = sorted({str(s) for _, test in tests for s in test.sequence})
    raise ConfigError("--sequence", f"no test sequence '{sequence}'; this experiment tests "
                                    f"{', '.join(names)}")
