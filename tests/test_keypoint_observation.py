"""Observations of 2-D keypoints through a camera (plugins/keypoint_observation.py), the prior
free to stand anywhere (pca_gaussian's translation_std), and lifting runs: synthetic
detections through OpenPose JSON (experiment=keypoints), a user's files
(experiment=keypoints_file) on the real Pose2Sim detections, the recovered 3-D projected
back onto the keypoints."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bayesmotion import ConfigError, ObservationContext
from bayesmotion.keypoints.layouts import BODY_25B
from bayesmotion.keypoints.pose2sim import calibration_world
from bayesmotion.keypoints.tracking import KeypointTrack
from bayesmotion.plugins.cameras import (
    OrthographicCamera,
    OrthographicCameraConfig,
    PinholeCamera,
    PinholeConfig,
)
from bayesmotion.plugins.keypoint_observation import (
    AffineKeypointsObservation,
    KeypointsConfig,
    KeypointsObservation,
)
from bayesmotion.plugins.marker_sets import COMMON_MARKERS, COMMON_STICKS
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import SegmentLayout

from conftest import SHARED_DATA, require, run_cli

LAYOUT = SegmentLayout(4, COMMON_MARKERS)


def _segments(rng, n=3) -> np.ndarray:
    """Segments of 17 points scattered over a person-sized box at the origin."""
    points = rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 1.8], (n, LAYOUT.n_frames, 17, 3))
    return LAYOUT.flatten(points)


def _track(frames: int) -> KeypointTrack:
    return KeypointTrack("clip", BODY_25B, np.zeros((frames, 25, 2)), np.ones((frames, 25)),
                         np.zeros(frames, dtype=np.int64), 20.0, "memory")


def _bound(model, camera):
    model.bind(ObservationContext(camera_model=camera, keypoints={"clip": _track(8)},
                                  marker_names=COMMON_MARKERS))
    return model


def test_the_frame_jacobians_are_those_of_the_prediction():
    rng = np.random.default_rng(0)
    model = _bound(KeypointsObservation(), PinholeCamera(PinholeConfig(plugin="pinhole")))
    segments = _segments(rng)
    blocks = model.frame_jacobians(segments, LAYOUT)
    full = model.jacobian(segments, LAYOUT)
    step = 1e-6
    numeric = np.stack([(model.predict(segments + step * e, LAYOUT)
                         - model.predict(segments - step * e, LAYOUT)) / (2 * step)
                        for e in np.eye(LAYOUT.dim)], axis=-1)
    # Central differences: error about step^2 f / z^4 (~1e-10 px/m) plus rounding ~1e-7.
    np.testing.assert_allclose(full, numeric, atol=1e-4)
    width = 17 * 3
    for f in range(LAYOUT.n_frames):
        rows = slice(f * blocks.shape[2], (f + 1) * blocks.shape[2])
        np.testing.assert_array_equal(full[:, rows, f * width:(f + 1) * width], blocks[:, f])


def test_the_casadi_form_is_the_prediction():
    import casadi

    rng = np.random.default_rng(1)
    model = _bound(KeypointsObservation(), PinholeCamera(PinholeConfig(plugin="pinhole")))
    segment = _segments(rng, 1)
    symbol = casadi.MX.sym("x", LAYOUT.dim)
    function = casadi.Function("f", [symbol], [model.casadi_predict(symbol, LAYOUT)])
    np.testing.assert_allclose(np.asarray(function(segment[0])).ravel(),
                               model.predict(segment, LAYOUT)[0], atol=1e-8)


def test_the_affine_observation_is_linear_in_pixels_less_the_offset():
    rng = np.random.default_rng(2)
    camera = OrthographicCamera(OrthographicCameraConfig(
        plugin="orthographic", pixels_per_metre=300.0, principal_point=[640.0, 360.0]))
    model = _bound(AffineKeypointsObservation(), camera)
    segments = _segments(rng)
    pixels = _bound(KeypointsObservation(), camera).predict(segments, LAYOUT)
    np.testing.assert_allclose(model.predict(segments, LAYOUT),
                               segments @ model.matrix(LAYOUT).T, atol=1e-12)
    np.testing.assert_allclose(model.pixels(model.predict(segments, LAYOUT)), pixels,
                               atol=1e-9)


def test_the_affine_observation_refuses_a_perspective_camera():
    with pytest.raises(ConfigError, match="camera.*needs an affine camera"):
        _bound(AffineKeypointsObservation(), PinholeCamera(PinholeConfig(plugin="pinhole")))


def test_an_observation_of_keypoints_needs_a_camera():
    with pytest.raises(ConfigError, match="camera=NAME"):
        KeypointsObservation().bind(ObservationContext())


def test_confidence_sets_the_noise_and_the_threshold_drops_keypoints():
    model = KeypointsObservation(KeypointsConfig(plugin="keypoints_2d", std_px=2.0,
                                                 confidence_power=1.0, min_confidence=0.3))
    confidence = np.array([1.0, 0.5, 0.29, 0.0])
    np.testing.assert_allclose(model._std(confidence[:2]), [2.0, 4.0])
    assert model._seen(confidence).tolist() == [True, True, False, False]


def test_keypoints_without_markers_are_left_out():
    model = KeypointsObservation()
    weights, used = model.keypoint_map(BODY_25B.names, COMMON_MARKERS)
    assert "nose" not in used and "left_heel" not in used and len(used) == 16
    upper_neck = weights[used.index("upper_neck")]
    assert upper_neck[COMMON_MARKERS.index("neck")] == 0.75
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    with pytest.raises(ConfigError, match="markers.set=common"):
        model.keypoint_map(BODY_25B.names, ("a", "b"))


def test_pose2sim_names_and_a_tracks_keypoints_in_3d():
    from bayesmotion.keypoints.marker_map import keypoint_positions
    from bayesmotion.keypoints.pose2sim import layout_name

    assert [layout_name(n) for n in ("RHip", "LBigToe", "RSmallToe", "Neck", "Head",
                                     "Nose", "LWrist")] == [
        "right_hip", "left_big_toe", "right_small_toe", "upper_neck", "head_top", "nose",
        "left_wrist"]
    markers = np.random.default_rng(5).normal(size=(4, len(COMMON_MARKERS), 3))
    points, used = keypoint_positions(markers, COMMON_MARKERS,
                                      ("nose", "upper_neck", "left_big_toe", "mid_hip"))
    assert used == ("upper_neck", "left_big_toe", "mid_hip") and points.shape == (4, 3, 3)
    index = COMMON_MARKERS.index
    np.testing.assert_allclose(points[:, 0], 0.75 * markers[:, index("neck")]
                               + 0.25 * markers[:, index("head_top")])
    np.testing.assert_allclose(points[:, 1], markers[:, index("left_toe")])
    np.testing.assert_allclose(points[:, 2], (markers[:, index("left_hip")]
                                              + markers[:, index("right_hip")]) / 2)


def test_a_prior_free_to_stand_anywhere():
    rng = np.random.default_rng(3)
    train = _segments(rng, 200) + np.repeat(rng.normal(0, 2.0, (200, 3)), 68, axis=0
                                            ).reshape(200, -1)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=10,
                                               translation_std=5.0)).fit(train)
    assert prior.n_components == 13
    np.testing.assert_allclose(prior.basis_.T @ prior.basis_, np.eye(13), atol=1e-10)
    segment = _segments(rng, 1)
    shift = np.array([1.0, -2.0, 0.5])
    moved = segment + np.tile(shift, LAYOUT.dim // 3)
    difference = prior.encode(moved) - prior.encode(segment)
    np.testing.assert_allclose(difference[0, :10], 0.0, atol=1e-10)
    # A move by d costs |d|^2 / (2 std^2) of prior energy, whatever the figure.
    gain = prior.energy(prior.encode(moved)) - prior.energy(prior.encode(segment))
    expected = (np.sum((prior.encode(moved)[0, 10:]) ** 2)
                - np.sum(prior.encode(segment)[0, 10:] ** 2)) / (2 * 25.0 * 68)
    assert gain[0] == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(difference[0, 10:], shift * np.sqrt(68), atol=1e-10)


def _run(tmp_path, *overrides) -> dict:
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", *overrides,
                           f"hydra.run.dir={out}"], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads((out / "results.json").read_text()) | {"_dir": str(out)}


def _reprojection(results: dict) -> np.ndarray:
    """Per segment, the weighted RMS of (projected estimate - keypoints) / sigma."""
    estimates = np.load(results["_dir"] + "/estimates.npz")
    layout = SegmentLayout(int(estimates["frames_per_segment"]),
                           tuple(estimates["marker_names"]))
    model = _bound(KeypointsObservation(), PinholeCamera(PinholeConfig(plugin="pinhole")))
    predicted = model.predict(estimates["estimate"], layout)
    mask = estimates["mask"]
    residual = np.where(mask, (predicted - estimates["observations"])
                        / estimates["observation_noise_std"], 0.0)
    return np.sqrt((residual ** 2).sum(axis=1) / mask.sum(axis=1))


@pytest.mark.slow
def test_synthetic_detections_are_lifted_and_reproject_onto_the_keypoints(tmp_path):
    """The walk is in the prior's training clips (test_source), so the prior can hold it:
    the estimate projected through the camera meets the keypoints to about their noise
    (a weighted RMS near 1; a least-squares fit of 53 of 320 values per segment leaves
    sqrt(1 - 53/320) = 0.91 of it) and no worse than the truth does."""
    results = _run(tmp_path, "experiment=keypoints", "test_source=deepmimic",
                   "test_source.clips=[walk]", "prior.n_components=300",
                   "keypoints.synthetic.outlier_fraction=0")
    rms = _reprojection(results)
    assert (rms < 1.0).all() and (rms > 0.3).all()
    metrics = results["metrics"]["bayes"]
    assert set(metrics) >= {"pa_mpjpe_mm", "mpjpe_root_aligned_mm", "mpjpe_mm", "n_mpjpe_mm",
                            "mpjve_mm", "acceleration_error_mm"}


@pytest.mark.slow
def test_contact_stands_the_lifted_walk_on_the_floor(tmp_path):
    """Through a perspective camera a figure nearer and higher up looks nearly the same:
    with bone lengths alone the walk's lowest foot floats (measured: 34 mm above the
    floor, z = 0 in the DeepMimic clips, on average; the truth's is 12 mm), with contact
    (each frame's lowest foot on the learnt floor within 3 cm) it comes down (-8 mm) and
    the figure back towards its depth (its mean depth error from -92 to -73 mm)."""
    height, depth = {}, {}
    for constraints in ("bone_lengths", "bone_lengths,contact"):
        results = _run(tmp_path / constraints.replace(",", "_"), "experiment=keypoints",
                       "split.mode=named", "split.test=[walk]",
                       f"solver.constraints=[{constraints}]")
        estimates = np.load(results["_dir"] + "/estimates.npz")
        names = list(estimates["marker_names"])
        feet = [i for i, n in enumerate(names) if "ankle" in n or "toe" in n]
        estimate, truth = (estimates[k].reshape(-1, len(names), 3)
                           for k in ("estimate", "truth"))
        height[constraints] = abs(estimate[:, feet, 2].min(axis=1).mean())
        depth[constraints] = abs((estimate[:, :, 1] - truth[:, :, 1]).mean())
    assert height["bone_lengths,contact"] < 0.5 * height["bone_lengths"]
    assert depth["bone_lengths,contact"] < depth["bone_lengths"]
    violations = results["solver"]["info"][0]["constraint_violations"]
    assert violations["bone_length_m"] < 1e-9 and 0 < violations["contact_m"] < 0.15


def pose2sim(path: str):
    target = SHARED_DATA / "pose2sim" / path
    require(target.exists(), f"the Pose2Sim test data is not here: {target}")
    return target


@pytest.mark.slow
def test_real_detections_are_lifted_in_the_calibrations_world(tmp_path):
    results = _run(tmp_path, "experiment=keypoints_file",
                   f"keypoints.path={pose2sim('two_people/cam02')}", "keypoints.layout=BODY_25B",
                   "keypoints.person=1", "keypoints.fps=60",
                   f"camera.path={pose2sim('calibration.toml')}", "camera.name=cam_02")
    folder = tmp_path / "run" / "sequences"
    assert sorted(p.name for p in folder.iterdir()) == [
        "cam02.bvh", "cam02.c3d", "cam02.npz", "cam02.trc"]
    # The log names the files as they are, not the staging folder they were written in.
    log_text = (tmp_path / "run" / "run.log").read_text()
    assert "wrote cam02.bvh: 23 joints" in log_text and "staging" not in log_text
    track = np.load(folder / "cam02.npz")
    assert track["markers"].shape == (34, 17, 3) and float(track["fps"]) == 20.0
    assert tuple(track["names"]) == COMMON_MARKERS
    # Every frame of the user's detections is estimated: the preset covers the last four,
    # which segments of 10 frames every 5 would leave out.
    assert np.isfinite(track["markers"]).all()
    # The person chosen (index 1 on the first frame) is P2 of the triangulation: seen
    # through the camera, the track's centre follows P2's (measured: 47 px from P2, 377 px
    # from P1). Its depth along the line of sight is what one view knows least (1.3 m off:
    # a smaller figure nearer looks the same), so only the image is compared.
    from bayesmotion.plugins.trc import parse_trc

    camera = PinholeCamera(PinholeConfig(plugin="pinhole", path=str(pose2sim(
        "calibration.toml")), name="cam_02"))
    covered = np.isfinite(track["markers"]).all(axis=(1, 2))    # frames a segment covers
    centre = camera.project(track["markers"][covered].mean(axis=1))
    gaps = []
    for person in (1, 2):
        trc = pose2sim(f"two_people/triangulated_P{person}.trc")
        reference = calibration_world(parse_trc(trc.read_text(), trc)[0][::3][:34])
        gaps.append(np.median(np.linalg.norm(
            camera.project(reference[covered].mean(axis=1)) - centre, axis=1)))
    assert gaps[1] < 80.0 and gaps[0] > 3 * gaps[1]
    assert results["solver"]["info"][0]["failures"] == 0
    _check_reprojection_report(results, track["markers"], camera)


def _check_reprojection_report(results: dict, markers: np.ndarray, camera) -> None:
    """results.json's reprojection is the exported track's keypoints, projected through the
    calibrated camera, against the detections of the person followed (P2: index 1 on the
    first frame), resampled from 60 to 20 fps by the nearest frame: recomputed here from
    the files; its figures and its report.md table are there."""
    from bayesmotion.keypoints.formats import read_detections
    from bayesmotion.keypoints.marker_map import keypoint_positions
    from bayesmotion.keypoints.tracking import follow_person

    detections = read_detections(pose2sim("two_people/cam02"), "openpose", "BODY_25B")
    followed = follow_person(detections, "cam02", "1")
    frames = np.arange(len(markers)) * 3
    points, names = keypoint_positions(markers, COMMON_MARKERS, BODY_25B.names)
    columns = [BODY_25B.names.index(n) for n in names]
    seen = followed.pixels[frames][:, columns]
    found = (followed.confidence[frames][:, columns] > 0) & np.isfinite(seen).all(axis=-1)
    errors = np.linalg.norm(camera.project(points) - seen, axis=-1)[found]
    report = results["sequences"]["cam02"]["reprojection"]
    assert report["keypoints_counted"] == int(found.sum()) > 400
    assert report["median_px"] == pytest.approx(np.median(errors), rel=1e-9)
    assert report["p90_px"] == pytest.approx(np.percentile(errors, 90), rel=1e-9)
    assert report["rms_px"] == pytest.approx(np.sqrt(np.mean(errors ** 2)), rel=1e-9)
    assert report["per_keypoint_median_px"]["upper_neck"] == pytest.approx(
        np.median(np.linalg.norm(camera.project(points[:, names.index("upper_neck")])
                                 - seen[:, names.index("upper_neck")], axis=-1)[
            found[:, names.index("upper_neck")]]), rel=1e-9)
    run = Path(results["_dir"])
    for name in ("cam02_keypoints.png", "cam02_reprojection.png"):
        assert f"figures/{name}" in results["figures"]
        assert (run / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (f"| cam02 | {report['keypoints_counted']} | {report['median_px']:.1f} | "
            in (run / "report.md").read_text())


def _fused(tmp_path, views: list[str], persons: dict[str, str],
           choices: dict[str, list[str]] | None = None, overrides: tuple[str, ...] = ()
           ) -> dict:
    """A run fusing ``views`` (the first is the experiment's), each following the person
    ``persons[view]`` (and ``choices[view]``: more of the person's options)."""
    choices = choices or {}
    root = pose2sim("two_people")
    first, rest = views[0], views[1:]
    options = ["experiment=keypoints_file", f"keypoints.path={root / f'cam{first}'}",
               "keypoints.layout=BODY_25B", f"keypoints.person={persons[first]}",
               "keypoints.fps=60", f"camera.path={pose2sim('calibration.toml')}",
               f"camera.name=cam_{first}", "solver.formulation=segment", *overrides,
               *choices.get(first, [])]
    for view in rest:
        key = f"observations.cam{view}"
        options += [f"+observation@{key}=keypoints_2d", f"{key}.path={root / f'cam{view}'}",
                    f"{key}.camera_name=cam_{view}", f"{key}.person={persons[view]}",
                    *[c.replace("keypoints.", f"{key}.") for c in choices.get(view, [])]]
    return _run(tmp_path / "-".join(views), *options)


def _pa_mpjpe_to_triangulation(results: dict, person: str) -> float:
    """PA-MPJPE (mm) of a fused run's track of ``person`` (P1, P2) against Pose2Sim's
    four-camera triangulation, over the 16 joints both have."""
    from bayesmotion.keypoints.marker_map import keypoint_positions
    from bayesmotion.keypoints.pose2sim import layout_name
    from bayesmotion.plugins.pose_metrics import similarity_align
    from bayesmotion.plugins.trc import parse_trc

    trc = pose2sim(f"two_people/triangulated_{person}.trc")
    reference, trc_names, _, _ = parse_trc(trc.read_text(), trc)
    reference = calibration_world(reference[::3])
    names = tuple(layout_name(n) for n in trc_names)
    track = np.load(results["_dir"] + "/sequences/cam02.npz")
    estimate, joints = keypoint_positions(track["markers"], tuple(track["names"]), names)
    assert len(joints) == 16                 # hips to big toes, upper neck, head top, arms
    truth = reference[:len(estimate)][:, [names.index(n) for n in joints]]
    seen = np.isfinite(estimate).all(axis=(1, 2))
    return float(np.linalg.norm(similarity_align(estimate[seen], truth[seen]) - truth[seen],
                                axis=-1).mean() * 1000.0)


@pytest.mark.slow
def test_four_cameras_fused_come_within_15_mm_of_the_triangulation(tmp_path):
    """P1 seen by all four cameras: the views between them see depth, and the lifted track
    meets the four-camera triangulation; the posterior shrinks as cameras are added."""
    persons = {"01": "0", "02": "0", "03": "0", "04": "1"}
    one = _fused(tmp_path, ["02"], persons)
    four = _fused(tmp_path, ["02", "03", "04", "01"], persons)
    assert four["uncertainty"]["cam02"]["mean_mm"] < 0.7 * one["uncertainty"]["cam02"][
        "mean_mm"]
    assert _pa_mpjpe_to_triangulation(four, "P1") < 15.0       # measured 3.5 mm


@pytest.mark.slow
def test_the_detections_other_views_outvote_are_dropped_before_fusing(tmp_path):
    """P2's detections disagree across the views (camera 3's hips 30-54 px from where the
    other three put them): Pose2Sim's triangulation drops such views, and so does the run
    (keypoints.consensus, the same rule), so the fused track meets it; with every
    detection used as it is, the disagreeing views pull it 22 mm off."""
    persons = {"01": "nearest", "02": "1", "03": "1", "04": "0"}
    views = ["02", "03", "04", "01"]
    extra = ["keypoints.person_point=[425,818]", "keypoints.person_frame=10"]
    agreed = _fused(tmp_path, views, persons, {"01": extra})
    report = agreed["view_consensus"][0]["sequences"]["cam02"]
    assert len(agreed["view_consensus"][0]["views"]) == 4
    assert report["dropped"][1] == max(report["dropped"]) > 100     # camera 3 (measured 182)
    summary = Path(agreed["_dir"], "report.md").read_text()
    assert "## Views fused (fold 1)" in summary
    assert f"| cam02 | {report['judged']} | {report['unresolved']} | " + " | ".join(
        str(n) for n in report["dropped"]) + " |" in summary
    assert _pa_mpjpe_to_triangulation(agreed, "P2") < 15.0      # measured 5.2 mm
    every = _fused(tmp_path / "every", views, persons, {"01": extra},
                   ("keypoints.consensus.gate_px=null",))
    assert every["view_consensus"] == []
    assert _pa_mpjpe_to_triangulation(every, "P2") > 15.0       # measured 22.0 mm
    # Each view's detections against the fused track seen through its own camera: the
    # experiment's view is the headline; camera 3's outvoted detections are not counted.
    fits = agreed["sequences"]["cam02"]["reprojection_views"]
    assert list(fits) == agreed["view_consensus"][0]["views"]
    assert fits[list(fits)[0]] == agreed["sequences"]["cam02"]["reprojection"]
    unchecked = every["sequences"]["cam02"]["reprojection_views"]
    camera_3 = list(fits)[1]
    assert camera_3.endswith("cam03")
    assert unchecked[camera_3]["keypoints_counted"] > fits[camera_3]["keypoints_counted"]
    assert all(fit["median_px"] < 15.0 for fit in fits.values()), fits


@pytest.mark.slow
def test_the_bone_direction_prior_lifts_keypoints_standing_free(tmp_path):
    """prior=bone_directions under the keypoints preset (its translation_std): the walk is
    lifted with every bone of the track at the prior's length (measured: PA-MPJPE 82.8 mm,
    MPJPE 91.2 with the default seed)."""
    results = _run(tmp_path, "experiment=keypoints", "prior=bone_directions",
                   "outputs.formats=[npz]")
    metrics = results["metrics"]["bayes"]
    assert metrics["pa_mpjpe_mm"] < 100.0 and metrics["mpjpe_mm"] < 150.0
    estimates = np.load(results["_dir"] + "/estimates.npz")
    names = tuple(estimates["marker_names"])
    frames = SegmentLayout(int(estimates["frames_per_segment"]), names).unflatten(
        estimates["estimate"])
    parent, child = np.array([(names.index(a), names.index(b)) for a, b in COMMON_STICKS]).T
    lengths = np.linalg.norm(frames[..., child, :] - frames[..., parent, :], axis=-1)
    # One length per bone on every frame of every segment (the training figure's).
    np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0, 0], lengths.shape),
                               rtol=1e-9)


def test_a_preset_names_the_values_it_needs(tmp_path):
    done = subprocess.run([sys.executable, "-m", "bayesmotion", "experiment=keypoints_file",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert re.fullmatch(r"bayesmotion: error: config key '(keypoints|camera)\.path': this "
                        r"experiment needs it: add (keypoints|camera)\.path=\.\.\.", last)
    # The folder holds the failure's record and nothing else.
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["failure.json"]


def _refused_in_one_line(args: list[str], run_dir: Path, message: str, *,
                         before_loading: bool) -> None:
    """The run exits 2 with one line holding ``message``, and its folder holds the
    failure's record alone; ``before_loading``: refused before any source was read (no
    source's log line)."""
    done = run_cli(args, run_dir)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], done.stderr
    if before_loading:
        assert " clips, " not in done.stdout + done.stderr             # no source has loaded
    assert [p.name for p in run_dir.iterdir()] == ["failure.json"]


def _with_a_further_view(option: str) -> list[str]:
    """Pose2Sim's camera 2 (P2) fused with camera 3 as ``observations.cam03``, whose
    ``option`` (``person=9``) is the one under test."""
    root, key = pose2sim("two_people"), "observations.cam03"
    return ["experiment=keypoints_file", f"keypoints.path={root / 'cam02'}",
            "keypoints.layout=BODY_25B", "keypoints.person=1",
            f"camera.path={pose2sim('calibration.toml')}", "camera.name=cam_02",
            f"+observation@{key}=keypoints_2d", f"{key}.path={root / 'cam03'}",
            f"{key}.camera_name=cam_03", f"{key}.{option}"]


@pytest.mark.parametrize("override, message", [
    ("keypoints.path={missing}", "missing: no such file or folder"),
    ("keypoints.person=-1", "config key 'keypoints.person': must be largest, nearest, all or "
                            "a person's index on that frame (0, 1, ...), got '-1'"),
    ("keypoints.layout=BODY_99", "config key 'keypoints.layout': unknown layout 'BODY_99'"),
    ("keypoints.format=xyz", "config key 'keypoints.format': unknown format 'xyz'"),
    ("keypoints.person=nearest", "config key 'keypoints.person_point': person=nearest needs "
                                 "the pixel"),
    ("keypoints.image_size=[1088]", "config key 'keypoints.image_size': the image's width and "
                                    "height in pixels (two numbers), got [1088]"),
    ("keypoints.confidence_scale=0", "config key 'keypoints.confidence_scale': must be in "),
])
def test_a_slip_in_the_detections_options_is_refused_before_any_data_loads(
        tmp_path, override, message):
    """Judged from the options alone, before the training clips are read: the log holds no
    source's line, and the folder the failure's record alone."""
    folder = SHARED_DATA / "pose2sim"
    require(folder.is_dir(), f"the Pose2Sim test data is not here: {folder}")
    _refused_in_one_line([
        "experiment=keypoints_file", f"keypoints.path={folder / 'two_people' / 'cam02'}",
        "keypoints.layout=BODY_25B", f"camera.path={folder / 'calibration.toml'}",
        "camera.name=cam_02", override.format(missing=tmp_path / "missing")],
        tmp_path / "run", message, before_loading=True)


@pytest.mark.parametrize("choice, message", [
    ("person=9", "config key 'observations.cam03.person': person 9 chosen, the first frame "
                 "with people has"),
    ("person_frame=5000", "config key 'observations.cam03.person_frame': "),
    ("camera_name=cam_99", "config key 'observations.cam03.camera_name': no camera 'cam_99' "
                           "in "),
])
def test_a_further_views_refusal_names_that_views_key(tmp_path, choice, message):
    """A second view's person and camera are its own (``observations.NAME.person``,
    ``.camera_name``), and so is the key its refusal names, not the first view's
    ``keypoints.person`` or ``camera.name``: what needs the files, judged when the view is
    read (``person=nearest`` without its pixel is judged at once: the test below)."""
    _refused_in_one_line([*_with_a_further_view(choice), "analysis.figures=false"],
                         tmp_path / "run", message, before_loading=False)


@pytest.mark.parametrize("choice, message", [
    ("person=tallest", "config key 'observations.cam03.person': must be largest, nearest, "
                       "all or a person's index"),
    ("person=all", "config key 'observations.cam03.person': a further view follows one "
                   "person"),
    ("person=nearest", "config key 'observations.cam03.person_point': person=nearest needs "
                       "the pixel"),
    ("path={missing}", "config key 'observations.cam03.path': {missing}: no such file or "
                       "folder"),
])
def test_a_further_views_slip_is_refused_before_any_data_loads(tmp_path, choice, message):
    """What a further view's own options say alone (its person, its file) is judged before
    the training clips are read (``Observation.check_options``), as the experiment's
    ``keypoints.*`` are: one line under the view's key, no source's log line, the record
    alone."""
    missing = tmp_path / "missing"
    _refused_in_one_line(_with_a_further_view(choice.format(missing=missing)),
                         tmp_path / "run", message.format(missing=missing),
                         before_loading=True)


def test_a_calibration_whose_world_is_a_cameras_own_frame_is_lifted_once_up_is_said(
        tmp_path):
    """OpenCV's stereo calibration and anipose without a board put the world in a
    camera's own frame, where z is the line of sight, not up. Such a world is told about
    (the prior stands figures along z: PA-MPJPE 263 mm against 134 in Pose2Sim's z-up
    world, measured), and with ``camera.up`` (here Pose2Sim's vertical as camera 2 sees
    it) the lift is the z-up world's, up to the prior's turns about z: 130 mm measured,
    the same 12 px from the detections; the track stands along z."""
    import tomllib

    from bayesmotion.imaging.calibration import read_calibration
    from bayesmotion.keypoints.marker_map import keypoint_positions
    from bayesmotion.plugins.pose_metrics import similarity_align
    from bayesmotion.plugins.trc import parse_trc

    source = pose2sim("calibration.toml")
    table = tomllib.loads(source.read_text())["cam_02"]
    own = tmp_path / "own_frame.toml"
    own.write_text(f'[cam_02]\nname = "cam_02"\nsize = {table["size"]}\n'
                   f'matrix = {table["matrix"]}\ndistortions = {table["distortions"]}\n'
                   f'rotation = [0.0, 0.0, 0.0]\ntranslation = [0.0, 0.0, 0.0]\n')
    up = read_calibration(source)["cam_02"].rotation[:, 2]      # world z in camera 2
    common = ["experiment=keypoints_file", f"keypoints.path={pose2sim('two_people/cam02')}",
              "keypoints.layout=BODY_25B", "keypoints.person=1", "keypoints.fps=60",
              f"camera.path={own}", "camera.name=cam_02", "outputs.formats=[npz]",
              "analysis.figures=false"]
    warned = subprocess.run([sys.executable, "-m", "bayesmotion", *common,
                             f"hydra.run.dir={tmp_path / 'unsaid'}"], capture_output=True,
                            text=True, timeout=600)
    assert warned.returncode == 0, warned.stderr[-2000:]
    said_there = warned.stdout + warned.stderr
    assert ("90 degrees from the image's up" in said_there
            and "camera.up=[0,-1,0] is this camera's image up" in said_there), said_there
    said = tmp_path / "said"
    done = subprocess.run([sys.executable, "-m", "bayesmotion", *common,
                           f"camera.up=[{','.join(f'{v:.6f}' for v in up)}]",
                           f"hydra.run.dir={said}"], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "degrees from the image's up" not in done.stdout + done.stderr
    results = json.loads((said / "results.json").read_text())
    assert results["sequences"]["cam02"]["reprojection"]["median_px"] < 15.0
    track = np.load(said / "sequences" / "cam02.npz")
    names = list(track["names"])
    head, ankle = (track["markers"][:, names.index(n), 2] for n in ("head_top", "left_ankle"))
    assert (head - ankle > 0.5).all()                        # standing along z
    trc = pose2sim("two_people/triangulated_P2.trc")
    reference, ref_names, _, _ = parse_trc(trc.read_text(), trc)
    from bayesmotion.keypoints.pose2sim import layout_name

    ref_names = [layout_name(n) for n in ref_names]
    estimate, joints = keypoint_positions(track["markers"], tuple(names), tuple(ref_names))
    truth = calibration_world(reference)[::3][:len(estimate)][:, [ref_names.index(j)
                                                                  for j in joints]]
    aligned = similarity_align(estimate, truth)
    pa_mm = float(np.linalg.norm(aligned - truth, axis=-1).mean() * 1000.0)
    assert pa_mm < 145.0, pa_mm


@pytest.mark.parametrize("up, message", [
    ("[0,0,0]", "config key 'camera.up': must be a direction, not zero"),
    ("[0,1]", "config key 'camera.up': must be three numbers, the world's up direction"),
])
def test_an_up_that_is_no_direction_is_one_line_before_any_data_loads(tmp_path, up, message):
    _refused_in_one_line(["experiment=keypoints", f"camera.up={up}"], tmp_path / "run",
                         message, before_loading=True)


def test_detections_made_on_a_video_of_another_size_are_told_about(tmp_path, caplog):
    """Pixels from a copy of the video twice the calibration's size put the figure at the
    wrong place and scale without any error: the run says that most detections lie outside
    the calibrated image. None of the eight real tracks of the demo is warned about."""
    from bayesmotion.keypoints.formats import read_detections
    from bayesmotion.keypoints.synthetic import write_openpose
    from bayesmotion.keypoints.tracking import follow_person
    from bayesmotion.pipeline.keypoint_input import check_image_extent

    tracks = {}
    with caplog.at_level("WARNING", logger="bayesmotion.pipeline.keypoint_input"):
        for camera in ("01", "02", "03", "04"):
            detections = read_detections(pose2sim(f"two_people/cam{camera}"), "openpose",
                                         "BODY_25B", image_size=(1088, 1920))
            for person in ("0", "1"):
                tracks[camera, person] = follow_person(detections, "c", person)
                check_image_extent(tracks[camera, person].pixels, (1088, 1920), "real")
    assert not caplog.records
    track = tracks["02", "1"]                                           # P2, camera 2
    doubled = np.concatenate([np.nan_to_num(2.0 * track.pixels),
                              track.confidence[..., None]], axis=-1)
    folder = write_openpose(tmp_path / "doubled", "cam02", doubled)
    done = subprocess.run([
        sys.executable, "-m", "bayesmotion", "experiment=keypoints_file",
        f"keypoints.path={folder}", "keypoints.layout=BODY_25B", "keypoints.fps=60",
        f"camera.path={pose2sim('calibration.toml')}", "camera.name=cam_02",
        "outputs.formats=[npz]", f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    said = done.stdout + done.stderr
    assert re.search(r"\d+% of the detections lie outside the camera's 1088 x 1920 image "
                     r"\(they reach \d+ x \d+ px\): were they detected on a video of another "
                     r"size", said), said[-3000:]
    # OpenPose's --keypoint_scale 3 writes coordinates normalised to [0, 1].
    caplog.clear()
    with caplog.at_level("WARNING", logger="bayesmotion.pipeline.keypoint_input"):
        check_image_extent(track.pixels / np.array([1088.0, 1920.0]), (1088, 1920), "scaled")
    (record,) = caplog.records
    assert "every coordinate lies within [-1, 1], as normalised ones do" in record.message


def test_every_person_is_lifted_as_if_alone(tmp_path):
    """``keypoints.person=all``: each person on the first frame is a test sequence of its
    own (``NAME_personI``, I their index there), followed, lifted and written as one
    chosen alone would be: camera 2 of the demo holds three (the two people and a narrow,
    faint third detection), and the second's track is the ``person=1`` run's."""
    common = ["experiment=keypoints_file", f"keypoints.path={pose2sim('two_people/cam02')}",
              "keypoints.layout=BODY_25B", "keypoints.fps=60",
              f"camera.path={pose2sim('calibration.toml')}", "camera.name=cam_02",
              "outputs.formats=[npz]", "outputs.figure_fit=false"]
    every = _run(tmp_path / "all", *common, "keypoints.person=all")
    names = ["cam02_person0", "cam02_person1", "cam02_person2"]
    assert sorted(every["sequences"]) == names
    folder = Path(every["_dir"]) / "sequences"
    assert sorted(p.name for p in folder.iterdir()) == [f"{n}.npz" for n in names]
    alone = _run(tmp_path / "one", *common, "keypoints.person=1")
    np.testing.assert_allclose(np.load(folder / "cam02_person1.npz")["markers"],
                               np.load(Path(alone["_dir"]) / "sequences" / "cam02.npz")
                               ["markers"], atol=1e-4)                 # 0.1 mm; 3e-6 found
    assert (every["sequences"]["cam02_person1"]["reprojection"]["median_px"]
            == pytest.approx(alone["sequences"]["cam02"]["reprojection"]["median_px"],
                             abs=0.01))


def test_detections_too_sparse_for_a_scale_say_so_not_a_key_the_camera_lacks(tmp_path):
    """With 90% of the keypoints dropped no frame has a long limb's both ends: the start's
    weak-perspective stand-in cannot fix its scale. The pinhole camera has no
    pixels_per_metre to give, so the refusal is about the detections."""
    _refused_in_one_line(["experiment=keypoints", "keypoints.synthetic.missing_fraction=0.9",
                          "analysis.figures=false"], tmp_path / "run",
                         "no frame has both ends of a long limb detected", before_loading=False)
