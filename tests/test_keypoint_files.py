"""2-D keypoint files in (bayesmotion.keypoints): each format as its tool writes it, read
back to the same pixels and confidences; layouts by name and by count; one person chosen and
followed while the detector's order of people changes; every damaged file refused with one
line naming it (1000 mutated files per format); and the real Pose2Sim detections."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayesmotion import ConfigError, DataError
from bayesmotion.keypoints.formats import read_detections
from bayesmotion.keypoints.layouts import LAYOUTS, layout_named
from bayesmotion.keypoints.tracking import follow_person

from byte_mutations import mutate
from conftest import SHARED_DATA, require

RNG = np.random.default_rng(7)
#: Two people of 25 keypoints over 6 frames: A walks right from (300, 200), B stands at
#: (900, 240); each keypoint scattered about its person's centre, confidences in (0.3, 1).
FRAMES = 6


def _people() -> np.ndarray:
    offsets = RNG.normal(0.0, 60.0, (2, 25, 2))
    out = np.zeros((FRAMES, 2, 25, 3))
    for t in range(FRAMES):
        out[t, 0, :, :2] = np.array([300.0 + 12.0 * t, 200.0]) + offsets[0]
        out[t, 1, :, :2] = np.array([900.0, 240.0]) + offsets[1]
    out[..., 2] = RNG.uniform(0.3, 1.0, (FRAMES, 2, 25))
    out[2, 0, 4] = 0.0            # a keypoint not found: OpenPose writes 0, 0, 0
    return np.round(out, 3)


PEOPLE = _people()


def _order(t: int) -> list[int]:
    """The detector's order of the two people on frame t: it swaps every other frame."""
    return [0, 1] if t % 2 == 0 else [1, 0]


def write_openpose(folder, people=PEOPLE):
    folder.mkdir(exist_ok=True)
    for t in range(len(people)):
        entries = [{"person_id": [-1], "pose_keypoints_2d": people[t, p].ravel().tolist(),
                    "face_keypoints_2d": [], "hand_left_keypoints_2d": []}
                   for p in _order(t)]
        (folder / f"clip_{t:012d}_keypoints.json").write_text(
            json.dumps({"version": 1.3, "people": entries}))
    return folder


def write_coco(path, people=PEOPLE):
    entries = [{"image_id": 100 + t, "category_id": 1,
                "keypoints": people[t, p].ravel().tolist(), "score": 0.9}
               for t in range(len(people)) for p in _order(t)]
    entries.append({"image_id": 100, "category_id": 2, "keypoints": [1, 2, 3], "score": 1})
    path.write_text(json.dumps(entries, indent=1))
    return path


def write_mediapipe(path, size=(1280, 720)):
    frames = []
    for t in range(FRAMES):
        person = PEOPLE[t, 0]
        landmarks = [{"x": float(person[j, 0] / size[0]), "y": float(person[j, 1] / size[1]),
                      "z": -0.1, "visibility": float(person[j, 2])} for j in range(25)]
        landmarks += [{"x": 0.5, "y": 0.5, "z": 0.0, "visibility": 0.5}] * 8
        frames.append({"landmarks": [landmarks]})
    path.write_text(json.dumps({"width": size[0], "height": size[1], "fps": 30,
                                "frames": frames}, indent=1))
    return path


def write_csv(path, layout="BODY_25B", by_name=True):
    names = LAYOUTS[layout].names
    rows = ["frame,person,keypoint,x,y,confidence"]
    for t in range(FRAMES):
        for slot, p in enumerate(_order(t)):
            for j in range(25):
                x, y, c = PEOPLE[t, p, j]
                rows.append(f"{t},{slot},{names[j] if by_name else j},{x},{y},{c}")
    path.write_text("\n".join(rows) + "\n")
    return path


def _expected(person: int) -> tuple[np.ndarray, np.ndarray]:
    pixels = PEOPLE[:, person, :, :2].copy()
    confidence = PEOPLE[:, person, :, 2].copy()
    pixels[confidence == 0] = np.nan
    return pixels, confidence


@pytest.mark.parametrize("fmt", ["openpose", "coco", "csv"])
def test_each_person_is_followed_as_the_detectors_order_changes(tmp_path, fmt):
    writer = {"openpose": lambda: write_openpose(tmp_path / "openpose"),
              "coco": lambda: write_coco(tmp_path / "results.json"),
              "csv": lambda: write_csv(tmp_path / "keypoints.csv")}[fmt]
    detections = read_detections(writer(), fmt, "BODY_25B")
    assert detections.n_frames == FRAMES and detections.layout.name == "BODY_25B"
    for person, choice in ((0, "0"), (1, "1"), (0, "nearest")):
        track = follow_person(detections, "clip", choice, point=[310.0, 190.0])
        pixels, confidence = _expected(person)
        np.testing.assert_allclose(track.pixels, pixels, atol=1e-9)
        np.testing.assert_allclose(track.confidence, confidence, atol=1e-9)
        assert track.chosen.tolist() == [_order(t).index(person) for t in range(FRAMES)]


@pytest.mark.parametrize("fmt", ["openpose", "coco", "csv"])
def test_frames_without_detections_keep_their_place_in_time(tmp_path, fmt, caplog):
    """COCO results and CSV rows list only the images with someone in them, and a tool may
    write no file for an empty frame: the frames the numbers skip are empty frames, so
    that the motion keeps its timing (frames 2 and 3 left out here: six frames back)."""
    kept = [0, 1, 4, 5]
    if fmt == "openpose":
        folder = write_openpose(tmp_path / "clip")
        for t in (2, 3):
            (folder / f"clip_{t:012d}_keypoints.json").unlink()
        path = folder
    elif fmt == "coco":
        path = tmp_path / "results.json"
        entries = [e for e in json.loads(write_coco(path).read_text())
                   if e["image_id"] - 100 in kept]
        path.write_text(json.dumps(entries))
    else:
        path = write_csv(tmp_path / "keypoints.csv")
        lines = path.read_text().splitlines()
        path.write_text("\n".join([lines[0]] + [line for line in lines[1:]
                                                 if int(line.split(",")[0]) in kept]) + "\n")
    with caplog.at_level("INFO", logger="bayesmotion.keypoints.formats"):
        detections = read_detections(path, fmt, "BODY_25B")
    assert detections.n_frames == FRAMES
    np.testing.assert_array_equal(detections.frame_numbers - detections.frame_numbers[0],
                                  np.arange(FRAMES))
    assert any("2 frame(s) between" in r.message and "have no detections" in r.message
               for r in caplog.records)
    track = follow_person(detections, "clip", "0")
    pixels, confidence = _expected(0)
    np.testing.assert_allclose(track.pixels[kept], pixels[kept], atol=1e-9)
    assert np.isnan(track.pixels[[2, 3]]).all() and (track.confidence[[2, 3]] == 0).all()
    assert (track.chosen[[2, 3]] == -1).all()


def test_image_ids_far_apart_are_read_in_their_order(tmp_path, caplog):
    """Ids that are no frame numbers (COCO's own image ids) would make a recording of
    mostly empty frames: beyond ten times as many frames, they are read in their order,
    with a warning."""
    path = tmp_path / "results.json"
    entries = json.loads(write_coco(path).read_text())
    for entry in entries:
        entry["image_id"] = 397133 + 1000 * (entry["image_id"] - 100)
    path.write_text(json.dumps(entries))
    with caplog.at_level("WARNING", logger="bayesmotion.keypoints.formats"):
        detections = read_detections(path, "coco", "BODY_25B")
    assert detections.n_frames == FRAMES
    (record,) = caplog.records
    assert "read as consecutive frames, in their order" in record.message


def test_mediapipe_landmarks_become_pixels(tmp_path):
    detections = read_detections(write_mediapipe(tmp_path / "pose.json"), "mediapipe")
    assert detections.layout.name == "MEDIAPIPE_33" and detections.fps == 30
    track = follow_person(detections, "pose")
    pixels, confidence = _expected(0)
    np.testing.assert_allclose(track.pixels[:, :25], pixels, atol=1e-6)
    np.testing.assert_allclose(track.confidence[:, :25], confidence, atol=1e-12)


def test_mediapipe_needs_the_image_size(tmp_path):
    path = tmp_path / "pose.json"
    path.write_text(json.dumps([[{"x": 0.5, "y": 0.5, "visibility": 0.9}] * 33]))
    with pytest.raises(ConfigError, match="keypoints.image_size"):
        read_detections(path, "mediapipe")
    track = follow_person(read_detections(path, "mediapipe", image_size=(640, 480)), "p")
    np.testing.assert_allclose(track.pixels[0, 0], [320.0, 240.0])


def test_the_largest_person_is_the_default_choice(tmp_path):
    people = PEOPLE.copy()
    people[:, 1, :, :2] = 900.0 + (people[:, 1, :, :2] - 900.0) * 2.0    # B twice as big
    detections = read_detections(write_openpose(tmp_path / "op", people), "openpose",
                                 "BODY_25B")
    track = follow_person(detections, "clip")
    np.testing.assert_allclose(track.pixels[0, 0], people[0, 1, 0, :2])


@pytest.mark.parametrize("person, message", [
    ("-1", "must be largest, nearest, all or a person's index on that frame (0, 1, ...), "
           "got '-1'"),
    ("all", "all lifts every person of the experiment's own detections"),
    ("tallest", "got 'tallest'"),
    ("2", "person 2 chosen, the first frame with people has 2"),
    ("\u00b2", "got '\u00b2'"),              # a digit to str.isdigit, not to int()
])
def test_a_person_who_is_not_there_is_refused_naming_the_key(tmp_path, person, message):
    detections = read_detections(write_openpose(tmp_path / "op", PEOPLE), "openpose",
                                 "BODY_25B")
    with pytest.raises(ConfigError) as refused:
        follow_person(detections, "clip", person)
    assert refused.value.key == "keypoints.person" and message in str(refused.value)


def test_a_person_who_disappears_leaves_frames_without_detections(tmp_path):
    people = PEOPLE.copy()
    people[3:5, 0] = 0.0                                       # A not found on frames 3, 4
    detections = read_detections(write_openpose(tmp_path / "op", people), "openpose",
                                 "BODY_25B")
    track = follow_person(detections, "clip", "nearest", point=[300.0, 200.0])
    assert track.chosen[3] == -1 and track.chosen[4] == -1
    assert np.isnan(track.pixels[3:5]).all() and (track.confidence[3:5] == 0).all()
    np.testing.assert_allclose(track.pixels[5], _expected(0)[0][5], atol=1e-9)


def test_layouts_by_name_and_by_count():
    assert {len(layout) for layout in LAYOUTS.values()} == {25, 18, 17, 33}
    assert layout_named(None, 17).name == "COCO_17"
    assert layout_named(None, 33).name == "MEDIAPIPE_33"
    assert layout_named("body_25b").name == "BODY_25B"
    with pytest.raises(ConfigError, match="BODY_25 or BODY_25B"):
        layout_named(None, 25)
    with pytest.raises(ConfigError, match="has 17 keypoints, the detections 25"):
        layout_named("COCO_17", 25)
    with pytest.raises(ConfigError, match="unknown layout 'BODY_26'"):
        layout_named("BODY_26")


def test_csv_keypoints_by_index_take_the_layout_from_the_count(tmp_path):
    rows = ["frame,keypoint,x,y,confidence"] + [f"0,{j},{10 + j},{20 + j},0.9"
                                                 for j in range(17)]
    (tmp_path / "k.csv").write_text("\n".join(rows))
    detections = read_detections(tmp_path / "k.csv", "csv")
    assert detections.layout.name == "COCO_17"
    np.testing.assert_allclose(detections.points[0, 0, 16], [26.0, 36.0, 0.9])


BAD_FILES = {
    "openpose": [('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "are not x, y, confidence"),
                 ('{"people": [{"pose_keypoints_2d": [1, 2, "a"]}]}', "not a finite number"),
                 ('{"persons": []}', 'no "people" list'),
                 ('{"people": [{"pose_keypoints_2d": [1, 2, -3]}]}', "outside [0, 100]"),
                 ('{"people": [', "line 1")],
    "coco": [('[{"image_id": 1}]', "has no keypoints"),
             ('[{"image_id": [1], "keypoints": [1, 2, 0.5]}]', "neither a number"),
             ('{"images": []}', "expected a list"),
             ('[{"image_id": 1, "category_id": 3, "keypoints": []}]', "no person detections")],
    "csv": [("frame,keypoint,x,y\n0,0,1,2\n", "the header must name"),
            ("frame,keypoint,x,y,confidence\n0,0,1,2,nan\n", "line 2"),
            ("frame,keypoint,x,y,confidence\n0,nose,1,2,0.5\n0,nose,1,2,0.5\n", "given twice"),
            ("frame,keypoint,x,y,confidence\n-1,0,1,2,0.5\n", "whole number >= 0")],
}


@pytest.mark.parametrize("fmt,text,message", [(f, t, m) for f, cases in BAD_FILES.items()
                                              for t, m in cases])
def test_bad_files_are_refused_with_one_line_naming_them(tmp_path, fmt, text, message):
    if fmt == "openpose":
        folder = tmp_path / "op"
        folder.mkdir()
        path = folder / "clip_000000000000_keypoints.json"
        path.write_text(text)
        target = folder
    else:
        path = tmp_path / ("k.csv" if fmt == "csv" else "k.json")
        path.write_text(text)
        target = path
    with pytest.raises((DataError, ConfigError)) as caught:
        read_detections(target, fmt, "COCO_17" if fmt == "csv" else None)
    assert message in str(caught.value) and "\n" not in str(caught.value)
    assert str(path) in str(caught.value) or isinstance(caught.value, ConfigError)


def test_one_openpose_file_of_another_keypoint_count_is_named(tmp_path):
    folder = write_openpose(tmp_path / "op")
    odd = folder / "clip_000000000003_keypoints.json"
    data = json.loads(odd.read_text())
    data["people"][1]["pose_keypoints_2d"] = data["people"][1]["pose_keypoints_2d"][:-3]
    odd.write_text(json.dumps(data))
    with pytest.raises(DataError) as refused:
        read_detections(folder, "openpose", "BODY_25B")
    assert str(odd) in str(refused.value) and "person 1: 24 keypoints, where person 0 of " \
        "clip_000000000000_keypoints.json has 25" in str(refused.value)


def test_two_files_of_one_frame_are_both_named_and_hidden_files_left_out(tmp_path):
    folder = write_openpose(tmp_path / "op")
    # macOS's AppleDouble companion of a copied file: a hidden file, no frame of a tool's
    (folder / "._clip_000000000003_keypoints.json").write_bytes(b"\x00\x05\x16\x07")
    assert read_detections(folder, "openpose", "BODY_25B").n_frames == FRAMES
    (folder / "copy_3.json").write_text((folder / "clip_000000000003_keypoints.json")
                                        .read_text())
    with pytest.raises(DataError, match="clip_000000000003_keypoints.json and copy_3.json "
                                        "both carry frame number 3"):
        read_detections(folder, "openpose", "BODY_25B")


def test_a_byte_order_mark_is_not_part_of_the_text(tmp_path):
    plain = read_detections(write_csv(tmp_path / "k.csv"), "csv")
    marked = tmp_path / "bom.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "k.csv").read_bytes())
    np.testing.assert_array_equal(read_detections(marked, "csv").points, plain.points)


def test_percentages_are_told_about_and_read_with_their_scale(tmp_path, caplog):
    people = PEOPLE.copy()
    people[..., 2] *= 100.0
    folder = write_openpose(tmp_path / "op", people)
    with caplog.at_level("WARNING"):
        clipped = read_detections(folder, "openpose", "BODY_25B")
    assert "confidences reach 99.8" in caplog.text and "keypoints.confidence_scale=100" in \
        caplog.text
    assert np.all(clipped.points[..., 2][clipped.points[..., 2] > 0] == 1.0)
    caplog.clear()
    with caplog.at_level("WARNING"):
        scaled = read_detections(folder, "openpose", "BODY_25B", confidence_scale=100.0)
    assert "confidences reach" not in caplog.text
    truth = read_detections(write_openpose(tmp_path / "plain"), "openpose", "BODY_25B")
    np.testing.assert_allclose(scaled.points[..., 2], truth.points[..., 2], atol=1e-12)
    # a heatmap's overshoot (RTMPose's scores reach about 1.1) is clipped without a word
    people = PEOPLE.copy()
    people[..., 2] = np.where(people[..., 2] > 0, people[..., 2] + 0.2, 0.0)
    caplog.clear()
    with caplog.at_level("WARNING"):
        read_detections(write_openpose(tmp_path / "peaks", people), "openpose", "BODY_25B")
    assert "confidences reach" not in caplog.text


def test_a_folder_of_unnumbered_files_is_refused(tmp_path):
    (tmp_path / "a.json").write_text('{"people": []}')
    with pytest.raises(DataError, match="no frame number"):
        read_detections(tmp_path, "openpose")


def test_an_unknown_format_names_the_key(tmp_path):
    with pytest.raises(ConfigError, match="keypoints.format.*openpose, coco, mediapipe, csv"):
        read_detections(tmp_path, "alphapose")


@pytest.fixture(scope="module")
def mutant_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("keypoint_fuzz")
    originals = {
        "openpose": (write_openpose(root / "op_source") /
                     "clip_000000000002_keypoints.json").read_bytes(),
        "coco": write_coco(root / "coco.json").read_bytes(),
        "mediapipe": write_mediapipe(root / "mp.json").read_bytes(),
        "csv": write_csv(root / "k.csv").read_bytes(),
    }
    return root, originals


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["openpose", "coco", "mediapipe", "csv"])
def test_damaged_files_read_or_raise_one_error(mutant_dir, fmt):
    root, originals = mutant_dir
    folder = root / f"mutants_{fmt}"
    folder.mkdir(exist_ok=True)

    @settings(max_examples=1000, deadline=2000, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(data=st.data())
    def check(data):
        if fmt == "openpose":
            path = folder / "clip_000000000000_keypoints.json"
            target = folder
        else:
            path = target = folder / ("mutant.csv" if fmt == "csv" else "mutant.json")
        path.write_bytes(mutate(originals[fmt], data.draw))
        before = sorted(p.name for p in folder.iterdir())
        try:
            detections = read_detections(target, fmt, "BODY_25B" if fmt != "mediapipe"
                                         else None)
        except (DataError, ConfigError) as error:
            assert "\n" not in str(error)
            assert str(path) in str(error) or isinstance(error, ConfigError)
            return
        finally:
            assert sorted(p.name for p in folder.iterdir()) == before    # nothing written
        points = detections.points
        assert points.ndim == 4 and points.shape[-1] == 3
        assert not np.isinf(points).any()
        confidence = points[..., 2]
        assert ((confidence >= 0) & (confidence <= 1)).all()
        assert np.isnan(points[..., :2][confidence == 0]).all()

    check()


def pose2sim(camera: str):
    folder = SHARED_DATA / "pose2sim" / "two_people" / camera
    require(folder.is_dir(), f"the Pose2Sim test data is not here: {folder}")
    return folder


def test_real_openpose_files_of_two_people(tmp_path):
    detections = read_detections(pose2sim("cam02"), "openpose", "BODY_25B")
    assert detections.n_frames == 100
    assert detections.frame_numbers.tolist() == list(range(100))
    assert detections.points.shape[1] >= 2          # two people, some spurious detections
    found = np.isfinite(detections.points[..., 0]).sum(axis=-1)
    assert (np.sort(found, axis=1)[:, -2] >= 10).all()    # two people on every frame


def test_a_person_chosen_on_a_later_frame_is_followed_backwards_too(tmp_path):
    people = PEOPLE.copy()
    detections = read_detections(write_openpose(tmp_path / "op", people), "openpose",
                                 "BODY_25B")
    track = follow_person(detections, "clip", "nearest", point=[900.0, 240.0], frame=3)
    pixels, _ = _expected(1)
    np.testing.assert_allclose(track.pixels, pixels, atol=1e-9)
    assert (track.chosen >= 0).all()
    with pytest.raises(ConfigError, match="keypoints.person_frame.*has no frame 9: its "
                                          "frames are numbered 0 to 5"):
        follow_person(detections, "clip", frame=9)


def test_the_person_frame_is_a_frame_number_as_the_files_give_it(tmp_path):
    # COCO's image ids 100 to 105: person_frame=103 is the fourth frame, not the 104th
    detections = read_detections(write_coco(tmp_path / "k.json"), "coco", "BODY_25B")
    assert detections.frame_numbers.tolist() == list(range(100, 106))
    track = follow_person(detections, "clip", "nearest", point=[900.0, 240.0], frame=103)
    np.testing.assert_allclose(track.pixels, _expected(1)[0], atol=1e-9)
    with pytest.raises(ConfigError, match="has no frame 3: its frames are numbered 100 to "
                                          "105"):
        follow_person(detections, "clip", frame=3)


#: How a user picks each person of Pose2Sim's demo in each camera: an index on the first
#: frame, or (camera 1, which P2 walks into) the one nearest a pixel on frame 10.
POSE2SIM_PEOPLE = {"P1": {"01": ("0", None, None), "02": ("0", None, None),
                          "03": ("0", None, None), "04": ("1", None, None)},
                   "P2": {"01": ("nearest", [425.0, 818.0], 10), "02": ("1", None, None),
                          "03": ("1", None, None), "04": ("0", None, None)}}


def test_each_real_track_follows_its_person_through_every_frame():
    """The detector's order of the two people (and of its spurious detections) changes from
    frame to frame; every track's centre stays nearer its own person's triangulated
    position (projected through the camera) than the other's on every frame it has."""
    from bayesmotion.keypoints.pose2sim import calibration_world
    from bayesmotion.plugins.cameras import PinholeCamera, PinholeConfig
    from bayesmotion.plugins.trc import parse_trc

    calibration = pose2sim("cam01").parent.parent / "calibration.toml"
    centres = {}
    for person in POSE2SIM_PEOPLE:
        trc = pose2sim("cam01").parent / f"triangulated_{person}.trc"
        centres[person] = calibration_world(parse_trc(trc.read_text(), trc)[0]).mean(axis=1)
    for person, cameras in POSE2SIM_PEOPLE.items():
        other = "P2" if person == "P1" else "P1"
        for camera, (choice, point, frame) in cameras.items():
            projector = PinholeCamera(PinholeConfig(plugin="pinhole", path=str(calibration),
                                                    name=f"cam_{camera}"))
            track = follow_person(read_detections(pose2sim(f"cam{camera}"), "openpose",
                                                  "BODY_25B"), "t", choice, point, frame=frame)
            found = track.chosen >= 0
            assert found.sum() >= 98, (person, camera)
            centre = np.nanmean(track.pixels[found], axis=1)
            mine = np.linalg.norm(projector.project(centres[person][found]) - centre, axis=1)
            theirs = np.linalg.norm(projector.project(centres[other][found]) - centre, axis=1)
            assert (mine < theirs).all(), (person, camera)


def test_a_further_view_is_matched_with_the_first_by_frame_number(tmp_path, caplog):
    from bayesmotion.config.schema import KeypointsConfig
    from bayesmotion.pipeline.keypoint_input import on_frames, read_track

    folder = write_openpose(tmp_path / "op")
    whole = read_detections(folder, "openpose", "BODY_25B")
    numbers = whole.frame_numbers
    assert on_frames(whole, numbers) is whole              # in step: nothing to match
    for t in (0, 1):                                       # this camera's files start later
        (folder / f"clip_{t:012d}_keypoints.json").unlink()
    late = read_detections(folder, "openpose", "BODY_25B")
    assert late.frame_numbers.tolist() == [2, 3, 4, 5]
    with caplog.at_level("WARNING"):
        matched = on_frames(late, numbers)
    assert "matched with the first view's (0 to 5) by number, 4 of them in common" in \
        caplog.text
    assert matched.frame_numbers.tolist() == numbers.tolist()
    assert np.isnan(matched.points[:2, ..., 0]).all() and (matched.points[:2, ..., 2] == 0).all()
    np.testing.assert_array_equal(matched.points[2:], whole.points[2:])
    # through the reader a further view uses: the person's pixels where they were filmed
    options = KeypointsConfig(format="openpose", layout="BODY_25B")
    track = read_track(options, 20.0, str(folder), "nearest", [900.0, 240.0], None, 6,
                       frames_of=numbers)
    assert (track.chosen[:2] == -1).all() and (track.chosen[2:] >= 0).all()
    np.testing.assert_allclose(track.pixels[2:], _expected(1)[0][2:], atol=1e-9)
    # ids of their own (no number shared): in their order, said
    caplog.clear()
    with caplog.at_level("WARNING"):
        kept = on_frames(late, numbers + 1000)
    assert kept is late and "sharing no number, they are matched in their order" in caplog.text
