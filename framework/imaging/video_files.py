"""Reading and writing image sequences: video files, GIFs and folders of images.

Real footage enters the project here (the edge-sensor observation turns frames into sensor
responses) and rendered figures leave it here (previews, videos of estimates), so both
directions use one convention: frames are grey ``(T, H, W)`` float64 in [0, 1] (or colour
``(T, H, W, 3)`` RGB, or uint8 in [0, 255]), row 0 at the top.

Every problem with an input file is a :class:`~bayesmotion.errors.DataError` that names the
file (and the frame), so the command line prints one clear line. Every output is written
to a temporary file in its final folder and renamed over its final name, so a failed write
leaves no half-written file and keeps an existing one intact (docs/file-formats.md).
"""

from __future__ import annotations

import io
import logging
import re
from pathlib import Path

import cv2
import numpy as np

from bayesmotion.data.input_files import read_bytes, regular_file
from bayesmotion.errors import DataError
from bayesmotion.outputs.atomic import atomic_path_write, atomic_write
from bayesmotion.progress import progress

log = logging.getLogger(__name__)

#: File extensions read as single images (in a folder, or as a one-frame sequence).
IMAGE_EXTENSIONS = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"})
#: Output formats :func:`write_video` knows.
VIDEO_EXTENSIONS = frozenset({".mp4", ".gif"})
#: The rate of a sequence whose file gives none (a folder of images).
DEFAULT_FPS = 20.0
#: Limits of what is read (see :func:`read_frames`): frames are float64, 8 bytes a pixel.
MAX_FRAMES = 10_000
MAX_BYTES = 4 << 30
MAX_FRAME_PIXELS = 8192 * 8192


class _Budget:
    """Counts the frames and bytes read so far against the limits, so that no video (a
    GIF of a few bytes whose frame delays ask for hours, a declared canvas of 65535 x
    65535) can fill memory before it is refused."""

    def __init__(self, path: Path, max_frames: int | None, max_bytes: int | None) -> None:
        self.path = path
        self.max_frames = MAX_FRAMES if max_frames is None else int(max_frames)
        self.max_bytes = MAX_BYTES if max_bytes is None else int(max_bytes)

    def check_size(self, width: int, height: int, frame: int | None = None) -> None:
        if width * height > MAX_FRAME_PIXELS:
            raise DataError(self.path, f"has frames of {width}x{height} pixels, more than "
                                       f"the {MAX_FRAME_PIXELS} pixels a frame may have",
                            frame=frame)

    def check_frames(self, count: int, width: int, height: int) -> None:
        need = count * width * height * 8
        if need > self.max_bytes:
            raise DataError(self.path, f"{count} frames of {width}x{height} pixels would need "
                                       f"{need / 2**30:.1f} GiB as float64, more than the "
                                       f"{self.max_bytes / 2**30:.1f} GiB allowed "
                                       f"(video.max_gigabytes); use a shorter or smaller "
                                       f"video, or fewer frames (video.max_frames)")

    def keep(self, count: int) -> int:
        """How many of ``count`` frames to keep: at most max_frames, with a warning."""
        if count > self.max_frames:
            log.warning("%s has %d frames; reading the first %d (video.max_frames)",
                        self.path, count, self.max_frames)
            return self.max_frames
        return count


# -- reading ------------------------------------------------------------------------------

def to_grey(image: np.ndarray, path: Path | str, *, colour_order: str = "BGR",
            frame: int | None = None) -> np.ndarray:
    """One decoded image (``(H, W)``, ``(H, W, 1)``, ``(H, W, 3)`` or ``(H, W, 4)``, integer or
    float) as grey float64 in [0, 1].

    Integer images are scaled by their type's maximum so 8- and 16-bit files read alike;
    alpha is ignored (a frame is what the camera saw, not a composite). ``colour_order`` is
    "BGR" for OpenCV's decoders, "RGB" for Pillow's.
    """
    image = np.asarray(image)
    if image.size == 0 or image.ndim < 2 or 0 in image.shape[:2]:
        raise DataError(path, f"has a frame of zero size (shape {image.shape})", frame=frame)
    if image.ndim > 3 or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
        raise DataError(path, f"has frames of shape {image.shape}; expected grey or colour "
                              f"images", frame=frame)
    if np.issubdtype(image.dtype, np.integer):
        scale = float(np.iinfo(image.dtype).max)
    elif np.issubdtype(image.dtype, np.floating) or image.dtype == np.bool_:
        scale = 1.0
    else:
        raise DataError(path, f"has pixels of type {image.dtype}, which is not an image "
                              f"type", frame=frame)
    grey = image.astype(np.float64)
    if grey.ndim == 3 and grey.shape[2] == 1:
        grey = grey[..., 0]
    elif grey.ndim == 3:
        weights = np.array([0.299, 0.587, 0.114])          # ITU-R BT.601, as OpenCV uses
        grey = grey[..., :3] @ (weights[::-1] if colour_order == "BGR" else weights)
    return np.clip(grey / scale, 0.0, 1.0)


def read_image(path: Path | str) -> np.ndarray:
    """One image file as grey ``(H, W)`` float64 in [0, 1]; a clear error if it is missing or
    cannot be decoded (an empty, truncated or non-image file)."""
    path = Path(path)
    # imdecode of the bytes, not imread: imread cannot open non-ASCII paths on Windows and
    # says nothing about why it failed.
    # OpenCV refuses images beyond its own pixel limit (CV_IO_MAX_IMAGE_PIXELS, 2^30).
    data = np.frombuffer(read_bytes(path, "image file", MAX_BYTES), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise DataError(path, "cannot be read as an image (empty, truncated or not an "
                              "image file)")
    # IMREAD_UNCHANGED keeps the file's bit depth (to_grey scales 16-bit files right).
    return to_grey(image, path)


def _natural_key(path: Path) -> list:
    """Sort key that orders ``frame2`` before ``frame10`` (numbers compared as numbers)."""
    return [int(part) if part.isascii() and part.isdigit() else part.lower()
            for part in re.split(r"(\d+)", path.name)]


def image_files(folder: Path | str) -> list[Path]:
    """The image files of ``folder`` in frame order (by name, numbers compared as numbers);
    hidden files (temporary files of an unfinished write among them) are skipped."""
    folder = Path(folder)
    files = [p for p in folder.iterdir()
             if p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")
             and p.is_file()]
    return sorted(files, key=_natural_key)


def _read_folder(folder: Path, budget: _Budget) -> np.ndarray:
    files = image_files(folder)
    if not files:
        raise DataError(folder, f"contains no image files "
                                f"({', '.join(sorted(IMAGE_EXTENSIONS))})")
    files = files[:budget.keep(len(files))]
    frames = []
    for path in progress(files, desc=f"reading {folder.name}", unit="frame"):
        image = read_image(path)
        budget.check_frames(len(frames) + 1, image.shape[1], image.shape[0])
        if frames and image.shape != frames[0].shape:
            raise DataError(path, f"is {image.shape[1]}x{image.shape[0]} pixels but "
                                  f"{files[0].name} (the first frame) is "
                                  f"{frames[0].shape[1]}x{frames[0].shape[0]}; every frame "
                                  f"of a sequence must have the same size")
        frames.append(image)
    return np.stack(frames)


def _read_gif(path: Path, budget: _Budget) -> tuple[np.ndarray, float | None]:
    """A GIF's frames at a constant rate: the shortest frame delay is the frame period, and a
    frame shown for k periods is repeated k times. Writers merge identical consecutive
    frames into one longer one (Pillow does), so this gives their frames back too. The
    repeats count against the budget before they are made: one frame of 655 s beside one
    of 10 ms would otherwise be 65,500 copies."""
    from PIL import Image, ImageSequence, UnidentifiedImageError

    frames, delays = [], []
    try:
        with Image.open(path) as image:
            budget.check_size(*image.size)
            for i, frame in enumerate(ImageSequence.Iterator(image)):
                if i >= budget.max_frames:
                    break
                budget.check_frames(i + 1, *image.size)
                frames.append(to_grey(np.asarray(frame.convert("L")), path, frame=i))
                delays.append(float(frame.info.get("duration") or 0.0))
    except DataError:
        raise
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError, EOFError,
            Image.DecompressionBombError) as error:
        raise DataError(path, f"cannot be read as a GIF ({' '.join(str(error).split())})"
                        ) from None
    if not frames:
        raise DataError(path, "contains no frames")
    positive = [d for d in delays if d > 0]
    if not positive:
        return np.stack(frames), None
    period = min(positive)
    repeats = np.array([max(1, int(min(round(d / period), budget.max_frames))) if d > 0
                        else 1 for d in delays])
    total = budget.keep(int(repeats.sum()))
    cut = np.minimum(repeats, np.maximum(total - np.concatenate([[0], np.cumsum(repeats)[:-1]]),
                                         0))
    height, width = frames[0].shape
    budget.check_frames(int(cut.sum()), width, height)
    return np.repeat(np.stack(frames), cut, axis=0), 1000.0 / period


def _read_capture(path: Path, budget: _Budget) -> tuple[np.ndarray, float | None]:
    regular_file(path, "video file")
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise DataError(path, "cannot be opened as a video (not a video file, or a "
                                  "format this OpenCV build cannot decode)")
        fps = capture.get(cv2.CAP_PROP_FPS)
        frames: list[np.ndarray] = []
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            if len(frames) == budget.max_frames:
                log.warning("%s has more than %d frames; reading the first %d "
                            "(video.max_frames)", path, budget.max_frames, budget.max_frames)
                break
            budget.check_size(frame.shape[1], frame.shape[0], len(frames))
            budget.check_frames(len(frames) + 1, frame.shape[1], frame.shape[0])
            grey = to_grey(frame, path, frame=len(frames))
            if frames and grey.shape != frames[0].shape:
                raise DataError(path, f"is {grey.shape[1]}x{grey.shape[0]} pixels but frame "
                                      f"0 is {frames[0].shape[1]}x{frames[0].shape[0]}",
                                frame=len(frames))
            frames.append(grey)
    finally:
        capture.release()
    if not frames:
        raise DataError(path, "contains no frames (empty or unreadable video)")
    return np.stack(frames), (float(fps) if np.isfinite(fps) and fps > 0 else None)


def read_frames(path: Path | str, fps: float | None = None, *,
                max_frames: int | None = None, max_bytes: int | None = None
                ) -> tuple[np.ndarray, float]:
    """Grey frames ``(T, H, W)`` float64 in [0, 1] and their rate from ``path``.

    ``path`` is a video file (anything OpenCV decodes: .mp4, .avi, ...), a GIF, a folder of
    images (frames ordered by name, numbers compared as numbers), or one image (a
    one-frame sequence). Colour is converted to grey. The rate is the file's own where it
    has one; ``fps`` (default 20) is the rate of a folder or image, and of a video whose file
    gives none. ``max_frames`` (default 10,000) keeps only the first frames, with a
    warning; frames that would need more than ``max_bytes`` (default 4 GiB) as float64 are
    refused (10 minutes of 640x480 at 30 fps would be 44 GB).
    """
    path = Path(path)
    default = float(fps) if fps is not None else DEFAULT_FPS
    if not (np.isfinite(default) and default > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames must be a positive number of frames, got {max_frames}")
    if max_bytes is not None and max_bytes < 1:
        raise ValueError(f"max_bytes must be positive, got {max_bytes}")
    if not path.exists():
        raise DataError(path, "no such file or folder")
    budget = _Budget(path, max_frames, max_bytes)
    if path.is_dir():
        frames, rate = _read_folder(path, budget), None
    elif path.suffix.lower() in IMAGE_EXTENSIONS:
        frames, rate = read_image(path)[None], None
    elif path.suffix.lower() == ".gif":
        frames, rate = _read_gif(regular_file(path, "GIF file"), budget)
    else:
        frames, rate = _read_capture(path, budget)
    frames = frames[:budget.max_frames]
    rate = rate if rate is not None else default
    log.debug("read %d frames of %dx%d at %g fps from %s", len(frames), frames.shape[2],
              frames.shape[1], rate, path)
    return frames, rate


# -- writing ------------------------------------------------------------------------------

def to_uint8(frames: np.ndarray) -> np.ndarray:
    """Frames ``(T, H, W)`` or ``(T, H, W, 3)`` as uint8: floats in [0, 1] are scaled by 255
    and rounded (values a rounding error outside are clipped), uint8 is kept as it is."""
    frames = np.asarray(frames)
    if frames.ndim not in (3, 4) or (frames.ndim == 4 and frames.shape[3] != 3):
        raise ValueError(f"frames must be (T, H, W) grey or (T, H, W, 3) RGB, "
                         f"got shape {frames.shape}")
    if 0 in frames.shape:
        raise ValueError(f"frames must hold at least one non-empty frame, got shape "
                         f"{frames.shape}")
    if frames.dtype == np.uint8:
        return frames
    if not np.issubdtype(frames.dtype, np.floating):
        raise ValueError(f"frames must be float in [0, 1] or uint8, got {frames.dtype}")
    if not np.all(np.isfinite(frames)):
        raise ValueError("frames contain NaN or infinite values")
    low, high = float(frames.min()), float(frames.max())
    if low < -1e-6 or high > 1 + 1e-6:
        raise ValueError(f"float frames must lie in [0, 1], got values in [{low:g}, {high:g}]")
    return np.rint(np.clip(frames, 0.0, 1.0) * 255.0).astype(np.uint8)


def _to_bgr(frame: np.ndarray) -> np.ndarray:
    """One uint8 frame as the 3-channel BGR image OpenCV's encoders want."""
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)


def _write_mp4(path: Path, frames: np.ndarray, fps: float) -> None:
    height, width = frames.shape[1:3]
    if width % 2 or height % 2:
        # FFmpeg's MPEG-4 encoder silently crops odd sizes to even ones: refuse rather than
        # hand back a video one pixel smaller than the frames.
        raise DataError(path, f"cannot be written: MP4 needs an even width and height, the "
                              f"frames are {width}x{height} pixels (render at an even size, "
                              f"or write a .gif or PNG frames)")

    def write(temporary: Path) -> None:
        writer = cv2.VideoWriter(str(temporary), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                 (width, height), True)
        try:
            if not writer.isOpened():
                raise DataError(path, f"cannot be written: OpenCV's VideoWriter would not "
                                      f"open an MP4 (mp4v) file of {width}x{height} pixels; "
                                      f"this OpenCV build may lack an MPEG-4 encoder (write "
                                      f"a .gif, or frames as PNG, instead)")
            for frame in progress(frames, desc=f"writing {path.name}", unit="frame"):
                writer.write(_to_bgr(frame))
        finally:
            writer.release()
        if temporary.stat().st_size == 0:
            raise DataError(path, "cannot be written: OpenCV's VideoWriter wrote an empty "
                                  "file")

    atomic_path_write(path, write)


def _write_gif(path: Path, frames: np.ndarray, fps: float) -> None:
    """Pillow's GIF writer (what imageio uses too). Players round frame delays to hundredths
    of a second, so rates other than 100/n play slightly off; identical consecutive frames
    are merged into one longer frame, which :func:`read_frames` expands again."""
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=1000.0 / fps, loop=0, optimize=False)
    atomic_write(path, lambda stream: stream.write(buffer.getvalue()))


def write_video(path: Path | str, frames: np.ndarray, fps: float) -> Path:
    """Write ``frames`` (``(T, H, W)`` grey or ``(T, H, W, 3)`` RGB; float in [0, 1] or
    uint8) as a video at ``fps`` frames per second; the format follows the extension:
    ``.mp4`` (MPEG-4 part 2, lossy; even sizes only) or ``.gif`` (lossless for grey, an
    adaptive 256-colour palette for colour). Atomic: an existing file is replaced only by
    a complete new one."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_EXTENSIONS:
        raise DataError(path, f"unknown video format '{path.suffix}'; write one of "
                              f"{', '.join(sorted(VIDEO_EXTENSIONS))}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    frames = to_uint8(frames)
    if suffix == ".mp4":
        _write_mp4(path, frames, float(fps))
    else:
        _write_gif(path, frames, float(fps))
    log.debug("wrote %d frames to %s", len(frames), path)
    return path


def write_frames(folder: Path | str, frames: np.ndarray, prefix: str = "frame_") -> list[Path]:
    """Write each frame as ``folder/PREFIXnnnnn.png`` (zero-padded, so sorting by name keeps
    the order; lossless, so :func:`read_frames` gives uint8 frames back exactly). Each file
    is written atomically. Returns the paths in frame order."""
    folder = Path(folder)
    frames = to_uint8(frames)
    digits = max(5, len(str(len(frames) - 1)))
    paths = []
    for i, frame in enumerate(progress(frames, desc=f"writing {folder.name}", unit="frame")):
        ok, encoded = cv2.imencode(".png", frame if frame.ndim == 2 else _to_bgr(frame))
        if not ok:
            raise DataError(folder, f"frame {i} could not be encoded as PNG")
        paths.append(atomic_write(folder / f"{prefix}{i:0{digits}d}.png",
                                  lambda stream, data=encoded: stream.write(data.tobytes())))
    log.debug("wrote %d frames to %s", len(frames), folder)
    return paths
