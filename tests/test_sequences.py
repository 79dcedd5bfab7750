"""Whole sequences from overlapped segments: depth continuity along the line of sight, then
the linear blend."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.imaging.camera import camera_axes
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.segments.cutting import SegmentLayout, blend_segments, cut_segments
from bayesmotion.segments.sequences import assemble_all, assemble_sequence, depth_offset

LENGTH, STRIDE = 10, 5


@pytest.fixture(scope="module")
def clips():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["spin", "walk"])
                           ).load(20.0)


@pytest.fixture(scope="module")
def spin(clips):
    return next(c for c in clips if c.name == "spin")


def cut(clip, length=LENGTH, stride=STRIDE):
    segments = cut_segments([clip], length, stride)
    return segments.layout.unflatten(segments.segments), segments.start


def covered(starts, length):
    return np.arange(int(starts.max()) + length)


@pytest.mark.parametrize("azimuth", [0.0, 30.0, 90.0])
def test_random_depth_offsets_are_undone_up_to_one_global_offset(spin, azimuth):
    frames, starts = cut(spin)
    view = camera_axes(azimuth)[1]
    rng = np.random.default_rng(7)
    offsets = rng.uniform(-2.0, 2.0, len(starts))
    shifted = frames + offsets[:, None, None, None] * view
    order = rng.permutation(len(starts))          # the order given must not matter
    out = assemble_sequence(shifted[order], starts[order], spin.n_frames, view)
    keep = covered(starts, LENGTH)
    assert np.isnan(out[keep[-1] + 1:]).all()     # frames no segment covers
    difference = out[keep] - spin.markers[keep]
    # one offset along the line of sight, the first segment's, and nothing else
    np.testing.assert_allclose(difference @ view, offsets[0], atol=1e-10)
    np.testing.assert_allclose(difference - (difference @ view)[..., None] * view, 0.0,
                               atol=1e-10)


def test_without_offsets_it_is_the_plain_blend(spin):
    frames, starts = cut(spin, 10, 3)
    view = camera_axes(0.0)[1]
    out = assemble_sequence(frames, starts, spin.n_frames, view)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(blend_segments(frames, starts,
                                                                         spin.n_frames)))
    keep = covered(starts, 10)
    np.testing.assert_allclose(out[keep], blend_segments(frames, starts, spin.n_frames)[keep],
                               atol=1e-12)
    np.testing.assert_allclose(out[keep], spin.markers[keep], atol=1e-12)


def test_a_segment_that_does_not_overlap_keeps_its_depth(spin):
    view = camera_axes(0.0)[1]
    frames = np.stack([spin.markers[0:10], spin.markers[12:22], spin.markers[17:27]])
    starts = np.array([0, 12, 17])
    shifted = frames + np.array([0.0, 1.5, -3.0])[:, None, None, None] * view
    out = assemble_sequence(shifted, starts, 30, view)
    np.testing.assert_allclose(out[:10], spin.markers[:10], atol=1e-12)
    assert np.isnan(out[10:12]).all()
    # the second segment is on its own (a gap before it): its depth stays; the third follows it
    np.testing.assert_allclose(out[12:27], spin.markers[12:27] + 1.5 * view, atol=1e-12)
    assert np.isnan(out[27:]).all()


def test_segments_that_only_touch_do_not_overlap(spin):
    view = np.array([0.0, 2.0, 0.0])              # normalised by the function
    frames = np.stack([spin.markers[0:10], spin.markers[10:20]])
    shifted = frames + np.array([0.0, 0.7])[:, None, None, None] * view / 2.0
    out = assemble_sequence(shifted, np.array([0, 10]), 20, view)
    np.testing.assert_allclose(out[10:], spin.markers[10:20] + [0.0, 0.7, 0.0], atol=1e-12)


def test_nan_markers_are_left_out_of_the_offset_and_the_blend(spin):
    frames, starts = cut(spin)
    view = camera_axes(45.0)[1]
    offsets = np.linspace(-1.0, 1.0, len(starts))
    shifted = frames + offsets[:, None, None, None] * view
    shifted[1, 0, 3] = np.nan                     # frame 5, seen by segment 0
    shifted[1, 5:8, :, :] = np.nan                # segment 1 (frames 5-14): 10-12 unseen
    shifted[2, :, 7] = np.nan                     # segment 2 (frames 10-19): marker 7 unseen
    out = assemble_sequence(shifted, starts, spin.n_frames, view)
    keep = covered(starts, LENGTH)
    missing = np.zeros(out.shape[:2], dtype=bool)
    missing[10:13, 7] = True                      # no covering segment sees it there
    assert np.isnan(out[missing]).all()
    assert np.isfinite(out[keep][~missing[keep]]).all()
    difference = out[keep] - spin.markers[keep]
    np.testing.assert_allclose(difference[~missing[keep]] @ view, offsets[0], atol=1e-10)


def test_a_segment_sharing_nothing_seen_with_the_previous_keeps_its_depth(spin):
    view = camera_axes(0.0)[1]
    frames = np.stack([spin.markers[0:10], spin.markers[5:15]]) + 0.0
    frames[1] += 2.0 * view
    frames[0, 5:] = np.nan
    out = assemble_sequence(frames, np.array([0, 5]), 15, view)
    np.testing.assert_allclose(out[5:], spin.markers[5:15] + 2.0 * view, atol=1e-12)


def test_depth_offset_is_the_mean_difference():
    view = np.array([0.0, 1.0, 0.0])
    placed = np.zeros((2, 3, 3))
    segment = np.zeros((2, 3, 3))
    segment[..., 1] = [[1.0, 2.0, 3.0], [4.0, np.nan, 5.0]]
    assert depth_offset(placed, segment, view) == pytest.approx(-3.0)
    assert np.isnan(depth_offset(placed, np.full_like(segment, np.nan), view))


def test_assemble_all_gives_every_sequence(clips):
    segments = cut_segments(clips, LENGTH, STRIDE)
    view = camera_axes(20.0)[1]
    rng = np.random.default_rng(1)
    frames = segments.layout.unflatten(segments.segments)
    frames = frames + rng.normal(0.0, 1.0, len(segments))[:, None, None, None] * view
    estimates = segments.layout.flatten(frames)
    lengths = {c.name: c.n_frames for c in clips}
    out = assemble_all(estimates, segments.sequence, segments.start, segments.layout,
                       dict(lengths, unused=5), view)
    assert list(out) == [c.name for c in clips]
    for clip in clips:
        keep = segments.sequence == clip.name
        assert out[clip.name].shape == clip.markers.shape
        expected = assemble_sequence(frames[keep], segments.start[keep], clip.n_frames, view)
        np.testing.assert_array_equal(out[clip.name], expected)


def test_bad_input_is_refused_clearly(spin):
    frames, starts = cut(spin)
    view = camera_axes(0.0)[1]
    layout = SegmentLayout(LENGTH, spin.marker_names)
    infinite = frames.copy()
    infinite[2, 3, 4, 1] = np.inf
    cases = [
        (lambda: assemble_sequence(frames[0], starts, 89, view), "(S, L, M, 3)"),
        (lambda: assemble_sequence(frames[..., :2], starts, 89, view), "(S, L, M, 3)"),
        (lambda: assemble_sequence(frames, starts[:-1], 89, view), "starts must be"),
        (lambda: assemble_sequence(frames, starts + 0.5, 89, view), "whole frame numbers"),
        (lambda: assemble_sequence(frames, starts, 40, view), "outside the sequence"),
        (lambda: assemble_sequence(frames, starts - 1, 89, view), "outside the sequence"),
        (lambda: assemble_sequence(frames, starts, 89, np.zeros(3)), "non-zero"),
        (lambda: assemble_sequence(frames, starts, 89, np.ones(2)), "3-vector"),
        (lambda: assemble_sequence(frames, starts, -1, view), "n_frames"),
        (lambda: assemble_sequence(infinite, starts, 89, view), "infinite"),
        (lambda: assemble_all(np.zeros((3, 5)), ["a"] * 3, [0, 5, 10], layout, {"a": 30},
                              view), f"(N, {layout.dim})"),
        (lambda: assemble_all(layout.flatten(frames[:2]), ["a"], [0, 5], layout, {"a": 30},
                              view), "sequences must name"),
        (lambda: assemble_all(layout.flatten(frames[:2]), ["a", "b"], [0, 5], layout,
                              {"a": 30}, view), "how long sequence 'b'"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
            call()
