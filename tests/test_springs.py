"""User springs (paper Eq. 7): files, errors, and combining with another observation."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from bayesmotion.errors import DataError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import ObservationContext
from bayesmotion.plugins.closed_form import ClosedFormConfig, ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.mpjpe import per_segment_mpjpe, remove_depth_offset
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.springs import SpringsConfig, SpringsObservation, read_springs
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments


@pytest.fixture(scope="module")
def data():
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != "walk"], [0, 90]),
                         10, 5)
    test = cut_segments([c for c in clips if c.name == "walk"], 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=50))
    return prior.fit(train.segments, np.random.default_rng(0)), test


def springs(**options) -> SpringsObservation:
    return SpringsObservation(SpringsConfig(plugin="springs", **options))


def test_one_spring_per_frame_lowers_the_error_of_an_unseen_marker(data):
    prior, test = data
    layout = test.layout
    hand = layout.marker_names.index("left_hand")
    camera = OrthographicObservation(OrthographicConfig(plugin="orthographic",
                                                        missing_markers=["left_hand"]))
    with_springs = CompositeObservation(
        [camera, springs(every_n_frames=1, markers=["left_hand"], std=0.01)])
    solver = ClosedFormSolver(ClosedFormConfig(plugin="closed_form"))
    truth = layout.unflatten(test.segments)
    errors = []
    for observation in (camera, with_springs):
        batch = observation.observe(test, np.random.default_rng(1), {"walk": 26})
        estimate = layout.unflatten(prior.decode(
            solver.solve(prior, observation, batch, layout).coeffs))
        # The figure's depth offset is unobservable either way: remove it, then measure the
        # hand alone.
        aligned = remove_depth_offset(estimate, truth, camera.view_direction())
        errors.append(per_segment_mpjpe(aligned[:, :, [hand]], truth[:, :, [hand]]).mean()
                      * 1000)
    without, with_ = errors
    # Unseen, the hand is wherever the prior puts it; one click per frame with 1 cm noise
    # pins its image position, which also constrains its depth through the prior.
    assert with_ < 0.7 * without, errors


def test_composite_closed_form_equals_the_dense_posterior(data):
    prior, test = data
    layout = test.layout
    observation = CompositeObservation([
        OrthographicObservation(OrthographicConfig(plugin="orthographic", noise_std=0.01)),
        springs(every_n_frames=3, markers=["left_knee"], std=0.002)])
    batch = observation.observe(test, np.random.default_rng(2), {"walk": 26})
    coeffs = ClosedFormSolver(ClosedFormConfig(plugin="closed_form")).solve(
        prior, observation, batch, layout).coeffs
    p, lam = observation.matrix(layout), np.diag(prior.variances_)
    for i in range(len(batch)):
        rows = batch.mask[i]
        a = p[rows] @ prior.basis_
        sigma = np.diag(observation.batch_noise_std(batch, layout)[i, rows] ** 2)
        expected = lam @ a.T @ np.linalg.solve(a @ lam @ a.T + sigma,
                                               batch.values[i, rows] - p[rows] @ prior.mean_)
        np.testing.assert_allclose(coeffs[i], expected, rtol=1e-8,
                                   atol=1e-8 * np.abs(expected).max())


def test_springs_from_csv_and_json_land_on_their_segments(tmp_path, data):
    _, test = data
    csv_file = tmp_path / "clicks.csv"
    csv_file.write_text("sequence,frame,marker,x,z,std\nwalk,7,left_knee,0.25,0.5,0.02\n"
                        "walk,7,right_hand,0.1,1.1\n")
    json_file = tmp_path / "clicks.json"
    json_file.write_text(json.dumps({"springs": [
        {"sequence": "walk", "frame": 7, "marker": "left_knee", "x": 0.25, "z": 0.5,
         "std": 0.02},
        {"sequence": "walk", "frame": 7, "marker": "right_hand", "x": 0.1, "z": 1.1}]}))
    layout = test.layout
    for path in (csv_file, json_file):
        batch = springs(path=str(path), std=0.05).observe(test, np.random.default_rng(0),
                                                          {"walk": 26})
        # Frame 7 is in the segments starting at 0 and 5 (10 frames each), not 10 or 15.
        assert batch.mask.sum(axis=1).tolist() == [4, 4, 0, 0]
        knee = layout.marker_names.index("left_knee")
        column = 2 * ((7 - 5) * layout.n_markers + knee)
        np.testing.assert_array_equal(batch.values[1, column:column + 2], [0.25, 0.5])
        assert batch.noise_std[1, column] == 0.02
        hand = 2 * ((7 - 0) * layout.n_markers + layout.marker_names.index("right_hand"))
        assert batch.noise_std[0, hand] == 0.05              # the default std


@pytest.mark.parametrize("azimuth", [0.0, 35.0])
def test_clicks_in_pixels_become_the_points_the_camera_draws_there(tmp_path, data, azimuth):
    """A click at the pixel where the video's camera draws a marker is the marker's own
    image-plane point: rows count down from the top of the image, metres up."""
    _, test = data
    camera = ImageCamera(azimuth, 160, 128, 80.0, (0.2, 0.9))
    knee = test.layout.marker_names.index("left_knee")
    truth = test.layout.unflatten(test.segments)[1, 2, knee]         # frame 7 (5 + 2)
    u, v = camera.to_pixels(truth)
    clicks = tmp_path / "clicks.csv"
    clicks.write_text(f"sequence,frame,marker,x,z,std\nwalk,7,left_knee,{float(u)!r},"
                      f"{float(v)!r},3.0\n")
    observation = springs(path=str(clicks), units="pixels", azimuth_deg=azimuth)
    observation.bind(ObservationContext(camera=camera))
    batch = observation.observe(test, np.random.default_rng(0), {"walk": 26})
    column = 2 * (2 * test.layout.n_markers + knee)
    np.testing.assert_allclose(batch.values[1, column:column + 2], camera.image_plane(truth),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(camera.pixels_to_plane(camera.to_pixels(truth)),
                               camera.image_plane(truth), rtol=0, atol=1e-12)
    assert batch.noise_std[1, column] == pytest.approx(3.0 / 80.0)


@pytest.mark.parametrize("content, message", [
    ("sequence,frame,marker,x,z\nwalk,3,left_hnd,0.1,1\n", "line 2: unknown marker 'left_hnd'"),
    ("sequence,frame,marker,x,z\nwalk,30,left_hand,0.1,1\n", "line 2: frame 30 is out of range"),
    ("sequence,frame,marker,x,z\nwalk,3,left_hand,abc,1\n", "line 2: x is not a number"),
    ("sequence,frame,marker,x,z\nwalk,1.5,left_hand,0,1\n", "line 2: frame must be a whole"),
    ("sequence,frame,marker,x,z\nwalk,1,left_hand,0,nan\n", "line 2: z is not finite"),
    ("sequence,frame,marker,x\nwalk,1,left_hand,0\n", "line 1: the header must name"),
    ("sequence,frame,marker,x,z,std\nwalk,1,left_hand,0,1,-2\n", "line 2: std must be in "
                                                                  "[1e-09, 1e+06]"),
    ("sequence,frame,marker,x,z\nwalk,1,left_hand,0,1\nwalk,1,left_hand,0,2\n",
     "line 3: 'walk' frame 1: marker 'left_hand' has a spring on line 2 already"),
    ("sequence,frame,marker,x,z,x\nwalk,1,left_hand,0,1,2\n", "line 1: the header names x "
                                                             "twice"),
    ("sequence,frame,marker,x,z,std\nwalk,1,left_hand,0,1,1e-300\n", "line 2: std must be in "
                                                                     "[1e-09, 1e+06] (in the "
                                                                     "springs' units), got "
                                                                     "1e-300"),
    ("sequence,frame,marker,x,z\nwalk,1,left_hand,0\n", "line 2: missing z"),
    ("sequence,frame,marker,x,z\nwalk,1,left_hand,0,1,2\n", "line 2: 6 values"),
])
def test_bad_springs_files_name_the_line(tmp_path, data, content, message):
    _, test = data
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(DataError, match=re.escape(message)):
        springs(path=str(path)).observe(test, np.random.default_rng(0), {"walk": 26})


def test_bad_json_names_the_line(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('[{"sequence": "walk",\n "frame": }]')
    with pytest.raises(DataError, match="bad.json, line 2: not valid JSON"):
        read_springs(path, 0.01)


def test_springs_in_a_run_through_the_config(cli, tmp_path):
    clicks = tmp_path / "clicks.csv"
    clicks.write_text("sequence,frame,marker,x,z\nwalk,3,left_hand,0.1,1.0\n")
    result = cli(["experiment=quick", "analysis.figures=false",
                  "+observation@observations.springs=springs",
                  f"observations.springs.path={clicks}"])
    assert result.returncode == 0, result.output
    estimates = np.load(result.run_dir / "estimates.npz")
    # The springs' values follow the camera's (L * M * 2 = 360 each), and of them exactly
    # the one click is observed: two values, in walk's first segment (frames 0-9) only.
    camera = 10 * 18 * 2
    assert estimates["mask"].shape[1] == estimates["projection"].shape[0] == 2 * camera
    walk = estimates["sequence"] == "walk"
    springs_seen = estimates["mask"][:, camera:]
    assert springs_seen.sum() == 2 and springs_seen[walk][0].sum() == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("sequence,frame,marker,x,z\nwalk,99,left_hand,0.1,1.0\n")
    failed = cli(["experiment=quick", "+observation@observations.springs=springs",
                  f"observations.springs.path={bad}"])
    assert failed.returncode == 2 and "line 2: frame 99 is out of range" in failed.stderr
    assert not (failed.run_dir / "results.json").exists()
