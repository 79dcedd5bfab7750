"""Segments: cutting clips into overlapping windows, the flatten order, rotation about the
vertical, normalisation and the linear blend of overlapping segments (docs/math.md)."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.data.clip import Clip
from bayesmotion.segments.cutting import (
    SegmentLayout,
    augment_by_rotation,
    blend_segments,
    cut_segments,
    normalize_segments,
    rotate_clip,
    rotation_about_vertical,
    segment_starts,
)

NAMES = ("a", "b", "c")


def make_clip(name: str, n_frames: int, seed: int = 0, names=NAMES) -> Clip:
    rng = np.random.default_rng(seed)
    return Clip(name, rng.normal(size=(n_frames, len(names), 3)), 20.0, names,
                sticks=((0, 1), (1, 2)))


def coded_clip(name: str, n_frames: int) -> Clip:
    """Marker value = 100 * frame + 10 * marker + axis, so any position says where it was."""
    t, m, a = np.meshgrid(np.arange(n_frames), np.arange(len(NAMES)), np.arange(3),
                          indexing="ij")
    return Clip(name, 100.0 * t + 10.0 * m + a, 20.0, NAMES)


# --- cutting and flattening ---------------------------------------------------------------

def test_flatten_order_is_frame_then_marker_then_xyz():
    clip = coded_clip("coded", 12)
    cut = cut_segments([clip], length=10, stride=5)
    first = cut.segments[0]
    assert cut.layout.dim == 10 * 3 * 3 == first.shape[0]
    np.testing.assert_array_equal(first[0:3], [0, 1, 2])            # frame 0, marker 0
    np.testing.assert_array_equal(first[3:6], [10, 11, 12])         # frame 0, marker 1
    np.testing.assert_array_equal(first[9:12], [100, 101, 102])     # frame 1, marker 0
    # The whole segment equals the frames in C order, and unflatten inverts it.
    np.testing.assert_array_equal(first, clip.markers[0:10].ravel())
    np.testing.assert_array_equal(cut.layout.unflatten(cut.segments), np.stack(
        [clip.markers[s:s + 10] for s in cut.start]))
    np.testing.assert_array_equal(cut.layout.flatten(cut.layout.unflatten(cut.segments)),
                                  cut.segments)


def test_starts_for_length_10_stride_5():
    np.testing.assert_array_equal(segment_starts(10, 10, 5), [0])
    np.testing.assert_array_equal(segment_starts(14, 10, 5), [0])
    np.testing.assert_array_equal(segment_starts(15, 10, 5), [0, 5])
    np.testing.assert_array_equal(segment_starts(26, 10, 5), [0, 5, 10, 15])
    np.testing.assert_array_equal(segment_starts(9, 10, 5), [])


def test_covering_the_end_adds_a_last_window_only_where_the_stride_misses_it():
    np.testing.assert_array_equal(segment_starts(26, 10, 5, cover_end=True),
                                  [0, 5, 10, 15, 16])
    np.testing.assert_array_equal(segment_starts(14, 10, 5, cover_end=True), [0, 4])
    np.testing.assert_array_equal(segment_starts(25, 10, 5, cover_end=True), [0, 5, 10, 15])
    np.testing.assert_array_equal(segment_starts(10, 10, 5, cover_end=True), [0])
    np.testing.assert_array_equal(segment_starts(9, 10, 5, cover_end=True), [])


def test_cut_records_sequence_and_start_and_skips_short_clips():
    clips = [coded_clip("long", 26), coded_clip("short", 9), coded_clip("exact", 10)]
    cut = cut_segments(clips, length=10, stride=5)
    assert len(cut) == 5
    assert list(cut.sequence) == ["long"] * 4 + ["exact"]
    np.testing.assert_array_equal(cut.start, [0, 5, 10, 15, 0])
    # Segment 2 starts at frame 10 of "long": its first value is 100 * 10.
    assert cut.segments[2, 0] == 1000.0
    assert cut.layout.marker_names == NAMES
    sub = cut.select(cut.sequence == "exact")
    assert len(sub) == 1 and sub.start[0] == 0


def test_clips_all_shorter_than_a_segment_give_none():
    cut = cut_segments([coded_clip("short", 9)], length=10, stride=5)
    assert len(cut) == 0
    assert cut.segments.shape == (0, 10 * 3 * 3)


def test_cut_refuses_no_clips_and_mixed_marker_sets():
    with pytest.raises(ValueError, match="no clips"):
        cut_segments([], 10, 5)
    other = make_clip("other", 12, names=("a", "b", "x"))
    with pytest.raises(ValueError, match="'other'"):
        cut_segments([make_clip("first", 12), other], 10, 5)


# --- rotation ------------------------------------------------------------------------------

def test_rotation_by_90_maps_x_to_y_and_keeps_z():
    r = rotation_about_vertical(90.0)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_rotate_clip_turns_every_marker_and_back_is_identity():
    clip = make_clip("walk", 15, seed=3)
    turned = rotate_clip(clip, 90.0)
    # Every marker p becomes R p: (x, y, z) -> (-y, x, z).
    np.testing.assert_allclose(turned.markers[..., 0], -clip.markers[..., 1], atol=1e-12)
    np.testing.assert_allclose(turned.markers[..., 1], clip.markers[..., 0], atol=1e-12)
    np.testing.assert_array_equal(turned.markers[..., 2], clip.markers[..., 2])
    assert turned.name != clip.name and turned.metadata["rotated_deg"] == 90.0
    back = rotate_clip(rotate_clip(clip, 37.0), -37.0)
    np.testing.assert_allclose(back.markers, clip.markers, atol=1e-12)
    assert rotate_clip(clip, 0.0) is clip


def test_augment_by_rotation_gives_every_clip_once_per_angle():
    clips = [make_clip("a1", 12, 1), make_clip("a2", 12, 2)]
    out = augment_by_rotation(clips, [0.0, 90.0])
    assert len(out) == 4
    assert out[0] is clips[0] and out[2] is clips[1]
    np.testing.assert_allclose(out[1].markers, clips[0].markers @ rotation_about_vertical(90).T)
    assert len({c.name for c in out}) == 4    # names stay unique for splits by sequence


# --- normalisation -------------------------------------------------------------------------

def test_normalize_center_gives_zero_centroid_and_keeps_shape_of_motion():
    cut = cut_segments([make_clip("a", 30, 5)], 10, 5)
    layout = cut.layout
    shifted = cut.segments + layout.flatten(np.broadcast_to([5.0, -2.0, 1.0], (10, 3, 3)))
    centred = normalize_segments(shifted, layout, "center")
    frames = layout.unflatten(centred)
    np.testing.assert_allclose(frames.mean(axis=(1, 2)), 0.0, atol=1e-12)
    # Only a constant per segment was removed: differences between values are unchanged,
    # and the shift added above is gone entirely.
    np.testing.assert_allclose(centred, normalize_segments(cut.segments, layout, "center"),
                               atol=1e-12)
    np.testing.assert_allclose(np.diff(frames, axis=1),
                               np.diff(layout.unflatten(shifted), axis=1), atol=1e-12)
    assert normalize_segments(shifted, layout, "none") is shifted
    with pytest.raises(ValueError, match="unknown normalisation"):
        normalize_segments(shifted, layout, "whiten")


# --- blending ------------------------------------------------------------------------------

def test_blend_of_identical_overlapping_segments_returns_the_frames():
    clip = make_clip("a", 25, seed=7)
    starts = segment_starts(25, 10, 5)
    frames = np.stack([clip.markers[s:s + 10] for s in starts])
    out = blend_segments(frames, starts, 25)
    np.testing.assert_allclose(out, clip.markers, atol=1e-12)


def test_blend_weights_are_linear_in_the_overlap_and_uncovered_frames_are_nan():
    layout = SegmentLayout(10, ("a",))
    zeros = np.zeros((10, 1, 3))
    ones = np.ones((10, 1, 3))
    out = blend_segments(np.stack([zeros, ones]), np.array([0, 5]), 17)
    value = out[:, 0, 0]
    np.testing.assert_array_equal(value[:5], 0.0)          # only the first segment
    np.testing.assert_array_equal(value[10:15], 1.0)        # only the second
    overlap = value[5:10]
    # The weight of the second segment rises linearly across the overlap, from 0 to 1
    # exclusive, with constant steps; it is the same for every coordinate.
    steps = np.diff(np.concatenate([[0.0], overlap, [1.0]]))
    np.testing.assert_allclose(steps, steps[0], atol=1e-12)
    assert 0 < overlap[0] < overlap[-1] < 1
    np.testing.assert_allclose(out[5:10, 0, :], overlap[:, None].repeat(3, axis=1))
    assert np.isnan(out[15:]).all()
    assert layout.dim == 30


def test_a_track_of_centred_segments_is_scored_against_the_truth_blended_alike():
    """segments.normalize=center: each segment loses its own centroid, so the blended track
    has no world position; its truth is the truth's segments blended the same way (a track
    of perfect estimates then scores 0), not the clip's markers in the world."""
    from types import SimpleNamespace

    from bayesmotion.config.schema import Normalization
    from bayesmotion.pipeline.fold_step import track_truths
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
    from bayesmotion.segments.cutting import SegmentSet, cut_segments, normalize_segments
    from bayesmotion.segments.sequences import assemble_all

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    cut = cut_segments([walk], 10, 5)
    centred = SegmentSet(normalize_segments(cut.segments, cut.layout, "center"), cut.sequence,
                         cut.start, cut.layout)
    observation = SimpleNamespace(unseen_offset=lambda: None)
    world = SimpleNamespace(segments=SimpleNamespace(normalize=Normalization.none))
    assert track_truths(centred, [walk], world, observation)["walk"] is walk.markers
    config = SimpleNamespace(segments=SimpleNamespace(normalize=Normalization.center))
    truth = track_truths(centred, [walk], config, observation)["walk"]
    perfect = assemble_all(centred.segments, centred.sequence, centred.start, centred.layout,
                           {"walk": walk.n_frames}, None)["walk"]
    covered = np.isfinite(perfect).all(axis=(1, 2))
    np.testing.assert_allclose(truth[covered], perfect[covered], atol=1e-12)
    assert np.abs(np.nanmean(truth, axis=(0, 1))).max() < 0.05      # near the origin
    assert np.linalg.norm(np.nanmean(walk.markers, axis=(0, 1))) > 0.5   # the world's is not
