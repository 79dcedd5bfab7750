"""What the constrained solver learns from a fold's training segments, and the constraints
it turns that into, as CasADi expressions of a symbolic segment.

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
  segment has no floor).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from bayesmotion.data.bones import bone_lengths
from bayesmotion.segments.cutting import SegmentLayout

log = logging.getLogger(__name__)

#: The constraint kinds, in the order their rows appear in the NLP.
CONSTRAINT_KINDS = ("bone_lengths", "hinges", "floor")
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


@dataclass
class LearntConstraints:
    """Everything :meth:`CasadiIpoptSolver.prepare` learns from one fold's training data.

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
            hinges.append(Hinge(name, i_a, i_j, i_b, (r_a, r_b), sign, consistency, enabled))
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
    log.debug("casadi_ipopt: learnt %s", skipped or "every constraint")
    return LearntConstraints(layout.marker_names, layout.sticks, lengths, hinges, floor, feet,
                             centred, skipped)


# ---------------------------------------------------------------- symbolic constraints
def marker_point(segment, layout: SegmentLayout, frame: int, marker: int):
    """The symbolic 3-vector of ``marker`` at ``frame`` of a flattened ``(D, 1)`` segment."""
    start = (frame * layout.n_markers + marker) * 3
    return segment[start:start + 3]


def bone_length_rows(segment, layout: SegmentLayout, squared_lengths) -> list:
    """``|x_b - x_a|^2 - l^2`` for every stick and frame (equal to 0); ``squared_lengths``
    holds one number or symbol per stick."""
    rows = []
    for frame in range(layout.n_frames):
        for s, (a, b) in enumerate(layout.sticks):
            d = marker_point(segment, layout, frame, b) - marker_point(segment, layout,
                                                                        frame, a)
            rows.append(d[0] ** 2 + d[1] ** 2 + d[2] ** 2 - squared_lengths[s])
    return rows


def hinge_rows(segment, layout: SegmentLayout, hinges: list[Hinge]) -> list:
    """``s * ((a - j) x (b - j)) . ref`` for every enabled hinge and frame (>= 0)."""
    import casadi

    rows = []
    for frame in range(layout.n_frames):
        def point(m):
            return marker_point(segment, layout, frame, m)

        for h in hinges:
            joint = point(h.joint)
            normal = casadi.cross(point(h.proximal) - joint, point(h.distal) - joint)
            ref = point(h.reference[0]) - point(h.reference[1])
            rows.append(h.sign * casadi.dot(normal, ref))
    return rows


def foot_height_indices(layout: SegmentLayout, feet: list[int]) -> np.ndarray:
    """Indices into the flattened segment of the z coordinate of every foot marker."""
    return np.array([(frame * layout.n_markers + m) * 3 + 2
                     for frame in range(layout.n_frames) for m in feet], dtype=np.int64)
