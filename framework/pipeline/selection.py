"""From the composed config to the plugins of a run, checked before any work.

Every key known and every number in its declared range (:func:`check_config`), one plugin
per selected kind with its typed config (:func:`select_plugins`), the combination possible
(:mod:`bayesmotion.capabilities`), the metrics and exporters named by ``metrics`` and
``outputs.formats`` installed (:func:`listed_plugins`), and the options that depend on
each other consistent (:func:`check_run_options`). A mistake anywhere here is one
:class:`~bayesmotion.errors.ConfigError` naming the key, before any data is loaded.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from bayesmotion.capabilities import check_combination
from bayesmotion.config.checks import (
    check_known_keys,
    check_values,
    closest,
    hydra_error,
    preset_note,
)
from bayesmotion.config.schema import ExperimentConfig
from bayesmotion.errors import ConfigError, PluginError
from bayesmotion.interfaces import CONFIG_GROUPS, Observation, Plugin, PluginConfig
from bayesmotion.keypoints.formats import check_detections_path
from bayesmotion.keypoints.layouts import layout_named
from bayesmotion.keypoints.tracking import check_person_options
from bayesmotion.pipeline.state import SelectedPlugin
from bayesmotion.plugin_manager import PluginRegistry


def plugin_config(kind: str, node: Any, cls: type[Plugin]) -> Any:
    """The plugin's dataclass config from a node of the typed config (its dataclass, or a
    dict where a node was given without one)."""
    obj = node
    if isinstance(obj, cls.Config):
        return obj
    if isinstance(obj, dict):
        try:
            return cls.Config(**obj)
        except TypeError as exc:
            raise ConfigError(kind, f"does not fit plugin '{cls.name}': {exc}") from None
    raise ConfigError(kind, f"expected the config of plugin '{cls.name}', got {obj!r}")


def check_config(cfg: DictConfig, registry: PluginRegistry) -> ExperimentConfig:
    """The composed config as the typed objects of its schema, the one form the pipeline
    passes on: a key that no config dataclass has (``+prior.n_componets=30``) and any number
    that is not finite or lies outside its declared bounds are refused, naming the key."""
    names = {info.cls.Config: f"{info.kind} '{info.name}'" for info in registry}
    try:
        check_known_keys(cfg, names=names)
    except ConfigError as error:
        raise _with_preset(error) from None
    try:
        values = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as exc:
        raise hydra_error(exc) from None
    if not isinstance(values, ExperimentConfig):
        raise ConfigError("config", "the experiment's config must be composed on its schema "
                                    "(the defaults list's experiment_schema)")
    check_values(values)
    return values


def _with_preset(error: ConfigError) -> ConfigError:
    """:func:`~bayesmotion.config.checks.preset_note` with the running job's overrides."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hydra = HydraConfig.get()
        overrides, groups = list(hydra.overrides.task), set(hydra.runtime.choices)
    except (ValueError, AttributeError):            # composed outside a Hydra run
        return error
    return preset_note(error, overrides, groups)


def select_plugins(cfg: ExperimentConfig, registry: PluginRegistry
                   ) -> dict[str, SelectedPlugin]:
    """The plugin class and config of every kind in ``cfg``; an impossible combination is
    refused here, before any data is touched."""
    selected = {}
    for kind, plugin_kind in CONFIG_GROUPS.items():
        node = getattr(cfg, kind)
        if node is None:
            continue
        name = _plugin_name(node)
        if not name:
            raise ConfigError(kind, f"no plugin selected; choose one with {kind}=NAME "
                                    f"(available: {', '.join(registry.names(plugin_kind))})")
        cls = registry.get(plugin_kind, name)
        selected[kind] = SelectedPlugin(cls, plugin_config(kind, node, cls))
    for kind in ("source", "prior", "observation", "solver"):
        if kind not in selected:
            raise ConfigError(kind, f"an experiment needs a {kind}; choose one with "
                                    f"{kind}=NAME (available: {', '.join(registry.names(kind))})")
    classes = {kind: s.cls for kind, s in selected.items()}
    check_combination(classes, registry)
    selected.update(_named_plugins(cfg.sources, "sources", "source", registry))
    further = _named_plugins(cfg.observations, "observations", "observation", registry)
    for part in further.values():
        # every part meets the solver
        check_combination({**classes, "observation": part.cls}, registry)
    selected.update(further)
    return selected


def _named_plugins(group: dict | None, field: str, kind: str, registry: PluginRegistry
                   ) -> dict[str, SelectedPlugin]:
    """The plugins of a group the user names entries of (``sources.NAME``,
    ``observations.NAME``), each of ``kind``, under the key ``FIELD.NAME``."""
    out = {}
    for label, node in (group or {}).items():
        key = f"{field}.{label}"
        name = _plugin_name(node)
        if not name:
            raise ConfigError(key, f"no plugin selected; add one with +{kind}@{key}=NAME")
        cls = registry.get(kind, name)
        out[key] = SelectedPlugin(cls, plugin_config(key, node, cls))
    return out


def observation_keys(plugins: dict[str, SelectedPlugin]) -> list[str]:
    """The config keys of the experiment's observation models: ``observation`` first,
    then each ``observations.NAME``."""
    return ["observation"] + [key for key in plugins if key.startswith("observations.")]


def observation_parts(plugins: dict[str, SelectedPlugin]) -> list[Observation]:
    """The experiment's observation models, in the order of :func:`observation_keys`."""
    return [plugins[key].make() for key in observation_keys(plugins)]


def _plugin_name(node: Any) -> str | None:
    """The plugin a config node selects: its dataclass's ``plugin``, or a dict's."""
    if isinstance(node, PluginConfig):
        return node.plugin
    return node.get("plugin") if isinstance(node, dict) else None


def _at(cfg: ExperimentConfig, key: str) -> Any:
    """The value at a dotted ``key`` of the typed config."""
    value: Any = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def listed_plugins(cfg: ExperimentConfig, registry: PluginRegistry, kind: str, key: str,
                   options_key: str) -> list[SelectedPlugin]:
    """The plugins of ``kind`` named by the list at ``key`` (``metrics``,
    ``outputs.formats``), in order, each with its config: the defaults, updated by
    ``options_key.NAME`` (``metric_options.NAME.OPTION=value``), type- and range-checked."""
    names = [str(name) for name in _at(cfg, key) or []]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ConfigError(key, f"names {', '.join(repeated)} more than once")
    options = _at(cfg, options_key) or {}
    stray = [name for name in options if name not in names]
    if stray:
        raise ConfigError(f"{options_key}.{stray[0]}", f"options for {kind} '{stray[0]}', "
                                                       f"which {key} does not name "
                                                       f"({', '.join(names) or 'none'})")
    selected = []
    for name in names:
        try:
            cls = registry.get(kind, name)
        except PluginError as exc:
            raise ConfigError(key, str(exc)) from None
        node = OmegaConf.structured(cls.Config(plugin=name))
        given = options.get(name)
        known = [item.name for item in dataclasses.fields(cls.Config) if item.name != "plugin"]
        for option in (given or {}):
            if option not in known:
                suggestion = closest(str(option), known)
                hint = (f"did you mean {options_key}.{name}.{suggestion}?" if suggestion
                        else f"its options are: {', '.join(known) or 'none'}")
                raise ConfigError(f"{options_key}.{name}.{option}",
                                  f"no such key in the options of {kind} '{name}'; {hint}")
        try:
            if given is not None:
                node = OmegaConf.merge(node, given)
            config = OmegaConf.to_object(node)
        except OmegaConfBaseException as exc:
            error = hydra_error(exc)
            raise ConfigError(f"{options_key}.{name}.{error.key}".rstrip("."),
                              error.reason) from None
        check_values(config, f"{options_key}.{name}")
        selected.append(SelectedPlugin(cls, config))
    return selected


def check_run_options(cfg: ExperimentConfig, plugins: dict[str, SelectedPlugin],
                      registry: PluginRegistry) -> None:
    """The options that depend on each other: segments, the video, streaming the fit."""
    if cfg.segments.length < 2:
        raise ConfigError("segments.length", f"must be at least 2 frames, got "
                                             f"{cfg.segments.length}")
    if cfg.segments.stride < 1:
        raise ConfigError("segments.stride", f"must be at least 1, got {cfg.segments.stride}")
    if not cfg.segments.augment_angles_deg:
        raise ConfigError("segments.augment_angles_deg",
                          "needs at least one angle (0 keeps the data as it is)")
    if not cfg.fps > 0:
        raise ConfigError("fps", f"must be positive, got {cfg.fps}")
    if cfg.video.source == "file" and not cfg.video.path:
        raise ConfigError("video.path", "give the video to observe: video.path=FILE (a "
                                        "video file or a folder of images)")
    _check_keypoint_files(cfg)
    _check_fit_chunk(cfg, plugins, registry)


def _check_keypoint_files(cfg: ExperimentConfig) -> None:
    """The detections' path, format, layout and person as far as they can be judged
    without reading the files: before the training data is loaded, so that a typing
    slip is refused at once."""
    options = cfg.keypoints
    check_person_options(str(options.person), options.person_point)
    if options.layout is not None:
        layout_named(options.layout)
    if options.image_size is not None and len(options.image_size) != 2:
        raise ConfigError("keypoints.image_size", f"the image's width and height in pixels "
                                                  f"(two numbers), got "
                                                  f"{list(options.image_size)}")
    if options.path:
        check_detections_path(options.path, str(options.format))


def _check_fit_chunk(cfg: ExperimentConfig, plugins: dict[str, SelectedPlugin],
                     registry: PluginRegistry) -> None:
    """``segments.fit_chunk`` streams the training segments to ``prior.partial_fit``: the
    prior must declare ``"partial_fit"``, and a chunk must be able to fit it (more
    segments than a fixed K), since every call leaves a fitted prior."""
    chunk = cfg.segments.fit_chunk
    if chunk is None:
        return
    prior = plugins["prior"]
    if "partial_fit" not in prior.cls.capabilities:
        streaming = [name for name in registry.names("prior")
                     if "partial_fit" in registry.get("prior", name).capabilities]
        raise ConfigError(
            "segments.fit_chunk", f"prior '{prior.cls.name}' cannot be fitted from a stream "
            f"of chunks: it does not declare 'partial_fit'; set segments.fit_chunk=null to "
            f"fit it on the stacked training segments, or choose a prior that streams "
            f"({', '.join(streaming) or 'none is installed'})")
    low = prior.make().min_fit_segments()
    if chunk < low:
        raise ConfigError("segments.fit_chunk", f"must be at least {low}, the fewest segments "
                                                f"prior '{prior.cls.name}' can fit with its "
                                                f"config: every chunk refits it, got {chunk}")


def check_exporters(exporters: list[SelectedPlugin], figure_fit: bool) -> None:
    """Each exporter writes a file extension of its own, and one that writes the fitted
    body needs the body fitted."""
    seen: dict[str, str] = {}
    for selected in exporters:
        cls = selected.cls
        if cls.extension in seen:
            raise ConfigError("outputs.formats", f"exporters '{seen[cls.extension]}' and "
                                                 f"'{cls.name}' both write "
                                                 f"'{cls.extension}' files")
        seen[cls.extension] = cls.name
        if "markers" not in cls.capabilities and not figure_fit:
            raise ConfigError("outputs.formats", f"exporter '{cls.name}' writes the fitted "
                                                 f"figure: set outputs.figure_fit=true, or "
                                                 f"leave '{cls.name}' out")
