"""Read Acclaim skeleton files (ASF), the skeleton half of CMU's motion-capture database.

A file is a sequence of sections, each opened by a keyword that starts with ``:``::

    :version 1.10
    :name VICON
    :units
      mass 1.0
      length 0.45          # file lengths are in units of 1/0.45 inch (CMU)
      angle deg            # deg or rad: the unit of axis, orientation and limits
    :documentation
       free text, up to the next section
    :root
       order TX TY TZ RX RY RZ   # the root's values in an AMC line, in this order
       axis XYZ                  # the order in which the root's rotations apply
       position 0 0 0
       orientation 0 0 0
    :bonedata
      begin
         id 1
         name lfemur
         direction 0.34202 -0.939693 0    # of the bone in the rest pose, world axes
         length 7.1578
         axis 0 0 20 XYZ                  # the bone's local frame: Euler angles and order
         dof rx ry rz                     # what an AMC line gives for it, in this order
         limits (-160.0 20.0)             # one (min max) per dof; may span lines
                (-70.0 70.0)
                (-60.0 70.0)
      end
    :hierarchy
      begin
        root lhipjoint rhipjoint lowerback   # a parent, then its children
        lhipjoint lfemur
      end

``#`` starts a comment anywhere. Keywords are case-insensitive; bone names are kept as
written. What real files do and this reader accepts: values on the keyword's line or on the
lines after it (``:units``, ``:root``), optional ``id``, ``bodymass`` and ``cofmass`` in a bone,
``inf`` in limits, ``position`` and ``orientation`` left out (zero). Everything else that is
wrong raises :class:`DataError` with the file and line: an unknown or repeated keyword or
section, a missing field, a number that is not a finite number, a bone defined twice, a
hierarchy that names an unknown bone, gives a bone two parents, or leaves a bone unattached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from bayesmotion.errors import DataError
from bayesmotion.plugins.asf_amc.text import read_bytes, text_lines

#: Degrees of freedom a bone may have: rotations, translations, length change.
BONE_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
#: Degrees of freedom of the root.
ROOT_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")
#: Metres per inch: CMU's lengths are in 1/L inch, L from ``:units length``.
INCH = 0.0254

_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata",
             ":hierarchy")


@dataclass(frozen=True)
class Bone:
    """One bone of the skeleton, as the ASF gives it (file units, the file's angle unit).

    Attributes:
        name: the bone's name ("lfemur").
        direction: ``(3,)`` the bone's direction in the rest pose, world (file) axes.
        length: the bone's length in file units.
        axis: ``(3,)`` Euler angles of the bone's local frame, in the file's angle unit.
        axis_order: the order those rotations apply in ("XYZ": about x first).
        dofs: what an AMC line gives for the bone, in order (a subset of :data:`BONE_DOFS`).
        limits: one ``(min, max)`` per dof (may be infinite); empty if the file gives none.
        id: the bone's ``id`` (None if the file leaves it out).
        line: the line of the bone's ``begin``.
    """

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dofs: tuple[str, ...] = ()
    limits: tuple[tuple[float, float], ...] = ()
    id: Optional[int] = None
    line: int = 0


@dataclass(frozen=True)
class Root:
    """The root segment: its AMC value order, rotation order, rest position and orientation."""

    order: tuple[str, ...]
    axis_order: str
    position: np.ndarray
    orientation: np.ndarray


@dataclass(frozen=True)
class Skeleton:
    """A parsed ASF file.

    Attributes:
        path: the file.
        root: the root segment.
        bones: the bones in the order of ``:bonedata``.
        parents: bone name -> parent name ("root" for the root's children).
        length_unit: ``:units length`` (L: file lengths are in 1/L inch in CMU's files).
        angle_unit: "deg" or "rad" (``:units angle``), for axis, orientation and limits.
        mass_unit: ``:units mass``.
        name, version, documentation: the file's ``:name``, ``:version``, ``:documentation``.
    """

    path: str
    root: Root
    bones: tuple[Bone, ...]
    parents: dict[str, str]
    length_unit: float = 1.0
    angle_unit: str = "deg"
    mass_unit: float = 1.0
    name: str = ""
    version: str = ""
    documentation: str = ""
    _index: dict[str, int] = field(default_factory=dict, repr=False, compare=False)

    _children: dict[str, list[str]] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._index.update({bone.name: i for i, bone in enumerate(self.bones)})
        self._children.update({name: [] for name in ("root",) + self.bone_names})
        for bone in self.bones:
            self._children[self.parents[bone.name]].append(bone.name)

    @property
    def bone_names(self) -> tuple[str, ...]:
        return tuple(bone.name for bone in self.bones)

    def bone(self, name: str) -> Bone:
        return self.bones[self._index[name]]

    def dof_counts(self) -> dict[str, int]:
        """Values per AMC line: ``root``, then every bone in file order (0: no dofs)."""
        counts = {"root": len(self.root.order)}
        counts.update({bone.name: len(bone.dofs) for bone in self.bones})
        return counts

    def children(self, name: str) -> list[str]:
        """The children of ``name`` ("root" or a bone), in the order of ``:bonedata``."""
        return list(self._children[name])

    def topological_order(self) -> list[str]:
        """The bones, each after its parent (depth first from the root)."""
        order: list[str] = []
        stack = list(reversed(self.children("root")))
        while stack:
            name = stack.pop()
            order.append(name)
            stack.extend(reversed(self.children(name)))
        return order

    def metres_per_unit(self) -> float:
        """CMU's rule: file lengths are in 1/L inch, L the ``:units length`` value."""
        return INCH / self.length_unit


def _number(path: Path, token: str, line: int, what: str, *, allow_inf: bool = False) -> float:
    try:
        value = float(token)
    except ValueError:
        raise DataError(path, f"{what}: '{token}' is not a number", line=line) from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise DataError(path, f"{what}: '{token}' is not a finite number", line=line)
    return value


def _numbers(path: Path, tokens: list[str], count: int, line: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise DataError(path, f"{what} needs {count} number(s), got {len(tokens)}", line=line)
    return np.array([_number(path, t, line, what) for t in tokens], dtype=np.float64)


def _rotation_order(path: Path, token: str, line: int, what: str) -> str:
    order = token.upper()
    if len(order) != 3 or sorted(order) != ["X", "Y", "Z"]:
        raise DataError(path, f"{what}: '{token}' is not a rotation order (a permutation "
                              f"of XYZ such as XYZ or ZYX)", line=line)
    return order


class _Lines:
    """A cursor over ``(line, tokens)`` pairs."""

    def __init__(self, lines: list[tuple[int, str]]) -> None:
        self.items = [(number, text.split()) for number, text in lines]
        self.at = 0
        self.last_line = lines[-1][0] if lines else 1

    def here(self) -> int:
        """The line of the next entry (the last line at the end of the file)."""
        item = self.peek()
        return item[0] if item is not None else self.last_line

    def peek(self) -> Optional[tuple[int, list[str]]]:
        return self.items[self.at] if self.at < len(self.items) else None

    def next(self) -> tuple[int, list[str]]:
        item = self.items[self.at]
        self.at += 1
        return item

    def section_ahead(self) -> bool:
        item = self.peek()
        return item is None or item[1][0].startswith(":")


def parse_asf(path: Path | str) -> Skeleton:
    """Parse the ASF file at ``path``; raises :class:`DataError` naming the file and line."""
    path = Path(path)
    return parse_asf_bytes(path, read_bytes(path))


def parse_asf_bytes(path: Path | str, data: bytes) -> Skeleton:
    """Parse ASF ``data`` (the content of ``path``, which is used in messages)."""
    path = Path(path)
    cursor = _Lines(text_lines(path, data))
    seen: dict[str, int] = {}
    info: dict[str, object] = {"version": "", "name": "", "documentation": "",
                               "units": {"mass": 1.0, "length": 1.0, "angle": "deg"}}
    root: Optional[Root] = None
    bones: list[Bone] = []
    hierarchy: list[tuple[int, list[str]]] = []
    while cursor.peek() is not None:
        line, tokens = cursor.next()
        keyword = tokens[0].lower()
        if keyword not in _SECTIONS:
            raise DataError(path, f"expected a section (one of {', '.join(_SECTIONS)}), got "
                                  f"'{tokens[0][:40]}'", line=line)
        if keyword in seen:
            raise DataError(path, f"section {keyword} appears twice (first at line "
                                  f"{seen[keyword]})", line=line)
        seen[keyword] = line
        rest = tokens[1:]
        if keyword in (":version", ":name"):
            if len(rest) != 1 and keyword == ":version":
                raise DataError(path, ":version needs one value", line=line)
            if not rest:
                raise DataError(path, ":name needs a value", line=line)
            info[keyword[1:]] = " ".join(rest)
            if not cursor.section_ahead():
                extra_line, extra = cursor.peek()
                raise DataError(path, f"unexpected '{extra[0][:40]}' after {keyword}",
                                line=extra_line)
        elif keyword == ":documentation":
            text = [" ".join(rest)] if rest else []
            while not cursor.section_ahead():
                text.append(" ".join(cursor.next()[1]))
            info["documentation"] = "\n".join(text)
        elif keyword == ":units":
            _parse_units(path, cursor, rest, line, info["units"])  # type: ignore[arg-type]
        elif keyword == ":root":
            root = _parse_root(path, cursor, rest, line, info["units"])  # type: ignore[arg-type]
        elif keyword == ":bonedata":
            if rest:
                raise DataError(path, f"unexpected '{rest[0][:40]}' after :bonedata", line=line)
            while not cursor.section_ahead():
                bones.append(_parse_bone(path, cursor))
        else:  # :hierarchy
            if rest:
                raise DataError(path, f"unexpected '{rest[0][:40]}' after :hierarchy",
                                line=line)
            hierarchy = _parse_hierarchy_block(path, cursor)
    if not cursor.items:
        raise DataError(path, "the file is empty or holds only comments; not an ASF skeleton",
                        line=1)
    for required in (":root", ":bonedata"):
        if required not in seen:
            raise DataError(path, f"no {required} section up to the end of the file; is this "
                                  f"an ASF skeleton file?", line=cursor.last_line)
    assert root is not None
    units = info["units"]
    parents = _resolve_hierarchy(path, bones, hierarchy, ":hierarchy" in seen, cursor.last_line)
    return Skeleton(str(path), root, tuple(bones), parents,
                    length_unit=float(units["length"]),  # type: ignore[index]
                    angle_unit=str(units["angle"]),  # type: ignore[index]
                    mass_unit=float(units["mass"]),  # type: ignore[index]
                    name=str(info["name"]), version=str(info["version"]),
                    documentation=str(info["documentation"]))


def _key_values(cursor: _Lines, first: list[str], line: int) -> list[tuple[int, list[str]]]:
    """``key value...`` entries of a section: on the keyword's line, then one per line."""
    entries = [(line, first)] if first else []
    while not cursor.section_ahead():
        entries.append(cursor.next())
    return entries


def _parse_units(path: Path, cursor: _Lines, rest: list[str], line: int,
                 units: dict[str, object]) -> None:
    tokens_lines = _key_values(cursor, rest, line)
    # Values may follow on one line ("mass 1.0 length 0.45 angle deg") or one per line.
    seen: set[str] = set()
    for number, tokens in tokens_lines:
        if len(tokens) % 2:
            raise DataError(path, f":units entries are 'key value' pairs, got "
                                  f"'{' '.join(tokens)[:60]}'", line=number)
        for key, value in zip(tokens[0::2], tokens[1::2]):
            key = key.lower()
            if key in seen:
                raise DataError(path, f":units {key} is given twice", line=number)
            seen.add(key)
            if key in ("mass", "length"):
                amount = _number(path, value, number, f":units {key}")
                if not amount > 0:
                    raise DataError(path, f":units {key} must be positive, got {value}",
                                    line=number)
                units[key] = amount
            elif key == "angle":
                unit = value.lower()
                if unit in ("deg", "degree", "degrees"):
                    units["angle"] = "deg"
                elif unit in ("rad", "radian", "radians"):
                    units["angle"] = "rad"
                else:
                    raise DataError(path, f":units angle must be deg or rad, got '{value}'",
                                    line=number)
            else:
                raise DataError(path, f"unknown :units entry '{key[:40]}' (expected mass, "
                                      f"length or angle)", line=number)


def _parse_root(path: Path, cursor: _Lines, rest: list[str], line: int,
                units: dict[str, object]) -> Root:
    fields: dict[str, tuple[int, list[str]]] = {}
    for number, tokens in _key_values(cursor, rest, line):
        key = tokens[0].lower()
        if key not in ("order", "axis", "position", "orientation"):
            raise DataError(path, f"unknown :root entry '{tokens[0][:40]}' (expected order, "
                                  f"axis, position or orientation)", line=number)
        if key in fields:
            raise DataError(path, f":root {key} is given twice (first at line "
                                  f"{fields[key][0]})", line=number)
        fields[key] = (number, tokens[1:])
    for key in ("order", "axis"):
        if key not in fields:
            raise DataError(path, f":root has no '{key}' entry", line=line)
    number, order_tokens = fields["order"]
    order = tuple(token.lower() for token in order_tokens)
    for token, dof in zip(order_tokens, order):
        if dof not in ROOT_DOFS:
            raise DataError(path, f":root order: '{token[:40]}' is not one of "
                                  f"{' '.join(d.upper() for d in ROOT_DOFS)}", line=number)
    if len(set(order)) != len(order):
        raise DataError(path, ":root order names a channel twice", line=number)
    number, axis_tokens = fields["axis"]
    if len(axis_tokens) != 1:
        raise DataError(path, ":root axis needs one rotation order (XYZ)", line=number)
    axis_order = _rotation_order(path, axis_tokens[0], number, ":root axis")
    vectors = {}
    for key in ("position", "orientation"):
        if key in fields:
            number, tokens = fields[key]
            vectors[key] = _numbers(path, tokens, 3, number, f":root {key}")
        else:
            vectors[key] = np.zeros(3)
    return Root(order, axis_order, vectors["position"], vectors["orientation"])


_BONE_KEYS = ("id", "name", "direction", "length", "axis", "dof", "limits", "bodymass",
              "cofmass")


def _parse_bone(path: Path, cursor: _Lines) -> Bone:
    begin_line, tokens = cursor.next()
    if tokens[0].lower() != "begin" or len(tokens) != 1:
        raise DataError(path, f"expected 'begin' to open a bone, got '{' '.join(tokens)[:60]}'",
                        line=begin_line)
    fields: dict[str, tuple[int, list[str]]] = {}
    limit_tokens: list[tuple[int, str]] = []
    in_limits = False
    while True:
        if cursor.section_ahead():
            raise DataError(path, f"the bone opened at line {begin_line} has no 'end'",
                            line=cursor.here())
        number, tokens = cursor.next()
        key = tokens[0].lower()
        if key == "end":
            if len(tokens) != 1:
                raise DataError(path, f"unexpected '{tokens[1][:40]}' after 'end'", line=number)
            break
        if key == "begin":
            raise DataError(path, f"the bone opened at line {begin_line} has no 'end' before "
                                  f"this 'begin'", line=number)
        if in_limits and tokens[0].startswith("("):
            limit_tokens.extend((number, t) for t in tokens)
            continue
        in_limits = False
        if key not in _BONE_KEYS:
            raise DataError(path, f"unknown bone entry '{tokens[0][:40]}' (expected one of "
                                  f"{', '.join(_BONE_KEYS)} or end)", line=number)
        if key in fields:
            raise DataError(path, f"bone entry '{key}' is given twice in one bone (first at "
                                  f"line {fields[key][0]})", line=number)
        fields[key] = (number, tokens[1:])
        if key == "limits":
            in_limits = True
            limit_tokens.extend((number, t) for t in tokens[1:])
    for key in ("name", "direction", "length", "axis"):
        if key not in fields:
            raise DataError(path, f"the bone opened at line {begin_line} has no '{key}'",
                            line=begin_line)
    number, tokens = fields["name"]
    if len(tokens) != 1:
        raise DataError(path, "a bone name is one word", line=number)
    name = tokens[0]
    if name.lower() == "root":
        raise DataError(path, "a bone cannot be called 'root'", line=number)
    bone_id = None
    if "id" in fields:
        number, tokens = fields["id"]
        digits = tokens[0].lstrip("+-") if len(tokens) == 1 else ""
        if not (digits.isascii() and digits.isdigit()):
            raise DataError(path, f"bone id must be one integer, got '{' '.join(tokens)[:40]}'",
                            line=number)
        bone_id = int(tokens[0])
    for key in ("bodymass", "cofmass"):
        if key in fields:
            number, tokens = fields[key]
            _numbers(path, tokens, 1, number, f"bone {name}: {key}")
    number, tokens = fields["direction"]
    direction = _numbers(path, tokens, 3, number, f"bone {name}: direction")
    number, tokens = fields["length"]
    length = float(_numbers(path, tokens, 1, number, f"bone {name}: length")[0])
    if length < 0:
        raise DataError(path, f"bone {name}: length must not be negative, got {length:g}",
                        line=number)
    number, tokens = fields["axis"]
    if len(tokens) != 4:
        raise DataError(path, f"bone {name}: axis needs three angles and an order "
                              f"('axis 0 0 20 XYZ'), got {len(tokens)} value(s)", line=number)
    axis = _numbers(path, tokens[:3], 3, number, f"bone {name}: axis")
    axis_order = _rotation_order(path, tokens[3], number, f"bone {name}: axis")
    dofs: tuple[str, ...] = ()
    if "dof" in fields:
        number, tokens = fields["dof"]
        dofs = tuple(token.lower() for token in tokens)
        for token, dof in zip(tokens, dofs):
            if dof not in BONE_DOFS:
                raise DataError(path, f"bone {name}: dof '{token[:40]}' is not one of "
                                      f"{' '.join(BONE_DOFS)}", line=number)
        if not dofs:
            raise DataError(path, f"bone {name}: 'dof' names no degree of freedom",
                            line=number)
        if len(set(dofs)) != len(dofs):
            raise DataError(path, f"bone {name}: dof names a degree of freedom twice",
                            line=number)
    limits = _parse_limits(path, name, limit_tokens, len(dofs), fields.get("limits"))
    return Bone(name, direction, length, axis, axis_order, dofs, limits, bone_id, begin_line)


def _parse_limits(path: Path, name: str, tokens: list[tuple[int, str]], n_dofs: int,
                  entry: Optional[tuple[int, list[str]]]) -> tuple[tuple[float, float], ...]:
    """``(min max)`` pairs, as many as the bone has dofs."""
    if entry is None:
        return ()
    text = " ".join(token for _, token in tokens)
    line_of = entry[0]
    values: list[tuple[float, float]] = []
    rest = text.strip()
    while rest:
        if not rest.startswith("("):
            raise DataError(path, f"bone {name}: limits are '(min max)' pairs, got "
                                  f"'{rest[:40]}'", line=line_of)
        close = rest.find(")")
        if close < 0:
            raise DataError(path, f"bone {name}: a limit '(' has no ')'", line=line_of)
        pair = rest[1:close].split()
        if len(pair) != 2:
            raise DataError(path, f"bone {name}: a limit needs two numbers (min max), got "
                                  f"'({rest[1:close][:40]})'", line=line_of)
        low, high = (_number(path, t, line_of, f"bone {name}: limits", allow_inf=True)
                     for t in pair)
        values.append((low, high))
        rest = rest[close + 1:].strip()
    if len(values) != n_dofs:
        raise DataError(path, f"bone {name}: {len(values)} limit(s) for {n_dofs} dof(s)",
                        line=line_of)
    return tuple(values)


def _parse_hierarchy_block(path: Path, cursor: _Lines) -> list[tuple[int, list[str]]]:
    if cursor.section_ahead():
        raise DataError(path, ":hierarchy needs a begin ... end block", line=cursor.here())
    line, tokens = cursor.next()
    if tokens[0].lower() != "begin" or len(tokens) != 1:
        raise DataError(path, f"expected 'begin' after :hierarchy, got "
                              f"'{' '.join(tokens)[:60]}'", line=line)
    entries = []
    while True:
        if cursor.section_ahead():
            raise DataError(path, f"the :hierarchy block opened at line {line} has no 'end'",
                            line=cursor.here())
        number, tokens = cursor.next()
        if tokens[0].lower() == "end":
            if len(tokens) != 1:
                raise DataError(path, f"unexpected '{tokens[1][:40]}' after 'end'",
                                line=number)
            break
        if len(tokens) < 2:
            raise DataError(path, f"a hierarchy line is a parent and its children, got only "
                                  f"'{tokens[0][:40]}'", line=number)
        entries.append((number, tokens))
    if not cursor.section_ahead():
        number, tokens = cursor.peek()
        raise DataError(path, f"unexpected '{tokens[0][:40]}' after the :hierarchy block",
                        line=number)
    return entries


def _resolve_hierarchy(path: Path, bones: list[Bone], entries: list[tuple[int, list[str]]],
                       has_section: bool, last_line: int) -> dict[str, str]:
    """Bone -> parent, checked: known names, one parent each, every bone reachable."""
    names: dict[str, int] = {}
    for bone in bones:
        if bone.name in names:
            raise DataError(path, f"bone '{bone.name}' is defined twice (first at line "
                                  f"{names[bone.name]})", line=bone.line)
        names[bone.name] = bone.line
    if bones and not has_section:
        raise DataError(path, "no :hierarchy section up to the end of the file; the bones are "
                              "not connected", line=last_line)
    parents: dict[str, str] = {}
    parent_line: dict[str, int] = {}
    for number, tokens in entries:
        parent = "root" if tokens[0].lower() == "root" else tokens[0]
        if parent != "root" and parent not in names:
            raise DataError(path, f"hierarchy: unknown parent '{parent[:40]}'", line=number)
        for child in tokens[1:]:
            if child.lower() == "root":
                raise DataError(path, "hierarchy: the root cannot be a child", line=number)
            if child not in names:
                raise DataError(path, f"hierarchy: unknown bone '{child[:40]}'", line=number)
            if child in parents:
                raise DataError(path, f"hierarchy: bone '{child}' has two parents "
                                      f"('{parents[child]}' at line {parent_line[child]} and "
                                      f"'{parent}')", line=number)
            parents[child] = parent
            parent_line[child] = number
    for bone in bones:
        if bone.name not in parents:
            raise DataError(path, f"bone '{bone.name}' is not in the :hierarchy",
                            line=bone.line)
    # Every bone must reach the root: the bones not reached from it form cycles.
    children: dict[str, list[str]] = {}
    for child, parent in parents.items():
        children.setdefault(parent, []).append(child)
    reached: set[str] = set()
    stack = ["root"]
    while stack:
        for child in children.get(stack.pop(), []):
            reached.add(child)
            stack.append(child)
    for bone in bones:
        if bone.name not in reached:
            raise DataError(path, f"hierarchy: bone '{bone.name}' is in a cycle, not "
                                  f"connected to the root", line=parent_line[bone.name])
    return parents
