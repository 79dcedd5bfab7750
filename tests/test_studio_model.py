"""The studio's session state without a browser (bayesmotion.studio.model, .loading,
.exports, .access): every change the page makes, its refusals, the saved springs, undo and
redo, the tracked range, the picked person, the exports, and the command line's errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bayesmotion.errors import ConfigError, DataError
from bayesmotion.plugins.springs import read_springs
from bayesmotion.studio import exports
from bayesmotion.studio.access import SessionFiles, is_loopback
from bayesmotion.studio.loading import camera_on_person, guessed_camera, load_source
from bayesmotion.studio.model import StudioError, StudioModel

pytestmark = pytest.mark.needs_opengl

#: Quick to build: the walk's edge sensors alone, gauss_newton from the prior's mean only.
QUICK = ["solver.starts=[prior_mean]"]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return load_source(None, QUICK, tmp_path_factory.mktemp("studio") / "walk")


@pytest.fixture
def model(source):
    for path in source.output_dir.glob("*"):
        path.unlink()
    return StudioModel(source)


@pytest.fixture(scope="module")
def with_a_spring(source):
    """One session for the refusals (which change nothing), with a spring on frame 8."""
    model = StudioModel(source)
    model.place(8, "chest", *true_pixel(model, 8, "chest"))
    return model


def true_pixel(model: StudioModel, frame: int, marker: str) -> np.ndarray:
    return model.pixels(model.clip.markers[frame, model.marker_names.index(marker)])


def test_a_spring_re_solves_its_segments_and_is_saved(model):
    assert read_springs(model.springs_path, 0.01) == []
    before, track = model.score(), model.track()
    u, v = true_pixel(model, 20, "left_hand")
    redraw = model.place(20, "left_hand", u, v)
    # frame 20 lies in one segment of the 26-frame walk (starts 0, 5, 10, 15): frames
    # 15-24 move, nothing else does
    assert redraw.segments == 1
    assert set(redraw.frames) <= set(range(15, 25)) and 20 in redraw.frames
    moved = np.flatnonzero(np.any(np.abs(model.track() - track) > 1e-9, axis=(1, 2)))
    assert set(moved) <= set(range(15, 25))
    assert redraw.score == pytest.approx(model.score()) and redraw.score < before
    saved = read_springs(model.springs_path, 0.01)
    assert [(s.sequence, s.frame, s.marker) for s in saved] == [("walk", 20, "left_hand")]
    # saved in the springs model's units (image-plane metres), back at the pixel clicked
    assert np.allclose(model.camera.plane_to_pixels(np.array([saved[0].x, saved[0].z])),
                       [u, v], atol=1e-9)
    assert saved[0].std == pytest.approx(model.source.spring_std_px /
                                         model.camera.pixels_per_metre)
    assert model.springs_on(20)["left_hand"] == pytest.approx((u, v))
    # the estimate follows the spring: the hand is drawn near where it was dropped
    hand = model.pixels(model.track()[20, model.marker_names.index("left_hand")])
    assert np.hypot(*(hand - [u, v])) < 1.0


def test_moving_a_spring_replaces_it(model):
    u, v = true_pixel(model, 12, "head_top")
    model.place(12, "head_top", u + 3, v)
    model.place(12, "head_top", u, v)
    assert len(model.springs()) == 1
    assert model.springs_on(12)["head_top"] == pytest.approx((u, v))


@pytest.mark.parametrize("change, message", [
    (lambda m: m.place(20, "left_hand", -3.0, 40.0), "outside the image"),
    (lambda m: m.place(20, "left_hand", 40.0, 128.0), "outside the image"),
    (lambda m: m.place(20, "left_hand", float("nan"), 40.0), "not a finite pixel"),
    (lambda m: m.place(26, "left_hand", 40.0, 40.0), "outside the tracked range"),
    (lambda m: m.place(-1, "left_hand", 40.0, 40.0), "outside the tracked range"),
    (lambda m: m.place(2.5, "left_hand", 40.0, 40.0), "whole number"),
    (lambda m: m.place(20, "left_paw", 40.0, 40.0), "unknown marker 'left_paw'"),
    (lambda m: m.remove(20, "left_hand"), "no spring on 'left_hand'"),
    (lambda m: m.redo(), "nothing to redo"),
    (lambda m: m.set_range(0, 5), "at least one segment of 10 frames"),
    (lambda m: m.set_range(10, 40), "must lie in frames 0 to 25"),
    (lambda m: m.pick_person(500.0, 10.0), "outside the image"),
])
def test_a_refused_change_changes_nothing(with_a_spring, change, message):
    model = with_a_spring
    saved = model.springs_path.read_bytes()
    state = (model.revision, model.track().copy(), model.springs(), model.range)
    with pytest.raises(StudioError, match=message):
        change(model)
    assert model.springs_path.read_bytes() == saved
    assert model.revision == state[0] and model.range == state[3]
    assert model.springs() == state[2]
    np.testing.assert_array_equal(model.track(), state[1])


def test_a_fresh_session_has_nothing_to_undo(model):
    saved, revision = model.springs_path.read_bytes(), model.revision
    with pytest.raises(StudioError, match="nothing to undo"):
        model.undo()
    assert model.springs_path.read_bytes() == saved and model.revision == revision


def test_undo_and_redo_walk_the_history(model):
    original = model.track().copy()
    first = true_pixel(model, 20, "left_hand")
    second = true_pixel(model, 3, "right_ankle")
    model.place(20, "left_hand", *first)
    one = model.track().copy()
    assert np.nanmax(np.abs(one - original)) > 0.05       # the spring moved the figure
    model.place(3, "right_ankle", *second)
    model.remove(20, "left_hand")
    assert [s.marker for s in model.springs()] == ["right_ankle"]
    model.undo()
    assert {s.marker for s in model.springs()} == {"right_ankle", "left_hand"}
    model.undo()
    model.undo()
    assert model.springs() == [] and not model.can_undo and model.can_redo
    assert read_springs(model.springs_path, 0.01) == []
    # back where it started: the same energy minimum, found again from the changed start.
    # The video presets stop at a predicted decrease of 1e-6 of the energy, where the
    # energy is flattest: along the line of sight (y), which the image hardly sees, and the
    # blend chains each segment's depth to the last. Measured: 2.2 mm in the image plane,
    # 8.3 mm in depth; the undone spring alone moved the hand by 87 mm.
    def close(a, b):
        difference = np.abs(a - b)
        return np.nanmax(difference[..., [0, 2]]) < 5e-3 and \
            np.nanmax(difference[..., 1]) < 2e-2

    assert close(model.track(), original)
    model.redo()
    assert close(model.track(), one)
    # a new change after undo forgets the undone future
    model.place(5, "chest", *true_pixel(model, 5, "chest"))
    assert not model.can_redo


def test_the_tracked_range_limits_the_estimate_and_keeps_outer_springs(model):
    model.place(22, "left_hand", *true_pixel(model, 22, "left_hand"))
    model.set_range(0, 16)
    track = model.track()
    assert np.all(np.isnan(track[16:]))
    assert np.all(np.isfinite(track[:15]))
    assert len(model.session.segments) == 2
    # the spring on frame 22 is outside: kept in the file and the page, not used
    assert [s.frame for s in read_springs(model.springs_path, 0.01)] == [22]
    with pytest.raises(StudioError, match="outside the tracked range"):
        model.place(20, "chest", 40.0, 40.0)
    model.set_range(0, 26)
    assert np.all(np.isfinite(model.track()[:25]))


def two_walkers(source, offset: float = 0.6):
    """The walk's video with a second walker beside the first (both drawn by pyrender,
    ``offset`` metres to either side), and each walker's true pixels per frame."""
    from bayesmotion.plugins.pyrender_renderer import PyrenderRenderer

    clip, camera = source.clip, source.camera
    shift = np.array([offset, 0.0, 0.0])
    left, right = clip.markers - shift, clip.markers + shift
    renderer = PyrenderRenderer()
    frames = np.maximum(renderer.render(left, clip.sticks, camera),
                        renderer.render(right, clip.sticks, camera))
    return frames, camera.to_pixels(left), camera.to_pixels(right)


def test_picking_a_person_tracks_that_one(source, tmp_path):
    import dataclasses

    frames, left, right = two_walkers(source)
    model = StudioModel(dataclasses.replace(source, frames=frames,
                                            output_dir=tmp_path / "two"))
    for person, other in ((right, left), (left, right)):
        u, v = person[0].mean(axis=0)
        model.pick_person(u, v)
        # the camera puts the training figures' mean centroid on the click ...
        train = np.concatenate([c.markers for c in source.train_clips]).reshape(-1, 3)
        assert np.allclose(model.camera.to_pixels(np.nanmean(train, axis=0)), [u, v],
                           atol=1e-6)
        # ... and the estimate follows that walker through the clip, not the other one
        # (they are 0.6 m = 38 px to either side of the walk's place; the edge sensors
        # alone leave the figure's centroid some 15-25 px off the one it follows)
        estimate = model.pixels(model.track()[:25])
        to_person = np.linalg.norm(estimate.mean(axis=1) - person[:25].mean(axis=1), axis=-1)
        to_other = np.linalg.norm(estimate.mean(axis=1) - other[:25].mean(axis=1), axis=-1)
        assert np.all(to_person + 20.0 < to_other), (to_person, to_other)


def test_camera_on_person_keeps_the_scale(source):
    camera = camera_on_person(source.camera, (10.0, 20.0), source.train_clips)
    assert camera.pixels_per_metre == source.camera.pixels_per_metre
    assert (camera.width, camera.height) == (source.camera.width, source.camera.height)


def test_a_guessed_camera_fits_the_figure_in_the_image(source):
    frames = np.zeros((3, 240, 320))
    camera = guessed_camera(frames, 0.0, source.train_clips)
    pixels = camera.to_pixels(np.concatenate([c.markers for c in source.train_clips]))
    rows = pixels[..., 1]
    heights = np.nanmax(rows, axis=1) - np.nanmin(rows, axis=1)
    assert np.nanmedian(heights) == pytest.approx(0.6 * 240, rel=1e-6)
    # the training figures' centroid (they travel: runs, cartwheels) on the image centre
    assert np.allclose(np.nanmean(pixels.reshape(-1, 2), axis=0), [159.5, 119.5], atol=1e-6)


def test_every_format_is_written_from_the_estimate(model):
    model.place(20, "left_hand", *true_pixel(model, 20, "left_hand"))
    written = {extension: exports.export(model, extension) for extension in
               exports.formats()}
    assert set(written) == {".bvh", ".c3d", ".csv", ".npz", ".trc", ".mp4"}
    for path in written.values():
        assert path.parent == model.source.output_dir and path.stat().st_size > 0
    with np.load(written[".npz"]) as data:
        markers = data["markers"]
    covered = np.all(np.isfinite(model.track()), axis=(1, 2))
    np.testing.assert_allclose(markers, model.track()[covered], atol=1e-9)
    with pytest.raises(StudioError, match="no installed exporter writes '.xyz'"):
        exports.export(model, ".xyz")


def test_session_files_are_served_by_name_only(tmp_path):
    files = SessionFiles()
    path = tmp_path / "walk.csv"
    path.write_text("x")
    assert files.add(path) == "walk.csv"
    assert files.get("walk.csv") == path
    for name in ("../walk.csv", str(path), "springs.csv", "", ".."):
        assert files.get(name) is None


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.0.0.2", True),
                                            ("::1", True), ("localhost", True),
                                            ("0.0.0.0", False), ("192.168.1.4", False),
                                            ("::", False), ("example.org", False)])
def test_which_hosts_are_loopback(host, loopback):
    assert is_loopback(host) == loopback


def test_resuming_a_session_reads_its_saved_springs(source, model):
    model.place(20, "left_hand", *true_pixel(model, 20, "left_hand"))
    again = StudioModel(load_source(None, QUICK, source.output_dir))
    assert [(s.frame, s.marker) for s in again.springs()] == [(20, "left_hand")]
    np.testing.assert_allclose(again.track(), model.track(), atol=1e-3, equal_nan=True)


def replayed(model: StudioModel, tmp_path, sequence: str) -> np.ndarray:
    """The track of the batch run the page's command makes, run in ``tmp_path/run``."""
    import shlex

    command = shlex.split(model.replay_command())
    assert command[0] == "bayesmotion"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", *command[1:],
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True,
                          text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    with np.load(tmp_path / "run" / "sequences" / f"{sequence}.npz") as data:
        return data["markers"]


@pytest.mark.slow
def test_a_session_replays_as_a_batch_run(source, model, tmp_path):
    """The command the page prints, run as a batch run on the saved springs, gives the
    track a session solved from scratch on them gives."""

    for frame, marker in ((20, "left_hand"), (4, "right_ankle"), (11, "head_top")):
        model.place(frame, marker, *true_pixel(model, frame, marker))
    batch = replayed(model, tmp_path, "walk")
    fresh = StudioModel(load_source(None, QUICK, source.output_dir)).track()
    assert batch.shape == fresh.shape                    # the whole clip; NaN where no
    np.testing.assert_allclose(batch, fresh, atol=1e-6)  # segment covers a frame
    # and the run's directory opens in the studio as that run: its overrides, its springs
    reopened = StudioModel(load_source(str(tmp_path / "run"), [], tmp_path / "again"))
    assert [(s.frame, s.marker) for s in reopened.springs()] == \
        [(s.frame, s.marker) for s in model.springs()]
    np.testing.assert_allclose(reopened.track(), batch, atol=1e-6)


def test_a_users_video_without_clicks_starts_from_a_guessed_camera(tmp_path):
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    from conftest import user_video

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    video, clicks = user_video(tmp_path, walk)
    guessed = load_source(str(video), ["solver.starts=[prior_mean]"], tmp_path / "guess")
    assert guessed.clip.name == "my_walk" and not np.isfinite(guessed.clip.markers).any()
    assert guessed.cover_end          # a user's video is estimated to its last frame
    assert guessed.initial_springs == []
    assert guessed.camera == guess_for(guessed)
    # with the clicks of frame 0 the camera is fitted to them, as experiment=video fits it
    clicked = load_source(str(video), ["solver.starts=[prior_mean]",
                                       f"observations.springs.path={clicks}"],
                          tmp_path / "clicked")
    assert len(clicked.initial_springs) == 18
    # (the scale from the longest stick clicked, against the training figures' lengths:
    # within the spread of people's limb lengths of the camera that drew the video)
    from bayesmotion.imaging.camera import ImageCamera

    drawn = ImageCamera.framing(walk.markers, 0.0, 160, 128)
    assert clicked.camera.pixels_per_metre == pytest.approx(drawn.pixels_per_metre, rel=0.15)
    assert guessed.camera.pixels_per_metre != pytest.approx(clicked.camera.pixels_per_metre)
    model = StudioModel(clicked)
    assert model.score() is None and not model.has_truth
    assert model.springs_path.is_file()
    # The session covers the video to its last frame (segments.cover_end from the preset):
    # 26 frames in segments of 10 every 5 and one on the last ten.
    assert len(model.session.segments) == 5 and np.isfinite(model.track()).all()


def test_opening_another_video_replaces_the_session_or_changes_nothing(source, model,
                                                                      tmp_path, monkeypatch):
    from bayesmotion.studio.workspace import Workspace

    monkeypatch.chdir(tmp_path)              # the opened video's outputs/studio/NAME

    from conftest import user_video

    workspace = Workspace(model, QUICK)
    model.place(20, "left_hand", *true_pixel(model, 20, "left_hand"))
    saved = model.springs_path.read_bytes()
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video" * 20)
    for path, reason in ((broken, "broken.mp4"), (tmp_path / "none.mp4", "no such video")):
        with pytest.raises(StudioError, match=f"cannot open {path}: .*{reason}"):
            workspace.open(str(path))
        assert workspace.model is model and workspace.generation == 0
        assert model.springs_path.read_bytes() == saved
    walk = source.clip
    video, _ = user_video(tmp_path, walk)
    opened = workspace.open(str(video))
    assert workspace.model is opened and workspace.generation == 1
    assert opened.clip.name == "my_walk" and opened.n_frames == walk.n_frames
    assert model.springs_path.read_bytes() == saved        # the other session's, untouched


def guess_for(source):
    return guessed_camera(source.frames, source.camera.azimuth_deg, source.train_clips)


# ---------------------------------------------------------------------- the command line
def studio_cli(args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "bayesmotion", "studio", *args,
                           "--no-browser"], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["missing.mp4"], "missing.mp4: no such video"),
    (["a.mp4", "b.mp4"], "one PATH at most"),
    (["--port", "0"], "--port must be 1 to 65535"),
    (["--port", "http"], "invalid int value"),
    (["prior.n_componets=3"], "n_componets"),
    (["observation=orthographic"], "does not observe images"),
])
def test_bad_command_lines_are_one_line(tmp_path, args, message):
    done = studio_cli(args, tmp_path)
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines()
             if line.startswith("bayesmotion studio: error")]
    assert len(lines) == 1 and message in lines[0], done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "outputs").exists()


def test_an_unreadable_video_leaves_the_saved_springs_alone(tmp_path):
    video = tmp_path / "broken.mp4"
    video.write_bytes(b"not a video at all" * 10)
    folder = tmp_path / "session"
    folder.mkdir()
    (folder / "springs.csv").write_text("sequence,frame,marker,x,z,std\n"
                                        "broken,0,chest,80,40,2\n")
    saved = (folder / "springs.csv").read_bytes()
    done = studio_cli([str(video), "--output", str(folder)], tmp_path)
    assert done.returncode == 2
    assert "broken.mp4" in done.stderr and "Traceback" not in done.stderr
    assert (folder / "springs.csv").read_bytes() == saved
    assert sorted(p.name for p in folder.iterdir()) == ["springs.csv"]


def test_a_port_in_use_is_refused_before_the_estimate(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = studio_cli(["--port", str(port)], tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"config key '--port': 127.0.0.1:{port} cannot be served" in done.stderr
    assert "estimating" not in done.stderr and not (tmp_path / "outputs").exists()


def test_reopening_with_the_first_clicks_resumes_the_saved_session(tmp_path, caplog):
    """The user guide's command, run again: the session saved since (its corrections) is
    resumed, not overwritten by the clicks it began from; another video of the same name
    is refused that folder; a file's spring on a frame the video lacks is refused as a
    run refuses it."""
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    from conftest import user_video

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    video, clicks = user_video(tmp_path, walk)
    given = QUICK + [f"observations.springs.path={clicks}"]
    folder = tmp_path / "session"
    first = StudioModel(load_source(str(video), given, folder))
    first.place(12, "left_hand", 40.0, 50.0)                     # a correction, saved
    saved = (folder / "springs.csv").read_text()
    with caplog.at_level("WARNING"):
        again = StudioModel(load_source(str(video), given, folder))
    assert "resuming the session saved in" in caplog.text
    assert (12, "left_hand") in {(s.frame, s.marker) for s in again.springs()}
    assert (folder / "springs.csv").read_text() == saved
    # another my_walk.mp4 elsewhere: not this session's
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / video.name).write_bytes(video.read_bytes())
    with pytest.raises(ConfigError, match=r"--output.*holds the session of .*my_walk.mp4, "
                                          r"not of .*elsewhere/my_walk.mp4"):
        load_source(str(other / video.name), QUICK, folder)
    # a spring beyond the video's 26 frames: refused, naming the file's line
    late = tmp_path / "late.csv"
    late.write_text(clicks.read_text() + "my_walk,400,pelvis,80.0,60.0\n")
    with pytest.raises(DataError, match=r"late.csv, line 20: frame 400 is out of range: "
                                        r"'my_walk' has frames 0 to 25"):
        load_source(str(video), QUICK + [f"observations.springs.path={late}"],
                    tmp_path / "late")


@pytest.mark.slow
def test_a_users_video_replays_with_the_camera_the_session_left(tmp_path):
    """A guessed camera, moved to a picked person, with springs off frame 0: the command the
    page prints states that camera, so the batch run gives the page's track; reopening the
    session sees the video through it again."""
    import shlex

    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    from conftest import user_video

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    video, _ = user_video(tmp_path, walk)
    folder = tmp_path / "session"
    model = StudioModel(load_source(str(video), QUICK, folder))
    for frame, marker, pixel in ((5, "left_hand", (60.0, 70.0)), (12, "head_top", (82.0, 20.0)),
                                 (20, "right_ankle", (75.0, 115.0))):
        model.place(frame, marker, *pixel)
    guessed = model.camera
    model.pick_person(70.0, 64.0)
    assert model.camera != guessed
    assert f"video.pixels_per_metre={model.camera.pixels_per_metre!r}" in shlex.split(
        model.replay_command())
    batch = replayed(model, tmp_path, "my_walk")
    np.testing.assert_allclose(batch, model.track(), atol=1e-6)
    reopened = StudioModel(load_source(str(video), QUICK, folder))
    assert reopened.camera == model.camera
    np.testing.assert_allclose(reopened.track(), model.track(), atol=1e-6)


def test_two_videos_of_one_name_get_session_folders_of_their_own(tmp_path, monkeypatch):
    import json

    from bayesmotion.studio.loading import SESSION_FILE, default_session_folder

    monkeypatch.chdir(tmp_path)
    first, second = tmp_path / "a" / "walk.mp4", tmp_path / "b" / "walk.mp4"
    assert default_session_folder("walk", str(first)) == tmp_path.joinpath(
        "outputs", "studio", "walk").relative_to(tmp_path)
    folder = tmp_path / "outputs" / "studio" / "walk"
    folder.mkdir(parents=True)
    (folder / SESSION_FILE).write_text(json.dumps({"source": str(first.resolve())}))
    assert default_session_folder("walk", str(first)).name == "walk"      # its own again
    assert default_session_folder("walk", str(second)).name == "walk_2"   # not the other's
    assert default_session_folder("walk", None).name == "walk"            # synthetic
