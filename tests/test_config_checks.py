"""Config values checked where they are declared, unknown keys refused, Hydra's errors as
one line (bayesmotion.config.checks), in process."""

from __future__ import annotations

import dataclasses
import os
import typing
from dataclasses import dataclass, field
from typing import Optional

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig

from bayesmotion.config.checks import (
    BOUNDS,
    Bounds,
    check_known_keys,
    check_values,
    hydra_error,
    items,
    number,
)
from bayesmotion.config.schema import ExperimentConfig, store_schema
from bayesmotion.errors import ConfigError
from bayesmotion.plugin_manager import discover

REGISTRY = discover(os.environ)


@dataclass
class Inner:
    gain: float = number(1.0, gt=0, le=10)


@dataclass
class Sample:
    rate: float = number(20.0, gt=0, le=1000)
    count: int = number(3, ge=1, le=5)
    angles: list[float] = number(default_factory=lambda: [0.0, 90.0], ge=-360, le=360,
                                 max_items=3)
    starts: list[str] = items(lambda: ["a"], max_items=2)
    noise: dict[str, float] = number(default_factory=dict, ge=1e-9, le=1)
    limit: Optional[float] = number(None, gt=0)
    free: float = 1.5
    big: int = 0
    flag: bool = True
    inner: Inner = field(default_factory=Inner)


@pytest.mark.parametrize("changes, key, message", [
    ({"rate": float("nan")}, "s.rate", "must be a finite number, got nan"),
    ({"rate": float("inf")}, "s.rate", "must be a finite number, got inf"),
    ({"rate": 0.0}, "s.rate", "must be in (0, 1000], got 0.0"),
    ({"rate": 1e7}, "s.rate", "must be in (0, 1000], got 10000000.0"),
    ({"count": 0}, "s.count", "must be in [1, 5], got 0"),
    ({"count": 6}, "s.count", "must be in [1, 5], got 6"),
    ({"angles": [0.0, float("nan")]}, "s.angles[1]", "must be a finite number"),
    ({"angles": [400.0]}, "s.angles[0]", "must be in [-360, 360]"),
    ({"angles": [0.0] * 4}, "s.angles", "holds 4 items, more than the 3 it may hold"),
    ({"starts": ["a", "b", "c"]}, "s.starts", "holds 3 items, more than the 2 it may hold"),
    ({"noise": {"knee": 1e-300}}, "s.noise.knee", "must be in [1e-09, 1], got 1e-300"),
    ({"limit": -1.0}, "s.limit", "must be in (0, inf), got -1.0"),
    ({"free": float("-inf")}, "s.free", "must be a finite number"),     # undeclared: finite
    ({"big": 2 ** 64}, "s.big", "must fit in 64 bits"),
    ({"inner": Inner(gain=20.0)}, "s.inner.gain", "must be in (0, 10], got 20.0"),
])
def test_a_number_outside_its_declared_range_names_its_key(changes, key, message):
    with pytest.raises(ConfigError) as info:
        check_values(dataclasses.replace(Sample(), **changes), "s")
    assert info.value.key == key and message in str(info.value)


def test_numbers_within_their_bounds_pass_and_none_and_flags_are_not_numbers():
    check_values(Sample(rate=1000.0, count=5, angles=[-360.0, 360.0], noise={"a": 1e-9},
                        limit=None, flag=False), "s")


def test_bounds_are_described_as_intervals():
    assert Bounds(gt=0, le=1000).describe() == "(0, 1000]"
    assert Bounds(ge=0, lt=2 ** 63).describe() == "[0, 9223372036854775808)"
    assert Bounds().describe() == "(-inf, inf)"
    assert not Bounds(gt=0).admits(0.0) and Bounds(ge=0).admits(0.0)
    assert not Bounds(lt=1).admits(1.0) and Bounds(le=1).admits(1.0)


NUMERIC = {int, float}


def _numeric(hint) -> bool:
    """Whether a field's type holds numbers: int, float, Optional of them, lists and dicts
    of them."""
    origin = typing.get_origin(hint)
    if hint in NUMERIC:
        return True
    if origin is typing.Union:
        return any(_numeric(a) for a in typing.get_args(hint) if a is not type(None))
    if origin in (list, dict):
        return _numeric(typing.get_args(hint)[-1])
    return False


def config_classes():
    classes = {"experiment": ExperimentConfig}
    for info in REGISTRY:
        classes[f"{info.kind}/{info.name}"] = info.cls.Config
    seen, todo = {}, list(classes.items())
    while todo:
        name, cls = todo.pop()
        seen[name] = cls
        for item in dataclasses.fields(cls):
            hint = typing.get_type_hints(cls)[item.name]
            if dataclasses.is_dataclass(hint):
                todo.append((f"{name}.{item.name}", hint))
    return seen


@pytest.mark.parametrize("name, cls", sorted(config_classes().items()))
def test_every_number_of_every_config_declares_its_bounds(name, cls):
    """What a user can type in is bounded where it is declared: every int and float field
    of the experiment's schema and of every built-in plugin's config, and the defaults lie
    within those bounds."""
    hints = typing.get_type_hints(cls)
    undeclared = [item.name for item in dataclasses.fields(cls)
                  if _numeric(hints[item.name]) and hints[item.name] is not bool
                  and BOUNDS not in item.metadata]
    assert undeclared == [], f"{name}: {undeclared} have no declared bounds"
    if "plugin" in {f.name for f in dataclasses.fields(cls)}:
        check_values(cls(plugin="x"), name)
    else:
        check_values(cls(), name)


def composed(*overrides: str) -> DictConfig:
    store_schema()
    REGISTRY.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.mark.parametrize("override, key, message", [
    ("+prior.n_componets=30", "prior.n_componets",
     "no such key in the options of prior 'pca_gaussian'; did you mean prior.n_components?"),
    ("+segments.lenght=4", "segments.lenght", "no such key in 'segments'; did you mean "
                                              "segments.length?"),
    ("+foo=1", "foo", "no such key in the experiment's config; its keys are: analysis, "),
    ("+observation@observations.springs=springs", None, None),           # a known option
    ("+observations.springs.stdd=1", "observations.springs.stdd",
     "no such key in the options of observation 'springs'; did you mean "
     "observations.springs.std?"),
    ("+observation.marker_noise_std.knee=0.1", None, None),      # a dict's keys are free
])
def test_a_key_no_config_has_is_refused_with_the_closest_one(override, key, message):
    overrides = [override]
    if override.startswith("+observations.springs."):
        overrides.insert(0, "+observation@observations.springs=springs")
    cfg = composed(*overrides)
    names = {info.cls.Config: f"{info.kind} '{info.name}'" for info in REGISTRY}
    if key is None:
        check_known_keys(cfg, names=names)
        return
    with pytest.raises(ConfigError) as info:
        check_known_keys(cfg, names=names)
    assert info.value.key == key and message in str(info.value)


@pytest.mark.parametrize("override, text", [
    ("prior.n_componets=30", "config key 'prior.n_componets': no such key in 'prior'; did "
                             "you mean prior.n_components?"),
    ("prior=gmmm", "config key 'prior': no option 'gmmm'; did you mean prior=gmm? "
                   "(available: gmm, pca_gaussian)"),
    ("experiment=quik", "config key 'experiment': no option 'quik'; did you mean "
                        "experiment=quick?"),
    ("fps=fast", "config key 'fps': Value 'fast' of type 'str' could not be converted to "
                 "Float"),
    ("+prior.n_components=3", "config key 'prior.n_components': already exists; set it "
                              "without the leading '+'"),
    ("prior.n_components=[1,", "config key 'prior.n_components=[1,': cannot be parsed as "
                               "an override (no viable alternative at input '[1,'"),
    # A further source's option set before the source is added.
    ("sources.cmu.paths=[a.bvh]", "config key 'sources.cmu.paths': no such key: the run has "
                                  "no further source 'cmu'; add it with "
                                  "+source@sources.cmu=FORMAT (installed: bvh, trc)"),
])
def test_hydras_composition_errors_become_one_line_naming_the_key(override, text):
    with pytest.raises(Exception) as raised:
        composed(override)
    error = hydra_error(raised.value, {"prior": ["gmm", "pca_gaussian"],
                                       "source": ["trc", "bvh"]})
    assert isinstance(error, ConfigError)
    assert str(error).startswith(text), str(error)
    assert "\n" not in str(error)


def test_integers_must_fit_in_64_bits_at_both_ends():
    @dataclass
    class Wide:
        value: int = 0

    for fits in (2 ** 63 - 1, -(2 ** 63)):
        check_values(Wide(fits), "w")
    for beyond in (2 ** 63, -(2 ** 63) - 1):
        with pytest.raises(ConfigError, match="w.value': must fit in 64 bits"):
            check_values(Wide(beyond), "w")


def test_open_upper_bounds_exclude_everything_above():
    bounds = Bounds(ge=0, lt=0.5)
    assert bounds.admits(0.49) and not bounds.admits(0.5) and not bounds.admits(0.7)
    assert not Bounds(gt=0, le=1).admits(1.5) and not Bounds(gt=0).admits(-1.0)


def test_the_closest_key_is_the_most_alike():
    from bayesmotion.config.checks import closest

    assert closest("n_componets", ["max_iter", "n_components", "n_init"]) == "n_components"
    assert closest("n_inits", ["n_iter", "n_init", "max_iter"]) == "n_init"
    assert closest("zzz", ["n_init"]) is None


def test_dict_fields_are_told_from_config_fields():
    from bayesmotion.config.checks import _is_dict_field

    @dataclass
    class Fields:
        plain: dict[str, float] = field(default_factory=dict)
        optional: Optional[dict[str, float]] = None
        bare: dict = field(default_factory=dict)
        nested: Inner = field(default_factory=Inner)
        maybe: Optional[Inner] = None
        number: float = 1.0

    found = {name: _is_dict_field(Fields, name) for name in
             ("plain", "optional", "bare", "nested", "maybe", "number")}
    assert found == {"plain": True, "optional": True, "bare": True, "nested": False,
                     "maybe": False, "number": False}


def test_a_key_error_without_hydras_override_text_still_names_the_closest_key():
    """OmegaConf's own ConfigKeyError (from a merge, not an override) carries the key and
    the dataclass it is not in."""
    from omegaconf.errors import ConfigKeyError

    from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig

    error = ConfigKeyError("Key 'n_componets' not in 'PcaGaussianConfig'")
    error.full_key, error.object_type = "prior.n_componets", PcaGaussianConfig
    wrapped = RuntimeError("Error merging 'experiment/x'")
    wrapped.__cause__ = error
    message = str(hydra_error(wrapped))
    assert message == ("config key 'prior.n_componets': no such key in 'prior'; did you "
                       "mean prior.n_components?")


def test_a_key_the_preset_set_says_so_and_one_typed_does_not():
    from bayesmotion.config.checks import preset_note

    unknown = ConfigError("source.clips", "no such key in 'source'")
    noted = preset_note(unknown, ["experiment=quick", "source=bvh", "source.paths=[a.bvh]"],
                        ["source", "prior"])
    assert noted.key == "source.clips" and str(noted).endswith(
        "(the key is set by experiment=quick, configs/experiment/quick.yaml: choose the data "
        "without that preset, or a plugin that has the key)")
    for typed in (["experiment=quick", "source=bvh", "source.clips=[walk]"],   # typed itself
                  ["experiment=quick", "source.clips.more=[walk]"],        # typed below it
                  ["source=bvh"]):                                         # no preset
        assert preset_note(unknown, typed, ["source"]) is unknown
