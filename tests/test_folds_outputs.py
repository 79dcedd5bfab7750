"""Train/test folds by sequence, and output files written atomically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bayesmotion.errors import ConfigError
from bayesmotion.outputs.atomic import atomic_write, write_json, write_npz, write_text
from bayesmotion.segments.folds import Fold, make_folds

SEQUENCES = ["jump", "run", "walk"]


# --- folds ---------------------------------------------------------------------------------

def test_leave_one_out_gives_one_fold_per_sequence():
    folds = make_folds(SEQUENCES, "leave_one_out", [])
    assert folds == [Fold(("run", "walk"), ("jump",)), Fold(("jump", "walk"), ("run",)),
                     Fold(("jump", "run"), ("walk",))]
    for fold in folds:
        assert not set(fold.train) & set(fold.test)
        assert set(fold.train) | set(fold.test) == set(SEQUENCES)


def test_leave_one_out_restricted_to_the_named_tests():
    assert make_folds(SEQUENCES, "leave_one_out", ["walk"]) == [
        Fold(("jump", "run"), ("walk",))]


def test_named_mode_tests_on_the_named_sequences_and_trains_on_the_rest():
    assert make_folds(SEQUENCES, "named", ["walk", "run"]) == [
        Fold(("jump",), ("walk", "run"))]


@pytest.mark.parametrize("sequences, mode, test, key", [
    (SEQUENCES, "named", ["swim"], "split.test"),
    (SEQUENCES, "leave_one_out", ["walk", "swim"], "split.test"),
    (SEQUENCES, "named", [], "split.test"),
    (SEQUENCES, "named", SEQUENCES, "split.test"),
    (SEQUENCES, "random", [], "split.mode"),
    (["walk"], "leave_one_out", [], "source"),
])
def test_bad_splits_raise_config_error_with_the_key(sequences, mode, test, key):
    with pytest.raises(ConfigError) as info:
        make_folds(sequences, mode, test)
    assert info.value.key == key and f"'{key}'" in str(info.value)


def test_unknown_test_name_is_named_in_the_message():
    with pytest.raises(ConfigError, match="swim") as info:
        make_folds(SEQUENCES, "named", ["swim"])
    assert "walk" in str(info.value)     # lists the sequences there are


# --- outputs -------------------------------------------------------------------------------

def leftovers(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


def test_atomic_write_failure_keeps_old_content_and_leaves_no_temp_file(tmp_path):
    target = tmp_path / "results.json"
    target.write_text("old")

    def half_then_fail(stream):
        stream.write(b"partial new content")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, half_then_fail)
    assert target.read_text() == "old"
    assert leftovers(tmp_path, {"results.json"}) == []


def test_atomic_write_failure_on_a_new_file_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "new.txt", lambda stream: (_ for _ in ()).throw(
            KeyboardInterrupt()))
    assert list(tmp_path.iterdir()) == []


def test_write_text_replaces_and_creates_folders(tmp_path):
    target = tmp_path / "deep" / "er" / "report.md"
    write_text(target, "first")
    write_text(target, "second é")
    assert target.read_text(encoding="utf-8") == "second é"
    assert leftovers(target.parent, {"report.md"}) == []


def test_write_json_refuses_nan_and_keeps_the_old_file(tmp_path):
    target = tmp_path / "results.json"
    write_json(target, {"a": 1})
    for bad in ({"mpjpe": float("nan")}, {"mpjpe": np.float64("inf")},
                {"values": np.array([1.0, np.nan])}):
        with pytest.raises(ValueError):
            write_json(target, bad)
    assert json.loads(target.read_text()) == {"a": 1}
    assert leftovers(tmp_path, {"results.json"}) == []
    with pytest.raises(TypeError, match="not JSON serialisable"):
        write_json(target, {"x": object()})
    assert json.loads(target.read_text()) == {"a": 1}


def test_write_json_converts_numpy_and_paths(tmp_path):
    target = write_json(tmp_path / "r.json", {
        "k": np.int64(5), "v": np.array([[1.0, 2.0]]), "p": Path("/a/b"), "f": np.float32(0.5)})
    assert json.loads(target.read_text()) == {"k": 5, "v": [[1.0, 2.0]], "p": "/a/b", "f": 0.5}


def test_write_npz_round_trips(tmp_path):
    arrays = {"mean": np.arange(4.0), "basis": np.eye(3)}
    target = write_npz(tmp_path / "prior.npz", arrays)
    with np.load(target) as data:
        assert set(data.files) == {"mean", "basis"}
        np.testing.assert_array_equal(data["basis"], np.eye(3))
    assert leftovers(tmp_path, {"prior.npz"}) == []
