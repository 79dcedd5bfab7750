"""The image experiments end to end, as a user runs them: ``experiment=synthetic_video``
(rendered video where the truth is known, with and without springs) and ``experiment=video``
(a user's own video file and first-frame springs in pixels), and their bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

from conftest import user_video

FAST = ["segments.augment_angles_deg=[0]"]


@pytest.fixture(scope="module")
def walk():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]


@pytest.mark.slow
@pytest.mark.needs_opengl
def test_synthetic_video_reports_both_estimates_and_leaves_fig7_and_the_video(cli):
    result = cli(["experiment=synthetic_video", *FAST])
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    metrics = results["metrics"]
    with_springs = metrics["bayes"]["mpjpe_depth_aligned_mm"]
    without = metrics["without_springs"]["mpjpe_depth_aligned_mm"]
    assert np.isfinite(with_springs) and np.isfinite(without)
    assert with_springs < without            # the springs help
    # The second solve's non-converged segments are listed like the first's.
    assert isinstance(results["solver"]["compare_without"]["without_springs"]["failed"], list)
    assert results["observation_check"]["correlation_mean"] > 0.8
    figures = results["figures"]
    for name in ("fig7_input.png", "fig7_markers.png", "fig7_figure.png",
                 "walk_side_by_side.mp4"):
        assert f"figures/{name}" in figures
        assert (result.run_dir / "figures" / name).stat().st_size > 1000
    for extension in ("npz", "csv", "c3d", "bvh"):
        assert (result.run_dir / "sequences" / f"walk.{extension}").is_file()
    walk = results["sequences"]["walk"]
    assert walk["frames"] == 26 and walk["figure_fit_rms_mm"] < 50
    # The log names what was written as it is in the run, never the staging folder that
    # is renamed into place at the end.
    log_text = (result.run_dir / "run.log").read_text()
    assert "wrote figures/walk_side_by_side.mp4: 25 frames at 20 fps" in log_text
    assert "written to figures/" in log_text and "staging" not in log_text


@pytest.mark.slow
@pytest.mark.needs_opengl
def test_a_users_video_gives_the_same_outputs_without_metrics(cli, tmp_path, walk):
    video, clicks = user_video(tmp_path, walk)
    result = cli(["experiment=video", f"video.path={video}",
                  f"observations.springs.path={clicks}", *FAST])
    assert result.returncode == 0, result.output
    assert "no truth to score against" in result.stdout
    results = json.loads((result.run_dir / "results.json").read_text())
    assert results["metrics"] == {}
    assert results["data"]["test_sequences"] == ["my_walk"]
    for name in ("fig7_input.png", "fig7_markers.png", "fig7_figure.png",
                 "my_walk_side_by_side.mp4"):
        assert (result.run_dir / "figures" / name).is_file()
    track = np.load(result.run_dir / "sequences" / "my_walk.npz")["markers"]
    # 26 frames, segments of 10 every 5 and one on the last ten (segments.cover_end, as the
    # preset sets it): every frame is estimated, the last one too.
    assert track.shape == (26, 18, 3) and np.isfinite(track).all()
    assert results["data"]["test_segments"] == 5
    assert (result.run_dir / "sequences" / "my_walk.bvh").is_file()
    # The clicks pin the first frame: the recovered figure, projected through the camera
    # the run fitted to the video, lands on them. The clicks are within 1 px of the truth
    # and weigh as 2 px of noise (springs.std); the edge sensors pull too. Measured: 2.2 px
    # RMS (4.4 px at most); with the pixel rows flipped in the clicks' conversion (the
    # figure upside down) 62 px.
    (camera,) = results["cameras"]
    projected = ImageCamera(camera["azimuth_deg"], camera["width"], camera["height"],
                            camera["pixels_per_metre"], tuple(camera["centre_m"]))
    clicked = np.loadtxt(clicks, delimiter=",", skiprows=1, usecols=(3, 4))
    miss = np.linalg.norm(projected.to_pixels(track[0]) - clicked, axis=1)
    assert np.sqrt(np.mean(miss ** 2)) < 5.0, miss


@pytest.mark.parametrize("content, message", [
    (b"this is not a video", "my_walk.mp4"),
    (b"", "my_walk.mp4"),
])
def test_an_unreadable_or_empty_video_is_one_clear_error(cli, tmp_path, content, message):
    video = tmp_path / "my_walk.mp4"
    video.write_bytes(content)
    clicks = tmp_path / "clicks.csv"
    clicks.write_text("sequence,frame,marker,x,z\nmy_walk,0,pelvis,80,60\n")
    result = cli(["experiment=video", f"video.path={video}",
                  f"observations.springs.path={clicks}"])
    assert result.returncode == 2, result.output
    error = [line for line in result.stderr.splitlines() if line.startswith("bayesmotion:")]
    assert len(error) == 1 and message in error[0] and "Traceback" not in result.stderr
    assert not (result.run_dir / "results.json").exists()


def test_an_empty_image_folder_is_one_clear_error(cli, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    result = cli(["experiment=video", f"video.path={folder}"])
    assert result.returncode == 2, result.output
    assert "frames" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.needs_opengl
def test_springs_beyond_the_videos_length_name_the_line(cli, tmp_path, walk):
    video, clicks = user_video(tmp_path, walk)
    clicks.write_text(clicks.read_text() + "my_walk,400,pelvis,80,60\n")
    result = cli(["experiment=video", f"video.path={video}",
                  f"observations.springs.path={clicks}", *FAST])
    assert result.returncode == 2, result.output
    assert "line 20" in result.stderr and "frame 400 is out of range" in result.stderr
    assert not (result.run_dir / "results.json").exists()


def test_a_video_needs_its_path(cli):
    result = cli(["experiment=video"])
    assert result.returncode == 2
    assert "video.path" in result.stderr


def test_a_stated_scale_and_centre_fix_a_real_videos_camera():
    """video.pixels_per_metre with video.centre_m: the camera as given (what the studio's
    replay states), whatever the clicks; a centre that is not two numbers names its key."""
    from types import SimpleNamespace

    from bayesmotion.errors import ConfigError
    from bayesmotion.pipeline.video_input import fit_camera
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    train = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["run"])).load(20.0)
    clicks = {"head_top": (80.0, 20.0), "left_ankle": (70.0, 110.0)}
    stated = SimpleNamespace(pixels_per_metre=61.5, centre_m=[0.25, 0.875])
    camera = fit_camera(clicks, 160, 128, 0.0, stated, train)
    assert camera.pixels_per_metre == 61.5 and camera.centre == (0.25, 0.875)
    fitted = fit_camera(clicks, 160, 128, 0.0, SimpleNamespace(pixels_per_metre=61.5,
                                                              centre_m=None), train)
    assert fitted.centre != (0.25, 0.875)
    with pytest.raises(ConfigError, match="video.centre_m.*two numbers, got \\[0.25\\]"):
        fit_camera(clicks, 160, 128, 0.0, SimpleNamespace(pixels_per_metre=61.5,
                                                         centre_m=[0.25]), train)
