"""What a constrained solver learns from a fold's training segments: kinematic constraints,
and their residuals as numbers (for penalty methods such as ``gauss_newton``).

Three kinds of prior knowledge that the PCA Gaussian cannot express but every real figure
obeys (docs/math.md, "The energy of the iterative solvers"): bones keep their length, knees and
elbows bend one way, and feet stay above the floor. Each is learnt from the training data rather
than assumed, because marker sets, units and skeletons differ between sources:

* bone lengths: the median length of every stick over the training frames;
* hinges: the sign of ``((a - j) x (b - j)) . ref`` (``a - j - b`` the hinge's markers,
  ``ref`` a lateral axis of the body) over the training frames. A hinge is constrained only
  where that sign is consistent in at least :data:`HINGE_CONSISTENCY` of the frames: a
  hinge whose sign flips in the training data (the elbow against the shoulder axis, which
  turns with the upper arm) would be a wrong constraint, not a helpful one;
* floor: a low percentile of the training foot heights (world coordinates only: a centred
  segment has no floor). ``floor`` keeps every foot above it; ``contact`` (gauss_newton's)
  puts each frame's lowest foot on it, within a stated distance: a figure seen by a
  perspective camera can otherwise float nearer and above the floor where a smaller
  figure would look the same, and its feet stand on the floor in a walk.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from bayesmotion.data.bones import bone_lengths
from bayesmotion.errors import ConfigError
from bayesmotion.inference.least_squares_terms import Terms
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

#: The constraint kinds, in the order their rows appear in the NLP.
CONSTRAINT_KINDS = ("bone_lengths", "hinges", "floor")
#: Two-sided where ``floor`` is one-sided: each frame's lowest foot marker stands on the
#: floor. Its residual follows whichever foot is lowest, so it is not smooth where the
#: feet swap: a Gauss-Newton penalty (its active foot per step), not an NLP row.
CONTACT = "contact"
#: A hinge is constrained when its training sign agrees in at least this share of frames.
HINGE_CONSISTENCY = 0.98
#: |normalised hinge value| below this counts as straight: consistent with either sign.
STRAIGHT = 1e-9
#: Candidate hinges: (name part, proximal, joint, distal, reference from, reference to).
HINGE_PARTS = (
    ("knee", "hip", "knee", "ankle", "left_hip", "right_hip"),
    ("elbow", "shoulder", "elbow", "hand", "left_shoulder", "right_shoulder"),
)
SIDES = ("left", "right")
#: Segments whose 3-D centroid is below this (metres) are taken as centred.
CENTRED_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Hinge:
    """One candidate hinge: marker indices, its learnt sign and how consistent it was."""

    name: str
    proximal: int
    joint: int
    distal: int
    reference: tuple[int, int]
    sign: float
    consistency: float
    enabled: bool
    #: The median of ``|a - j| |b - j| |ref|`` over the training frames (m^3): divides the
    #: hinge value into a dimensionless one (the sine of the bend, roughly) for penalties.
    scale: float = 1.0


@dataclass
class LearntConstraints:
    """Everything a constrained solver's ``prepare`` learns from one fold's training data.

    ``skipped`` names, per constraint kind or hinge, why it is not used (missing markers,
    centred segments, inconsistent training sign), so that results.json says so.
    """

    marker_names: tuple[str, ...]
    sticks: tuple[tuple[int, int], ...]
    bone_lengths: np.ndarray | None
    hinges: list[Hinge]
    floor: float | None
    feet: list[int]
    centred: bool
    skipped: dict[str, str] = field(default_factory=dict)

    @property
    def enabled_hinges(self) -> list[Hinge]:
        return [h for h in self.hinges if h.enabled]

    def fingerprint(self) -> tuple:
        """What a built NLP depends on: equal fingerprints can share one NLP."""
        lengths = None if self.bone_lengths is None else tuple(self.bone_lengths.tolist())
        hinges = tuple((h.proximal, h.joint, h.distal, h.reference, h.sign)
                       for h in self.enabled_hinges)
        return (self.marker_names, self.sticks, lengths, hinges, self.floor,
                tuple(self.feet))

    def summary(self) -> dict:
        """The JSON-serialisable record of what was learnt, for ``Solution.info``."""
        return {
            "bone_lengths_m": None if self.bone_lengths is None else {
                f"{self.marker_names[a]}-{self.marker_names[b]}": float(length)
                for (a, b), length in zip(self.sticks, self.bone_lengths)},
            "hinges": {h.name: {"enabled": h.enabled, "sign": int(h.sign),
                                "consistency": float(h.consistency)} for h in self.hinges},
            "floor_m": self.floor,
            "centred": self.centred,
            "skipped": dict(self.skipped),
        }


def hinge_values(frames: np.ndarray, proximal: int, joint: int, distal: int,
                 reference: tuple[int, int]) -> np.ndarray:
    """``((a - j) x (b - j)) . ref`` per frame of ``frames (..., M, 3)``, unnormalised."""
    a = frames[..., proximal, :] - frames[..., joint, :]
    b = frames[..., distal, :] - frames[..., joint, :]
    ref = frames[..., reference[0], :] - frames[..., reference[1], :]
    return np.einsum("...i,...i->...", np.cross(a, b), ref)


def learn_hinges(frames: np.ndarray, names: tuple[str, ...], skipped: dict[str, str]
                 ) -> list[Hinge]:
    """The candidate hinges found by marker name, each with its training sign.

    ``frames (F, M, 3)``: every frame of every training segment. The consistency is the
    share of frames whose sign is the majority sign; straight frames (value ~0 relative to
    the three lengths) count as consistent, as they satisfy ``s * value >= 0`` either way.
    """
    where = {name: i for i, name in enumerate(names)}
    hinges = []
    for part, prox, joint, dist, ref_a, ref_b in HINGE_PARTS:
        for side in SIDES:
            name = f"{side}_{part}"
            wanted = [f"{side}_{prox}", f"{side}_{joint}", f"{side}_{dist}", ref_a, ref_b]
            missing = [m for m in dict.fromkeys(wanted) if m not in where]
            if missing:
                skipped[f"hinge {name}"] = f"no marker(s) {', '.join(missing)}"
                continue
            i_a, i_j, i_b, r_a, r_b = (where[m] for m in wanted)
            values = hinge_values(frames, i_a, i_j, i_b, (r_a, r_b))
            scale = (np.linalg.norm(frames[:, i_a] - frames[:, i_j], axis=-1)
                     * np.linalg.norm(frames[:, i_b] - frames[:, i_j], axis=-1)
                     * np.linalg.norm(frames[:, r_a] - frames[:, r_b], axis=-1))
            with np.errstate(invalid="ignore", divide="ignore"):
                normalised = values / scale
            normalised = normalised[np.isfinite(normalised)]
            if len(normalised) == 0:
                skipped[f"hinge {name}"] = "no finite training frames"
                continue
            straight = np.abs(normalised) < STRAIGHT
            positive = np.mean((normalised > 0) | straight)
            negative = np.mean((normalised < 0) | straight)
            sign = 1.0 if positive >= negative else -1.0
            consistency = float(max(positive, negative))
            enabled = consistency >= HINGE_CONSISTENCY
            if not enabled:
                skipped[f"hinge {name}"] = (f"training sign consistent in only "
                                            f"{100 * consistency:.1f}% of frames (< "
                                            f"{100 * HINGE_CONSISTENCY:g}%)")
            typical = float(np.nanmedian(scale)) if np.isfinite(scale).any() else 1.0
            hinges.append(Hinge(name, i_a, i_j, i_b, (r_a, r_b), sign, consistency, enabled,
                                typical if typical > 0 else 1.0))
    return hinges


def learn_constraints(train: np.ndarray, layout: SegmentLayout,
                      floor_percentile: float) -> LearntConstraints:
    """Bone lengths, hinge signs and the floor from training segments ``(N, D)``."""
    frames = layout.unflatten(np.asarray(train, dtype=np.float64)).reshape(
        -1, layout.n_markers, 3)
    skipped: dict[str, str] = {}
    lengths = None
    if layout.sticks:
        lengths = bone_lengths(frames, layout.sticks)
    else:
        skipped["bone_lengths"] = "the marker set has no sticks"
    hinges = learn_hinges(frames, layout.marker_names, skipped)
    centroids = np.nanmean(layout.unflatten(train), axis=(-3, -2))
    centred = bool(np.all(np.abs(centroids) < CENTRED_TOLERANCE))
    feet = [i for i, name in enumerate(layout.marker_names)
            if "ankle" in name or "toe" in name]
    floor = None
    if centred:
        skipped["floor"] = "the segments are centred, so they have no floor"
    elif not feet:
        skipped["floor"] = "no ankle or toe markers"
    else:
        heights = frames[:, feet, 2]
        floor = float(np.nanpercentile(heights, floor_percentile))
    log.debug("kinematic constraints: learnt %s", skipped or "every constraint")
    return LearntConstraints(layout.marker_names, layout.sticks, lengths, hinges, floor, feet,
                             centred, skipped)


def foot_height_indices(layout: SegmentLayout, feet: list[int]) -> np.ndarray:
    """Indices into the flattened segment of the z coordinate of every foot marker."""
    return np.array([(frame * layout.n_markers + m) * 3 + 2
                     for frame in range(layout.n_frames) for m in feet], dtype=np.int64)


# ---------------------------------------------------------------- penalties
@dataclass(frozen=True)
class PenaltyWeights:
    """The standard deviations that turn constraints into least-squares residuals.

    ``bone_length_m``: how far a bone may stretch (metres); ``hinge``: how far a hinge may
    bend the wrong way (its value divided by :attr:`Hinge.scale`, about the sine of the
    bend); ``floor_m``: how far a foot may sink below the floor (metres); ``contact_m``:
    how far each frame's lowest foot marker lies from the floor, either way (metres). A
    penalty method holds a constraint to about its standard deviation times the square
    root of the ratio of the data's pull to the penalty's. These defaults are a solver's
    defaults (a solver's config reads them from here).
    """

    bone_length_m: float = 1e-3
    hinge: float = 1e-3
    floor_m: float = 1e-3
    contact_m: float = 0.03


def penalty_residuals(frames: np.ndarray, learnt: LearntConstraints, kinds: list[str],
                      weights: PenaltyWeights, floor_margin: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The constraints of ``kinds`` as residuals of every frame of ``frames (N, L, M, 3)``.

    Returns ``residuals (N, L, Q)`` and their Jacobians ``(N, L, Q, M * 3)`` with respect to
    the frame's own markers (every constraint involves one frame only). Bone lengths give
    ``(|d|^2 - l^2) / (2 l sigma)`` per stick (about ``(|d| - l) / sigma``, smooth where
    ``|d|`` is not); hinges and the floor are one-sided, zero with a zero Jacobian where
    they hold: ``min(0, s h / scale) / sigma`` and ``min(0, z - floor) / sigma``; contact
    is ``(min_feet z - floor) / sigma`` on every frame, its Jacobian at the lowest foot.
    """
    frames = np.asarray(frames, dtype=np.float64)
    n, length, m, _ = frames.shape
    residuals, jacobians = [], []

    def rows(count: int) -> np.ndarray:
        return np.zeros((n, length, count, m, 3))

    if "bone_lengths" in kinds and learnt.bone_lengths is not None and learnt.sticks:
        a = np.array([s[0] for s in learnt.sticks])
        b = np.array([s[1] for s in learnt.sticks])
        lengths = learnt.bone_lengths
        d = frames[:, :, b] - frames[:, :, a]                              # (N, L, S, 3)
        scale = 2.0 * lengths * weights.bone_length_m
        residuals.append((np.sum(d * d, axis=-1) - lengths ** 2) / scale)
        jac = rows(len(a))
        index = np.arange(len(a))
        derivative = 2.0 * d / scale[:, None]
        jac[:, :, index, b] += derivative
        jac[:, :, index, a] -= derivative
        jacobians.append(jac)
    hinges = learnt.enabled_hinges if "hinges" in kinds else []
    if hinges:
        value = np.empty((n, length, len(hinges)))
        jac = rows(len(hinges))
        for q, h in enumerate(hinges):
            u = frames[:, :, h.proximal] - frames[:, :, h.joint]
            v = frames[:, :, h.distal] - frames[:, :, h.joint]
            w = frames[:, :, h.reference[0]] - frames[:, :, h.reference[1]]
            factor = h.sign / (h.scale * weights.hinge)
            value[:, :, q] = factor * np.einsum("...i,...i->...", np.cross(u, v), w)
            du, dv, dw = (factor * np.cross(v, w), factor * np.cross(w, u),
                          factor * np.cross(u, v))
            jac[:, :, q, h.proximal] += du
            jac[:, :, q, h.distal] += dv
            jac[:, :, q, h.joint] -= du + dv
            jac[:, :, q, h.reference[0]] += dw
            jac[:, :, q, h.reference[1]] -= dw
        violated = value < 0
        residuals.append(np.where(violated, value, 0.0))
        jacobians.append(np.where(violated[..., None, None], jac, 0.0))
    if "floor" in kinds and learnt.floor is not None and learnt.feet:
        feet = np.asarray(learnt.feet)
        below = (frames[:, :, feet, 2] - (learnt.floor - floor_margin)) / weights.floor_m
        violated = below < 0
        residuals.append(np.where(violated, below, 0.0))
        jac = rows(len(feet))
        jac[:, :, np.arange(len(feet)), feet, 2] = np.where(violated, 1.0 / weights.floor_m,
                                                            0.0)
        jacobians.append(jac)
    if CONTACT in kinds and learnt.floor is not None and learnt.feet:
        feet = np.asarray(learnt.feet)
        heights = frames[:, :, feet, 2]                                    # (N, L, F)
        lowest = heights.argmin(axis=2)
        low = np.take_along_axis(heights, lowest[..., None], axis=2)
        residuals.append((low - learnt.floor) / weights.contact_m)
        jac = rows(1)
        np.put_along_axis(jac[:, :, 0, :, 2], feet[lowest][..., None],
                          1.0 / weights.contact_m, axis=2)
        jacobians.append(jac)
    if not residuals:
        return np.zeros((n, length, 0)), np.zeros((n, length, 0, m * 3))
    return (np.concatenate(residuals, axis=2),
            np.concatenate(jacobians, axis=2).reshape(n, length, -1, m * 3))


def constraint_violations(frames: np.ndarray, learnt: LearntConstraints, kinds: list[str],
                          floor_margin: float = 0.0) -> dict[str, float]:
    """The largest violation of each constraint kind over ``frames (N, L, M, 3)``: bone
    length error (m), hinge value on the wrong side (dimensionless), depth below the floor
    (m); what results.json reports of a penalty method, to compare with exact constraints."""
    frames = np.asarray(frames, dtype=np.float64)
    out: dict[str, float] = {}
    if "bone_lengths" in kinds and learnt.bone_lengths is not None and learnt.sticks:
        a = [s[0] for s in learnt.sticks]
        b = [s[1] for s in learnt.sticks]
        lengths = np.linalg.norm(frames[:, :, b] - frames[:, :, a], axis=-1)
        out["bone_length_m"] = float(np.max(np.abs(lengths - learnt.bone_lengths), initial=0))
    if "hinges" in kinds and learnt.enabled_hinges:
        worst = 0.0
        for h in learnt.enabled_hinges:
            value = h.sign * hinge_values(frames, h.proximal, h.joint, h.distal,
                                          h.reference) / h.scale
            worst = max(worst, float(np.max(-value, initial=0.0)))
        out["hinge"] = worst
    if "floor" in kinds and learnt.floor is not None and learnt.feet:
        depth = (learnt.floor - floor_margin) - frames[:, :, learnt.feet, 2]
        out["floor_m"] = float(np.max(depth, initial=0.0))
    if CONTACT in kinds and learnt.floor is not None and learnt.feet:
        lowest = frames[:, :, learnt.feet, 2].min(axis=2)
        out["contact_m"] = float(np.max(np.abs(lowest - learnt.floor), initial=0.0))
    return out


@dataclass(frozen=True)
class Penalties:
    """The constraints of ``kinds`` as least-squares penalties on whole segments, in the
    Gauss-Newton form of :mod:`bayesmotion.inference.least_squares_terms` (every residual
    lies in one frame, so the curvature is frame blocks)."""

    learnt: LearntConstraints
    kinds: tuple[str, ...]
    weights: PenaltyWeights = PenaltyWeights()
    floor_margin: float = 0.0

    def _residuals(self, segments: np.ndarray, layout: SegmentLayout
                   ) -> tuple[np.ndarray, np.ndarray]:
        return penalty_residuals(layout.unflatten(np.atleast_2d(segments)), self.learnt,
                                 list(self.kinds), self.weights, self.floor_margin)

    def energy(self, segments: np.ndarray, layout: SegmentLayout) -> np.ndarray:
        residuals, _ = self._residuals(segments, layout)
        return 0.5 * np.sum(residuals ** 2, axis=(1, 2))

    def terms(self, segments: np.ndarray, layout: SegmentLayout) -> Terms:
        residuals, jacobians = self._residuals(segments, layout)
        n = len(residuals)
        gradient = np.einsum("nlq,nlqd->nld", residuals, jacobians).reshape(n, layout.dim)
        blocks = np.swapaxes(jacobians, 2, 3) @ jacobians
        return Terms(0.5 * np.sum(residuals ** 2, axis=(1, 2)), gradient, blocks)


def stick_tree(sticks: tuple[tuple[int, int], ...], n_markers: int, root: int = 0
               ) -> list[tuple[int, int, int]]:
    """A spanning tree of the sticks from ``root``, as ``(stick index, parent, child)`` in
    breadth-first order (sticks closing a cycle are left out)."""
    neighbours: dict[int, list[tuple[int, int]]] = {i: [] for i in range(n_markers)}
    for index, (a, b) in enumerate(sticks):
        neighbours[a].append((index, b))
        neighbours[b].append((index, a))
    seen, order, queue = {root}, [], [root]
    while queue:
        parent = queue.pop(0)
        for index, child in neighbours[parent]:
            if child not in seen:
                seen.add(child)
                order.append((index, parent, child))
                queue.append(child)
    return order


def project_bone_lengths(frames: np.ndarray, lengths: np.ndarray,
                         tree: list[tuple[int, int, int]]) -> np.ndarray:
    """``frames (..., M, 3)`` with every tree bone set to its length, keeping each bone's
    direction and the root: from the root outwards, a child moves to its parent's new
    position plus the bone's length along the bone's old direction (and its subtree moves
    with it, as the next bones start from it)."""
    old = np.asarray(frames, dtype=np.float64)
    new = old.copy()
    for index, parent, child in tree:
        bone = old[..., child, :] - old[..., parent, :]
        norm = np.linalg.norm(bone, axis=-1, keepdims=True)
        direction = np.where(norm > 0, bone / np.where(norm > 0, norm, 1.0), 0.0)
        new[..., child, :] = new[..., parent, :] + lengths[index] * direction
    return new


def constraint_plan(wanted: list[str], learnt: LearntConstraints | None,
                    layout: SegmentLayout) -> tuple[list[str], dict[str, str]]:
    """The constraint kinds of ``wanted`` that ``learnt`` can serve on ``layout``, and why
    the others (and any learnt piece of them, such as one hinge) are not used.

    A :class:`~bayesmotion.errors.ConfigError` names ``solver.constraints`` where nothing
    was learnt (``prepare`` not called) or it was learnt on other markers.
    """
    wanted = list(dict.fromkeys(wanted))
    if not wanted:
        return [], {}
    if learnt is None:
        raise ConfigError("solver.constraints",
                          f"constraints {wanted} are learnt from the training data: call "
                          f"prepare(train, layout) before solve, or set constraints=[]")
    if learnt.marker_names != layout.marker_names:
        raise ConfigError("solver.constraints", "prepare() saw other markers than the "
                                                "segments being solved")
    prefixes = {"bone_lengths": "bone_lengths", "hinges": "hinge", "floor": "floor",
                CONTACT: "floor"}
    skipped = {key: why for key, why in learnt.skipped.items()
               if any(key.startswith(prefixes[kind]) for kind in wanted)}
    used = []
    for kind in wanted:
        if kind == "bone_lengths" and (not layout.sticks or learnt.bone_lengths is None):
            skipped.setdefault("bone_lengths", "the marker set has no sticks")
        elif kind == "hinges" and not learnt.enabled_hinges:
            skipped.setdefault("hinges", "no hinge has a consistent training sign")
        elif kind in ("floor", CONTACT) and learnt.floor is None:
            skipped.setdefault(kind, "no floor was learnt")
        else:
            used.append(kind)
    return used, skipped


def check_constraint_kinds(kinds: list[str], allowed: tuple[str, ...] = CONSTRAINT_KINDS,
                           why_not: str = "") -> None:
    """Refuse names that are not constraint kinds of the solver (``allowed``), naming
    ``solver.constraints``; a kind known here that the solver lacks is said to be one, with
    the solver's ``why_not`` (what to use instead)."""
    unknown = [c for c in kinds if c not in allowed]
    if not unknown:
        return
    others = [c for c in unknown if c in (*CONSTRAINT_KINDS, CONTACT)]
    if others:
        raise ConfigError("solver.constraints",
                          f"constraint(s) {others} not handled by this solver"
                          f"{': ' + why_not if why_not else ''}; choose from {list(allowed)}")
    raise ConfigError("solver.constraints", f"unknown constraint(s) {unknown}; "
                                            f"choose from {list(allowed)}")
