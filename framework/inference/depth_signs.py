"""Each bone's depth sign, chosen over a whole sequence.

One view fixes every bone's image-plane part; with the bone's length known, its depth part
is known up to a sign, ``d = s * sqrt(L^2 - |v_image|^2)`` (Taylor's reconstruction). The
signs are what a single view leaves open, and a segment-by-segment solve chooses them alone.
Here they are chosen jointly, for every bone on every frame of a sequence, as the minimum
of one energy (in nats) over the sign field ``s (T, B)``:

- a Gaussian over a frame's bone vectors (:class:`BoneVectorGaussian`, learnt from the
  training frames turned about the vertical, so it knows that the two hips point apart and
  which way a knee bends relative to the hips, whatever the figure's heading): for fixed
  image-plane parts it is a quadratic in the signs, an Ising model of the frame's bones;
- a bone's depth does not jump between frames: ``(s_t m_t - s_{t-1} m_{t-1})^2 / 2
  sigma_b^2`` with ``sigma_b`` the training frames' step of that bone, so a sign flips
  only where the bone passes through the image plane (``m`` near 0);
- optionally, the solver's own estimate of each depth difference, ``(s m - mu)^2 /
  2 sigma_hint^2``;
- the hinges (knees, elbows, found by marker name): the training frames bend each one way
  in a share ``p`` of frames (the sign of ``((a - j) x (b - j)) . r``, ``r`` the hips' or
  shoulders' axis), so a frame that bends it the other way costs ``log(p / (1 - p))``
  nats: the log-odds of that Bernoulli, no free weight.

The minimum is found by block coordinate descent: each bone's signs over the whole
sequence are the exact minimum of a chain (Viterbi) given the other bones', sweeping
until nothing changes, from two starts (the estimate's signs, and each frame's exact
minimum by enumeration when the bones are few enough); the lower is kept. How sure the
choice is: for every bone and frame the min-marginal gap (forward-backward min-sum on the
final chains), the energy the best field with that one sign changed costs more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayesmotion.data.bones import stick_tree
from bayesmotion.inference.kinematic_constraints import learn_hinges
from bayesmotion.segments.cutting import rotation_about_vertical

#: Each frame's signs are enumerated exactly (2^B fields) up to this many bones, and while
#: the sequence's frames times 2^B stay within MAX_ENUMERATED_FIELDS (a long clip then
#: starts from the estimate's signs alone: the enumeration's time grows as T 2^B B).
MAX_ENUMERATED_BONES = 18
MAX_ENUMERATED_FIELDS = 2 ** 26
#: The enumeration's frames are taken so many energies (float64) at a time (16 MiB).
FRAME_BLOCK_VALUES = 2 ** 21
#: A bone whose depth part is below this fraction of its length has no sign worth counting.
SIGNIFICANT_DEPTH = 0.1
#: A hinge's training share is held within [1/2, this] before its log-odds is taken: a hinge
#: never seen bent the other way costs at most log(199), 5.3 nats, not infinitely many.
MAX_HINGE_SHARE = 0.995


@dataclass(frozen=True)
class HingeSide:
    """Which way one hinge bends in the training frames, in bone terms.

    ``paths``: the three differences ``a - j``, ``b - j`` and ``r`` as lists of
    ``(bone, +-1)`` (each a sum of bone vectors along the figure's tree); ``sign``: the
    training majority of ``((a - j) x (b - j)) . r``; ``cost``: the nats a frame bent the
    other way costs, ``log(p / (1 - p))`` for the training share ``p``.
    """

    name: str
    paths: tuple[tuple[tuple[int, float], ...], ...]
    sign: float
    cost: float

    @property
    def bones(self) -> frozenset[int]:
        return frozenset(bone for path in self.paths for bone, _ in path)

    def values(self, image_vectors: np.ndarray, signed_depth: np.ndarray,
               view: np.ndarray) -> np.ndarray:
        """``((a - j) x (b - j)) . r`` per frame for bone vectors ``v + s m n``."""
        bones = image_vectors + signed_depth[..., None] * view
        a, b, r = (sum(sense * bones[:, bone] for bone, sense in path) for path in self.paths)
        return np.einsum("ti,ti->t", np.cross(a, b), r)

    def penalty(self, image_vectors: np.ndarray, signed_depth: np.ndarray,
                view: np.ndarray) -> np.ndarray:
        """``(T,)``: ``cost`` where the frame bends the hinge the other way, else 0."""
        bent = self.values(image_vectors, signed_depth, view) * self.sign < 0
        return np.where(bent, self.cost, 0.0)


def _tree_path(sticks: tuple[tuple[int, int], ...], start: int, end: int
               ) -> tuple[tuple[int, float], ...] | None:
    """``x_end - x_start`` as ``(stick, +-1)`` along the sticks' tree, or None when the
    two markers are not joined."""
    neighbours: dict[int, list[tuple[int, int, float]]] = {}
    for index, (a, b) in enumerate(sticks):
        neighbours.setdefault(a, []).append((b, index, 1.0))    # x_b - x_a = +bone
        neighbours.setdefault(b, []).append((a, index, -1.0))
    came: dict[int, tuple[int, int, float] | None] = {start: None}
    queue = [start]
    while queue:
        node = queue.pop(0)
        for other, index, sense in neighbours.get(node, []):
            if other not in came:
                came[other] = (node, index, sense)
                queue.append(other)
    if end not in came:
        return None
    path = []
    node = end
    while came[node] is not None:
        previous, index, sense = came[node]
        path.append((index, sense))
        node = previous
    return tuple(reversed(path))


def learn_hinge_sides(frames: np.ndarray, names: tuple[str, ...],
                      sticks: tuple[tuple[int, int], ...]) -> tuple[HingeSide, ...]:
    """The figure's hinges (:func:`~bayesmotion.inference.kinematic_constraints.learn_hinges`
    by marker name) from training frames ``(F, M, 3)``, as bone paths with their cost."""
    sides = []
    for hinge in learn_hinges(frames, names, {}):
        ends = ((hinge.joint, hinge.proximal), (hinge.joint, hinge.distal), hinge.reference[::-1])
        paths = tuple(_tree_path(sticks, start, end) for start, end in ends)
        if any(path is None or not path for path in paths):
            continue
        share = min(max(hinge.consistency, 0.5), MAX_HINGE_SHARE)
        sides.append(HingeSide(hinge.name, paths, float(hinge.sign),
                               float(np.log(share / (1.0 - share)))))
    return tuple(sides)


@dataclass(frozen=True)
class BoneVectorGaussian:
    """A Gaussian over one frame's bone vectors ``(B, 3)`` flattened, with each bone's
    length and frame-to-frame step.

    ``mean (3B,)``, ``precision (3B, 3B)``, ``lengths (B,)`` (median over the training
    frames), ``step_std (B,)`` (the standard deviation of a bone vector's component
    between consecutive frames, pooled over its three axes), ``hinges`` (which way each of
    the figure's hinges bends, :class:`HingeSide`; empty without marker names).
    """

    mean: np.ndarray
    precision: np.ndarray
    lengths: np.ndarray
    step_std: np.ndarray
    hinges: tuple[HingeSide, ...] = ()

    @classmethod
    def fit(cls, tracks: list[np.ndarray], sticks: tuple[tuple[int, int], ...],
            n_azimuths: int, marker_names: tuple[str, ...] | None = None
            ) -> "BoneVectorGaussian":
        """Learn from training tracks ``(T, M, 3)`` turned to ``n_azimuths`` headings about
        the vertical (evenly spaced): frames missing a marker are left out. With the
        markers' names, the hinges found by name are learnt too."""
        parent, child = np.array(sticks, dtype=np.int64).T
        vectors, steps = [], []
        for track in tracks:
            bones = track[:, child] - track[:, parent]                        # (T, B, 3)
            whole = np.isfinite(bones).all(axis=(1, 2))
            vectors.append(bones[whole])
            step = np.diff(bones, axis=0)
            steps.append(step[np.isfinite(step).all(axis=(1, 2))])
        frames = np.concatenate(vectors)
        if len(frames) < 2:
            raise ValueError("the training tracks hold fewer than 2 frames with every marker")
        angles = np.arange(n_azimuths) * 360.0 / n_azimuths
        turned = np.concatenate([frames @ rotation_about_vertical(a).T for a in angles])
        flat = turned.reshape(len(turned), -1)
        covariance = np.cov(flat, rowvar=False)
        # A ridge of a millionth of the mean variance: the hips' vectors are often exact
        # opposites, which leaves the covariance singular.
        covariance += np.eye(len(covariance)) * 1e-6 * np.trace(covariance) / len(covariance)
        step_frames = np.concatenate(steps) if steps else np.zeros((0,) + frames.shape[1:])
        step_std = (np.sqrt(np.mean(step_frames ** 2, axis=(0, 2))) if len(step_frames)
                    else np.full(frames.shape[1], np.inf))
        lengths = np.median(np.linalg.norm(frames, axis=-1), axis=0)
        hinges = ()
        if marker_names is not None:
            whole = [t[np.isfinite(t).all(axis=(1, 2))] for t in tracks]
            hinges = learn_hinge_sides(np.concatenate(whole), tuple(marker_names), sticks)
        return cls(flat.mean(axis=0), np.linalg.inv(covariance), lengths,
                   np.maximum(step_std, 1e-6 * np.maximum(lengths, 1e-9)), hinges)

    @property
    def n_bones(self) -> int:
        return len(self.lengths)


@dataclass(frozen=True)
class SignChoice:
    """The chosen sign field and how sure it is.

    ``signs (T, B)`` of +-1 (along the line of sight), ``depth (T, B)`` (each bone's
    depth part's size, :func:`depth_lengths`), ``energy`` (nats), ``gaps (T, B)``
    (min-marginal gaps: how many nats the best field with that one sign changed costs
    more; 0 where the sign does not matter), ``starts`` (each start's final energy).
    """

    signs: np.ndarray
    depth: np.ndarray
    energy: float
    gaps: np.ndarray
    starts: dict[str, float]


def depth_lengths(image_vectors: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``sqrt(L^2 - |v|^2)`` per frame and bone, 0 where the image part is longer than the
    bone (noise)."""
    return np.sqrt(np.maximum(lengths ** 2 - np.sum(image_vectors ** 2, axis=-1), 0.0))


def _frame_terms(image_vectors: np.ndarray, depth: np.ndarray, view: np.ndarray,
                 model: BoneVectorGaussian) -> tuple[np.ndarray, np.ndarray]:
    """The pose energy as ``sum_a s_a h_a + sum_{a != b} s_a s_b J_ab / 2`` per frame:
    ``h (T, B)``, ``J (T, B, B)`` with a zero diagonal (``s_a^2 = 1`` is a constant)."""
    n_bones = depth.shape[1]
    precision = model.precision.reshape(n_bones, 3, n_bones, 3)
    # Only the precision's view-direction rows enter: n^T Lambda_ab (3-vectors, (B, B, 3)).
    along_view = np.einsum("i,aibj->abj", view, precision)
    offset = image_vectors - model.mean.reshape(n_bones, 3)
    linear = depth * np.einsum("abj,tbj->ta", along_view, offset)
    coupling = depth[:, :, None] * depth[:, None, :] * (along_view @ view)[None]
    coupling[:, np.arange(n_bones), np.arange(n_bones)] = 0.0
    return linear, coupling


@dataclass(frozen=True)
class _Hinges:
    """The hinge terms of one sequence: its sides and what their values are made of."""

    sides: tuple[HingeSide, ...]
    image_vectors: np.ndarray
    view: np.ndarray

    def penalty(self, signs: np.ndarray, depth: np.ndarray) -> float:
        return float(sum(side.penalty(self.image_vectors, signs * depth, self.view).sum()
                         for side in self.sides))

    def local(self, bone: int, signs: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """``(T,)``: half the cost of bone ``bone`` at +1 less at -1, the others as they
        are: the hinges' part of the coefficient of its sign in the chain."""
        out = np.zeros(len(signs))
        for side in self.sides:
            if bone not in side.bones:
                continue
            trial = signs.copy()
            cost = []
            for state in (1.0, -1.0):
                trial[:, bone] = state
                cost.append(side.penalty(self.image_vectors, trial * depth, self.view))
            out += 0.5 * (cost[0] - cost[1])
        return out


def _field_energy(signs: np.ndarray, linear: np.ndarray, coupling: np.ndarray,
                  depth: np.ndarray, step_std: np.ndarray,
                  hinges: _Hinges | None = None) -> float:
    pose = np.sum(signs * linear) + 0.5 * np.einsum("ta,tab,tb->", signs, coupling, signs)
    moved = np.diff(signs * depth, axis=0)
    bent = 0.0 if hinges is None else hinges.penalty(signs, depth)
    return float(pose + 0.5 * np.sum((moved / step_std) ** 2) + bent)


def _chain(local: np.ndarray, depth: np.ndarray, step_std: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """One bone's exact best signs over the frames, ``local (T,)`` being the coefficient of
    its sign on each frame; returns the signs and the min-marginal gaps."""
    n_frames = len(local)
    states = np.array([1.0, -1.0])
    unary = states[None, :] * local[:, None]                              # (T, 2)
    pair = [(states[None, :] * depth[t] - states[:, None] * depth[t - 1]) ** 2
            / (2 * step_std ** 2) for t in range(1, n_frames)]            # prev x current
    forward = np.zeros((n_frames, 2))
    forward[0] = unary[0]
    back = np.zeros((n_frames, 2), dtype=np.int64)
    for t in range(1, n_frames):
        total = forward[t - 1][:, None] + pair[t - 1]
        back[t] = total.argmin(axis=0)
        forward[t] = total.min(axis=0) + unary[t]
    backward = np.zeros((n_frames, 2))
    for t in range(n_frames - 2, -1, -1):
        backward[t] = (pair[t] + (backward[t + 1] + unary[t + 1])[None, :]).min(axis=1)
    chosen = np.zeros(n_frames, dtype=np.int64)
    chosen[-1] = int(forward[-1].argmin())
    for t in range(n_frames - 1, 0, -1):
        chosen[t - 1] = back[t, chosen[t]]
    marginal = forward + backward                                         # (T, 2)
    best = marginal[np.arange(n_frames), chosen]
    return states[chosen], marginal[np.arange(n_frames), 1 - chosen] - best


def _descend(signs: np.ndarray, linear: np.ndarray, coupling: np.ndarray,
             depth: np.ndarray, step_std: np.ndarray, max_sweeps: int,
             hinges: _Hinges | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Block coordinate descent from ``signs``: each bone's chain exactly, given the
    others, until a sweep changes nothing; returns the signs and the last gaps."""
    signs = signs.copy()
    gaps = np.zeros_like(signs)
    for _ in range(max_sweeps):
        changed = False
        for bone in range(signs.shape[1]):
            local = linear[:, bone] + np.einsum("tc,tc->t", coupling[:, bone], signs)
            if hinges is not None:
                local = local + hinges.local(bone, signs, depth)
            new, gaps[:, bone] = _chain(local, depth[:, bone], float(step_std[bone]))
            changed |= bool(np.any(new != signs[:, bone]))
            signs[:, bone] = new
        if not changed:
            break
    return signs, gaps


def sign_fields(index: np.ndarray, n_bones: int) -> np.ndarray:
    """``(len(index), B)``: the fields of ``B`` signs numbered ``index`` in the order of
    enumeration (bone 0 the most significant, +1 before -1: field 0 is all +1)."""
    return 1.0 - 2.0 * ((np.asarray(index)[:, None] >> np.arange(n_bones - 1, -1, -1)) & 1)


def frame_minima(linear: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    """Each frame's exact best signs, ignoring time: every one of the 2^B fields.

    Meet in the middle: with the bones split in two halves ``a`` and ``b``, a field's
    energy is ``E_a(a) + E_b(b) + a^T J_ab b`` (``J`` symmetrised), so a frame's ``2^B``
    energies are the two halves' ``2^(B/2)`` own energies added to one product of
    ``2^(B/2) x B/2`` by ``B/2 x 2^(B/2)`` matrices: ``2^B B`` operations instead of
    ``2^B B^2``. Frames are taken ``FRAME_BLOCK_VALUES / 2^B`` at a time (16 MiB of
    energies); a tie goes to the field enumerated first (all +1 is the first).
    """
    n_frames, n_bones = linear.shape
    symmetric = 0.5 * (coupling + np.swapaxes(coupling, 1, 2))
    half = n_bones // 2
    head = sign_fields(np.arange(2 ** half), half)                        # (2^h, h)
    tail = sign_fields(np.arange(2 ** (n_bones - half)), n_bones - half)  # (2^l, l)
    a, b = slice(0, half), slice(half, n_bones)
    chosen = np.zeros(n_frames, dtype=np.int64)
    block = max(1, FRAME_BLOCK_VALUES // 2 ** n_bones)
    for start in range(0, n_frames, block):
        t = slice(start, start + block)
        own_head = (linear[t, a] @ head.T
                    + 0.5 * np.einsum("fi,tij,fj->tf", head, symmetric[t, a, a], head))
        own_tail = (linear[t, b] @ tail.T
                    + 0.5 * np.einsum("fi,tij,fj->tf", tail, symmetric[t, b, b], tail))
        cross = np.einsum("fi,tij->tfj", head, symmetric[t, a, b]) @ tail.T   # (T, 2^h, 2^l)
        cross += own_head[:, :, None]
        cross += own_tail[:, None, :]
        chosen[t] = cross.reshape(len(own_head), -1).argmin(axis=1)
    return sign_fields(chosen, n_bones)


def choose_signs(image_vectors: np.ndarray, view: np.ndarray, model: BoneVectorGaussian,
                 hint: np.ndarray | None = None, hint_std: float | None = None,
                 max_sweeps: int = 50) -> SignChoice:
    """The sign field of least energy for bones whose image-plane parts are
    ``image_vectors (T, B, 3)`` (orthogonal to the unit ``view``).

    ``hint (T, B)``: an estimate of each bone's depth part (the solver's), trusted to
    ``hint_std`` metres; None leaves it out (and starts from all signs +1).
    """
    depth = depth_lengths(image_vectors, model.lengths)
    linear, coupling = _frame_terms(image_vectors, depth, view, model)
    starts = {}
    if hint is not None:
        linear = linear - depth * hint / hint_std ** 2
        starts["estimate"] = np.where(hint < 0, -1.0, 1.0)
    else:
        starts["plus"] = np.ones_like(depth)
    if (model.n_bones <= MAX_ENUMERATED_BONES
            and len(depth) * 2 ** model.n_bones <= MAX_ENUMERATED_FIELDS):
        starts["frames"] = frame_minima(linear, coupling)
    hinges = _Hinges(model.hinges, image_vectors, view) if model.hinges else None
    results = {name: _descend(start, linear, coupling, depth, model.step_std, max_sweeps,
                              hinges)
               for name, start in starts.items()}
    energies = {name: _field_energy(signs, linear, coupling, depth, model.step_std, hinges)
                for name, (signs, _) in results.items()}
    best = min(energies, key=energies.get)
    signs, gaps = results[best]
    return SignChoice(signs, depth, energies[best], gaps, energies)


def rebuild(image_markers: np.ndarray, signs: np.ndarray, depth: np.ndarray,
            sticks: tuple[tuple[int, int], ...], view: np.ndarray,
            root_depth: np.ndarray) -> np.ndarray:
    """The track ``(T, M, 3)`` with every bone at its length: each child its parent plus
    the bone's image part and ``sign * depth`` along ``view``; the roots (and markers on
    no stick) at their image-plane place and ``root_depth (M,)`` along ``view``, constant
    over the frames: one view cannot see the figure move along its line of sight."""
    flat = image_markers - (image_markers @ view)[..., None] * view
    out = flat + root_depth[None, :, None] * view
    for parent, child, index in stick_tree(sticks, image_markers.shape[1]):
        image_part = flat[:, child] - flat[:, parent]
        out[:, child] = out[:, parent] + image_part + (signs[:, index] * depth[:, index]
                                                       )[:, None] * view
    return out


def sign_agreement(signs: np.ndarray, truth_depth: np.ndarray, lengths: np.ndarray
                   ) -> tuple[int, int]:
    """How many of the bone-frames whose true depth part exceeds ``SIGNIFICANT_DEPTH`` of
    the bone's length have the true sign: ``(agreeing, counted)``."""
    counted = np.isfinite(truth_depth) & (np.abs(np.nan_to_num(truth_depth))
                                          > SIGNIFICANT_DEPTH * lengths)
    agreeing = counted & (np.sign(np.nan_to_num(truth_depth)) == signs)
    return int(agreeing.sum()), int(counted.sum())
