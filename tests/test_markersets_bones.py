"""Marker sets (mapping any source's points to a prior's markers) and bone rescaling."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bayesmotion.data.bones import bone_lengths, rescale_bones, stick_tree
from bayesmotion.data.clip import Clip
from bayesmotion.data.marker_selection import MarkerSet
from bayesmotion.errors import ConfigError
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.bvh.cmu import CMU_HIP, CMU_UPLEG
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.marker_sets import COMMON_MARKERS

TOY = MarkerSet("toy", ("a", "b", "mid"), (("a", "b"), ("b", "mid")),
                {"first": {"a": "A", "b": "B", "mid": ("A", "C")},
                 "second": {"a": "x", "b": "y", "mid": "z"}})


def clip_of(names, markers) -> Clip:
    return Clip("c", np.asarray(markers, dtype=float), 20.0, tuple(names))


def test_a_marker_set_maps_points_and_averages_groups():
    markers = np.arange(2 * 4 * 3, dtype=float).reshape(2, 4, 3)
    clip = clip_of(["A", "B", "C", "D"], markers)
    mapped = TOY.apply(clip)
    assert mapped.marker_names == ("a", "b", "mid")
    np.testing.assert_array_equal(mapped.markers[:, 0], markers[:, 0])
    np.testing.assert_array_equal(mapped.markers[:, 2], (markers[:, 0] + markers[:, 2]) / 2)
    assert mapped.sticks == ((0, 1), (1, 2))
    assert mapped.metadata["naming"] == "first"


def test_the_first_matching_naming_wins_and_no_match_is_a_clear_error():
    assert TOY.naming_for(["x", "y", "z"]) == "second"
    with pytest.raises(ConfigError, match="markers.set.*none of the namings.*first, second"):
        TOY.apply(clip_of(["A", "B"], np.zeros((1, 2, 3))))


def test_invalid_marker_sets_are_refused():
    with pytest.raises(ValueError, match="no origin"):
        MarkerSet("bad", ("a", "b"), (), {"n": {"a": "A"}})
    with pytest.raises(ValueError, match="unknown marker"):
        MarkerSet("bad", ("a",), (("a", "q"),), {"n": {"a": "A"}})


def test_builtin_sets_are_discovered():
    registry = discover(os.environ)
    assert {"deepmimic", "cmu31", "common"} <= set(registry.marker_sets)
    with pytest.raises(ConfigError, match="unknown marker set 'nope'.*common"):
        registry.marker_set("nope")


def test_deepmimic_maps_to_common_with_its_own_positions():
    registry = discover(os.environ)
    (clip,) = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)
    common = registry.marker_set("common").apply(clip)
    assert common.marker_names == COMMON_MARKERS and len(COMMON_MARKERS) == 17
    for name in COMMON_MARKERS:
        np.testing.assert_array_equal(common.markers[:, COMMON_MARKERS.index(name)],
                                      clip.markers[:, clip.marker_names.index(name)])
    # The common sticks form one tree over all 17 markers, so bones can be rescaled.
    assert len(stick_tree(common.sticks, common.n_markers)) == 16


def test_cmu31_namings_cover_both_cmu_skeletons():
    registry = discover(os.environ)
    cmu31 = registry.marker_set("cmu31")
    assert len(CMU_UPLEG) == len(CMU_HIP) == 31
    assert cmu31.naming_for(CMU_UPLEG) == "cmu_upleg"
    assert cmu31.naming_for(CMU_HIP) == "cmu_hip"
    assert len(stick_tree(cmu31.stick_indices, 31)) == 30


def test_rescaled_bones_have_the_target_lengths_and_keep_their_directions():
    rng = np.random.default_rng(0)
    sticks = ((0, 1), (1, 2), (1, 3))
    markers = rng.normal(size=(5, 4, 3))
    target = np.array([0.5, 0.25, 2.0])
    out = rescale_bones(markers, sticks, target)
    for (a, b), length in zip(sticks, target):
        np.testing.assert_allclose(np.linalg.norm(out[:, b] - out[:, a], axis=-1), length)
        before = markers[:, b] - markers[:, a]
        after = out[:, b] - out[:, a]
        cosine = np.sum(before * after, -1) / np.linalg.norm(before, axis=-1) / length
        np.testing.assert_allclose(cosine, 1.0)
    np.testing.assert_array_equal(out[:, 0], markers[:, 0])      # the root stays put
    np.testing.assert_allclose(bone_lengths(out, sticks), target)


def test_sticks_with_a_loop_cannot_be_rescaled():
    with pytest.raises(ConfigError, match="loop"):
        stick_tree(((0, 1), (1, 2), (2, 0)), 3)


def test_a_run_trained_and_tested_on_common_markers_with_bone_normalisation(cli):
    result = cli(["source.clips=[walk,run,jump,kick,punch,roll]", "prior.n_components=20",
                  "markers.set=common", "markers.normalize_bones=true",
                  "analysis.figures=false"])
    assert result.returncode == 0, result.output
    import json
    results = json.loads((result.run_dir / "results.json").read_text())
    assert results["data"]["markers"] == list(COMMON_MARKERS)
    assert results["data"]["marker_set"] == "common"
    truth = np.load(result.run_dir / "estimates.npz")["truth"]
    frames = truth.reshape(len(truth), -1, 17, 3)
    common = discover(os.environ).marker_set("common")
    lengths = np.linalg.norm(frames[:, :, [b for _, b in common.stick_indices]]
                             - frames[:, :, [a for a, _ in common.stick_indices]], axis=-1)
    # Every test figure of a fold has the same bones (the fold's training means).
    folds = np.load(result.run_dir / "estimates.npz")["fold"]
    for fold in set(folds.tolist()):
        spread = lengths[folds == fold].std(axis=(0, 1))
        assert spread.max() < 1e-9


def test_vicon_labels_with_a_subject_prefix_map_as_without_it():
    """Vicon Nexus writes Bob:LASI (C3D's SUBJECTS:LABEL_PREFIXES): mapped to common as the
    bare labels are; names of two subjects, or without one prefix, are not stripped."""
    from bayesmotion.data.clip import Clip
    from bayesmotion.data.marker_selection import without_subject_prefix
    from bayesmotion.plugin_manager import discover

    labels = ("LFHD RFHD LBHD RBHD C7 LSHO LELB LWRA LWRB RSHO RELB RWRA RWRB LASI RASI LPSI "
              "RPSI LKNE LANK LTOE RKNE RANK RTOE").split()
    markers = np.random.default_rng(0).uniform(0.1, 1.5, (4, len(labels), 3))
    common = discover().marker_set("common")
    bare = common.apply(Clip("pig", markers, 100.0, tuple(labels), ()))
    prefixed = common.apply(Clip("pig", markers, 100.0, tuple(f"Bob:{n}" for n in labels), ()))
    np.testing.assert_array_equal(prefixed.markers, bare.markers)
    assert prefixed.marker_names == bare.marker_names
    assert without_subject_prefix(("Bob:LASI", "Ann:RASI")) is None
    assert without_subject_prefix(("Bob:LASI", "RASI")) is None
