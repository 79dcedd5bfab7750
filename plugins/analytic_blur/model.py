"""The blurred stick figure in closed form: responses, their Jacobian, and a CasADi form.

Each stick (a pair of marker indices) projected into the image is a line segment ``p0 -> p1``
(pixels) of edge strength ``s`` per unit length. Blurred by an isotropic Gaussian of standard
deviation ``sigma`` its edge map at a point ``q`` is the line integral of the Gaussian along
the segment. The 2-D Gaussian factorises along the segment (unit direction ``d``) and across
it (unit normal ``n``), so with ``w = q - p0``, ``a = d.w``, ``h = n.w``, length ``l`` and
``c = sqrt(2) sigma``::

    r(q) = s * g(h) * E(a, l)
    g(h) = exp(-h^2 / (2 sigma^2)) / (sqrt(2 pi) sigma)        across the stick
    E    = (erf(a / c) - erf((a - l) / c)) / 2                  along it

Closed form instead of drawing and blurring an image because the edge-sensor observation
needs ``f(x)`` of paper Eq. 7 at every solver step, with its exact derivative (numpy) or as
a CasADi expression (IPOPT); a rasterised image has neither.

Numerics, all so that short sticks (a bone seen end on) stay finite and accurate:

* ``E`` is evaluated from ``erfc`` (no cancellation in the tails, far along the stick's
  line), and by Gauss-Legendre quadrature of its integrand when the stick is shorter
  than ``_SHORT * c`` (there the difference of two close values cancels).
* The Jacobian needs ``E / l`` and ``(dE/da) / l``; both are computed without dividing by
  ``l`` where ``l`` is small (quadrature, and ``exprel``).
* A stick of exactly zero length has no direction; ``d = n = 0`` is used. Its response is 0
  (the point limit ``l * G(q - p0)``) and its Jacobian is 0, the average of the one-sided
  derivatives (``r`` grows like ``|p1 - p0|`` there, a cone, and is not differentiable).

Missing markers: a stick with a non-finite end (NaN marker) contributes nothing to the
responses and nothing to the Jacobian, so one lost marker removes its sticks instead of
poisoning every sensor.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numpy as np
from scipy import special

log = logging.getLogger(__name__)

SQRT_2PI = math.sqrt(2.0 * math.pi)
SQRT_PI = math.sqrt(math.pi)
# Sticks shorter than _SHORT * sqrt(2) sigma take E by quadrature: there the erf difference
# loses ~log10(1/_SHORT) digits more than the quadrature's error (6 nodes: < 1e-16 relative).
_SHORT = 0.05
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(6)
# Largest (frames x sticks x sensors) block evaluated at once: bounds memory for render(),
# whose "sensors" are every pixel.
_BLOCK = 1 << 20

Sticks = Sequence[tuple[int, int]]


def check_sticks(sticks: Sticks | np.ndarray, n_markers: int) -> np.ndarray:
    """``sticks`` as an int array ``(K, 2)``, after checking every index names a marker.

    Raises ValueError with the offending stick: an out-of-range index would otherwise wrap
    around (negative) or fail deep inside the vectorised code.
    """
    array = np.asarray(sticks)
    if array.size == 0:
        return np.zeros((0, 2), dtype=np.intp)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"sticks must be pairs of marker indices, got shape {array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.equal(np.mod(array, 1), 0)):
            raise ValueError("sticks must be pairs of integer marker indices")
    array = array.astype(np.intp)
    bad = np.flatnonzero(np.any((array < 0) | (array >= n_markers), axis=1))
    if len(bad):
        k = int(bad[0])
        raise ValueError(f"stick {k} {tuple(int(i) for i in array[k])} names a marker out of "
                         f"range: there are {n_markers} markers (indices 0..{n_markers - 1})")
    return array


def _check_inputs(pixels: np.ndarray, centres: np.ndarray, sigma: float,
                  strength: float) -> tuple[np.ndarray, np.ndarray]:
    pixels = np.asarray(pixels, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.float64)
    if pixels.ndim != 3 or pixels.shape[2] != 2:
        raise ValueError(f"pixels must be (frames, markers, 2), got shape {pixels.shape}")
    if centres.ndim != 2 or centres.shape[1] != 2:
        raise ValueError(f"sensor centres must be (sensors, 2), got shape {centres.shape}")
    if not np.all(np.isfinite(centres)):
        raise ValueError("sensor centres must be finite")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive number of pixels, got {sigma}")
    if not np.isfinite(strength):
        raise ValueError(f"strength must be finite, got {strength}")
    return pixels, centres


def _f(t: np.ndarray) -> np.ndarray:
    """The integrand of ``E`` in scaled coordinates: ``d/dt erf(t) / 2``."""
    return np.exp(-t * t) / SQRT_PI


def _half_erf_difference(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(erf(hi) - erf(lo)) / 2`` for ``lo <= hi``, from two ``erfc`` and no cancellation.

    Far from the stick along its direction both ``erf`` are near +-1 and their plain
    difference keeps no digits. Both below 0 is mirrored to both above, where
    ``erfc(lo) - erfc(hi)`` is exact to rounding; across 0 it is
    ``2 - erfc(hi) - erfc(-lo)``, a sum of positives.
    """
    mirror = hi <= 0
    lo, hi = np.where(mirror, -hi, lo), np.where(mirror, -lo, hi)
    across = lo < 0
    first = special.erfc(np.abs(lo))
    second = special.erfc(hi)
    return 0.5 * np.where(across, 2.0 - second - first, first - second)


@dataclass(frozen=True)
class _Geometry:
    """Per frame, stick (and sensor): what the closed form is written in."""

    valid: np.ndarray      # (T, K) both ends finite
    length: np.ndarray     # (T, K)
    d: np.ndarray          # (T, K, 2) unit direction (0 for a zero-length stick)
    n: np.ndarray          # (T, K, 2) unit normal, d turned +90 degrees
    a: np.ndarray          # (T, K, S) along-stick coordinate of the sensor from p0
    h: np.ndarray          # (T, K, S) across-stick coordinate


def _geometry(pixels: np.ndarray, sticks: np.ndarray, centres: np.ndarray) -> _Geometry:
    p0 = pixels[:, sticks[:, 0]]                                   # (T, K, 2)
    p1 = pixels[:, sticks[:, 1]]
    valid = np.all(np.isfinite(p0), axis=-1) & np.all(np.isfinite(p1), axis=-1)
    p0 = np.where(valid[..., None], p0, 0.0)
    p1 = np.where(valid[..., None], p1, 0.0)
    e = p1 - p0
    length = np.hypot(e[..., 0], e[..., 1])
    safe = np.where(length > 0, length, 1.0)
    d = np.where((length > 0)[..., None], e / safe[..., None], 0.0)
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    # a = d.(q - p0), h = n.(q - p0) as products with the centres: no (T, K, S, 2) array.
    a = d @ centres.T - np.sum(d * p0, axis=-1)[..., None]
    h = n @ centres.T - np.sum(n * p0, axis=-1)[..., None]
    return _Geometry(valid, length, d, n, a, h)


def _quadrature_over_l(a: np.ndarray, length: np.ndarray, c: float) -> np.ndarray:
    """``E / l`` by Gauss-Legendre over ``[(a - l) / c, a / c]``: the integral is
    ``(l / 2c) sum(w_i f(t_i))``, so ``E / l = sum(w_i f(t_i)) / (2 c)``, no division by
    the length."""
    mid = (a - 0.5 * length) / c
    half = 0.5 * length / c
    nodes = mid[..., None] + half[..., None] * _GL_NODES
    return (_f(nodes) @ _GL_WEIGHTS) / (2.0 * c)


def _along(a: np.ndarray, length: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """``(E, E / l)`` for ``a (T, K, S)`` and ``length (T, K, 1)``, accurate for every
    length, 0 included (``E / l -> f(a/c) / c``).

    Quadrature only for the (rare) short sticks: over every sensor it would cost six
    exponentials per value, most of the time of :func:`stick_responses`.
    """
    e = _half_erf_difference((a - length) / c, a / c)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_over_l = e / length
    short = np.nonzero(length[..., 0] < _SHORT * c)
    if len(short[0]):
        quad = _quadrature_over_l(a[short], length[short], c)
        e[short] = length[short] * quad
        e_over_l[short] = quad
    return e, e_over_l


def _along_derivatives(a: np.ndarray, length: np.ndarray,
                       c: float) -> tuple[np.ndarray, np.ndarray]:
    """``(dE/da / l, dE/dl)``.

    ``dE/da = (f(a/c) - f((a-l)/c)) / c`` cancels for short sticks; with
    ``x = l (2a - l) / c^2``, ``f((a-l)/c) = f(a/c) e^x``, so
    ``dE/da / l = -f(a/c) (2a - l) exprel(x) / c^3``, used while ``|x| < 1`` (beyond, the
    direct difference keeps its digits and ``e^x`` could overflow).
    """
    fa = _f(a / c)
    fb = _f((a - length) / c)
    x = length * (2.0 * a - length) / (c * c)
    small = np.abs(x) < 1.0
    stable = -fa * (2.0 * a - length) * special.exprel(np.where(small, x, 0.0)) / c ** 3
    with np.errstate(divide="ignore", invalid="ignore"):
        direct = (fa - fb) / (c * length)
    return np.where(small, stable, direct), fb / c


def _frame_blocks(n_frames: int, per_frame: int) -> Iterator[slice]:
    """Frame ranges whose (frames x sticks x sensors) arrays stay under ``_BLOCK``."""
    step = max(1, _BLOCK // max(per_frame, 1))
    if step < n_frames:
        log.debug("%d frames in blocks of %d (%d values per frame)", n_frames, step,
                  per_frame)
    for start in range(0, n_frames, step):
        yield slice(start, min(start + step, n_frames))


def _responses_block(pixels: np.ndarray, sticks: np.ndarray, centres: np.ndarray,
                     sigma: float, strength: float) -> np.ndarray:
    geo = _geometry(pixels, sticks, centres)
    c = math.sqrt(2.0) * sigma
    e, _ = _along(geo.a, geo.length[..., None], c)
    g = np.exp(-geo.h ** 2 / (2.0 * sigma ** 2)) / (SQRT_2PI * sigma)
    per_stick = np.where(geo.valid[..., None], strength * g * e, 0.0)
    return per_stick.sum(axis=1)


def stick_responses(pixels: np.ndarray, sticks: Sticks | np.ndarray, centres: np.ndarray,
                    sigma: float, strength: float = 1.0) -> np.ndarray:
    """Blurred edge map of the sticks at each centre: ``(T, S)``.

    ``pixels (T, M, 2)`` marker pixel coordinates (column, row) per frame, ``sticks`` pairs
    of marker indices, ``centres (S, 2)`` where to sample, ``sigma`` the blur (pixels),
    ``strength`` the edge strength per pixel of stick. Sticks with a non-finite end
    contribute nothing.
    """
    pixels, centres = _check_inputs(pixels, centres, sigma, strength)
    sticks = check_sticks(sticks, pixels.shape[1])
    out = np.zeros((pixels.shape[0], len(centres)))
    if not len(sticks):
        return out
    for block in _frame_blocks(len(pixels), len(sticks) * len(centres)):
        out[block] = _responses_block(pixels[block], sticks, centres, sigma, strength)
    return out


def _jacobian_block(pixels: np.ndarray, sticks: np.ndarray, centres: np.ndarray,
                    sigma: float, strength: float) -> tuple[np.ndarray, np.ndarray]:
    """``(r, d r / d pixels)`` for a block of frames; see the module docstring for the form.
    The responses come along for free: the derivatives need every term they are made of.

    With ``e = p1 - p0`` and ``w = q - p0``: ``da/de = h n / l``, ``dh/de = -a n / l``,
    ``dl/de = d``, ``da/dw = d``, ``dh/dw = n``, hence ::

        dr/de = s g [ (E_a / l) h n + (h a / sigma^2) (E / l) n + E_l d ]
        dr/dw = s g [ E_a d - (h / sigma^2) E n ]
        dr/dp1 = dr/de,   dr/dp0 = -dr/de - dr/dw
    """
    geo = _geometry(pixels, sticks, centres)
    c = math.sqrt(2.0) * sigma
    length = geo.length[..., None]
    e, e_over_l = _along(geo.a, length, c)
    ea_over_l, el = _along_derivatives(geo.a, length, c)
    g = np.exp(-geo.h ** 2 / (2.0 * sigma ** 2)) / (SQRT_2PI * sigma)
    sg = np.where(geo.valid[..., None], strength * g, 0.0)          # (T, K, S)
    h, a, var = geo.h, geo.a, sigma ** 2
    # dr/de = de_n n + de_d d and dr/dw = dw_n n + dw_d d: scalars per (frame, stick,
    # sensor) times the stick's two unit vectors.
    de_n = sg * h * (ea_over_l + a / var * e_over_l)
    de_d = sg * el
    dw_n = -sg * h / var * e
    dw_d = sg * length * ea_over_l
    # Per pixel component (broadcasting a trailing axis of 2 is several times slower).
    per_end = np.empty((len(pixels), 2, 2 * len(sticks), len(centres)))
    for comp in range(2):
        n, d = geo.n[..., comp, None], geo.d[..., comp, None]      # (T, K, 1)
        de = de_n * n + de_d * d
        per_end[:, comp, len(sticks):] = de
        per_end[:, comp, :len(sticks)] = -de - dw_n * n - dw_d * d
    responses = np.where(geo.valid[..., None], sg * e, 0.0).sum(axis=1)
    return responses, _scatter(per_end, sticks, pixels.shape[1])


def _scatter(per_end: np.ndarray, sticks: np.ndarray, n_markers: int) -> np.ndarray:
    """Derivatives by stick end ``(T, 2, 2K, S)`` (pixel component; all starts, then all
    ends; sensor) summed onto their markers as ``(T, S, M, 2)``: one product with the
    incidence matrix instead of a scatter loop."""
    incidence = np.zeros((n_markers, 2 * len(sticks)))
    incidence[np.concatenate([sticks[:, 0], sticks[:, 1]]), np.arange(2 * len(sticks))] = 1
    return (incidence @ per_end).transpose(0, 3, 2, 1)


def stick_responses_jacobian(pixels: np.ndarray, sticks: Sticks | np.ndarray,
                             centres: np.ndarray, sigma: float,
                             strength: float = 1.0) -> np.ndarray:
    """``d stick_responses / d pixels``: ``(T, S, M, 2)``, analytic.

    Zero for markers of no stick and for sticks with a non-finite end; zero-length sticks
    get the symmetric (zero) derivative, see the module docstring.
    """
    return stick_responses_and_jacobian(pixels, sticks, centres, sigma, strength)[1]


def stick_responses_and_jacobian(pixels: np.ndarray, sticks: Sticks | np.ndarray,
                                 centres: np.ndarray, sigma: float, strength: float = 1.0
                                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`stick_responses` and :func:`stick_responses_jacobian` in one pass over the
    geometry, for a solver that needs both at the same point."""
    pixels, centres = _check_inputs(pixels, centres, sigma, strength)
    sticks = check_sticks(sticks, pixels.shape[1])
    responses = np.zeros((pixels.shape[0], len(centres)))
    jacobian = np.zeros((pixels.shape[0], len(centres), pixels.shape[1], 2))
    if not len(sticks):
        return responses, jacobian
    for block in _frame_blocks(len(pixels), len(sticks) * len(centres)):
        responses[block], jacobian[block] = _jacobian_block(pixels[block], sticks, centres,
                                                            sigma, strength)
    return responses, jacobian


def _casadi_points(pixels: Any) -> list[tuple[Any, Any]]:
    """``(u, v)`` per marker of a CasADi ``(M * 2, 1)`` (u, v per marker), ``(1, M * 2)`` or
    ``(M, 2)`` expression."""
    rows, cols = pixels.shape
    if cols == 2 and rows != 1:
        return [(pixels[j, 0], pixels[j, 1]) for j in range(rows)]
    if 1 in (rows, cols) and (rows * cols) % 2 == 0:
        return [(pixels[2 * j], pixels[2 * j + 1]) for j in range(rows * cols // 2)]
    raise ValueError(f"CasADi pixels must be (M*2, 1) or (M, 2), got {pixels.shape}")


def _casadi_stick(casadi: Any, start: tuple[Any, Any], end: tuple[Any, Any], qu: Any,
                  qv: Any, sigma: float) -> Any:
    """One stick's ``g(h) E(a, l)`` at every sensor, smooth at zero length: the square root
    and the division only see a positive length (``if_else``), so its derivatives stay
    finite there (``d = 0`` as in the numpy form)."""
    eu, ev = end[0] - start[0], end[1] - start[1]
    l2 = eu * eu + ev * ev
    positive = l2 > 0
    safe = casadi.sqrt(casadi.if_else(positive, l2, 1.0))
    length = casadi.if_else(positive, safe, 0.0)
    du = casadi.if_else(positive, eu / safe, 0.0)
    dv = casadi.if_else(positive, ev / safe, 0.0)
    wu, wv = qu - start[0], qv - start[1]
    a = du * wu + dv * wv
    h = du * wv - dv * wu
    c = math.sqrt(2.0) * sigma
    along = 0.5 * (casadi.erf(a / c) - casadi.erf((a - length) / c))
    return casadi.exp(-h * h / (2.0 * sigma ** 2)) / (SQRT_2PI * sigma) * along


def stick_responses_casadi(pixels: Any, sticks: Sticks | np.ndarray, centres: np.ndarray,
                           sigma: float, strength: float = 1.0) -> Any:
    """:func:`stick_responses` of one frame as a CasADi expression ``(S, 1)``.

    ``pixels``: SX or MX, ``(M * 2, 1)`` ordered (u, v) per marker, or ``(M, 2)``. The
    symbolic markers are assumed finite (missing markers are a numeric matter). Equal to the
    numpy form to rounding; for sticks much shorter than ``sigma`` the plain ``erf``
    difference cancels, costing absolute accuracy ~1e-16 / sigma only.
    """
    import casadi

    centres = np.asarray(centres, dtype=np.float64)
    if centres.ndim != 2 or centres.shape[1] != 2:
        raise ValueError(f"sensor centres must be (sensors, 2), got shape {centres.shape}")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive number of pixels, got {sigma}")
    points = _casadi_points(pixels)
    sticks = check_sticks(sticks, len(points))
    qu, qv = casadi.DM(centres[:, 0]), casadi.DM(centres[:, 1])
    total = casadi.DM.zeros(len(centres), 1)
    for i, j in sticks:
        total = total + _casadi_stick(casadi, points[i], points[j], qu, qv, sigma)
    return strength * total
