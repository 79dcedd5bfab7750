"""The kinematic constraints of :mod:`bayesmotion.inference.kinematic_constraints` as CasADi
expressions of a symbolic segment: the rows of the constrained solver's NLP."""

from __future__ import annotations

from bayesmotion.inference.kinematic_constraints import (  # noqa: F401  (re-exported)
    CONSTRAINT_KINDS,
    CONTACT,
    HINGE_CONSISTENCY,
    Hinge,
    LearntConstraints,
    foot_height_indices,
    hinge_values,
    learn_constraints,
    learn_hinges,
)
from bayesmotion.segments.cutting import SegmentLayout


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
