"""Several calibrated views of one keypoint: its 3-D point, and which views agree on it.

A detector's mistake in one view (a hip placed on the wrong leg, a wrist on the other
person) is a point tens of pixels from where the other views put it. Fusing every view's
energy lets such a view pull the estimate; multi-view tools drop it first. Pose2Sim's rule,
which :func:`agreeing_views` follows: triangulate the keypoint from all the views that saw
it; while the mean reprojection error of the best set exceeds a gate (Pose2Sim's default:
15 px), try every set with one view fewer, down to two views; the views of the first set
within the gate are kept, the others dropped, and a keypoint on which no two views agree is
dropped from all of them.

Triangulation works for any camera that back-projects (:meth:`bayesmotion.Camera.rays`):
the point nearest the views' rays (weighted by confidence), then a few Gauss-Newton steps
on the weighted reprojection error through the cameras' own projection and Jacobian, so
lens distortion is honoured.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

#: Gauss-Newton steps after the rays' nearest point: each about squares the error, and the
#: rays' point is already within the lens model's undistortion error of the optimum.
REFINE_STEPS = 4
#: More views than this would mean ``2**V`` candidate sets per keypoint.
MOST_VIEWS = 12
#: Keypoints judged at once: a long recording's (frames x keypoints) in blocks, so the
#: working arrays (``V x block x 3 x 3``, the rays) stay a few megabytes.
BLOCK = 8192


def triangulate(cameras: Sequence[Any], pixels: np.ndarray, weights: np.ndarray,
                rays: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """World points ``(P, 3)`` from ``pixels (V, P, 2)`` seen by ``cameras`` (V), each
    view weighted by ``weights (V, P)`` (0: not seen); NaN where the seen views' rays do
    not fix a point (fewer than two, or parallel). ``rays``: the pixels' rays
    (:func:`view_rays`) where the caller has them already, as a caller that triangulates
    many sets of the same views does."""
    pixels = np.asarray(pixels, dtype=np.float64)
    weights = np.where(np.isfinite(pixels).all(axis=-1), np.asarray(weights, float), 0.0)
    filled = np.where(weights[..., None] > 0, pixels, 0.0)
    origins, directions = view_rays(cameras, filled) if rays is None else rays  # (V, P, 3)
    across = np.eye(3) - directions[..., :, None] * directions[..., None, :]  # (V, P, 3, 3)
    normal = np.einsum("vp,vpij->pij", weights, across)
    rhs = np.einsum("vp,vpij,vpj->pi", weights, across, origins)
    # Rays fix a point where the normal matrix is well conditioned (two non-parallel rays).
    eigen = np.linalg.eigvalsh(normal)
    fixed = eigen[:, 0] > 1e-9 * np.maximum(eigen[:, -1], 1e-300)
    points = np.full((pixels.shape[1], 3), np.nan)
    if not fixed.any():
        return points
    x = np.linalg.solve(normal[fixed], rhs[fixed][..., None])[..., 0]
    w, seen = weights[:, fixed], filled[:, fixed]
    for _ in range(REFINE_STEPS):
        residual = np.stack([c.project(x) for c in cameras]) - seen          # (V, P, 2)
        jac = np.stack([c.project_jacobian(x) for c in cameras])             # (V, P, 2, 3)
        hessian = np.einsum("vp,vpci,vpcj->pij", w, jac, jac)
        gradient = np.einsum("vp,vpci,vpc->pi", w, jac, residual)
        scale = np.trace(hessian, axis1=1, axis2=2)[:, None, None]
        step = np.linalg.solve(hessian + 1e-12 * scale * np.eye(3), gradient[..., None])
        x = x - step[..., 0]
    points[fixed] = x
    return points


def view_rays(cameras: Sequence[Any], pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rays of ``pixels (V, P, 2)`` (finite) through their views' ``cameras``: origins
    and unit directions, each ``(V, P, 3)``."""
    origins, directions = [], []
    for camera, view in zip(cameras, pixels):
        rays = camera.rays(view)
        if rays is None:
            raise ValueError(f"camera '{camera.name}' cannot back-project pixels "
                             f"(Camera.rays)")
        origins.append(rays[0])
        directions.append(rays[1])
    return np.stack(origins), np.stack(directions)


@dataclass(frozen=True)
class ViewAgreement:
    """What :func:`agreeing_views` decided: ``keep (V, T, J)``, False for each judged
    detection outvoted by the others; ``judged``: keypoints (frame, keypoint) seen by at
    least two views; ``unresolved``: those on which no two views agreed (dropped from
    all); ``dropped (V,)``: detections dropped per view."""

    keep: np.ndarray
    judged: int
    unresolved: int
    dropped: np.ndarray


def agreeing_views(cameras: Sequence[Any], pixels: np.ndarray, confidence: np.ndarray,
                   gate_px: float, min_confidence: float) -> ViewAgreement:
    """The detections that agree across views (Pose2Sim's rule; module docstring):
    ``pixels (V, T, J, 2)`` of the same keypoints in V views on the same frames,
    ``confidence (V, T, J)``; detections below ``min_confidence`` are neither judged nor
    used to judge (and are kept: the observation's own threshold decides them)."""
    pixels = np.asarray(pixels, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    n_views = len(cameras)
    if pixels.shape[:1] != (n_views,) or pixels.shape[-1] != 2 or \
            confidence.shape != pixels.shape[:-1]:
        raise ValueError(f"pixels (V, T, J, 2) and confidence (V, T, J) of {n_views} "
                         f"view(s); got {pixels.shape} and {confidence.shape}")
    if n_views > MOST_VIEWS:
        raise ValueError(f"{n_views} views: at most {MOST_VIEWS} are checked for agreement")
    if not (np.isfinite(gate_px) and gate_px > 0):
        raise ValueError(f"gate_px must be a positive number, got {gate_px}")
    shape = pixels.shape[1:-1]
    flat = pixels.reshape(n_views, -1, 2)
    weight = confidence.reshape(n_views, -1)
    seen = (weight >= min_confidence) & (weight > 0) & np.isfinite(flat).all(axis=-1)
    count = seen.sum(axis=0)
    chosen = np.zeros(seen.shape, dtype=bool)
    unresolved = np.zeros(len(count), dtype=bool)
    for block in np.array_split(np.arange(len(count)), max(1, -(-len(count) // BLOCK))):
        chosen[:, block], unresolved[block] = _agree(cameras, flat[:, block],
                                                     weight[:, block], seen[:, block], gate_px)
    keep = ~seen | chosen | (count < 2)
    return ViewAgreement(keep.reshape((n_views,) + shape), int((count >= 2).sum()),
                         int(unresolved.sum()), (~keep).sum(axis=1))


def _agree(cameras: Sequence[Any], pixels: np.ndarray, weight: np.ndarray, seen: np.ndarray,
           gate_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose2Sim's rule on one block of keypoints ``pixels (V, P, 2)``: the views chosen
    for each ``(V, P)`` and the keypoints no two views agree on ``(P,)``. Each detection's
    ray is found once; every candidate set of views reuses its members' rays."""
    n_views, n_points = seen.shape
    origins, directions = view_rays(cameras, np.where(seen[..., None], pixels, 0.0))
    chosen = np.zeros(seen.shape, dtype=bool)
    open_ = seen.sum(axis=0) >= 2
    for size in range(n_views, 1, -1):
        best = np.full(n_points, np.inf)
        best_set = np.zeros(seen.shape, dtype=bool)
        for subset in itertools.combinations(range(n_views), size):
            members = list(subset)
            usable = np.flatnonzero(open_ & seen[members].all(axis=0))
            if not len(usable):
                continue
            error = _reprojection_error([cameras[v] for v in members],
                                        pixels[members][:, usable], weight[members][:, usable],
                                        (origins[members][:, usable],
                                         directions[members][:, usable]))
            better = error < best[usable]
            best[usable[better]] = error[better]
            best_set[:, usable[better]] = False
            best_set[np.ix_(members, usable[better])] = True
        accepted = open_ & (best <= gate_px)
        chosen[:, accepted] = best_set[:, accepted]
        open_ &= ~accepted
    return chosen, open_


def _reprojection_error(cameras: Sequence[Any], pixels: np.ndarray, weights: np.ndarray,
                        rays: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The mean distance (pixels) between each view's detection and the projection of the
    point triangulated from all of them (``rays``: the detections'); inf where they fix no
    point."""
    points = triangulate(cameras, pixels, weights, rays)
    fixed = np.isfinite(points).all(axis=-1)
    error = np.full(len(points), np.inf)
    if fixed.any():
        projected = np.stack([c.project(points[fixed]) for c in cameras])
        error[fixed] = np.linalg.norm(projected - pixels[:, fixed], axis=-1).mean(axis=0)
    return error
