"""Experiments on real CMU motion capture, and the bayesmotion-data command."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import SHARED_DATA

CMU = SHARED_DATA / "cmu"
pytestmark = pytest.mark.needs_cmu
BVH_GLOB = f"source.paths=[{CMU}/*.bvh]"


def test_leave_one_out_on_cmu_bvh(cli):
    result = cli(["source=bvh", BVH_GLOB, "markers.set=common", "prior.n_components=30",
                  "analysis.figures=false"])
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    assert results["data"]["sequences"] == ["01_01", "131_01", "131_02", "131_03"]
    assert len(results["data"]["folds"]) == 4
    assert results["data"]["fps"] == 20.0
    assert results["data"]["frames"]["01_01"] == (2752 - 1) // 6 + 1    # 120 Hz to 20 Hz
    for metric in results["metrics"].values():
        assert np.isfinite(metric["mpjpe_depth_aligned_mm"])


def test_cmu_skeletons_with_two_namings_need_a_marker_set(cli):
    result = cli(["source=bvh", BVH_GLOB, "analysis.figures=false"])
    assert result.returncode == 2
    assert "markers.set" in result.stderr and "Traceback" not in result.output
    assert not (result.run_dir / "results.json").exists()


def test_trained_on_deepmimic_tested_on_cmu(cli):
    result = cli(["test_source=bvh", f"test_source.paths=[{CMU}/131_*.bvh]",
                  "markers.set=common", "markers.normalize_bones=true",
                  "analysis.figures=false"])
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    (fold,) = results["data"]["folds"]
    assert len(fold["train"]) == 15 and fold["test"] == ["131_01", "131_02", "131_03"]
    assert results["data"]["test_source"] == "bvh"
    assert results["data"]["markers"][:3] == ["pelvis", "neck", "head_top"]
    assert np.isfinite(results["metrics"]["bayes"]["mpjpe_depth_aligned_mm"])


def data_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bayesmotion.cli.data", *args],
                          capture_output=True, text=True, timeout=120)


def test_data_info_on_a_bvh_file():
    done = data_cli("info", str(CMU / "01_01.bvh"))
    assert done.returncode == 0, done.stderr
    assert "frames:    2752 at 120 fps" in done.stdout
    assert "duration:  22.925 s" in done.stdout
    assert "Head_end" in done.stdout and "common (naming cmu_upleg)" in done.stdout


def test_data_convert_bvh_to_npz_and_csv(tmp_path):
    out = tmp_path / "walk.npz"
    done = data_cli("convert", str(CMU / "131_02.bvh"), str(out), "--fps", "20",
                    "--markers", "common")
    assert done.returncode == 0, done.stderr
    with np.load(out) as data:
        markers, names, fps = data["markers"], data["names"], float(data["fps"])
    assert markers.shape == ((1247 - 1) // 6 + 1, 17, 3) and fps == 20.0
    assert list(names[:3]) == ["pelvis", "neck", "head_top"]
    height = markers[..., 2].max(axis=1) - markers[..., 2].min(axis=1)
    # Toe to head end site of subject 131 (a small adult): a person, in metres, z up.
    assert 1.3 < np.median(height) < 2.0
    csv = tmp_path / "walk.csv"
    assert data_cli("convert", str(CMU / "131_02.bvh"), str(csv)).returncode == 0
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:5] == ["frame", "time_s", "Hips_x", "Hips_y", "Hips_z"]


def test_data_cli_bad_input_is_one_line(tmp_path):
    broken = tmp_path / "broken.bvh"
    broken.write_bytes((CMU / "01_01.bvh").read_bytes()[:5000])
    for args in (("info", str(broken)), ("info", str(tmp_path / "missing.bvh")),
                 ("info", str(tmp_path / "notes.xyz")),
                 ("convert", str(broken), str(tmp_path / "out.npz"))):
        if args[1].endswith(".xyz"):
            (tmp_path / "notes.xyz").write_text("hello")
        done = data_cli(*args)
        assert done.returncode == 2, done
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "Traceback" not in done.stderr and "bayesmotion-data: error:" in done.stderr
    assert not (tmp_path / "out.npz").exists()
    # the errors name what this command was given, not the config keys of a run
    for args, key in (((str(CMU / "131_02.bvh"), str(tmp_path / "x.bvh")), "'OUT'"),
                      ((str(CMU / "131_02.bvh"), str(tmp_path / "x.c3d"), "--markers",
                        "nosuch"), "'--markers'")):
        done = data_cli("convert", *args)
        assert done.returncode == 2 and f"config key {key}:" in done.stderr, done.stderr
    assert not list(tmp_path.glob("x.*"))


def test_data_convert_an_amc_trial_to_a_person_in_metres(tmp_path):
    """CMU ASF/AMC through bayesmotion-data: a person 1.5 to 2 m tall, z up, metres."""
    out = tmp_path / "trial.npz"
    done = data_cli("convert", str(CMU / "01_01.amc"), str(out), "--markers", "common")
    assert done.returncode == 0, done.stderr
    with np.load(out) as data:
        markers, names = data["markers"], list(data["names"])
    assert markers.shape == (2751, 17, 3)
    head, toes = names.index("head_top"), [names.index("left_toe"), names.index("right_toe")]
    stature = markers[:, head, 2] - markers[:, toes, 2].min(axis=1)
    assert 1.5 < np.median(stature) < 2.0
    assert abs(np.percentile(markers[..., 2].min(axis=1), 5)) < 0.1   # feet on the floor


def test_data_convert_bvh_to_c3d_and_back(tmp_path):
    out = tmp_path / "hop.c3d"
    assert data_cli("convert", str(CMU / "131_03.bvh"), str(out), "--fps", "30").returncode == 0
    done = data_cli("info", str(out))
    assert done.returncode == 0, done.stderr
    assert "frames:    276 at 30 fps" in done.stdout and "units:     mm" in done.stdout


def test_data_info_describes_a_calibration_as_a_run_takes_it(tmp_path):
    """Each camera's image, focal length, distance from the world's origin and image-up
    angle; a world in a camera's own frame gets its camera.up, one in millimetres its
    camera.unit_m, Pose2Sim's (z up, metres) neither; a damaged one is one line."""
    import tomllib

    calibration = SHARED_DATA / "pose2sim" / "calibration.toml"
    done = data_cli("info", str(calibration))
    assert done.returncode == 0, done.stderr
    assert "cameras:   4" in done.stdout
    assert ("cam_02: 1088 x 1920 px, focal 1674 px, 3.17 m from the world's origin, its "
            "image up 18 degrees from the world's z") in done.stdout
    assert "camera.up" not in done.stdout and "camera.unit_m" not in done.stdout
    table = tomllib.loads(calibration.read_text())["cam_02"]
    for name, rotation, translation, advice in (
            ("own.toml", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
             "the world does not look z-up: camera.up=[0,-1,0] is this camera's image up"),
            ("mm.toml", table["rotation"], [1000.0 * v for v in table["translation"]],
             "lengths that far look like millimetres: camera.unit_m=0.001")):
        path = tmp_path / name
        path.write_text(f'[cam_02]\nname = "cam_02"\nsize = {table["size"]}\n'
                        f'matrix = {table["matrix"]}\ndistortions = {table["distortions"]}\n'
                        f'rotation = {rotation}\ntranslation = {translation}\n')
        done = data_cli("info", str(path))
        assert done.returncode == 0 and advice in done.stdout, done.stdout + done.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("[cam_02]\nmatrix = [1, 2\n")
    done = data_cli("info", str(broken))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "broken.toml" in done.stderr


def test_the_bvh_a_run_writes_reads_back_in_metres_with_its_scale(tmp_path):
    """bayesmotion's BVH is in centimetres, which the file cannot say (a BVH is read as
    CMU's 0.0564 m a unit): --scale 0.01 reads it back where the run's track is."""
    from conftest import run_cli

    done = run_cli(["experiment=quick", "outputs.formats=[npz,bvh]", "outputs.figure_fit=true",
                    "analysis.figures=false"],
                   tmp_path / "run")
    assert done.returncode == 0, done.stderr
    bvh, track = tmp_path / "run" / "sequences" / "walk.bvh", tmp_path / "run" / "sequences"
    out = tmp_path / "back.npz"
    assert data_cli("convert", str(bvh), str(out), "--markers", "deepmimic", "--scale",
                    "0.01").returncode == 0
    with np.load(out) as back, np.load(track / "walk.npz") as run:
        names = list(back["names"])
        pelvis = back["markers"][:, names.index("pelvis")]
        truth = run["markers"][:len(pelvis), list(run["names"]).index("pelvis")]
    fit = json.loads((tmp_path / "run" / "results.json").read_text())
    rms = fit["sequences"]["walk"]["figure_fit_rms_mm"] / 1000.0
    assert np.nanmax(np.abs(pelvis - truth)) < 5 * rms + 1e-3       # metres, not 5.64x
    done = data_cli("info", str(bvh), "--scale", "0")
    assert done.returncode == 2 and "config key '--scale': must be metres per file unit" in \
        done.stderr


def test_info_on_a_file_whose_points_are_all_missing_says_so(tmp_path):
    from bayesmotion.plugins.c3d_export import write_c3d

    markers = np.full((5, 2, 3), np.nan)
    markers[:2, 0] = [0.1, 0.2, 0.3]                 # seen on two frames only
    write_c3d(tmp_path / "gaps.c3d", markers, ("a", "b"), 50.0)
    write_c3d(tmp_path / "gone.c3d", np.full((5, 2, 3), np.nan), ("a", "b"), 50.0)
    gaps, gone = data_cli("info", str(tmp_path / "gaps.c3d")), data_cli(
        "info", str(tmp_path / "gone.c3d"))
    assert gaps.returncode == gone.returncode == 0, gaps.stderr + gone.stderr
    assert "Warning" not in gaps.stderr + gone.stderr
    assert "height:    0.000 m" in gaps.stdout and "height:    n/a (no frame has a point)" in \
        gone.stdout
