"""Marker sets: which markers a prior is trained on, taken from any source's points.

A source gives the points its format has (a BVH file its joints and end sites, a C3D file
its labelled markers). A marker set names the markers an experiment uses, the sticks that
join them (for drawing and for the edge-sensor model), and, per *naming*, where each marker
comes from in a source: one point of that name, or the mean of several points. A clip is
mapped by the first naming whose points it has, so one set serves sources with different
skeletons, and a prior trained on one source can be tested on another.

Marker sets are contributed by plugins through the ``bayesmotion_marker_sets`` hook, and
namings of any installed set through ``bayesmotion_marker_namings``: the plugin that reads a
format says how its points map to a set (the BVH source for CMU's BVH names, the C3D source
for Plug-in Gait labels), so no plugin needs another's tables.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence, Union

import numpy as np

from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError

Origin = Union[str, tuple[str, ...]]


def sided_origins(left: Mapping[str, Origin], right: Mapping[str, Origin]
                  ) -> dict[str, Origin]:
    """``{"left_" + part: origin}`` and ``{"right_" + part: origin}`` from one mapping per
    side: the two halves of a naming of a set whose markers are ``left_*`` and ``right_*``."""
    return {**{f"left_{k}": v for k, v in left.items()},
            **{f"right_{k}": v for k, v in right.items()}}


@dataclass(frozen=True)
class MarkerNaming:
    """Where the markers of the set ``marker_set`` come from in one source's points.

    Attributes:
        marker_set: the name of the set this naming belongs to.
        name: the naming's name (shown by ``bayesmotion plugins``, recorded in a clip's
            metadata).
        origins: marker -> a source point name, or a tuple of point names whose mean is
            the marker; origins of markers the set does not have are ignored.
    """

    marker_set: str
    name: str
    origins: Mapping[str, Origin]


@dataclass(frozen=True)
class MarkerSet:
    """A named list of markers with sticks and, per naming, their origin in a source.

    Attributes:
        name: what users select it by (``markers.set=NAME``).
        markers: the marker names, in order.
        sticks: pairs of marker names joined when drawn.
        namings: naming name -> {marker: a source point name, or a tuple of point names
            whose mean is the marker}.
        description: one line for ``bayesmotion plugins``.
    """

    name: str
    markers: tuple[str, ...]
    sticks: tuple[tuple[str, str], ...]
    namings: Mapping[str, Mapping[str, Origin]]
    description: str = ""
    _index: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(set(self.markers)) != len(self.markers):
            raise ValueError(f"marker set '{self.name}': duplicate marker names")
        for a, b in self.sticks:
            if a not in self.markers or b not in self.markers:
                raise ValueError(f"marker set '{self.name}': stick ({a}, {b}) names an "
                                 f"unknown marker")
        for naming, origins in self.namings.items():
            missing = [m for m in self.markers if m not in origins]
            if missing:
                raise ValueError(f"marker set '{self.name}', naming '{naming}': no origin "
                                 f"for {missing}")
        self._index.update({m: i for i, m in enumerate(self.markers)})

    def with_naming(self, naming: "MarkerNaming") -> "MarkerSet":
        """This set with one more naming, after those it has. Origins of markers the set
        does not have are dropped (a source can name all its points for any set); every
        marker of the set needs one, and a naming of a name already there is refused."""
        if naming.name in self.namings:
            raise ValueError(f"marker set '{self.name}' already has a naming "
                             f"'{naming.name}'")
        origins = {m: naming.origins[m] for m in self.markers if m in naming.origins}
        return replace(self, namings={**self.namings, naming.name: origins})

    @property
    def stick_indices(self) -> tuple[tuple[int, int], ...]:
        return tuple((self._index[a], self._index[b]) for a, b in self.sticks)

    def _naming_among(self, names: Sequence[str]) -> str | None:
        available = set(names)
        for naming, origins in self.namings.items():
            needed = {p for origin in origins.values()
                      for p in ((origin,) if isinstance(origin, str) else origin)}
            if needed <= available:
                return naming
        return None

    def matching(self, names: Sequence[str]) -> tuple[str, tuple[str, ...]] | None:
        """The first naming whose every point is among ``names``, and the names as it
        matched them: as given, or without the one subject prefix they all carry, as Vicon
        Nexus writes them (``Bob:LASI``); None where none matches."""
        for candidate in (tuple(names), without_subject_prefix(names)):
            naming = None if candidate is None else self._naming_among(candidate)
            if naming is not None:
                return naming, candidate
        return None

    def naming_for(self, names: Sequence[str]) -> str | None:
        """The naming :meth:`matching` finds for ``names``, or None."""
        matched = self.matching(names)
        return None if matched is None else matched[0]

    def apply(self, clip: Clip) -> Clip:
        """The clip's markers of this set (a marker from several points is their mean),
        its points named as :meth:`matching` matches them."""
        matched = self.matching(clip.marker_names)
        if matched is None:
            raise ConfigError("markers.set", f"clip '{clip.name}' ({clip.origin or 'no file'}) "
                                             f"has none of the namings of marker set "
                                             f"'{self.name}' ({', '.join(self.namings)}); its "
                                             f"points are: {', '.join(clip.marker_names)}")
        naming, point_names = matched
        where = {name: i for i, name in enumerate(point_names)}
        columns = []
        for marker in self.markers:
            origin = self.namings[naming][marker]
            points = (origin,) if isinstance(origin, str) else origin
            columns.append(clip.markers[:, [where[p] for p in points]].mean(axis=1))
        return Clip(clip.name, np.stack(columns, axis=1), clip.fps, self.markers,
                    self.stick_indices, clip.origin,
                    dict(clip.metadata, marker_set=self.name, naming=naming))


def without_subject_prefix(names: Sequence[str]) -> tuple[str, ...] | None:
    """``names`` without the one subject prefix they all carry (``Bob:LASI`` -> ``LASI``,
    C3D's SUBJECTS:LABEL_PREFIXES), or None where they do not all carry the same one."""
    prefixes = {name.split(":", 1)[0] for name in names if ":" in name}
    if len(prefixes) != 1 or not all(":" in name for name in names):
        return None
    return tuple(name.split(":", 1)[1] for name in names)
