"""Figures in the style of Leventon & Freeman (1998).

The paper shows motion as a "stroboscopic" display: an animated sequence temporally
subsampled and spatially offset, markers as circles joined by lines into a stick person, the
frames side by side. This module draws those displays (Figs. 1, 4, 5, 6) and the
line/bar plots of the analysis (Fig. 3, the PCA spectrum, MPJPE per estimator).

Design choices, and why:

* Only matplotlib's object-oriented API (:class:`~matplotlib.figure.Figure` with the Agg
  canvas), never ``pyplot``: no display or backend selection is needed, nothing global is
  touched, and figures are freed as soon as they go out of scope, so a sweep that writes
  thousands of figures neither leaks nor fights other code over the current figure.
* Every save is atomic (temporary file in the destination folder, then :func:`os.replace`),
  so a crash mid-render never leaves a half-written PNG that a later report would embed.
* Markers follow the project's conventions: ``(T, M, 3)`` metres, x right, y depth away from
  the camera, z up. A camera at azimuth ``a`` about the vertical looks along
  ``(-sin a, cos a, 0)``; its image right axis is ``(cos a, sin a, 0)`` and its up axis is z.
  Two-dimensional frames ``(T, M, 2)`` are (image right, image up) in the same units, as
  :func:`view_project` returns them.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from bayesmotion.outputs.atomic import atomic_write

__all__ = [
    "view_project",
    "draw_stick_figures",
    "plot_spectrum",
    "plot_variance_reduction",
    "plot_prior_draws",
    "plot_reconstructions",
    "plot_modes",
    "plot_mpjpe",
]

logger = logging.getLogger(__name__)

Sticks = Sequence[tuple[int, int]]

DPI = 150                 # legible when the PNG is viewed at its natural size
_ROW_HEIGHT_IN = 1.9      # height of one stroboscopic row, before the title
_MIN_WIDTH_IN = 6.0
_MAX_WIDTH_IN = 16.0      # 2400 px at 150 dpi: still opens comfortably in a report
_SPACING_FACTOR = 0.6     # default offset, as a fraction of the widest frame
_MAX_STROBE_FRAMES = 20   # longer rows are subsampled, or each person gets too small to read


# --------------------------------------------------------------------------- projection


def view_project(frames: np.ndarray, view_azimuth_deg: float) -> np.ndarray:
    """Orthographic projection of 3-D points onto the image plane of a camera at an azimuth.

    ``(..., 3) -> (..., 2)``: image x is the dot product with ``(cos a, sin a, 0)``, image y
    is z. Azimuth 0 is the project's observing camera (looking along +y), so it gives
    ``(x, z)``; azimuth 90 gives ``(y, z)``. Drawing from a non-zero azimuth is what shows the
    depth a reconstruction recovered, which the observing view cannot. NaN stays NaN.
    """
    pts = np.asarray(frames, dtype=np.float64)
    if pts.ndim < 1 or pts.shape[-1] != 3:
        raise ValueError(f"view_project: expected points of shape (..., 3), got {pts.shape}")
    a = np.deg2rad(float(view_azimuth_deg))
    right = pts[..., 0] * np.cos(a) + pts[..., 1] * np.sin(a)
    return np.stack([right, pts[..., 2]], axis=-1)


def _as_image_frames(frames: np.ndarray, view_azimuth_deg: float, what: str) -> np.ndarray:
    """``(T, M, 3)`` -> projected ``(T, M, 2)``; ``(T, M, 2)`` is taken as already an image."""
    arr = np.asarray(frames, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] not in (2, 3):
        raise ValueError(f"{what}: frames must be (T, M, 3) or (T, M, 2), got {arr.shape}")
    return view_project(arr, view_azimuth_deg) if arr.shape[2] == 3 else arr


def _check_sticks(sticks: Sticks, n_markers: int, what: str) -> np.ndarray:
    """Sticks as an ``(S, 2)`` int array, rejecting indices that name no marker."""
    arr = np.asarray(list(sticks), dtype=np.int64).reshape(-1, 2)
    if arr.size and (arr.min() < 0 or arr.max() >= n_markers):
        bad = arr[(arr < 0).any(axis=1) | (arr >= n_markers).any(axis=1)][0]
        raise ValueError(f"{what}: stick {tuple(int(v) for v in bad)} names a marker outside "
                         f"0..{n_markers - 1}")
    return arr


def _default_spacing(img: np.ndarray) -> float:
    """0.6 x the widest frame, so neighbours overlap a little, as in the paper's figures.

    A figure seen edge-on can be very narrow; its height keeps the spacing from collapsing.
    """
    finite = np.isfinite(img).all(axis=-1)
    widths, heights = [], []
    for frame, ok in zip(img, finite):
        if ok.any():
            p = frame[ok]
            widths.append(np.ptp(p[:, 0]))
            heights.append(np.ptp(p[:, 1]))
    if not widths:
        return 1.0
    extent = max(max(widths), 0.35 * max(heights))
    return _SPACING_FACTOR * extent if extent > 0 else 1.0


# --------------------------------------------------------------------------- drawing


def draw_stick_figures(ax: Axes, frames: np.ndarray, sticks: Sticks, *,
                       view_azimuth_deg: float = 0.0, spacing: float | None = None,
                       every: int = 1, color: str = "k", label: str | None = None) -> float:
    """Draw a sequence stroboscopically on ``ax``: stick people side by side.

    Every ``every``-th frame is drawn, the i-th drawn one shifted right by ``i * spacing``
    (default: 0.6 x the widest drawn frame, or 0.21 x the tallest if that is more, so an
    edge-on figure still gets room), with hollow circles at the markers and lines for
    the sticks. ``(T, M, 3)`` frames are projected from ``view_azimuth_deg``; ``(T, M, 2)``
    frames are drawn as they are. Non-finite markers, and the sticks touching them, are
    skipped, so partly tracked data draws what it has. The axes get equal aspect, no ticks,
    and a ground line at height 0 when that is within the drawn range.

    Returns the spacing used, so a second sequence can be overlaid in register (pass it back
    as ``spacing``, as :func:`plot_modes` does).
    """
    if every < 1:
        raise ValueError(f"draw_stick_figures: every must be >= 1, got {every}")
    img = _as_image_frames(frames, view_azimuth_deg, "draw_stick_figures")[::every]
    pairs = _check_sticks(sticks, img.shape[1], "draw_stick_figures")
    if spacing is None:
        spacing = _default_spacing(img)
    spacing = float(spacing)
    shifted = img.copy()
    shifted[..., 0] += spacing * np.arange(len(img))[:, None]

    ok = np.isfinite(shifted).all(axis=-1)                         # (T, M)
    if pairs.size and len(shifted):
        seg = shifted[:, pairs]                                     # (T, S, 2, 2)
        seg_ok = ok[:, pairs[:, 0]] & ok[:, pairs[:, 1]]
        segments = seg[seg_ok]
        if len(segments):
            ax.add_collection(LineCollection(segments, colors=color, linewidths=1.0),
                              autolim=True)
    pts = shifted[ok]
    ax.plot(pts[:, 0], pts[:, 1], linestyle="none", marker="o", markersize=3.0,
            markerfacecolor="none", markeredgecolor=color, markeredgewidth=0.8)
    if label is not None:   # proxy artist: one legend entry that looks like a stick person
        ax.plot([], [], color=color, linewidth=1.0, marker="o", markersize=3.0,
                markerfacecolor="none", label=label)

    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ("top", "right", "left", "bottom"):
        ax.spines[side].set_visible(False)
    if len(pts):
        lo, hi = pts[:, 1].min(), pts[:, 1].max()
        margin = 0.1 * max(hi - lo, 1e-9)
        has_ground = any(line.get_gid() == "ground" for line in ax.get_lines())
        if lo - margin <= 0.0 <= hi + margin and not has_ground:
            ax.axhline(0.0, color="0.6", linewidth=0.8, zorder=0, gid="ground")
    return spacing


# --------------------------------------------------------------------------- saving


def _new_figure(width_in: float, height_in: float) -> Figure:
    """A figure on an Agg canvas of its own: no pyplot, no global state."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    """Write ``fig`` as a PNG atomically (:func:`bayesmotion.outputs.atomic.atomic_write`): a
    failure leaves whatever was at ``path`` before untouched."""
    dest = atomic_write(path, lambda stream: fig.savefig(stream, format="png", dpi=DPI))
    logger.debug("wrote figure %s", dest)
    return dest


# --------------------------------------------------------------------------- stroboscopic rows

# One row: (title, [(frames, color, label), ...]); all layers of a row share one spacing.
_Layer = tuple[np.ndarray, str, "str | None"]


def _strobe_figure(rows: list[tuple[str, list[_Layer]]], sticks: Sticks,
                   view_azimuth_deg: float, suptitle: str, path: str | os.PathLike,
                   legend: bool = False) -> Path:
    """Lay stroboscopic rows out one above the other, sized so each row stays legible."""
    if not rows:
        raise ValueError(f"{suptitle}: nothing to draw")
    projected = [[_as_image_frames(f, view_azimuth_deg, title) for f, _, _ in layers]
                 for title, layers in rows]
    # one stride for the whole figure, so its rows stay in temporal register
    longest = max(len(img) for imgs in projected for img in imgs)
    every = max(1, -(-longest // _MAX_STROBE_FRAMES))
    prepared = []
    aspects = []
    for (title, layers), imgs in zip(rows, projected):
        imgs = [img[::every] for img in imgs]
        spacing = max(_default_spacing(i) for i in imgs)
        prepared.append((title, imgs, layers, spacing))
        allpts = np.concatenate(
            [(i + np.array([spacing, 0.0]) * np.arange(len(i))[:, None, None]).reshape(-1, 2)
             for i in imgs])
        allpts = allpts[np.isfinite(allpts).all(axis=1)]
        if len(allpts):
            w, h = np.ptp(allpts[:, 0]), np.ptp(allpts[:, 1])
            aspects.append(w / h if h > 0 else 1.0)
    aspect = max(aspects, default=1.0)
    frame_in = 0.5 + (1.9 if legend else 0.0)    # margins, and the legend to the right
    width = float(np.clip(_ROW_HEIGHT_IN * aspect + frame_in, _MIN_WIDTH_IN, _MAX_WIDTH_IN))
    row_h = min(_ROW_HEIGHT_IN, (width - frame_in) / max(aspect, 1e-9))
    fig = _new_figure(width, len(rows) * (row_h + 0.45) + 0.5)
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, (title, imgs, layers, spacing) in zip(axes, prepared):
        for img, (_, color, label) in zip(imgs, layers):
            draw_stick_figures(ax, img, sticks, spacing=spacing, color=color, label=label)
        ax.set_title(title, loc="left", fontsize=10)
        if legend and any(lbl for _, _, lbl in layers):
            # outside the axes, so it never hides a stick figure
            ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    if every > 1:
        suptitle += f", 1 frame in {every} shown"
    fig.suptitle(suptitle, fontsize=11)
    return _save(fig, path)


def plot_prior_draws(draws: np.ndarray, sticks: Sticks, path: str | os.PathLike, *,
                     view_azimuth_deg: float = 30.0) -> Path:
    """Paper Fig. 4: random draws from the prior, one stroboscopic row per draw.

    ``draws`` is ``(n, L, M, 3)`` (segments already reshaped to frames). Drawn from an
    oblique azimuth so the depth the prior implies is visible; if the draws look human, the
    prior has captured human motion.
    """
    arr = np.asarray(draws, dtype=np.float64)
    if arr.ndim != 4 or arr.shape[3] != 3:
        raise ValueError(f"plot_prior_draws: draws must be (n, L, M, 3), got {arr.shape}")
    rows = [(f"draw {i + 1}", [(d, "k", None)]) for i, d in enumerate(arr)]
    return _strobe_figure(rows, sticks, view_azimuth_deg,
                          f"Random draws from the prior (view azimuth {view_azimuth_deg:g}°)",
                          path)


def plot_reconstructions(panels: Sequence[tuple[str, np.ndarray]], sticks: Sticks,
                         path: str | os.PathLike, *, view_azimuth_deg: float = 30.0) -> Path:
    """Paper Fig. 5: original, observed image, and reconstructions, one row per panel.

    ``panels`` is a list of ``(title, frames)``; ``(T, M, 3)`` frames are drawn from
    ``view_azimuth_deg`` (so depth errors show), ``(T, M, 2)`` frames are an image already
    and drawn as is, e.g. ``("(b) orthographic projection", observed)``.
    """
    rows = [(title, [(frames, "k", None)]) for title, frames in panels]
    return _strobe_figure(rows, sticks, view_azimuth_deg,
                          f"Reconstructions (3-D rows seen from azimuth {view_azimuth_deg:g}°)",
                          path)


def plot_modes(mean_frames: np.ndarray, modes: Sequence[tuple[str, np.ndarray, float]],
               sticks: Sticks, path: str | os.PathLike, *,
               view_azimuth_deg: float = 60.0) -> Path:
    """Paper Fig. 6: motion modes, each as mean - scale*mode and mean + scale*mode overlaid.

    ``mean_frames`` is ``(L, M, 3)``; ``modes`` a list of ``(title, mode_frames (L, M, 3),
    scale)``, e.g. a basis column reshaped and a scale of a few posterior standard
    deviations. The two extremes share one spacing and two colours, so the direction in
    which the mode moves the figure can be read off frame by frame.
    """
    mean = np.asarray(mean_frames, dtype=np.float64)
    if mean.ndim != 3 or mean.shape[2] != 3:
        raise ValueError(f"plot_modes: mean_frames must be (L, M, 3), got {mean.shape}")
    rows = []
    for title, mode, scale in modes:
        mode = np.asarray(mode, dtype=np.float64)
        if mode.shape != mean.shape:
            raise ValueError(f"plot_modes: mode '{title}' has shape {mode.shape}, "
                             f"mean_frames {mean.shape}")
        s = float(scale)
        rows.append((title, [(mean - s * mode, "tab:blue", f"mean − {s:.3g}·mode"),
                             (mean + s * mode, "tab:red", f"mean + {s:.3g}·mode")]))
    return _strobe_figure(rows, sticks, view_azimuth_deg,
                          f"Motion modes (view azimuth {view_azimuth_deg:g}°)", path,
                          legend=True)


# --------------------------------------------------------------------------- analysis plots


def _thin_log_ticks(ax: Axes, values: np.ndarray) -> None:
    """Drop minor ticks on a log y axis spanning many decades.

    There they add no legibility (the majors are dense enough) yet cost most of the render
    time; over a few decades they are kept, since the majors alone would be too sparse.
    """
    v = values[np.isfinite(values) & (values > 0)]
    if v.size and np.log10(v.max() / v.min()) > 3.0:
        ax.yaxis.set_minor_locator(NullLocator())



def plot_spectrum(singular_values: np.ndarray, n_components: int, path: str | os.PathLike,
                  explained_variance_ratio: np.ndarray | None = None) -> Path:
    """PCA spectrum: singular values (semi-log) and cumulative explained variance, K marked.

    ``explained_variance_ratio`` is per component (as scikit-learn's); when omitted it is
    ``s**2 / sum(s**2)`` over the values given, which is exact only if all were given. The
    marker at K shows how much of the training motion the kept basis explains.
    """
    s = np.asarray(singular_values, dtype=np.float64).ravel()
    if s.size == 0:
        raise ValueError("plot_spectrum: no singular values")
    if explained_variance_ratio is None:
        total = float(np.sum(s ** 2))
        ratio = s ** 2 / total if total > 0 else np.zeros_like(s)
    else:
        ratio = np.asarray(explained_variance_ratio, dtype=np.float64).ravel()
    cum = np.cumsum(ratio)
    k = np.arange(1, s.size + 1)

    fig = _new_figure(7.0, 4.2)
    ax = fig.add_subplot()
    pos = s > 0                                  # a log axis cannot show zeros
    ax.semilogy(k[pos], s[pos], "k-", linewidth=1.5, label="singular value")
    ax.set_xlabel("component index k")
    ax.set_ylabel("singular value $s_k$")
    _thin_log_ticks(ax, s)
    ax.set_xlim(0.5, max(s.size, ratio.size) + 0.5)
    ax.grid(True, which="major", alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(np.arange(1, cum.size + 1), cum, color="tab:blue", linewidth=1.5,
             label="cumulative explained variance")
    ax2.set_ylim(0.0, 1.02)
    ax2.set_ylabel("cumulative explained variance", color="tab:blue")
    ax2.tick_params(axis="y", colors="tab:blue")
    kk = int(n_components)
    frac = f", {100 * cum[kk - 1]:.2f}% variance" if 1 <= kk <= cum.size else ""
    ax.axvline(kk, color="tab:red", linestyle="--", linewidth=1.0, label=f"K = {kk}{frac}")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="center right", fontsize=9)
    ax.set_title("PCA spectrum of the training segments")
    return _save(fig, path)


def plot_variance_reduction(prior_variances: np.ndarray, posterior_variances: np.ndarray,
                            path: str | os.PathLike) -> Path:
    """Paper Fig. 3: prior (solid) and posterior (dashed) variance per mode, semi-log.

    Each argument is a vector of variances or a square covariance whose diagonal is taken.
    The gap between the curves is what the observation tells about each mode; a mode with
    no gap is one the camera cannot see (in the paper, rigid motion along the line of sight).
    """
    def diag(v: np.ndarray, what: str) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.ndim == 2 and a.shape[0] == a.shape[1]:
            return np.diag(a).copy()
        if a.ndim != 1:
            raise ValueError(f"plot_variance_reduction: {what} must be (K,) or (K, K), "
                             f"got {a.shape}")
        return a

    prior, post = diag(prior_variances, "prior_variances"), diag(posterior_variances,
                                                                   "posterior_variances")
    fig = _new_figure(7.0, 4.2)
    ax = fig.add_subplot()
    for v, style, name in ((prior, "-", "prior"), (post, "--", "posterior")):
        v = np.where(v > 0, v, np.nan)           # a log axis cannot show zeros
        ax.semilogy(np.arange(1, v.size + 1), v, "k" + style, linewidth=1.5, label=name)
    ax.set_xlabel("mode index")
    ax.set_ylabel("variance (m$^2$)")
    _thin_log_ticks(ax, np.concatenate([prior, post]))
    ax.set_title("Prior and posterior variance per mode")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=9)
    return _save(fig, path)


def plot_mpjpe(per_sequence: Mapping[str, Mapping[str, float | None]],
               path: str | os.PathLike, label: str = "MPJPE (mm)") -> Path:
    """Grouped bar chart of an error metric: one group per sequence, one bar per estimator.

    ``per_sequence`` is ``{sequence: {estimator: value}}``; ``label`` names the metric and
    its unit (``"depth-aligned MPJPE (mm)"``) on the axis and in the title. Estimators are
    ordered as first seen; one missing for a sequence (absent, None or NaN) leaves a gap, not a
    misleading 0.
    """
    if not per_sequence:
        raise ValueError("plot_mpjpe: per_sequence is empty")
    seqs = list(per_sequence)
    ests: list[str] = []
    for row in per_sequence.values():
        ests += [e for e in row if e not in ests]
    vals = np.array([[np.nan if (v := per_sequence[s].get(e)) is None else float(v)
                      for e in ests] for s in seqs])

    n_s, n_e = len(seqs), max(len(ests), 1)
    width = float(np.clip(1.5 + 0.35 * n_s * (n_e + 1), _MIN_WIDTH_IN, _MAX_WIDTH_IN))
    fig = _new_figure(width, 4.5)
    ax = fig.add_subplot()
    x = np.arange(n_s)
    bar_w = 0.8 / n_e
    for j, est in enumerate(ests):
        bars = ax.bar(x - 0.4 + bar_w * (j + 0.5), np.nan_to_num(vals[:, j], nan=0.0),
                      bar_w, label=est)
        for b, v in zip(bars, vals[:, j]):
            if not np.isfinite(v):
                b.set_visible(False)
        if n_s * n_e <= 40:
            ax.bar_label(bars, labels=[f"{v:.0f}" if np.isfinite(v) else "" for v in vals[:, j]],
                         fontsize=7, padding=1)
    ax.set_xticks(x)
    long_names = n_s > 6 or max(len(s) for s in seqs) > 10
    ax.set_xticklabels(seqs, rotation=30 if long_names else 0,
                       ha="right" if long_names else "center")
    ax.set_ylabel(label)
    ax.set_xlabel("sequence")
    ax.set_title(f"{label[:1].upper()}{label[1:]} by sequence and estimator")
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    if ests:
        ax.legend(fontsize=9)
    return _save(fig, path)
