"""The paper's figure with constant limb lengths, fitted to a recovered marker track.

Segment estimates blended into a sequence (:mod:`bayesmotion.segments.sequences`) are free marker
positions: nothing keeps a forearm the same length from frame to frame. Leventon & Freeman
finish by fitting their cylinder figure to the recovered markers by least squares; this
module does that for any stick figure whose sticks form a tree.

The figure (:class:`FigureModel`): the markers are the nodes of a tree and the sticks its
bones, oriented away from a root marker. Its parameters are one length per bone, constant
over the clip, and per frame the root position and every bone's direction. Sticks that do
not make one tree (a loop, or markers in several pieces) are refused with a ValueError
rather than fitted piece by piece: a BVH file has one root, and a loop has no joint angles.
The root is the marker called "root", "pelvis" or "hips" if there is one, else the marker
with most sticks (:func:`choose_root`), or the caller's choice. The fit
(:func:`fit_figure`) minimises the squared distance of the figure's markers to the seen
markers with ``scipy.optimize.least_squares`` (``trf`` with its LSMR trust-region solver and
an analytic Jacobian; see "Speed" below for how thousands of frames stay fast).

Why directions, not joint rotations, are the fitted unknowns: marker positions fix each
bone's direction but not its twist about its own axis, so a full rotation per joint would
leave one unobservable parameter per bone (a singular Jacobian) and Euler angles would add
gimbal lock. Each direction is instead moved on the sphere by the exponential map in the
tangent plane at its starting value (two parameters, singular only half a turn away from
where it started, and the start is the observed direction). Joint rotations relative to the
parent are derived afterwards (:func:`joint_rotations`), with the twist chosen as follows;
every choice reproduces the fitted positions exactly, the twist only decides how the motion
is split between joints.

Joints. Every bone gets its own joint, because a joint with several children (a pelvis, a
chest) cannot point each child's bone in its own direction with one rotation. A marker with
one child is the joint that orients that child's bone. A marker with several children gets,
per child, a zero-offset joint named ``<marker>_to_<child>`` that orients that bone alone;
the marker's own joint then carries the best rigid rotation of all its child bones (a
least-squares Kabsch fit), which makes it the body part's orientation (the root's is the
figure's heading). A bone's joint turns relative to its parent joint by the smallest rotation
that takes the bone's rest direction to its current one. Leaf markers are joints without
motion. The rest pose (all joint rotations identity) is the fitted first frame.

Missing markers. A marker NaN in a frame is left out of the fit except for a weak pull
(:data:`GAP_WEIGHT`) towards its track interpolated in time from the frames where it is
seen, which fixes what the seen markers leave free (a knee can swing about the line from hip
to ankle when only its own marker is missing). So a fit never has NaN: every marker of every
frame is placed by the figure. Every stick must be seen with both ends in at least one frame
(its length comes from there).

Speed. Frames share only the lengths, so the Jacobian is block-diagonal plus a few columns.
Handed to ``least_squares`` as a plain sparse matrix, LSMR needed hundreds of inner
iterations per step. It gets instead a linear operator in unknowns preconditioned by the
exact block Cholesky factor of the starting Gauss-Newton matrix (:class:`_Preconditioner`),
and then needs a few per step (benchmarks/README.md, "Design measurements", has the times).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse.linalg import LinearOperator
from scipy.spatial.transform import Rotation

from bayesmotion.data.clip import Clip

logger = logging.getLogger(__name__)

#: Marker names taken as the root (in this order of preference), matched case-insensitively,
#: first as the whole name, then as part of it ("mixamorig:Hips").
ROOT_NAMES: tuple[str, ...] = ("root", "pelvis", "hips")

#: Weight of a marker in a frame where it is not seen, relative to a seen one: it is pulled
#: towards its track interpolated in time from the frames where it is seen. Without that, a
#: pose the seen markers do not fix (a knee whose marker is missing can swing about the
#: hip-ankle line; a frame with no marker at all) would leave the problem singular, and a
#: root whose children lie nearly in a line (a pelvis between the hips) would be fixed only
#: to second order, which Gauss-Newton steps handle badly. 0.3 keeps the pull small against
#: what is seen (where the interpolated point does not fit the figure, the seen markers of
#: that frame move by about 0.3^2, a tenth, of the mismatch) and yet lets the solver
#: converge: measured on DeepMimic "spin" at 20 fps, 1 cm noise, 5% of markers missing,
#: 0.1 needed over 400 iterations, 0.3 75 and 1.0 13; the error of the seen markers against
#: the truth was within 0.05 mm for the three.
GAP_WEIGHT: float = 0.3


# --- the figure: a tree of markers and its joints -------------------------------------------

def _check_sticks(n_markers: int, sticks: Sequence[Sequence[int]], names: Sequence[str]
                  ) -> tuple[tuple[int, int], ...]:
    """The sticks as int pairs, refusing anything that is not a spanning tree of the markers.

    Refused rather than fitted per component: a figure in several pieces has no single root
    to write as a BVH file, and a cycle cannot be drawn by joint rotations.
    """
    if n_markers < 2 or len(sticks) == 0:
        raise ValueError(f"a figure needs sticks joining its markers; got {n_markers} markers "
                         f"and {len(sticks)} sticks")
    pairs = []
    for stick in sticks:
        if len(stick) != 2:
            raise ValueError(f"a stick is a pair of marker indices, got {tuple(stick)}")
        a, b = (int(i) for i in stick)
        if (a, b) != tuple(stick):
            raise ValueError(f"stick {tuple(stick)}: marker indices must be whole numbers")
        if not (0 <= a < n_markers and 0 <= b < n_markers):
            raise ValueError(f"stick ({a}, {b}) names a marker outside 0..{n_markers - 1}")
        if a == b:
            raise ValueError(f"stick ({a}, {b}) joins marker '{names[a]}' to itself")
        pairs.append((a, b))
    group = list(range(n_markers))

    def find(i: int) -> int:
        while group[i] != i:
            group[i] = group[group[i]]
            i = group[i]
        return i

    for a, b in pairs:
        ra, rb = find(a), find(b)
        if ra == rb:
            raise ValueError(f"the sticks are not a tree: stick ('{names[a]}', '{names[b]}') "
                             f"closes a loop; a figure needs exactly one path between any two "
                             f"markers")
        group[ra] = rb
    roots = {find(i) for i in range(n_markers)}
    if len(roots) > 1:
        main = find(pairs[0][0])
        apart = [names[i] for i in range(n_markers) if find(i) != main]
        raise ValueError(f"the sticks do not join every marker into one figure: "
                         f"{', '.join(apart[:10])} {'are' if len(apart) > 1 else 'is'} not "
                         f"connected to '{names[pairs[0][0]]}'")
    return tuple(pairs)


def choose_root(names: Sequence[str], sticks: Sequence[tuple[int, int]]) -> int:
    """The marker called like a root (:data:`ROOT_NAMES`), else the one with most sticks
    (the first of those), since the middle of the body keeps the chains short."""
    lower = [name.lower() for name in names]
    for word in ROOT_NAMES:
        if word in lower:
            return lower.index(word)
    for word in ROOT_NAMES:
        for i, name in enumerate(lower):
            if word in name:
                return i
    degree = np.zeros(len(names), dtype=np.int64)
    for a, b in sticks:
        degree[a] += 1
        degree[b] += 1
    return int(np.argmax(degree))


@dataclass(frozen=True)
class FigureModel:
    """A stick figure as a tree of markers, and the joints that move it.

    Attributes:
        marker_names: the M markers.
        sticks: the M - 1 sticks, index pairs in the caller's order (lengths follow it).
        root: the root marker.
        parents: ``(M,)`` each marker's parent marker; -1 for the root.
        stick_of: ``(M,)`` the stick joining each marker to its parent; -1 for the root.
        order: the markers depth first from the root, children in index order.
        joint_names: the joints, depth first (the order of a BVH file): a joint per marker,
            named like it, plus ``<marker>_to_<child>`` per child of a marker with several.
        joint_parents: ``(J,)`` each joint's parent joint; -1 for the root.
        joint_markers: ``(J,)`` the marker each joint sits at.
        bone_joint: ``(M,)`` the joint that orients the bone from each marker's parent to it
            (-1 for the root).
    """

    marker_names: tuple[str, ...]
    sticks: tuple[tuple[int, int], ...]
    root: int
    parents: tuple[int, ...]
    stick_of: tuple[int, ...]
    order: tuple[int, ...]
    joint_names: tuple[str, ...]
    joint_parents: tuple[int, ...]
    joint_markers: tuple[int, ...]
    bone_joint: tuple[int, ...]

    @classmethod
    def from_sticks(cls, marker_names: Sequence[str], sticks: Sequence[Sequence[int]],
                    root: str | int | None = None) -> "FigureModel":
        """The figure of ``marker_names`` joined by ``sticks``, rooted at ``root`` (a name or
        index; None: :func:`choose_root`). A ValueError unless the sticks form one tree."""
        names = tuple(str(name) for name in marker_names)
        if len(set(names)) != len(names):
            repeated = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"marker names must differ; repeated: {', '.join(repeated)}")
        pairs = _check_sticks(len(names), sticks, names)
        if root is None:
            root_index = choose_root(names, pairs)
        elif isinstance(root, str):
            if root not in names:
                raise ValueError(f"root '{root}' is not one of the markers")
            root_index = names.index(root)
        else:
            root_index = int(root)
            if not 0 <= root_index < len(names):
                raise ValueError(f"root {root} is not a marker index")
        neighbours: list[list[tuple[int, int]]] = [[] for _ in names]
        for k, (a, b) in enumerate(pairs):
            neighbours[a].append((b, k))
            neighbours[b].append((a, k))
        parents = [-1] * len(names)
        stick_of = [-1] * len(names)
        children: list[list[int]] = [[] for _ in names]
        order: list[int] = []
        stack = [root_index]
        visited = {root_index}
        while stack:                         # depth first, children in index order
            marker = stack.pop()
            order.append(marker)
            for other, k in sorted(neighbours[marker]):
                if other not in visited:
                    visited.add(other)
                    parents[other] = marker
                    stick_of[other] = k
                    children[marker].append(other)
            stack.extend(reversed(children[marker]))

        joint_names: list[str] = []
        joint_parents: list[int] = []
        joint_markers: list[int] = []
        bone_joint = [-1] * len(names)
        used = set(names)

        def add(name: str, parent: int, marker: int) -> int:
            joint_names.append(name)
            joint_parents.append(parent)
            joint_markers.append(marker)
            return len(joint_names) - 1

        def intermediate_name(marker: int, child: int) -> str:
            name = f"{names[marker]}_to_{names[child]}"
            base, number = name, 1
            while name in used:
                number += 1
                name = f"{base}{number}"
            used.add(name)
            return name

        def visit(marker: int, parent_joint: int) -> None:   # depth of a figure: recursion ok
            joint = add(names[marker], parent_joint, marker)
            kids = children[marker]
            if len(kids) == 1:
                bone_joint[kids[0]] = joint
                visit(kids[0], joint)
            for kid in kids if len(kids) > 1 else ():
                middle = add(intermediate_name(marker, kid), joint, marker)
                bone_joint[kid] = middle
                visit(kid, middle)

        visit(root_index, -1)
        return cls(names, pairs, root_index, tuple(parents), tuple(stick_of), tuple(order),
                   tuple(joint_names), tuple(joint_parents), tuple(joint_markers),
                   tuple(bone_joint))

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def bones(self) -> tuple[int, ...]:
        """The bones, each named by its child marker, parents before children."""
        return self.order[1:]

    def children(self, marker: int) -> list[int]:
        return [m for m in self.order if self.parents[m] == marker]

    def marker_joint(self, marker: int) -> int:
        """The joint named like ``marker``."""
        return self.joint_names.index(self.marker_names[marker])


# --- the fitted figure -----------------------------------------------------------------------

@dataclass(frozen=True)
class FittedFigure:
    """A figure fitted to a clip: constant lengths, per-frame root position and joint angles.

    Attributes:
        model: the figure (tree, joints, names).
        fps: frames per second.
        lengths: ``(n_sticks,)`` metres, in the order of ``model.sticks``.
        root_positions: ``(T, 3)`` metres, project axes.
        rest_offsets: ``(J, 3)`` each joint's offset from its parent joint in the rest pose
            (metres; the rest pose is the first frame, with every joint rotation identity, so
            offsets are in world axes). Zero for the root and ``<marker>_to_<child>`` joints.
        local_rotations: ``(T, J, 3, 3)`` each joint's rotation relative to its parent joint
            (the root's: relative to the world), acting on column vectors.
        rms: root-mean-square distance (metres) from the fitted to the seen markers.
        iterations: Jacobian evaluations of the solver (its iterations).
        evaluations: residual evaluations of the solver.
        seconds: wall-clock time of the fit.
        converged: whether the solver met its tolerance (not stopped by its evaluation limit).
    """

    model: FigureModel
    fps: float
    lengths: np.ndarray
    root_positions: np.ndarray
    rest_offsets: np.ndarray
    local_rotations: np.ndarray
    rms: float = float("nan")
    iterations: int = 0
    evaluations: int = 0
    seconds: float = 0.0
    converged: bool = True

    @property
    def marker_names(self) -> tuple[str, ...]:
        return self.model.marker_names

    @property
    def parents(self) -> tuple[int, ...]:
        """Each marker's parent marker (-1 for the root)."""
        return self.model.parents

    @property
    def n_frames(self) -> int:
        return int(self.root_positions.shape[0])

    def world_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, J, 3)`` joint positions and ``(T, J, 3, 3)`` world rotations, by forward
        kinematics: ``R_j = R_parent @ local_j``, ``p_j = p_parent + R_parent @ offset_j``."""
        n = self.model.n_joints
        positions = np.empty((self.n_frames, n, 3))
        world = np.empty((self.n_frames, n, 3, 3))
        for j, parent in enumerate(self.model.joint_parents):
            if parent < 0:
                positions[:, j] = self.root_positions + self.rest_offsets[j]
                world[:, j] = self.local_rotations[:, j]
            else:
                positions[:, j] = positions[:, parent] + world[:, parent] @ self.rest_offsets[j]
                world[:, j] = world[:, parent] @ self.local_rotations[:, j]
        return positions, world

    def positions(self) -> np.ndarray:
        """``(T, M, 3)`` the markers of the fitted figure (metres, project axes), by forward
        kinematics of the joints."""
        joints, _ = self.world_poses()
        index = [self.model.marker_joint(m) for m in range(self.model.n_markers)]
        return joints[:, index]


# --- rotations -------------------------------------------------------------------------------

def _normalized(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=-1, keepdims=True)


def swing(rest: np.ndarray, current: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)``: the smallest rotations taking unit ``rest (3,)`` to unit ``current
    (T, 3)``.

    Half a turn (``current = -rest``) has no smallest rotation; a half turn about an axis
    perpendicular to ``rest`` is used.
    """
    rest = np.broadcast_to(rest, current.shape)
    axis = np.cross(rest, current)
    sine = np.linalg.norm(axis, axis=-1)
    cosine = np.einsum("ti,ti->t", rest, current)
    angle = np.arctan2(sine, cosine)
    flip = (sine < 1e-12) & (cosine < 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where((sine > 0)[:, None], axis / sine[:, None], 0.0)
    if flip.any():
        axis[flip] = _tangent_basis(rest[flip])[0]
        angle[flip] = np.pi
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()


def kabsch(rest: np.ndarray, current: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` the rotations best taking vectors ``rest (k, 3)`` to ``current (T, k, 3)``
    in least squares (Kabsch: an SVD of the cross-covariance, reflection excluded)."""
    cross = np.einsum("ki,tkj->tij", rest, current)          # sum_k rest_k current_k^T
    u, _, vt = np.linalg.svd(cross)
    sign = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    sign[sign == 0] = 1.0
    d = np.ones(u.shape[:2])
    d[:, 2] = sign
    return np.swapaxes(vt, 1, 2) @ (d[:, :, None] * np.swapaxes(u, 1, 2))


def joint_rotations(model: FigureModel, lengths: np.ndarray, directions: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Rest offsets ``(J, 3)`` and local rotations ``(T, J, 3, 3)`` that reproduce the bone
    ``directions (T, M, 3)`` (unit vectors per child marker; the root's row unused) with
    bone ``lengths (M,)`` (per child marker), by the joint rules of the module docstring."""
    n_frames = directions.shape[0]
    rest = directions[0]
    offsets = np.zeros((model.n_joints, 3))
    world = np.empty((n_frames, model.n_joints, 3, 3))
    local = np.empty_like(world)
    identity = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
    kids = {m: model.children(m) for m in range(model.n_markers)}
    for j, (parent, marker) in enumerate(zip(model.joint_parents, model.joint_markers)):
        parent_world = identity if parent < 0 else world[:, parent]
        is_marker_joint = model.joint_names[j] == model.marker_names[marker]
        if is_marker_joint:
            if marker != model.root:
                offsets[j] = lengths[marker] * rest[marker]
            children = kids[marker]
            if len(children) > 1:
                vectors = lengths[children, None] * directions[:, children]
                here = kabsch(lengths[children, None] * rest[children], vectors)
            elif len(children) == 1:
                child = children[0]
                wanted = np.einsum("tji,tj->ti", parent_world, directions[:, child])
                here = parent_world @ swing(rest[child], wanted)
            else:
                here = parent_world
        else:                                # <marker>_to_<child>: orients one bone
            child = next(c for c in kids[marker] if model.bone_joint[c] == j)
            wanted = np.einsum("tji,tj->ti", parent_world, directions[:, child])
            here = parent_world @ swing(rest[child], wanted)
        world[:, j] = here
        local[:, j] = np.swapaxes(parent_world, 1, 2) @ here
    return offsets, local


# --- the fit ---------------------------------------------------------------------------------

def _tangent_basis(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit vector of ``directions (..., 3)`` and to
    each other."""
    least = np.argmin(np.abs(directions), axis=-1)
    helper = np.zeros_like(directions)
    np.put_along_axis(helper, least[..., None], 1.0, axis=-1)
    first = _normalized(np.cross(directions, helper))
    return first, np.cross(directions, first)


def _sphere_exp(start: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directions ``exp_start(step)`` and their derivative ``d dir / d step (..., 3, 3)``.

    ``step (..., 3)`` lies in the tangent plane at the unit ``start``; the direction turns
    from ``start`` towards ``step`` by the angle ``|step|``:
    ``cos(a) start + sin(a) / a step``.
    """
    angle = np.linalg.norm(step, axis=-1)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    sinc = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    # (a cos a - sin a) / a^3, the derivative of sinc divided by a
    curve = np.where(small, -1.0 / 3.0 + angle**2 / 30.0,
                     (safe * np.cos(safe) - np.sin(safe)) / safe**3)
    direction = np.cos(angle)[..., None] * start + sinc[..., None] * step
    derivative = (sinc[..., None, None] * np.eye(3)
                  + (-sinc[..., None] * start + curve[..., None] * step)[..., :, None]
                  * step[..., None, :])
    return direction, derivative


def _fill_nearest(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values (T, ...)`` with rows where ``valid (T,)`` is False copied from the nearest
    valid row (earlier on ties)."""
    good = np.flatnonzero(valid)
    if len(good) == len(valid):
        return values
    frames = np.arange(len(valid))
    right = np.clip(np.searchsorted(good, frames), 0, len(good) - 1)
    left = np.clip(right - 1, 0, len(good) - 1)
    nearest = np.where(np.abs(good[left] - frames) <= np.abs(good[right] - frames),
                       good[left], good[right])
    return values[nearest]


class _Problem:
    """The least-squares problem: unknowns, residuals and their Jacobian.

    Unknowns, frame-major: per frame the root position (3) and a tangent step (2) per bone,
    then one length per bone. Residuals: every coordinate of every marker in every frame,
    the figure's minus the seen one, or, where the marker is not seen, minus the gap-filled
    track times :data:`GAP_WEIGHT` (:func:`fill_gaps`). The Jacobian is
    kept as dense per-frame blocks (the frames share only the lengths), which is what the
    preconditioner of :class:`_Preconditioner` needs.
    """

    def __init__(self, model: FigureModel, markers: np.ndarray) -> None:
        self.model = model
        self.n_frames, self.n_markers = markers.shape[:2]
        self.bones = np.array(model.bones, dtype=np.int64)          # child markers
        self.n_bones = len(self.bones)
        self.per_frame = 3 + 2 * self.n_bones
        self.n_unknowns = self.n_frames * self.per_frame + self.n_bones
        # ancestors[m, b]: 1 when bone b lies on the path from the root to marker m
        self.ancestors = np.zeros((self.n_markers, self.n_bones))
        for b, child in enumerate(self.bones):
            parent = model.parents[child]
            self.ancestors[child] = self.ancestors[parent]
            self.ancestors[child, b] = 1.0
        self.seen = np.isfinite(markers).all(axis=2)                 # (T, M)
        self.weight = np.where(self.seen, 1.0, GAP_WEIGHT)
        self.targets = fill_gaps(markers, self.seen)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        frames = x[:self.n_frames * self.per_frame].reshape(self.n_frames, self.per_frame)
        root = frames[:, :3]
        steps = frames[:, 3:].reshape(self.n_frames, self.n_bones, 2)
        lengths = x[self.n_frames * self.per_frame:]
        return root, steps, lengths

    def set_start(self, directions: np.ndarray) -> None:
        """Tangent planes at the starting bone directions ``(T, n_bones, 3)``."""
        self.start = directions
        self.basis = np.stack(_tangent_basis(directions), axis=-1)   # (T, B, 3, 2)

    def directions(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit bone directions ``(T, B, 3)`` and their derivative by the steps
        ``(T, B, 3, 2)``."""
        tangent = self.basis @ steps[..., None]
        direction, derivative = _sphere_exp(self.start, tangent[..., 0])
        return direction, derivative @ self.basis

    def positions(self, root: np.ndarray, direction: np.ndarray, lengths: np.ndarray
                  ) -> np.ndarray:
        """``(T, M, 3)``: the root plus the bone vectors on each marker's path."""
        return root[:, None, :] + np.einsum("mb,tbk->tmk", self.ancestors,
                                            lengths[:, None] * direction)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Every marker coordinate of every frame, weighted (:data:`GAP_WEIGHT`)."""
        root, steps, lengths = self.unpack(x)
        direction, _ = self.directions(steps)
        figure = self.positions(root, direction, lengths)
        return (self.weight[..., None] * (figure - self.targets)).ravel()

    def blocks(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Jacobian as ``(T, 3M, per_frame)`` blocks by each frame's own unknowns and
        ``(T, 3M, B)`` blocks by the lengths."""
        _, steps, lengths = self.unpack(x)
        direction, derivative = self.directions(steps)
        t, m, b, p = self.n_frames, self.n_markers, self.n_bones, self.per_frame
        by_frame = np.zeros((t, m, 3, p))
        by_frame[:, :, :, :3] = np.eye(3)
        by_frame[:, :, :, 3:] = np.einsum("mb,tbkj->tmkbj", self.ancestors,
                                          lengths[:, None, None] * derivative
                                          ).reshape(t, m, 3, 2 * b)
        by_length = np.einsum("mb,tbk->tmkb", self.ancestors, direction)
        w = self.weight[:, :, None, None]
        return ((w * by_frame).reshape(t, 3 * m, p), (w * by_length).reshape(t, 3 * m, b))


class _Preconditioner:
    """A change of unknowns ``x = x0 + P z`` that makes the Jacobian near ``x0`` orthonormal.

    ``P = L^-T`` with ``L L^T`` the Cholesky factorisation of ``J0^T J0`` (slightly damped,
    so that an unknown nothing sees stays finite). ``J0^T J0`` is an arrow matrix (a block
    per frame, coupled only through the lengths), so ``L`` is block-wise: per frame ``L_t``,
    the coupling ``W_t = L_t^-1 B_t``, and the lengths' Schur complement. Without it, the
    iterative trust-region solver (LSMR) of ``least_squares`` needs hundreds of inner
    iterations per step on long clips; with it, a few.
    """

    def __init__(self, by_frame: np.ndarray, by_length: np.ndarray, damping: float = 1e-9
                 ) -> None:
        frame_normal = np.swapaxes(by_frame, 1, 2) @ by_frame                 # (T, P, P)
        coupling = np.swapaxes(by_frame, 1, 2) @ by_length                    # (T, P, B)
        length_normal = np.einsum("tri,trj->ij", by_length, by_length)       # (B, B)
        scale = max(float(np.mean(np.diagonal(frame_normal, axis1=1, axis2=2))), 1e-12)
        frame_normal += damping * scale * np.eye(frame_normal.shape[1])
        length_normal += damping * scale * np.eye(length_normal.shape[0])
        self.frame_inverse = np.linalg.inv(np.linalg.cholesky(frame_normal))  # L_t^-1
        self.frame_inverse_t = np.ascontiguousarray(np.swapaxes(self.frame_inverse, 1, 2))
        self.coupling = self.frame_inverse @ coupling                         # W_t
        schur = length_normal - np.einsum("tpi,tpj->ij", self.coupling, self.coupling)
        self.length_inverse = np.linalg.inv(np.linalg.cholesky(schur))
        self.n_frames, self.per_frame = by_frame.shape[0], by_frame.shape[2]

    def apply(self, z: np.ndarray) -> np.ndarray:
        """``P z`` (solving ``L^T x = z``)."""
        split = self.n_frames * self.per_frame
        frames = z[:split].reshape(self.n_frames, self.per_frame)
        lengths = self.length_inverse.T @ z[split:]
        frames = (self.frame_inverse_t @ (frames - self.coupling @ lengths)[..., None])[..., 0]
        return np.concatenate([frames.ravel(), lengths])

    def apply_transposed(self, v: np.ndarray) -> np.ndarray:
        """``P^T v`` (solving ``L y = v``)."""
        split = self.n_frames * self.per_frame
        frames = (self.frame_inverse
                  @ v[:split].reshape(self.n_frames, self.per_frame)[..., None])[..., 0]
        coupled = self.coupling.reshape(-1, self.coupling.shape[2]).T @ frames.ravel()
        lengths = self.length_inverse @ (v[split:] - coupled)
        return np.concatenate([frames.ravel(), lengths])


def _jacobian_operator(problem: _Problem, x: np.ndarray, pre: _Preconditioner
                       ) -> LinearOperator:
    """``J(x) P`` as a linear operator, from the per-frame blocks."""
    by_frame, by_length = problem.blocks(x)
    t, rows, per_frame = by_frame.shape
    split = t * per_frame
    by_frame_t = np.ascontiguousarray(np.swapaxes(by_frame, 1, 2))

    def matvec(z: np.ndarray) -> np.ndarray:
        step = pre.apply(np.ravel(z))
        frames = step[:split].reshape(t, per_frame)
        return ((by_frame @ frames[..., None])[..., 0] + by_length @ step[split:]).ravel()

    def rmatvec(r: np.ndarray) -> np.ndarray:
        r = np.ravel(r).reshape(t, rows)
        frames = (by_frame_t @ r[..., None])[..., 0]
        lengths = by_length.reshape(-1, by_length.shape[2]).T @ r.ravel()
        return pre.apply_transposed(np.concatenate([frames.ravel(), lengths]))

    return LinearOperator((t * rows, split + by_length.shape[2]), matvec=matvec,
                          rmatvec=rmatvec, dtype=np.float64)


def fill_gaps(markers: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``markers (T, M, 3)`` with every marker's unseen frames linearly interpolated in time
    from its seen ones (held at the ends). A marker never seen stays NaN."""
    filled = markers.copy()
    frames = np.arange(markers.shape[0])
    for m in range(markers.shape[1]):
        good = seen[:, m]
        if good.all() or not good.any():
            continue
        for k in range(3):
            filled[~good, m, k] = np.interp(frames[~good], frames[good], markers[good, m, k])
    return filled


def _start(problem: _Problem, markers: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Starting root positions ``(T, 3)``, bone directions ``(T, B, 3)`` and lengths ``(B,)``:
    median lengths of the sticks where both ends are seen, and the root and directions of
    the gap-filled track (:func:`fill_gaps`)."""
    model, seen, filled = problem.model, problem.seen, problem.targets
    names = model.marker_names
    lengths = np.empty(problem.n_bones)
    directions = np.empty((problem.n_frames, problem.n_bones, 3))
    for b, c in enumerate(problem.bones):
        parent = model.parents[c]
        both = seen[:, c] & seen[:, parent]
        if not both.any():
            raise ValueError(f"stick ('{names[parent]}', '{names[c]}') is never seen with both "
                             f"ends in the same frame, so its length cannot be fitted")
        lengths[b] = float(np.median(np.linalg.norm(markers[both, c] - markers[both, parent],
                                                    axis=1)))
        vectors = filled[:, c] - filled[:, parent]
        norms = np.linalg.norm(vectors, axis=1)
        usable = norms > 1e-9
        if not usable.any():
            directions[:, b] = (0.0, 0.0, 1.0)
            continue
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = vectors / norms[:, None]
        directions[:, b] = _fill_nearest(unit, usable)
    return filled[:, model.root].copy(), directions, lengths


def _solve(problem: _Problem, x: np.ndarray, tolerance: float,
           max_evaluations: int, rounds: int = 2
           ) -> tuple[np.ndarray, object, int, int]:
    """``least_squares`` (trf, LSMR) in the preconditioned unknowns of :class:`_Preconditioner`.

    The preconditioner is exact at the start; when the solution moves far (many
    iterations), a fresh one is made at the solution and the solver run again from there,
    at most ``rounds`` times. Returns the solution, the last result and the iterations and
    residual evaluations of all rounds.
    """
    iterations = evaluations = 0
    for _ in range(rounds):
        pre = _Preconditioner(*problem.blocks(x))
        start = x
        result = least_squares(
            lambda z: problem.residuals(start + pre.apply(z)), np.zeros_like(x),
            jac=lambda z: _jacobian_operator(problem, start + pre.apply(z), pre),
            method="trf", tr_solver="lsmr", x_scale=1.0, ftol=tolerance, xtol=tolerance,
            gtol=tolerance, max_nfev=max_evaluations)
        x = start + pre.apply(result.x)
        iterations += int(result.njev)
        evaluations += int(result.nfev)
        logger.debug("figure fit round: %d iterations, cost %.6g, %s", result.njev,
                     result.cost, result.message)
        if result.njev <= 3 or result.status == 0:
            break
    return x, result, iterations, evaluations


def fit_figure(markers: np.ndarray, model: FigureModel, fps: float, *,
               tolerance: float = 1e-10, max_evaluations: int = 200) -> FittedFigure:
    """Fit ``model`` to ``markers (T, M, 3)`` (metres, NaN = not seen) by least squares.

    Returns the figure with constant lengths closest to the seen markers (see the module
    docstring for the parameters and joints). ``tolerance`` is scipy's ``ftol``, ``xtol``
    and ``gtol``; ``max_evaluations`` its ``max_nfev`` (per round of :func:`_solve`). A fit
    stopped by ``max_evaluations`` is returned with ``converged`` False and a warning logged.
    """
    markers = np.asarray(markers, dtype=np.float64)
    if markers.ndim != 3 or markers.shape[2] != 3:
        raise ValueError(f"markers must be (T, M, 3), got shape {markers.shape}")
    if markers.shape[1] != model.n_markers:
        raise ValueError(f"markers have {markers.shape[1]} markers but the figure has "
                         f"{model.n_markers} ({', '.join(model.marker_names[:5])}, ...)")
    if markers.shape[0] == 0:
        raise ValueError("markers have no frames: nothing to fit")
    if np.isinf(markers).any():
        raise ValueError("markers hold an infinite value; only NaN (not seen) may be "
                         "non-finite")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    began = time.perf_counter()
    problem = _Problem(model, markers)
    root, directions, lengths = _start(problem, markers)
    problem.set_start(directions)
    steps = np.zeros((problem.n_frames, 2 * problem.n_bones))
    x0 = np.concatenate([np.concatenate([root, steps], axis=1).ravel(), lengths])
    x, result, iterations, evaluations = _solve(problem, x0, tolerance, max_evaluations)
    root, steps, lengths = problem.unpack(x)
    direction, _ = problem.directions(steps)
    flipped = lengths < 0                    # L u == (-L)(-u): keep lengths positive
    lengths = np.abs(lengths)
    direction[:, flipped] *= -1.0
    squared = np.sum(result.fun.reshape(problem.seen.shape + (3,)) ** 2, axis=2)
    rms = float(np.sqrt(squared[problem.seen].mean()))

    per_marker_length = np.zeros(model.n_markers)
    per_marker_direction = np.zeros((problem.n_frames, model.n_markers, 3))
    per_marker_length[problem.bones] = lengths
    per_marker_direction[:, problem.bones] = _normalized(direction)
    offsets, local = joint_rotations(model, per_marker_length, per_marker_direction)
    stick_lengths = np.empty(len(model.sticks))
    for c in problem.bones:
        stick_lengths[model.stick_of[c]] = per_marker_length[c]
    seconds = time.perf_counter() - began
    converged = result.status > 0
    if not converged:
        logger.warning("figure fit stopped after %d evaluations before converging (rms %.3g "
                       "mm); raise max_evaluations to go on", evaluations, 1000 * rms)
    logger.info("figure fit: %d frames, %d markers, rms %.3g mm, %d iterations, %.2f s (%s)",
                problem.n_frames, model.n_markers, 1000 * rms, iterations, seconds,
                result.message)
    return FittedFigure(model, float(fps), stick_lengths, root.copy(), offsets, local, rms,
                        iterations, evaluations, seconds, converged)


def fit_clip(clip: Clip, root: str | int | None = None, **options) -> FittedFigure:
    """:func:`fit_figure` on a clip's markers, with the figure of its names and sticks."""
    model = FigureModel.from_sticks(clip.marker_names, clip.sticks, root)
    return fit_figure(clip.markers, model, clip.fps, **options)
