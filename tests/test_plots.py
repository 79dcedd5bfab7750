"""Tests of bayesmotion.outputs.plotting: every figure writes a real, non-blank PNG, atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imread

from bayesmotion.outputs import plotting as plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# 16 markers: head, neck, shoulders/elbows/wrists, hips/knees/ankles/toes (right, then left).
NAMES = ("head", "neck", "r_sho", "r_elb", "r_wri", "l_sho", "l_elb", "l_wri",
         "r_hip", "r_knee", "r_ank", "r_toe", "l_hip", "l_knee", "l_ank", "l_toe")
STICKS = ((0, 1), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7), (2, 8), (5, 12), (8, 12),
          (8, 9), (9, 10), (10, 11), (12, 13), (13, 14), (14, 15))


def walker(n_frames: int = 20, fps: float = 20.0, speed: float = 1.2) -> np.ndarray:
    """A simple 16-marker person walking along +x: (T, 16, 3) metres, feet near z = 0."""
    t = np.arange(n_frames) / fps
    phase = 2 * np.pi * 1.0 * t                     # one stride per second
    out = np.zeros((n_frames, 16, 3))
    thigh, shin, upper, fore, foot = 0.45, 0.43, 0.30, 0.27, 0.15
    for f in range(n_frames):
        root = np.array([speed * t[f], 0.0, 0.92 + 0.02 * np.cos(2 * phase[f])])
        pts = {}
        pts["neck"] = root + [0.0, 0.0, 0.55]
        pts["head"] = pts["neck"] + [0.02, 0.0, 0.22]
        for side, y, sgn in (("r", -0.12, 1.0), ("l", 0.12, -1.0)):
            swing = sgn * 0.45 * np.sin(phase[f])        # hip flexion angle
            knee = 0.5 * max(0.0, np.sin(phase[f] + sgn * 0.0 - sgn * 1.2)) + 0.1
            hip = root + [0.0, y * 0.8, 0.0]
            kn = hip + thigh * np.array([np.sin(swing), 0.0, -np.cos(swing)])
            ank = kn + shin * np.array([np.sin(swing - knee), 0.0, -np.cos(swing - knee)])
            toe = ank + [foot, 0.0, -0.05]
            sho = pts["neck"] + [0.0, y * 1.4, -0.05]
            arm = -0.6 * swing
            elb = sho + upper * np.array([np.sin(arm), 0.0, -np.cos(arm)])
            wri = elb + fore * np.array([np.sin(arm + 0.4), 0.0, -np.cos(arm + 0.4)])
            pts.update({f"{side}_hip": hip, f"{side}_knee": kn, f"{side}_ank": ank,
                        f"{side}_toe": toe, f"{side}_sho": sho, f"{side}_elb": elb,
                        f"{side}_wri": wri})
        out[f] = [pts[n] for n in NAMES]
    out[..., 2] -= out[..., 2].min()                 # lowest point touches the ground
    return out


def assert_png(path: Path) -> None:
    """A real PNG with something drawn in it, and no temporary files left beside it."""
    path = Path(path)
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert float(np.var(img[..., :3])) > 0.0
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture
def seq() -> np.ndarray:
    return walker()


# --------------------------------------------------------------------------- projection


def test_view_project_azimuth_0_and_90() -> None:
    pts = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 0.0]])
    np.testing.assert_allclose(plots.view_project(pts, 0.0), [[1.0, 3.0], [-0.5, 0.0]])
    np.testing.assert_allclose(plots.view_project(pts, 90.0), [[2.0, 3.0], [0.25, 0.0]],
                               atol=1e-12)


def test_view_project_general_azimuth_and_shape() -> None:
    a = np.deg2rad(30.0)
    pts = np.random.default_rng(0).normal(size=(4, 5, 3))
    out = plots.view_project(pts, 30.0)
    assert out.shape == (4, 5, 2)
    np.testing.assert_allclose(out[..., 0], pts[..., 0] * np.cos(a) + pts[..., 1] * np.sin(a))
    np.testing.assert_allclose(out[..., 1], pts[..., 2])
    with pytest.raises(ValueError):
        plots.view_project(np.zeros((3, 2)), 0.0)


# --------------------------------------------------------------------------- drawing


def _axes() -> tuple[Figure, object]:
    fig = Figure()
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def test_draw_stick_figures_offsets_and_sticks(seq: np.ndarray) -> None:
    fig, ax = _axes()
    spacing = plots.draw_stick_figures(ax, seq, STICKS, every=5, spacing=2.0)
    assert spacing == 2.0
    lc = ax.collections[0]
    assert len(lc.get_segments()) == 4 * len(STICKS)       # 20 frames, every 5th
    # the 4th drawn frame (frame 15) is shifted right by 3 spacings
    head_x = seq[15, 0, 0] + 3 * 2.0
    xs = ax.get_lines()[0].get_xdata()
    assert np.any(np.isclose(xs, head_x))
    assert any(line.get_gid() == "ground" for line in ax.get_lines())
    assert list(ax.get_xticks()) == [] and list(ax.get_yticks()) == []


def test_draw_stick_figures_default_spacing_and_2d_input(seq: np.ndarray) -> None:
    fig, ax = _axes()
    img = plots.view_project(seq, 0.0)
    spacing = plots.draw_stick_figures(ax, img, STICKS, every=4)
    widest = max(np.ptp(f[:, 0]) for f in img[::4])
    assert spacing == pytest.approx(0.6 * max(widest, 0.35 * max(np.ptp(f[:, 1])
                                                              for f in img[::4])))
    with pytest.raises(ValueError):
        plots.draw_stick_figures(ax, seq, [(0, 99)])
    with pytest.raises(ValueError):
        plots.draw_stick_figures(ax, seq, STICKS, every=0)


def test_nan_markers_are_skipped(seq: np.ndarray, tmp_path: Path) -> None:
    bad = seq.copy()
    bad[3, 4] = np.nan                  # one wrist missing in one frame
    bad[7] = np.nan                     # a whole frame missing
    fig, ax = _axes()
    plots.draw_stick_figures(ax, bad, STICKS, spacing=1.0)
    segs = ax.collections[0].get_segments()
    assert len(segs) == 19 * len(STICKS) - 1
    assert all(np.isfinite(s).all() for s in segs)
    assert_png(plots.plot_reconstructions([("(a) with gaps", bad)], STICKS,
                                          tmp_path / "nan.png"))
    all_nan = np.full_like(seq, np.nan)
    assert_png(plots.plot_prior_draws(np.stack([seq, all_nan]), STICKS,
                                      tmp_path / "allnan.png"))


# --------------------------------------------------------------------------- each figure


def test_plot_spectrum(tmp_path: Path) -> None:
    s = 10.0 * np.exp(-0.15 * np.arange(60))
    s[-1] = 0.0                          # a zero singular value must not break the log axis
    out = plots.plot_spectrum(s, 20, tmp_path / "sub" / "spectrum.png")
    assert out == tmp_path / "sub" / "spectrum.png"      # missing folders are created
    assert_png(out)


def test_plot_variance_reduction(tmp_path: Path) -> None:
    prior = np.exp(-0.1 * np.arange(50))
    post = prior * 1e-3
    post[0] = prior[0]
    # full covariances are accepted too: their diagonals are plotted
    assert_png(plots.plot_variance_reduction(prior, np.diag(post), tmp_path / "var.png"))
    with pytest.raises(ValueError):
        plots.plot_variance_reduction(prior, np.ones((2, 3)), tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_plot_prior_draws(seq: np.ndarray, tmp_path: Path) -> None:
    draws = np.stack([seq[:10], seq[5:15] + [0, 0.2, 0], seq[10:20]])
    assert_png(plots.plot_prior_draws(draws, STICKS, tmp_path / "draws.png"))
    with pytest.raises(ValueError):
        plots.plot_prior_draws(seq, STICKS, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_plot_reconstructions(seq: np.ndarray, tmp_path: Path) -> None:
    seq = seq[:8]
    panels = [("(a) original", seq),
              ("(b) orthographic projection", plots.view_project(seq, 0.0)),
              ("(c) likelihood only", seq * [1, -1, 1]),
              ("(d) Bayesian", seq + [0, 0.05, 0])]
    assert_png(plots.plot_reconstructions(panels, STICKS, tmp_path / "recon.png"))


def test_long_sequences_are_subsampled(monkeypatch: pytest.MonkeyPatch,
                                       tmp_path: Path) -> None:
    drawn = []
    real = plots.draw_stick_figures

    def spy(ax, frames, sticks, **kw):
        drawn.append(len(frames))
        return real(ax, frames, sticks, **kw)

    monkeypatch.setattr(plots, "draw_stick_figures", spy)
    long = walker(60)
    plots.plot_reconstructions([("(a)", long), ("(b)", plots.view_project(long, 0.0)[:30])],
                               STICKS, tmp_path / "long.png")
    assert drawn == [20, 10]            # one stride (3) for all rows keeps them in register


def test_plot_modes(seq: np.ndarray, tmp_path: Path) -> None:
    mean = seq[:10]
    depth = np.zeros_like(mean)
    depth[..., 1] = 1.0 / np.sqrt(mean[..., 1].size)          # rigid depth shift
    arms = np.zeros_like(mean)
    arms[:, [4, 7], 2] = 0.1
    out = plots.plot_modes(mean, [("mode 1", depth, 3.0), ("mode 2", arms, 2.0)], STICKS,
                           tmp_path / "modes.png")
    assert_png(out)
    with pytest.raises(ValueError):
        plots.plot_modes(mean, [("bad", arms[:5], 1.0)], STICKS, tmp_path / "m2.png")


def test_plot_mpjpe(tmp_path: Path) -> None:
    data = {"walk": {"likelihood only": 210.0, "bayesian": 62.5},
            "run": {"likelihood only": 250.0, "bayesian": 80.0, "gmm": 70.0},
            "jump": {"bayesian": float("nan"), "gmm": None}}
    assert_png(plots.plot_mpjpe(data, tmp_path / "mpjpe.png"))
    with pytest.raises(ValueError):
        plots.plot_mpjpe({}, tmp_path / "empty.png")


# --------------------------------------------------------------------------- atomic save


def test_failed_save_leaves_nothing(seq: np.ndarray, tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(self, *args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(FigureCanvasAgg, "print_png", boom)
    target = tmp_path / "out.png"
    with pytest.raises(RuntimeError, match="disk on fire"):
        plots.plot_reconstructions([("(a)", seq)], STICKS, target)
    with pytest.raises(RuntimeError):
        plots.plot_spectrum(np.ones(5), 2, target)
    assert list(tmp_path.iterdir()) == []


def test_failed_save_keeps_previous_file(seq: np.ndarray, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    target = plots.plot_prior_draws(seq[None, :5], STICKS, tmp_path / "keep.png")
    before = target.read_bytes()

    def boom(self, *args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(FigureCanvasAgg, "print_png", boom)
    with pytest.raises(RuntimeError):
        plots.plot_prior_draws(seq[None, 5:10], STICKS, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.png"]


def test_overwrite_is_clean(seq: np.ndarray, tmp_path: Path) -> None:
    target = tmp_path / "twice.png"
    plots.plot_prior_draws(seq[None, :5], STICKS, target)
    plots.plot_prior_draws(seq[None, 5:10], STICKS, target)
    assert_png(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["twice.png"]


# ------------------------------------------------------- what the run's figures draw


def test_the_least_reduced_modes_figure_draws_those_modes_at_both_extremes(monkeypatch,
                                                                          tmp_path):
    """The figure is checked through the lines it draws, not just that a PNG appears: its
    rows are the modes whose variance the view reduces least (the largest posterior over
    prior variance, computed here from the analysis), each drawn as mean - s * mode in blue
    and mean + s * mode in red with s = 2 prior standard deviations, so that every red
    stick minus its blue twin is 2 s times the mode's projected displacement."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from matplotlib.collections import LineCollection

    from bayesmotion.config.schema import store_schema
    from bayesmotion.outputs import results as run_outputs
    from bayesmotion.outputs import run_plots as figures
    from bayesmotion.pipeline.evaluation import estimator_metrics
    from bayesmotion.pipeline.runner import run_folds
    from bayesmotion.plugin_manager import discover

    registry = discover({"BAYESMOTION_DISABLE_PLUGIN_AUTOLOAD": "1"})
    store_schema()
    registry.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        cfg = compose("config", overrides=["experiment=quick", "outputs.sequences=false"])
    state = run_folds(cfg, registry)
    results = run_outputs.build_results(state, estimator_metrics(state))
    drawn = {}
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: drawn.setdefault(
        Path(path).name, fig) and save(fig, path))
    figures.write_figures(state, results, tmp_path)
    fig = drawn["least_reduced_modes.png"]

    fold = state.folds[0]
    analysis, prior, layout = fold.analysis, fold.prior, state.layout
    ratio = analysis.posterior_variances / analysis.prior_variances
    expected = np.argsort(-ratio)[:int(cfg.analysis.n_least_reduced)]
    assert ratio[expected].min() >= np.delete(ratio, expected).max()
    view = float(cfg.analysis.view_offset_deg)          # the camera looks along +y
    rows = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert len(rows) == len(expected)
    for ax, k in zip(rows, expected):
        assert ax.get_title(loc="left").startswith(f"mode {k + 1}: keeps "
                                                   f"{ratio[k]:.0%} of its variance")
        blue, red = [c for c in ax.collections if isinstance(c, LineCollection)]
        assert tuple(blue.get_colors()[0][:3]) != tuple(red.get_colors()[0][:3])
        low, high = np.array(blue.get_segments()), np.array(red.get_segments())
        mode = plots.view_project(layout.unflatten(prior.basis_[:, k]), view)
        scale = 2.0 * np.sqrt(analysis.prior_variances[k])
        pairs = np.array(layout.sticks)
        frames = np.arange(layout.n_frames)
        every = layout.n_frames // (len(low) // len(pairs))
        displacement = mode[frames[::every]][:, pairs].reshape(-1, 2, 2)
        np.testing.assert_allclose(high - low, 2.0 * scale * displacement, rtol=1e-9,
                                   atol=1e-12)
        centre = plots.view_project(layout.unflatten(prior.mean_), view)[frames[::every]]
        offsets = (high + low) / 2.0 - centre[:, pairs].reshape(-1, 2, 2)
        np.testing.assert_allclose(offsets[..., 1], 0.0, atol=1e-9)   # shifted only along x


def test_fig7_strips_say_what_they_show(tmp_path, monkeypatch):
    """Each Fig. 7 strip has a title saying what it shows, each frame its number and time,
    and a legend of its colours; the truth's colour only where there is a truth."""
    from bayesmotion.outputs import plotting, video_panels

    drawn = {}
    real_save = plotting._save

    def capture(fig, path):
        drawn[Path(path).name] = fig
        return real_save(fig, path)

    monkeypatch.setattr(plotting, "_save", capture)
    views = tuple(np.full((12, 24, 32, 3), value, np.uint8) for value in (0, 128, 255))
    frames = np.arange(3, 15)
    paths = video_panels.write_fig7(tmp_path, views, 20.0, frames=frames, n_columns=4)
    assert [p.name for p in paths] == ["fig7_input.png", "fig7_markers.png",
                                       "fig7_figure.png"]
    markers = drawn["fig7_markers.png"]
    assert markers.get_suptitle().startswith("(b) the recovered markers seen 30° off")
    assert [ax.get_title() for ax in markers.axes] == [
        "frame 3 (0.15 s)", "frame 7 (0.35 s)", "frame 10 (0.50 s)", "frame 14 (0.70 s)"]
    legend, = markers.legends
    assert [t.get_text() for t in legend.get_texts()] == ["recovered", "truth"]
    np.testing.assert_allclose(legend.get_lines()[1].get_color(),
                               np.array(video_panels.TRUTH_BGR[::-1]) / 255)
    # The image shown is the view's frame, converted from BGR.
    np.testing.assert_array_equal(markers.axes[0].images[0].get_array(), views[1][0][..., ::-1])
    assert drawn["fig7_input.png"].get_suptitle().startswith("(a) the input frames")
    drawn.clear()
    video_panels.write_fig7(tmp_path, views, 20.0, has_truth=False)
    legend, = drawn["fig7_markers.png"].legends
    assert [t.get_text() for t in legend.get_texts()] == ["recovered"]
    assert drawn["fig7_figure.png"].legends == []


def test_the_per_sequence_figure_names_the_metric_it_draws(tmp_path, monkeypatch):
    from bayesmotion.outputs import plotting

    drawn = []
    real_save = plotting._save
    monkeypatch.setattr(plotting, "_save", lambda fig, path: (drawn.append(fig),
                                                              real_save(fig, path))[1])
    plotting.plot_mpjpe({"walk": {"bayes": 12.0}}, tmp_path / "m.png",
                        label="depth-aligned MPJPE (mm)")
    ax, = drawn[0].axes
    assert ax.get_ylabel() == "depth-aligned MPJPE (mm)"
    assert ax.get_title() == "Depth-aligned MPJPE (mm) by sequence and estimator"
