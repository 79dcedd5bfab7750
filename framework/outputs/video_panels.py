"""The paper's Fig. 7 and a side-by-side video of a whole estimated sequence.

Fig. 7 shows, for a few frames, (a) the input frame with the recovered stick figure drawn
over it, (b) the recovered 3-D markers seen from 30 degrees off the camera, which is where
a single view's errors show (depth), and (c) the fitted cylinder figure from the same view.
Each row is one PNG (``fig7_input.png``, ``fig7_markers.png``, ``fig7_figure.png``); the MP4
puts the three side by side for every frame.

Drawing is in OpenCV on image arrays (fast enough for every frame of a video); the cylinder
figure is drawn by the experiment's image renderer when there is one (pyrender), else as
thick sticks.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.progress import progress

log = logging.getLogger(__name__)

Sticks = Sequence[tuple[int, int]]
#: How far off the camera the 3-D views look (the paper's Fig. 7: 30 degrees).
OFF_CAMERA_DEG = 30.0
ESTIMATE_BGR = (40, 40, 230)
TRUTH_BGR = (60, 170, 60)


def _to_bgr(frame: np.ndarray) -> np.ndarray:
    grey = np.clip(np.nan_to_num(frame), 0.0, 1.0)
    return np.repeat((grey * 255).astype(np.uint8)[..., None], 3, axis=2)


def draw_sticks(image: np.ndarray, pixels: np.ndarray, sticks: Sticks,
                color: tuple[int, int, int], thickness: int = 1) -> np.ndarray:
    """Sticks and markers of one frame's pixel coordinates ``(M, 2)`` drawn on a BGR
    ``image`` (in place, and returned); non-finite markers are skipped."""
    import cv2

    ok = np.all(np.isfinite(pixels), axis=1)
    points = np.round(np.where(ok[:, None], pixels, 0) * 4).astype(np.int64)   # 2 bits
    for a, b in sticks:
        if ok[a] and ok[b]:
            cv2.line(image, tuple(map(int, points[a])), tuple(map(int, points[b])), color,
                     thickness, cv2.LINE_AA, shift=2)
    for m in np.flatnonzero(ok):
        cv2.circle(image, tuple(map(int, points[m])), 2 * 4, color, 1, cv2.LINE_AA, shift=2)
    return image


def side_camera(camera: ImageCamera, markers: np.ndarray) -> ImageCamera:
    """A camera 30 degrees off ``camera`` framing ``markers`` with the same image size."""
    return ImageCamera.framing(markers, camera.azimuth_deg + OFF_CAMERA_DEG, camera.width,
                               camera.height)


def figure_images(figure_markers: np.ndarray, sticks: Sticks, camera: ImageCamera,
                  renderer: Any | None) -> np.ndarray:
    """BGR images ``(T, H, W, 3)`` of the cylinder figure: rendered by ``renderer`` when it
    draws images, else thick sticks."""
    if renderer is not None and "images" in getattr(renderer, "capabilities", ()):
        return np.stack([_to_bgr(f) for f in renderer.render(figure_markers, sticks, camera)])
    canvas = np.zeros((len(figure_markers), camera.height, camera.width, 3), np.uint8)
    pixels = camera.to_pixels(figure_markers)
    for t in range(len(figure_markers)):
        draw_sticks(canvas[t], pixels[t], sticks, (230, 230, 230), thickness=3)
    return canvas


def panels(frames: np.ndarray, estimate: np.ndarray, figure_markers: np.ndarray,
           sticks: Sticks, camera: ImageCamera, renderer: Any | None,
           truth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three Fig. 7 views of every frame, BGR ``(T, H, W, 3)`` each: the input with the
    estimate overlaid, the markers from 30 degrees off (truth in green when known), the
    cylinder figure from there."""
    n = min(len(frames), len(estimate))
    side = side_camera(camera, estimate[:n] if truth is None else
                       np.concatenate([estimate[:n], truth[:n]]))
    overlay = np.stack([_to_bgr(f) for f in frames[:n]])
    markers = np.full((n, camera.height, camera.width, 3), 255, np.uint8)
    on_image, off_image = camera.to_pixels(estimate[:n]), side.to_pixels(estimate[:n])
    truth_pixels = None if truth is None else side.to_pixels(truth[:n])
    for t in progress(range(n), desc="drawing video", unit="frame"):
        draw_sticks(overlay[t], on_image[t], sticks, ESTIMATE_BGR)
        if truth_pixels is not None:
            draw_sticks(markers[t], truth_pixels[t], sticks, TRUTH_BGR)
        draw_sticks(markers[t], off_image[t], sticks, ESTIMATE_BGR)
    figure = figure_images(figure_markers[:n], sticks, side, renderer)
    return overlay, markers, figure


#: Fig. 7's strips: file name, title, and what each colour means in it.
FIG7_STRIPS = (
    ("fig7_input", "(a) the input frames, the recovered figure drawn over them",
     (("recovered markers", ESTIMATE_BGR),)),
    ("fig7_markers", f"(b) the recovered markers seen {OFF_CAMERA_DEG:.0f}° off the camera, "
                     f"where a single view's depth errors show",
     (("recovered", ESTIMATE_BGR), ("truth", TRUTH_BGR))),
    ("fig7_figure", f"(c) the fitted cylinder figure, {OFF_CAMERA_DEG:.0f}° off the camera",
     ()),
)


def write_fig7(folder: Path, views: tuple[np.ndarray, np.ndarray, np.ndarray],
               fps: float, frames: np.ndarray | None = None, has_truth: bool = True,
               n_columns: int = 5) -> list[Path]:
    """One PNG strip per view (the paper's Fig. 7 a-c): ``n_columns`` frames spread over
    the sequence, each captioned with its frame number and time, under a title that says
    what the strip shows and a legend of its colours (the truth only where it is known).
    ``frames``: the sequence's frame number of each view row (default 0, 1, ...)."""
    from matplotlib.lines import Line2D

    from bayesmotion.outputs.plotting import _new_figure, _save

    count = len(views[0])
    numbers = np.arange(count) if frames is None else np.asarray(frames)
    picks = np.unique(np.linspace(0, count - 1, min(n_columns, count)).round().astype(int))
    height, width = views[0].shape[1:3]
    written = []
    for (name, title, colours), view in zip(FIG7_STRIPS, views):
        fig = _new_figure(min(2.2 * len(picks) * width / max(height, 1), 16.0) + 0.4, 3.2)
        axes = fig.subplots(1, len(picks), squeeze=False)[0]
        for ax, i in zip(axes, picks):
            ax.imshow(view[i][..., ::-1], interpolation="nearest")
            ax.set_title(f"frame {int(numbers[i])} ({numbers[i] / fps:.2f} s)", fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle(title, fontsize=10)
        shown = [(label, bgr) for label, bgr in colours if has_truth or label != "truth"]
        if shown:
            fig.legend([Line2D([], [], color=np.array(bgr[::-1]) / 255.0, lw=2)
                        for _, bgr in shown], [label for label, _ in shown],
                       loc="outside lower center", ncols=len(shown), fontsize=8)
        written.append(_save(fig, folder / f"{name}.png"))
    return written


def write_side_by_side(path: Path, views: tuple[np.ndarray, np.ndarray, np.ndarray],
                       fps: float) -> Path:
    """The three views side by side, every frame, as a video (MP4 or GIF by extension)."""
    from bayesmotion.imaging.video_files import write_video

    frames = np.concatenate(views, axis=2)[..., ::-1]    # BGR -> RGB for the writer
    # MPEG-4 needs even sizes: pad a row or column of black where the video's is odd.
    height, width = frames.shape[1:3]
    frames = np.pad(frames, ((0, 0), (0, height % 2), (0, width % 2), (0, 0)))
    written = write_video(path, frames, fps)
    # Named within the run (a run writes into a staging folder, renamed when it is done).
    log.info("wrote %s/%s: %d frames at %g fps", path.parent.name, path.name, len(frames), fps)
    return written
