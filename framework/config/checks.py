"""Every config value is checked where it is declared, and every key must exist.

Numbers: a config dataclass (the experiment's schema, every plugin's ``Config``) declares
the range of each number beside its default::

    fps: float = number(20.0, gt=0, le=1000)
    angles: list[float] = number(default_factory=lambda: [0.0], ge=-360, le=360)

:func:`check_values` then refuses, with the config key, any float that is NaN or
infinite (always, declared or not), any integer beyond 64 bits, and any number outside
its field's declared bounds, in lists and dicts of numbers too. The bounds are what the
code can work with in bounded memory and time: a frame rate of 1e7 or a 10^6-pixel wide
video are refused here, not discovered as an exhausted machine later.

Keys: Hydra refuses an unknown key given as ``key=value``, but ``+key=value`` adds it,
and a plugin's dataclass then drops it silently (``+prior.n_componets=30`` ran with
K = 50). :func:`check_known_keys` walks the composed config against the dataclasses it
was built from and refuses any key none of them has, naming the closest one that exists.
:func:`hydra_error` turns Hydra's own multi-line composition errors into the same one
line.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from bayesmotion.errors import ConfigError

BOUNDS = "bayesmotion.bounds"
INT64 = 2 ** 63
_NO_DEFAULT = dataclasses.MISSING


@dataclass(frozen=True)
class Bounds:
    """The admissible range of a number: ``ge``/``gt`` below, ``le``/``lt`` above; and of
    a list, ``max_items`` (each item is work: an angle is a copy of the training data, a
    start a whole solve)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    max_items: int | None = None

    def describe(self) -> str:
        def text(value: float) -> str:
            return str(value) if isinstance(value, int) else f"{value:g}"

        low = (f"[{text(self.ge)}" if self.ge is not None else f"({text(self.gt)}"
               if self.gt is not None else "(-inf")
        high = (f"{text(self.le)}]" if self.le is not None else f"{text(self.lt)})"
                if self.lt is not None else "inf)")
        return f"{low}, {high}"

    def admits(self, value: float) -> bool:
        return ((self.ge is None or value >= self.ge) and (self.gt is None or value > self.gt)
                and (self.le is None or value <= self.le)
                and (self.lt is None or value < self.lt))


def number(default: Any = _NO_DEFAULT, *, default_factory: Any = _NO_DEFAULT,
           ge: float | None = None, gt: float | None = None, le: float | None = None,
           lt: float | None = None, max_items: int | None = None) -> Any:
    """A dataclass field holding a number, or a list or dict of numbers, with its bounds
    (see the module docstring). ``None`` is always admitted where the type is Optional."""
    bounds = Bounds(ge, gt, le, lt, max_items)
    if default_factory is not _NO_DEFAULT:
        return field(default_factory=default_factory, metadata={BOUNDS: bounds})
    return field(default=default, metadata={BOUNDS: bounds})


def items(default_factory: Any, *, max_items: int) -> Any:
    """A dataclass field holding a list (of names, choices) of at most ``max_items``."""
    return field(default_factory=default_factory, metadata={BOUNDS: Bounds(max_items=max_items)})


def option(enum: type[Enum], value: Any, key: str) -> Enum:
    """The member of ``enum`` a config value names (a member, or its string value, as a
    config built in Python rather than by Hydra holds it), or a :class:`ConfigError`
    naming ``key`` and the choices."""
    try:
        return enum(value.value if isinstance(value, Enum) else value)
    except ValueError:
        choices = ", ".join(m.value for m in enum)
        raise ConfigError(key, f"must be one of {choices}, got {value!r}") from None


def _number_problem(value: float | int, bounds: Bounds | None) -> str | None:
    if isinstance(value, float) and not math.isfinite(value):
        return "must be a finite number"
    if isinstance(value, int) and not -INT64 <= value < INT64:
        return "must fit in 64 bits"
    if bounds is not None and not bounds.admits(value):
        return f"must be in {bounds.describe()}"
    return None


def _check_value(value: Any, key: str, bounds: Bounds | None) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        check_values(value, key)
    elif isinstance(value, (bool, str, Enum)) or value is None:
        return
    elif isinstance(value, (int, float)):
        problem = _number_problem(value, bounds)
        if problem:
            raise ConfigError(key, f"{problem}, got {value!r}")
    elif isinstance(value, Mapping):
        for name, item in value.items():
            _check_value(item, f"{key}.{name}", bounds)
    elif isinstance(value, (list, tuple)):
        if bounds is not None and bounds.max_items is not None and len(value) > bounds.max_items:
            raise ConfigError(key, f"holds {len(value)} items, more than the "
                                   f"{bounds.max_items} it may hold")
        for index, item in enumerate(value):
            _check_value(item, f"{key}[{index}]", bounds)


def check_values(config: Any, prefix: str = "") -> None:
    """Refuse the first number of the dataclass instance ``config`` (nested dataclasses,
    lists and dicts included) that is not finite, beyond 64 bits, or outside its field's
    declared bounds; the error names the key, under ``prefix``."""
    for item in dataclasses.fields(config):
        _check_value(getattr(config, item.name), f"{prefix}.{item.name}" if prefix
                     else item.name, item.metadata.get(BOUNDS))


def declared_bounds(config_type: type) -> dict[str, Bounds]:
    """The declared bounds of a config dataclass's fields, by field name (for docs)."""
    return {item.name: item.metadata[BOUNDS] for item in dataclasses.fields(config_type)
            if BOUNDS in item.metadata}


# -- keys --------------------------------------------------------------------------------

def closest(key: str, known: Iterable[str]) -> str | None:
    """The known key most like ``key``, if one is close (difflib's ratio >= 0.6)."""
    matches = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return matches[0] if matches else None


def _unknown_key_error(full_key: str, owner: str, known: list[str]) -> ConfigError:
    name = full_key.rsplit(".", 1)[-1]
    parent = full_key[:-len(name) - 1]
    suggestion = closest(name, known)
    hint = (f"did you mean {parent + '.' if parent else ''}{suggestion}?" if suggestion
            else f"its keys are: {', '.join(sorted(known)) or 'none'}")
    return ConfigError(full_key, f"no such key in {owner}; {hint}")


def _is_dict_field(config_type: type, name: str) -> bool:
    """Whether field ``name`` of ``config_type`` is a Dict (free keys)."""
    try:
        hint = typing.get_type_hints(config_type).get(name)
    except Exception:           # an unresolvable annotation: treat as a plain field
        return False
    origin = typing.get_origin(hint)
    if origin is typing.Union:  # Optional[dict[...]]
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        origin = typing.get_origin(args[0]) if len(args) == 1 else None
    return origin in (dict, Mapping) or hint is dict


def check_known_keys(node: Any, prefix: str = "", names: Mapping[type, str] | None = None
                     ) -> None:
    """Refuse any key of the composed config ``node`` (a DictConfig) that the dataclass it
    was built from does not have, in every nested config; dicts keep free keys, but their
    values are checked when they are configs themselves (``observations.NAME``).
    ``names``: a label per plugin config dataclass (``"prior 'gmm'"``) for the message."""
    from omegaconf import DictConfig, OmegaConf

    if not isinstance(node, DictConfig):
        return
    config_type = OmegaConf.get_type(node)
    known: set[str] | None = None
    if isinstance(config_type, type) and dataclasses.is_dataclass(config_type):
        known = {item.name for item in dataclasses.fields(config_type)}
        if names and config_type in names and prefix:
            owner = f"the options of {names[config_type]}"
        else:
            owner = f"'{prefix}'" if prefix else "the experiment's config"
        for key in node.keys():
            if str(key) not in known:
                full = f"{prefix}.{key}" if prefix else str(key)
                raise _unknown_key_error(full, owner, sorted(known))
    for key in node.keys():
        child = node._get_node(key)
        full = f"{prefix}.{key}" if prefix else str(key)
        if not isinstance(child, DictConfig):
            continue
        if known is not None and _is_dict_field(config_type, str(key)):
            for inner in child.keys():
                check_known_keys(child._get_node(inner), f"{full}.{inner}", names)
        else:
            check_known_keys(child, full, names)


# -- Hydra's own errors ------------------------------------------------------------------

def _cause_with(exc: BaseException, attribute: str) -> Any:
    seen = exc
    while seen is not None:
        if getattr(seen, attribute, None):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _first_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


def group_options(registry: Any) -> dict[str, list[str]]:
    """Per config group (``prior``, ``solver``, ...) the installed plugins' names, for the
    error that says which choices there are."""
    from bayesmotion.interfaces import CONFIG_GROUPS

    return {group: registry.names(kind) for group, kind in CONFIG_GROUPS.items()}


def hydra_error(exc: BaseException, known_options: Mapping[str, Iterable[str]] | None = None,
                broken: Mapping[str, str] | None = None) -> ConfigError:
    """One :class:`ConfigError` for an error Hydra or OmegaConf raised while composing the
    config (a misspelt key, an unknown group option, a value of the wrong type, bad
    override syntax), naming the key and, for a typo, the closest known one.
    ``known_options``: per config group, its options (for ``prior=gmmm``); ``broken``:
    the reasons of the plugins that are installed but broken, by name."""
    cause = exc
    while cause is not None:                      # a resolver's own error (required values)
        if isinstance(cause, ConfigError):
            return cause
        cause = cause.__cause__ or cause.__context__
    message = str(exc)
    missing = re.search(r"Could not find '([^']+)/([^'/]+)'", message)
    if missing:
        group, option = missing.groups()
        options = list((known_options or {}).get(group, ()))
        if not options:
            options = re.findall(r"^\t(\S+)$", message, flags=re.MULTILINE)
        if broken and option in broken:
            return ConfigError(group, f"'{option}' is installed but broken: "
                                      f"{broken[option]}")
        suggestion = closest(option, options)
        hint = f"did you mean {group}={suggestion}? " if suggestion else ""
        return ConfigError(group, f"no option '{option}'; {hint}(available: "
                                  f"{', '.join(sorted(options)) or 'none'})")
    keyed = _cause_with(exc, "full_key")
    override = re.search(r"Could not override '([^']+)'", message)
    if override or (keyed is not None and "not in" in str(keyed)):
        full_key = override.group(1) if override else str(keyed.full_key)
        object_type = getattr(keyed, "object_type", None) if keyed is not None else None
        known = ([item.name for item in dataclasses.fields(object_type)]
                 if isinstance(object_type, type) and dataclasses.is_dataclass(object_type)
                 else [])
        missing = re.search(r"Key '([^']+)' not in", str(keyed) if keyed is not None else "")
        parts = full_key.split(".")
        if missing and missing.group(1) in parts[:-1]:
            # observations.cam03.keypoints.path: the unknown key is 'keypoints', not 'path'
            full_key = ".".join(parts[:parts.index(missing.group(1)) + 1])
        if known:
            return _unknown_key_error(full_key, f"'{full_key.rsplit('.', 1)[0]}'"
                                      if "." in full_key else "the experiment's config",
                                      known)
        further = re.match(r"sources\.([^.]+)\.", full_key)
        if further:
            formats = ", ".join(sorted((known_options or {}).get("source", ()))) or "none"
            return ConfigError(full_key, f"no such key: the run has no further source "
                                         f"'{further.group(1)}'; add it with "
                                         f"+source@sources.{further.group(1)}=FORMAT "
                                         f"(installed: {formats})")
        return ConfigError(full_key, "no such key")
    if "Could not append to config" in message:
        found = re.search(r"at '([^']+)'", message)
        key = found.group(1) if found else "?"
        return ConfigError(key, "already exists; set it without the leading '+'")
    if keyed is not None:
        return ConfigError(str(keyed.full_key), _first_line(getattr(keyed, "msg", "")
                                                            or str(keyed)))
    override_text = getattr(exc, "override", None)
    if isinstance(override_text, str):          # hydra.errors.OverrideParseException
        return ConfigError(override_text, f"cannot be parsed as an override "
                                          f"({_first_line(getattr(exc, 'message', message))}; "
                                          f"see Hydra's override grammar)")
    return ConfigError("config", " ".join(message.split()))


#: ``${bayesmotion.required:KEY}``: a preset's value the user must give (OmegaConf's ``???``
#: does not override a schema default when merged, so a preset cannot demand one with it).
REQUIRED_RESOLVER = "bayesmotion.required"


def required_value(key: str) -> str:
    """Raise the error of a value the preset needs and the command line did not give."""
    raise ConfigError(key, f"this experiment needs it: add {key}=...")


def preset_note(error: ConfigError, overrides: Iterable[str],
                groups: Iterable[str] = ()) -> ConfigError:
    """``error`` about a key the user did not type, which an ``experiment=NAME`` preset
    among ``overrides`` set, saying so (with ``experiment=quick source=bvh`` the preset's
    ``source.clips`` is no option of bvh's); any other error as it is. ``groups``: the
    config groups, whose choice (``source=bvh``) types none of their options."""
    groups = set(groups) | {"experiment"}
    words = [str(o) for o in overrides]
    preset = next((w.split("=", 1)[1] for w in words
                   if w.lstrip("+").split("=", 1)[0] == "experiment" and "=" in w), None)
    keys = [w.lstrip("+~").split("=", 1)[0] for w in words]
    typed = any(error.key == k or k.startswith(f"{error.key}.")
                or (k not in groups and error.key.startswith(f"{k}.")) for k in keys)
    if not preset or typed or not error.reason.startswith("no such key"):
        return error
    return ConfigError(error.key, f"{error.reason} (the key is set by experiment={preset}, "
                                  f"configs/experiment/{preset}.yaml: choose the data without "
                                  f"that preset, or a plugin that has the key)")
