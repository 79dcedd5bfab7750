"""Read the joint tree and collision geometry of a URDF skeleton.

Only what forward kinematics and marker placement need is kept: per joint its type, parent
and child links, origin (translation and roll-pitch-yaw) and axis; per link its collision
shapes. The DeepMimic humanoid shipped with pybullet ends in a stray NUL byte, so the file is
read as bytes, decoded with replacement and stripped of control characters before XML
parsing, rather than handed to the XML parser as is.
"""

from __future__ import annotations

import logging
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bayesmotion.data import input_files
from bayesmotion.errors import DataError

logger = logging.getLogger(__name__)

JOINT_TYPES = frozenset({"fixed", "revolute", "continuous", "prismatic", "spherical",
                         "floating", "planar"})

# XML 1.0 forbids these control characters; pybullet's humanoid.urdf has a trailing NUL.
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")


@dataclass(frozen=True)
class Collision:
    """One collision shape of a link, in the link's frame, in URDF units (unscaled).

    ``size`` holds the box's three edge lengths, ``(radius,)`` for a sphere, or
    ``(radius, length)`` for a capsule or cylinder.
    """

    geometry: str
    xyz: np.ndarray
    rpy: np.ndarray
    size: tuple[float, ...]


@dataclass(frozen=True)
class Joint:
    """One URDF joint: it places ``child`` in ``parent``'s frame, at ``xyz`` (URDF units)."""

    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class UrdfModel:
    """A URDF's joint tree.

    Attributes:
        path: the file it came from, for messages.
        root_link: the one link that is no joint's child.
        joints: joints in topological order (every joint after the joint of its parent link).
        collisions: per link name, its collision shapes.
    """

    path: str
    root_link: str
    joints: tuple[Joint, ...]
    collisions: dict[str, tuple[Collision, ...]] = field(default_factory=dict)

    def joint(self, name: str) -> Joint:
        """The joint called ``name``; a ``KeyError`` names the ones there are."""
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(f"{self.path}: no joint '{name}' (joints: "
                       f"{', '.join(j.name for j in self.joints)})")

    def joint_of_link(self, link: str) -> Joint | None:
        """The joint whose child is ``link``, or ``None`` for the root link."""
        for joint in self.joints:
            if joint.child == link:
                return joint
        return None

    def parent_joint(self, joint: Joint) -> Joint | None:
        """The joint that moves ``joint``'s parent link (``None`` below the root link)."""
        return self.joint_of_link(joint.parent)

    def collision(self, link: str, geometry: str) -> Collision:
        """The first collision shape of kind ``geometry`` on ``link``."""
        for shape in self.collisions.get(link, ()):
            if shape.geometry == geometry:
                return shape
        raise DataError(self.path, f"link '{link}' has no collision {geometry}")


def _floats(path: str, text: str | None, n: int, what: str, default: str | None = None
            ) -> np.ndarray:
    """Parse ``n`` whitespace-separated numbers of attribute ``what``."""
    if text is None:
        if default is None:
            raise DataError(path, f"{what} is missing")
        text = default
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        raise DataError(path, f"{what} = '{text}' is not {n} numbers") from None
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise DataError(path, f"{what} = '{text}' is not {n} finite numbers")
    return values


def _origin(path: str, element: ET.Element | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The ``xyz`` and ``rpy`` of an optional ``<origin>`` element (URDF defaults: zeros)."""
    if element is None:
        return np.zeros(3), np.zeros(3)
    return (_floats(path, element.get("xyz"), 3, f"{what} origin xyz", "0 0 0"),
            _floats(path, element.get("rpy"), 3, f"{what} origin rpy", "0 0 0"))


def _collisions(path: str, link: ET.Element) -> tuple[Collision, ...]:
    shapes = []
    name = link.get("name")
    for collision in link.findall("collision"):
        xyz, rpy = _origin(path, collision.find("origin"), f"link '{name}' collision")
        geometry = collision.find("geometry")
        if geometry is None or len(geometry) == 0:
            continue
        shape = geometry[0]
        what = f"link '{name}' {shape.tag}"
        if shape.tag == "box":
            size = tuple(_floats(path, shape.get("size"), 3, f"{what} size"))
        elif shape.tag == "sphere":
            size = tuple(_floats(path, shape.get("radius"), 1, f"{what} radius"))
        elif shape.tag in ("capsule", "cylinder"):
            size = (float(_floats(path, shape.get("radius"), 1, f"{what} radius")[0]),
                    float(_floats(path, shape.get("length"), 1, f"{what} length")[0]))
        else:
            continue  # meshes and the like: not needed for markers
        shapes.append(Collision(shape.tag, xyz, rpy, tuple(float(s) for s in size)))
    return tuple(shapes)


def parse_urdf(path: str | Path) -> UrdfModel:
    """Read a URDF's joints and collision shapes.

    Raises :class:`DataError` naming the file for unreadable XML, a joint without parent or
    child, a link with two parents, a cycle, or more than one root link.
    """
    path = str(path)
    raw = input_files.read_bytes(path, "URDF file")
    text = _XML_INVALID.sub("", raw.decode("utf-8", errors="replace"))
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as exc:
        line = exc.position[0] if getattr(exc, "position", None) else None
        raise DataError(path, f"not valid URDF XML: {exc}", line=line) from None
    if robot.tag != "robot":
        raise DataError(path, f"the top element is <{robot.tag}>, not <robot>")

    links = [link.get("name") for link in robot.findall("link")]
    if len(set(links)) != len(links):
        raise DataError(path, "two links have the same name")
    collisions = {link.get("name"): _collisions(path, link) for link in robot.findall("link")}

    joints: list[Joint] = []
    for element in robot.findall("joint"):
        name = element.get("name")
        jtype = element.get("type")
        parent = element.find("parent")
        child = element.find("child")
        if not name or jtype not in JOINT_TYPES or parent is None or child is None:
            raise DataError(path, f"joint '{name}' lacks a name, a known type, a parent or "
                                  "a child")
        xyz, rpy = _origin(path, element.find("origin"), f"joint '{name}'")
        axis_el = element.find("axis")
        axis = _floats(path, None if axis_el is None else axis_el.get("xyz"), 3,
                       f"joint '{name}' axis", "1 0 0")
        norm = np.linalg.norm(axis)
        if jtype in ("revolute", "continuous", "prismatic") and norm == 0:
            raise DataError(path, f"joint '{name}' has a zero axis")
        joints.append(Joint(name, jtype, parent.get("link"), child.get("link"), xyz, rpy,
                            axis / norm if norm > 0 else axis))

    children = [j.child for j in joints]
    if len(set(children)) != len(children):
        raise DataError(path, "a link is the child of two joints")
    roots = [link for link in links if link not in set(children)]
    if len(roots) != 1:
        raise DataError(path, f"expected one root link, found {roots}")

    # Topological order: breadth first from the root link, keeping the file's order.
    ordered: list[Joint] = []
    frontier = [roots[0]]
    while frontier:
        link = frontier.pop(0)
        for joint in joints:
            if joint.parent == link:
                ordered.append(joint)
                frontier.append(joint.child)
    if len(ordered) != len(joints):
        raise DataError(path, "some joints are not connected to the root link")
    logger.debug("%s: %d joints, root link '%s'", path, len(ordered), roots[0])
    return UrdfModel(path, roots[0], tuple(ordered), collisions)
