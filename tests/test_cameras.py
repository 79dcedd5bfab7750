"""Cameras (plugins/cameras.py) and calibration files (bayesmotion.imaging.calibration):
the TOML that Pose2Sim and anipose write and OpenCV's FileStorage read to the same numbers;
the pinhole camera projects as OpenCV does, with a Jacobian and a CasADi form that agree
with it; the weak-perspective camera finds its scale; bad files and names are refused with
one clear error."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bayesmotion import ConfigError, DataError
from bayesmotion.imaging.calibration import calibrated_camera, read_calibration
from bayesmotion.interfaces import FigureReference
from bayesmotion.plugins.cameras import (
    OrthographicCamera,
    OrthographicCameraConfig,
    PinholeCamera,
    PinholeConfig,
    WeakPerspectiveCamera,
    WeakPerspectiveConfig,
)

from conftest import SHARED_DATA, require

CALIBRATION = SHARED_DATA / "pose2sim" / "calibration.toml"

TOML = """[cam_1]
name = "left"
size = [ 1280.0, 720.0]
matrix = [ [ 1000.0, 0.0, 640.0], [ 0.0, 1001.0, 360.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.1, 0.02, 0.001, -0.002]
rotation = [ 0.1, -0.2, 0.3]
translation = [ 0.5, -0.2, 3.0]
fisheye = false

[metadata]
adjusted = false
"""


def pose2sim_calibration():
    require(CALIBRATION.is_file(), f"the Pose2Sim test data is not here: {CALIBRATION}")
    return CALIBRATION


def test_pose2sim_calibration_reads_four_cameras():
    cameras = read_calibration(pose2sim_calibration())
    assert sorted(cameras) == ["cam_01", "cam_02", "cam_03", "cam_04"]
    cam = cameras["cam_01"]
    assert cam.size == (1088, 1920)
    assert cam.matrix[0, 0] == pytest.approx(1681.244873046875)
    np.testing.assert_allclose(cam.rvec, [1.68827548, 1.04832205, -0.41955852], atol=1e-7)
    np.testing.assert_allclose(cam.rotation @ cam.rotation.T, np.eye(3), atol=1e-12)
    # Every camera stands a few metres from the capture volume's origin.
    for camera in cameras.values():
        assert 2.0 < np.linalg.norm(camera.centre) < 6.0


def _write_opencv(path, prefix=""):
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    matrix = np.array([[900.0, 0, 320.5], [0, 905.0, 240.25], [0, 0, 1]])
    rotation = cv2.Rodrigues(np.array([[0.3], [0.1], [-0.2]]))[0]
    storage.write(prefix + "K", matrix)
    storage.write(prefix + "dist", np.array([[0.1, -0.05, 0.001, 0.002, 0.01]]))
    storage.write(prefix + "R", rotation)
    storage.write(prefix + "T", np.array([[0.1], [0.2], [2.5]]))
    storage.write(prefix + "image_width", 640)
    storage.write(prefix + "image_height", 480)
    storage.release()
    return matrix, rotation


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_opencv_filestorage_reads_back_what_opencv_wrote(tmp_path, suffix):
    path = tmp_path / f"calib{suffix}"
    matrix, rotation = _write_opencv(path)
    camera = calibrated_camera(path, None)
    np.testing.assert_array_equal(camera.matrix, matrix)
    np.testing.assert_allclose(camera.rotation, rotation, atol=1e-15)
    np.testing.assert_array_equal(camera.translation, [0.1, 0.2, 2.5])
    np.testing.assert_array_equal(camera.distortion, [0.1, -0.05, 0.001, 0.002, 0.01])
    assert camera.size == (640, 480)


def test_several_opencv_cameras_by_prefix(tmp_path):
    path = tmp_path / "rig.yaml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for prefix, fx in (("cam_1_", 800.0), ("cam_2_", 850.0)):
        storage.write(prefix + "K", np.array([[fx, 0, 320.0], [0, fx, 240.0], [0, 0, 1]]))
        storage.write(prefix + "R", np.eye(3))
        storage.write(prefix + "T", np.zeros((3, 1)))
    storage.release()
    assert calibrated_camera(path, "cam_2").matrix[0, 0] == 850.0
    with pytest.raises(ConfigError, match="camera.name.*2 cameras"):
        calibrated_camera(path, None)


def test_unknown_camera_names_the_ones_there(tmp_path):
    (tmp_path / "c.toml").write_text(TOML)
    assert calibrated_camera(tmp_path / "c.toml", "left").size == (1280, 720)
    assert calibrated_camera(tmp_path / "c.toml", "cam_1").name == "left"
    with pytest.raises(ConfigError, match="camera.name.*no camera 'right'.*left"):
        calibrated_camera(tmp_path / "c.toml", "right")


@pytest.mark.parametrize("change,message", [
    (("rotation = [ 0.1, -0.2, 0.3]", "rotation = [ 0.1, -0.2]"), "rotation must be"),
    (("[ 0.0, 0.0, 1.0]]", "[ 0.0, 0.0, 2.0]]"), "not camera intrinsics"),
    (("translation = [ 0.5, -0.2, 3.0]", "translation = [ 0.5, nan, 3.0]"), "not finite"),
    (("distortions = [ -0.1, 0.02, 0.001, -0.002]", "distortions = [ 1, 2, 3]"),
     "4, 5, 8, 12 or 14"),
    (("fisheye = false", "fisheye = true"), "fisheye"),
    (("size = [ 1280.0, 720.0]", "size = [ 1280.5, 720.0]"), "whole pixels"),
    (("translation = [ 0.5, -0.2, 3.0]\n", ""), "has no translation"),
    (("name = \"left\"", "name = \"left"), "line 2"),
    (("rotation = [ 0.1, -0.2, 0.3]", "rotation = [ [0.1, -0.2], 0.3]"), "not an array"),
    (("[ 1000.0, 0.0, 640.0]", "[ 1000.0, 200.0, 640.0]"), "a skew of 200"),
    (("[metadata]", "[cam_2]\n" + TOML.split("\n", 1)[1].split("[metadata]")[0]
      + "[metadata]"), "tables [cam_1] and [cam_2] both name the camera 'left'"),
    (("[metadata]", "[cam_2]\nname = \"cam_1\"\n"
      + TOML.split("\n", 2)[2].split("[metadata]")[0] + "[metadata]"),
     "table [cam_2] names its camera 'cam_1', which is the name of table [cam_1]"),
])
def test_bad_calibration_files_are_refused_naming_the_file(tmp_path, change, message):
    path = tmp_path / "calib.toml"
    path.write_text(TOML.replace(*change))
    with pytest.raises(DataError) as caught:
        read_calibration(path)
    assert message in str(caught.value) and str(path) in str(caught.value)
    assert "\n" not in str(caught.value)


def test_a_matrix_that_is_no_rotation_is_refused(tmp_path):
    path = tmp_path / "calib.yml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("K", np.array([[900.0, 0, 320], [0, 900, 240], [0, 0, 1]]))
    storage.write("R", np.diag([1.0, 1.0, -1.0]))
    storage.release()
    with pytest.raises(DataError, match="not a rotation"):
        read_calibration(path)


def _pinhole() -> PinholeCamera:
    return PinholeCamera(PinholeConfig(plugin="pinhole", path=str(pose2sim_calibration()),
                                       name="cam_02"))


def _points(rng, n=50) -> np.ndarray:
    return rng.uniform([-1.5, -1.5, 0.0], [0.5, 0.5, 1.8], (n, 3))


def test_the_pinhole_camera_projects_as_opencv_does():
    camera, rng = _pinhole(), np.random.default_rng(0)
    points = _points(rng)
    c = camera.calibration
    expected, _ = cv2.projectPoints(points, c.rvec, c.translation, c.matrix, c.distortion)
    np.testing.assert_allclose(camera.project(points), expected.reshape(-1, 2), atol=1e-8)
    assert camera.project(points.reshape(5, 10, 3)).shape == (5, 10, 2)


def test_the_pinhole_jacobian_and_casadi_form_agree_with_the_projection():
    import casadi

    camera, rng = _pinhole(), np.random.default_rng(1)
    points = _points(rng, 20)
    jacobian = camera.project_jacobian(points)
    step = 1e-6
    numeric = np.stack([(camera.project(points + step * e) - camera.project(points - step * e))
                        / (2 * step) for e in np.eye(3)], axis=-1)
    # Central differences err by about step^2 times the third derivative (f / z^4 ~ 1e2
    # px/m^3 here) plus rounding (1e-13 px / 1e-6 m): far below 1e-4 px/m.
    np.testing.assert_allclose(jacobian, numeric, atol=1e-4)
    symbol = casadi.MX.sym("p", 3)
    function = casadi.Function("f", [symbol], [camera.casadi_project(symbol)])
    for point in points:
        np.testing.assert_allclose(np.asarray(function(point)).ravel(),
                                   camera.project(point), atol=1e-8)


def test_points_behind_the_pinhole_camera_stay_finite():
    camera = PinholeCamera(PinholeConfig(plugin="pinhole"))
    behind = np.array([[0.0, -5.0, 1.0], [0.0, -4.0, 1.0]])       # at and behind the lens
    assert np.isfinite(camera.project(behind)).all()
    assert np.isfinite(camera.project_jacobian(behind)).all()


def test_the_default_pinhole_camera_looks_at_the_origin_from_four_metres():
    camera = PinholeCamera(PinholeConfig(plugin="pinhole"))
    np.testing.assert_allclose(camera.calibration.centre, [0.0, -4.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(camera.project(np.array([0.0, 0.0, 1.0])), [960.0, 540.0])
    # Up in the world is up in the image (rows decrease), right is right.
    up, right = camera.project(np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 1.0]]))
    assert up[1] < 540.0 and right[0] > 960.0


def test_the_orthographic_camera_is_affine():
    camera = OrthographicCamera(OrthographicCameraConfig(
        plugin="orthographic", azimuth_deg=90.0, pixels_per_metre=200.0,
        principal_point=[320.0, 240.0]))
    a, b = camera.affine()
    point = np.array([0.3, -0.2, 1.1])
    np.testing.assert_allclose(camera.project(point), a @ point + b)
    # Azimuth 90 looks along -x: camera right is +y, so y moves the point right.
    np.testing.assert_allclose(camera.project(np.array([0.0, 1.0, 0.0])), [520.0, 240.0],
                               atol=1e-12)


def test_the_weak_perspective_camera_finds_its_scale_and_offset():
    rng = np.random.default_rng(3)
    # A figure of three points: a vertical 0.5 m limb (always parallel to a level camera's
    # image) and a horizontal one, seen at 250 px per metre from an offset of (400, 300).
    figure = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.3, 0.2, 1.0]])
    frames = figure + rng.normal(0, 0.01, (40, 1, 3)) * [1, 1, 0]
    camera = WeakPerspectiveCamera(WeakPerspectiveConfig(plugin="weak_perspective"))
    truth = OrthographicCamera(OrthographicCameraConfig(
        plugin="orthographic", pixels_per_metre=250.0, principal_point=[400.0, 300.0]))
    camera.fit(FigureReference(truth.project(frames), frames, ((0, 1), (0, 2))))
    assert camera.scale_ == pytest.approx(250.0, rel=1e-9)
    # The offset puts the median of the frames' centroids on the mean one: they differ by
    # a fraction of the centroids' jitter (1 cm / sqrt(3) at 250 px/m, about 1.4 px).
    np.testing.assert_allclose(camera.project(frames), truth.project(frames), atol=1.0)


def test_a_short_limb_does_not_set_the_weak_perspective_scale():
    # The same 0.5 m vertical limb, and a 0.15 m head limb whose detections are 1.6 times
    # what the typical figures say (a head's keypoints mean other points to other figures):
    # were it counted, its ratio (400 px/m) would win every frame's largest.
    rng = np.random.default_rng(4)
    figure = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.0, 0.0, 1.65]])
    frames = figure + rng.normal(0, 0.01, (40, 1, 3)) * [1, 1, 0]
    truth = OrthographicCamera(OrthographicCameraConfig(
        plugin="orthographic", pixels_per_metre=250.0, principal_point=[400.0, 300.0]))
    seen = frames.copy()
    seen[:, 2] = seen[:, 1] + 1.6 * (frames[:, 2] - frames[:, 1])
    camera = WeakPerspectiveCamera(WeakPerspectiveConfig(plugin="weak_perspective"))
    camera.fit(FigureReference(truth.project(seen), frames, ((0, 1), (1, 2))))
    assert camera.scale_ == pytest.approx(250.0, rel=1e-9)


def test_a_weak_perspective_camera_without_limbs_asks_for_its_scale():
    camera = WeakPerspectiveCamera(WeakPerspectiveConfig(plugin="weak_perspective"))
    pixels = np.full((3, 2, 2), np.nan)
    with pytest.raises(ConfigError, match="camera.pixels_per_metre"):
        camera.fit(FigureReference(pixels, np.zeros((3, 2, 3)), ((0, 1),)))


@pytest.fixture(scope="module")
def calibration_originals(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibration_fuzz")
    _write_opencv(root / "calib.yml")
    _write_opencv(root / "calib.xml")
    return root, {".toml": TOML.encode(), ".yml": (root / "calib.yml").read_bytes(),
                  ".xml": (root / "calib.xml").read_bytes()}


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".toml", ".yml", ".xml"])
def test_damaged_calibration_files_read_or_raise_one_error(calibration_originals, suffix):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from byte_mutations import mutate

    root, originals = calibration_originals
    path = root / f"mutant{suffix}"

    @settings(max_examples=300, deadline=2000, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(data=st.data())
    def check(data):
        path.write_bytes(mutate(originals[suffix], data.draw))
        try:
            cameras = read_calibration(path)
        except DataError as error:
            assert str(path) in str(error) and "\n" not in str(error)
            return
        for camera in cameras.values():
            np.testing.assert_allclose(camera.rotation @ camera.rotation.T, np.eye(3),
                                       atol=1e-4)
            assert np.isfinite(camera.matrix).all() and np.isfinite(camera.translation).all()

    check()


@pytest.mark.parametrize("up", [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [0.3, -2.0, -0.5],
                                [0.0, 0.0, -4.0], [1e-7, 0.0, -1.0]])
def test_the_world_is_turned_so_that_up_is_z_and_the_camera_sees_the_same(up):
    """``camera.up``: the smallest rotation taking ``up`` to +z, a proper rotation (the
    identity for z itself, half a turn for -z); a point turned with it projects where it
    did in the calibration's own world, so only the frame the run works in changes."""
    from bayesmotion.imaging.world_frame import turned_to_z_up, up_rotation

    rotation = up_rotation(up)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(rotation @ (np.array(up) / np.linalg.norm(up)), [0, 0, 1],
                               atol=1e-12)
    if up == [0.0, 0.0, 1.0]:
        assert np.array_equal(rotation, np.eye(3))
    # Among the rotations taking up to z the smallest: its angle is the one between them.
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1)))
    between = np.degrees(np.arccos(np.clip(up[2] / np.linalg.norm(up), -1, 1)))
    assert angle == pytest.approx(between, abs=1e-6)
    original = calibrated_camera(pose2sim_calibration(), "cam_02")
    turned = turned_to_z_up(original, up)
    points = _points(np.random.default_rng(5))
    seen = PinholeCamera(PinholeConfig(plugin="pinhole", path=str(pose2sim_calibration()),
                                       name="cam_02", up=list(up)))
    np.testing.assert_allclose(seen.project(points @ rotation.T),
                               _pinhole().project(points), atol=1e-8)
    np.testing.assert_allclose(turned.rotation, seen.calibration.rotation)


@pytest.mark.parametrize("up, message", [
    ([0.0, 0.0, 0.0], "must be a direction, not zero"),
    ([0.0, 1.0], "must be three numbers"),
    ([0.0, float("nan"), 1.0], "must be three numbers"),
])
def test_an_up_that_is_no_direction_is_refused(up, message):
    from bayesmotion.imaging.world_frame import up_rotation

    with pytest.raises(ConfigError, match=f"camera.up.*{message}"):
        up_rotation(up)


def test_a_camera_whose_world_is_not_z_up_is_told_which_way_is_up(caplog):
    """The default camera is level (0 degrees from the world's z); one whose world is its
    own frame (OpenCV's stereo calibration) looks along z (90 degrees), and is warned with
    its image up in its world, which as camera.up makes it level."""
    from bayesmotion.imaging.world_frame import image_up_angle_deg

    level = PinholeCamera(PinholeConfig(plugin="pinhole"))
    assert image_up_angle_deg(level.calibration) == pytest.approx(0.0, abs=1e-6)
    own_frame = dict(focal_px=[1500.0, 1500.0], rotation=[0.0, 0.0, 0.0],
                     translation=[0.0, 0.0, 0.0])
    with caplog.at_level("WARNING", logger="bayesmotion.imaging.world_frame"):
        camera = PinholeCamera(PinholeConfig(plugin="pinhole", **own_frame))
    assert image_up_angle_deg(camera.calibration) == pytest.approx(90.0)
    (record,) = caplog.records
    assert "90 degrees from the image's up" in record.message
    assert "camera.up=[0,-1,0] is this camera's image up" in record.message
    caplog.clear()
    with caplog.at_level("WARNING", logger="bayesmotion.imaging.world_frame"):
        turned = PinholeCamera(PinholeConfig(plugin="pinhole", **own_frame, up=[0, -1, 0]))
    assert not caplog.records
    assert image_up_angle_deg(turned.calibration) == pytest.approx(0.0, abs=1e-6)


def test_a_calibration_in_millimetres_is_told_about_and_read_with_its_unit(tmp_path, caplog):
    """anipose measures in its board's unit, often millimetres: such a camera lies
    kilometres from its world's origin and is warned about; ``camera.unit_m=0.001`` makes
    it the camera in metres, projecting the same points (in metres) to the same pixels."""
    import tomllib

    table = tomllib.loads(pose2sim_calibration().read_text())["cam_02"]
    millimetres = tmp_path / "mm.toml"
    millimetres.write_text(
        f'[cam_02]\nname = "cam_02"\nsize = {table["size"]}\nmatrix = {table["matrix"]}\n'
        f'distortions = {table["distortions"]}\nrotation = {table["rotation"]}\n'
        f'translation = {[1000.0 * v for v in table["translation"]]}\n')
    with caplog.at_level("WARNING", logger="bayesmotion.imaging.world_frame"):
        PinholeCamera(PinholeConfig(plugin="pinhole", path=str(millimetres), name="cam_02"))
    (record,) = caplog.records
    far = 1000.0 * np.linalg.norm(_pinhole().calibration.centre)          # 3166 m
    assert f"is {far:.0f} m from its world's origin" in record.message
    assert "camera.unit_m=0.001" in record.message
    caplog.clear()
    with caplog.at_level("WARNING", logger="bayesmotion.imaging.world_frame"):
        metres = PinholeCamera(PinholeConfig(plugin="pinhole", path=str(millimetres),
                                             name="cam_02", unit_m=0.001))
    assert not caplog.records
    points = _points(np.random.default_rng(6))
    np.testing.assert_allclose(metres.project(points), _pinhole().project(points), atol=1e-6)
