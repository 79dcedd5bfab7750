"""Reading and writing image sequences: round trips through MP4, GIF and PNG folders, one
clear error naming the file for every bad input, and writes that never leave a broken file.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from bayesmotion.errors import DataError  # noqa: E402
from bayesmotion.imaging import video_files as video  # noqa: E402
from bayesmotion.imaging.video_files import (  # noqa: E402
    read_frames,
    read_image,
    write_frames,
    write_video,
)


def moving_bar(n: int = 8, height: int = 48, width: int = 64) -> np.ndarray:
    """Smooth grey frames (a soft bright bar sliding right over a gradient): what a lossy
    codec keeps well, so the round-trip tolerance can be tight."""
    rows, columns = np.mgrid[:height, :width]
    frames = []
    for t in range(n):
        bar = np.exp(-0.5 * ((columns - 10 - 5 * t) / 4.0) ** 2)
        frames.append(0.15 + 0.3 * rows / height + 0.5 * bar)
    return np.clip(np.array(frames), 0.0, 1.0)


def folder_files(folder) -> list[str]:
    return sorted(os.listdir(folder))


# -- round trips ---------------------------------------------------------------------------

def test_mp4_round_trip_keeps_count_size_rate_and_values(tmp_path):
    frames = moving_bar()
    path = write_video(tmp_path / "clip.mp4", frames, fps=25.0)
    back, fps = read_frames(path)
    assert back.shape == frames.shape and back.dtype == np.float64
    assert fps == pytest.approx(25.0)
    # MPEG-4 part 2 at OpenCV's default quality: smooth content comes back within a few
    # grey levels on average (measured 0.008, about 2 levels); allow 4x that, and no pixel
    # off by more than a fifth of the range (measured 0.03).
    error = np.abs(back - frames)
    assert error.mean() < 0.03 and error.max() < 0.2
    assert folder_files(tmp_path) == ["clip.mp4"]           # no temporary file left


def test_colour_frames_are_read_back_as_grey(tmp_path):
    frames = moving_bar(4)
    rgb = np.stack([frames, frames * 0.5, frames * 0.2], axis=-1)
    back, _ = read_frames(write_video(tmp_path / "colour.mp4", rgb, fps=10))
    grey = rgb @ np.array([0.299, 0.587, 0.114])
    assert back.shape == frames.shape
    assert np.abs(back - grey).mean() < 0.03


def test_gif_round_trip_is_exact_for_grey_and_keeps_repeated_frames(tmp_path):
    frames = (moving_bar(6) * 255).round().astype(np.uint8)
    frames[3] = frames[2]                           # GIF writers merge repeats: undo that
    back, fps = read_frames(write_video(tmp_path / "clip.gif", frames, fps=20))
    assert fps == pytest.approx(20.0)
    assert np.array_equal(np.rint(back * 255).astype(np.uint8), frames)


def test_png_folder_round_trip_is_exact_for_uint8(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(12, 20, 30), dtype=np.uint8)
    paths = write_frames(tmp_path / "frames", frames)
    assert [p.name for p in paths][:2] == ["frame_00000.png", "frame_00001.png"]
    back, fps = read_frames(tmp_path / "frames", fps=30)
    assert fps == 30.0
    assert np.array_equal(np.rint(back * 255).astype(np.uint8), frames)
    assert read_frames(tmp_path / "frames")[1] == 20.0       # the default rate
    assert read_frames(tmp_path / "frames", max_frames=5)[0].shape == (5, 20, 30)


def test_folders_are_ordered_by_frame_number_and_colour_and_16_bit_are_grey(tmp_path):
    folder = tmp_path / "shots"
    folder.mkdir()
    for number, level in [(10, 200), (2, 100), (1, 50)]:
        cv2.imwrite(str(folder / f"shot{number}.png"), np.full((4, 5, 3), level, np.uint8))
    (folder / "notes.txt").write_text("not a frame")
    back, _ = read_frames(folder)
    assert np.allclose(back[:, 0, 0] * 255, [50, 100, 200])      # 1, 2, 10 not 1, 10, 2
    deep = tmp_path / "deep.png"
    cv2.imwrite(str(deep), np.full((3, 3), 65535 // 4, np.uint16))
    assert read_image(deep) == pytest.approx(np.full((3, 3), 0.25), abs=1e-4)


def test_float_and_uint8_frames_write_alike(tmp_path):
    frames = (moving_bar(3) * 255).round().astype(np.uint8)
    write_frames(tmp_path / "a", frames)
    write_frames(tmp_path / "b", frames / 255.0)
    for name in folder_files(tmp_path / "a"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


# -- bad inputs ----------------------------------------------------------------------------

def check_error(path, match: str, **kwargs) -> DataError:
    with pytest.raises(DataError, match=match) as error:
        read_frames(path, **kwargs)
    assert os.path.basename(str(error.value.path)) in str(error.value)
    return error.value


def test_a_missing_path_names_it(tmp_path):
    error = check_error(tmp_path / "absent.mp4", "no such file")
    assert error.path.endswith("absent.mp4")


@pytest.mark.parametrize("name, content", [("random.mp4", os.urandom(2000)),
                                           ("notes.txt", b"hello, not a video"),
                                           ("empty.avi", b"")])
def test_a_file_that_is_not_a_video_names_it(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    error = check_error(path, "cannot be opened as a video|contains no frames")
    assert error.path.endswith(name)


def test_a_video_without_frames_names_it(tmp_path):
    path = tmp_path / "none.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20, (32, 32))
    writer.release()                                          # a header and no frame
    check_error(path, "none.mp4: (cannot be opened as a video|contains no frames)")


def test_a_video_frame_of_zero_size_names_the_file_and_frame(tmp_path, monkeypatch):
    path = write_video(tmp_path / "ok.mp4", moving_bar(3), fps=10)

    class EmptyFrames:
        """A capture whose second frame decodes to nothing (a damaged stream)."""

        def __init__(self, name):
            self.frames = [np.zeros((48, 64, 3), np.uint8), np.zeros((0, 0, 3), np.uint8)]

        def isOpened(self):
            return True

        def get(self, prop):
            return 10.0

        def read(self):
            return (True, self.frames.pop(0)) if self.frames else (False, None)

        def release(self):
            pass

    monkeypatch.setattr(video.cv2, "VideoCapture", EmptyFrames)
    error = check_error(path, "zero size")
    assert error.frame == 1 and "frame 1" in str(error)


def test_an_empty_folder_names_it(tmp_path):
    (tmp_path / "nothing").mkdir()
    (tmp_path / "nothing" / "readme.txt").write_text("no images here")
    check_error(tmp_path / "nothing", "nothing: contains no image files")


def test_images_of_different_sizes_name_the_first_that_differs(tmp_path):
    folder = tmp_path / "mixed"
    write_frames(folder, np.zeros((2, 10, 12), np.uint8))
    cv2.imwrite(str(folder / "frame_00002.png"), np.zeros((11, 12), np.uint8))
    cv2.imwrite(str(folder / "frame_00003.png"), np.zeros((9, 12), np.uint8))
    error = check_error(folder, "frame_00002.png: is 12x11 pixels but frame_00000.png")
    assert "12x10" in str(error)


def test_an_unreadable_image_in_a_folder_names_it(tmp_path):
    folder = tmp_path / "broken"
    write_frames(folder, np.zeros((2, 10, 12), np.uint8))
    (folder / "frame_00001.png").write_bytes(b"\x89PNG truncated")
    check_error(folder, "frame_00001.png: cannot be read as an image")
    (folder / "frame_00001.png").write_bytes(b"")
    check_error(folder, "frame_00001.png: cannot be read as an image")


def test_a_broken_gif_names_it(tmp_path):
    path = tmp_path / "broken.gif"
    path.write_bytes(b"GIF89a but nothing else")
    check_error(path, "broken.gif: cannot be read as a GIF")


# -- writing safely ------------------------------------------------------------------------

def test_an_unknown_extension_is_refused(tmp_path):
    with pytest.raises(DataError, match=r"clip.avi: unknown video format '.avi'"):
        write_video(tmp_path / "clip.avi", moving_bar(2), fps=10)
    assert folder_files(tmp_path) == []


def test_odd_sizes_are_refused_for_mp4_rather_than_cropped(tmp_path):
    with pytest.raises(DataError, match="even width and height.*63x47"):
        write_video(tmp_path / "odd.mp4", moving_bar(2, 47, 63), fps=10)
    back, _ = read_frames(write_video(tmp_path / "odd.gif", moving_bar(2, 47, 63), fps=10))
    assert back.shape == (2, 47, 63)


@pytest.mark.parametrize("frames, match", [
    (np.full((2, 8, 8), 1.5), r"\[0, 1\]"),
    (np.full((2, 8, 8), np.nan), "NaN"),
    (np.zeros((2, 8, 8), np.int32), "uint8"),
    (np.zeros((8, 8)), "shape"),
])
def test_bad_frames_are_refused_before_anything_is_written(tmp_path, frames, match):
    with pytest.raises(ValueError, match=match):
        write_video(tmp_path / "bad.gif", frames, fps=10)
    assert folder_files(tmp_path) == []


def test_a_failed_mp4_write_keeps_the_existing_file(tmp_path, monkeypatch):
    path = write_video(tmp_path / "keep.mp4", moving_bar(3), fps=10)
    before = path.read_bytes()
    real_writer = cv2.VideoWriter

    class FailingWriter:
        """Writes one real frame, then the disk fills up."""

        def __init__(self, name, *args):
            self.inner = real_writer(name, *args)
            self.count = 0

        def isOpened(self):
            return self.inner.isOpened()

        def write(self, frame):
            self.count += 1
            if self.count == 2:
                raise OSError("No space left on device")
            self.inner.write(frame)

        def release(self):
            self.inner.release()

    monkeypatch.setattr(video.cv2, "VideoWriter", FailingWriter)
    with pytest.raises(OSError, match="No space"):
        write_video(path, moving_bar(5), fps=10)
    assert path.read_bytes() == before
    assert folder_files(tmp_path) == ["keep.mp4"]


def test_a_writer_that_will_not_open_is_a_clear_error(tmp_path, monkeypatch):
    path = write_video(tmp_path / "keep.mp4", moving_bar(3), fps=10)
    before = path.read_bytes()

    class ClosedWriter:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return False

        def release(self):
            pass

    monkeypatch.setattr(video.cv2, "VideoWriter", ClosedWriter)
    with pytest.raises(DataError, match="keep.mp4: cannot be written: OpenCV's VideoWriter"):
        write_video(path, moving_bar(3), fps=10)
    assert path.read_bytes() == before
    assert folder_files(tmp_path) == ["keep.mp4"]


def test_a_failed_gif_or_png_write_keeps_the_existing_file(tmp_path, monkeypatch):
    gif = write_video(tmp_path / "keep.gif", moving_bar(3), fps=10)
    frames = write_frames(tmp_path / "frames", moving_bar(2))
    before = gif.read_bytes(), frames[0].read_bytes()

    def full_disk(*args, **kwargs):
        raise OSError("No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)      # the last step before the rename
    with pytest.raises(OSError):
        write_video(gif, moving_bar(4), fps=10)
    with pytest.raises(OSError):
        write_frames(tmp_path / "frames", moving_bar(2) * 0.5)
    assert (gif.read_bytes(), frames[0].read_bytes()) == before
    assert folder_files(tmp_path) == ["frames", "keep.gif"]
    assert folder_files(tmp_path / "frames") == ["frame_00000.png", "frame_00001.png"]


def test_frame_delays_are_expanded_within_the_frame_cap(tmp_path):
    """A GIF's frames at a constant rate: the shortest delay is the period and a frame shown
    k periods is repeated k times, but never past max_frames: a frame shown for 655 s next
    to one shown 10 ms would otherwise be 65,535 copies."""
    from PIL import Image

    path = tmp_path / "delays.gif"
    images = [Image.new("L", (8, 6), level) for level in (0, 128, 255)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=[10, 30, 655350],
                   loop=0)
    frames, fps = read_frames(path, max_frames=6)
    assert fps == pytest.approx(100.0) and len(frames) == 6
    levels = np.rint(frames[:, 0, 0] * 255).astype(int).tolist()
    assert levels == [0, 128, 128, 128, 255, 255]
    frames, _ = read_frames(path, max_frames=2)
    assert np.rint(frames[:, 0, 0] * 255).astype(int).tolist() == [0, 128]
    with pytest.raises(DataError, match=r"delays.gif: 6 frames of 8x6 pixels would need "
                                        r"0.0 GiB as float64, more than the 0.0 GiB allowed"):
        read_frames(path, max_frames=6, max_bytes=6 * 8 * 6 * 8 - 1)


@pytest.mark.parametrize("fps", [10.0, 30.0])
def test_a_folder_of_images_is_one_image_per_frame_at_the_experiments_rate(tmp_path, fps):
    """A folder has no rate: image k is frame k at whatever rate the experiment runs (a
    spring clicked on image 10 belongs to frame 10), not a 20 fps recording resampled."""
    from bayesmotion.pipeline.video_input import video_clip

    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(13):
        cv2.imwrite(str(folder / f"frame{k}.png"), np.full((16, 24), 10 * k, np.uint8))
    clip, frames = video_clip(str(folder), fps, ("a",), ())
    assert clip.n_frames == len(frames) == 13 and clip.fps == fps
    np.testing.assert_allclose(frames.mean(axis=(1, 2)) * 255.0, 10.0 * np.arange(13),
                               atol=1e-9)
