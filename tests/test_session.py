"""Interactive sessions: a spring changes, only the segments containing its frame are solved
again (from their last solution), and the track is blended anew."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.errors import ObservationError
from bayesmotion.imaging.camera import ImageCamera
from bayesmotion.interfaces import ObservationContext
from bayesmotion.pipeline.session import Session
from bayesmotion.plugins.closed_form import ClosedFormSolver
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.gauss_newton import GaussNewtonConfig, GaussNewtonSolver
from bayesmotion.plugins.orthographic import OrthographicConfig, OrthographicObservation
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.plugins.springs import Spring, SpringsConfig, SpringsObservation
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

# Markers and springs are linear Gaussian: the minimum is unique, and gauss_newton meets it
# to ~2e-11 relative from any start, so an incremental update equals a fresh solve.
AGREEMENT = 1e-8


@pytest.fixture(scope="module")
def pieces():
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    clip = next(c for c in clips if c.name == "spin")                  # 89 frames
    train = cut_segments(augment_by_rotation([c for c in clips if c.name != "spin"],
                                             [0, 90]), 10, 5)
    prior = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=20)).fit(
        train.segments)
    return clip, prior


def spring(clip, frame: int, marker: str, dx: float = 0.0) -> Spring:
    point = clip.markers[frame, clip.marker_names.index(marker)]
    return Spring(clip.name, frame, marker, float(point[0] + dx), float(point[2]), 0.01, 0)


def session(pieces, solver=None, springs=()) -> Session:
    clip, prior = pieces
    camera = OrthographicObservation(OrthographicConfig(plugin="orthographic", noise_std=0.02,
                                                        missing_fraction=0.5))
    return Session(prior, camera, SpringsObservation(SpringsConfig(plugin="springs")),
                   solver or GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton")),
                   clip, springs)


def test_a_moved_spring_resolves_only_its_segments_and_equals_a_fresh_solve(pieces):
    clip, _ = pieces
    live = session(pieces, springs=[spring(clip, 3, "left_hand")])
    live.solve_all()
    before = live.estimates.copy()
    update = live.update_springs([spring(clip, 22, "left_hand", dx=0.1)])
    # Frame 22 lies in the segments starting at 15 and 20 (10 frames, 5 apart).
    np.testing.assert_array_equal(live.segments.start[update.segments], [15, 20])
    untouched = np.setdiff1d(np.arange(len(before)), update.segments)
    np.testing.assert_array_equal(live.estimates[untouched], before[untouched])
    assert np.abs(live.estimates[update.segments] - before[update.segments]).max() > 1e-3
    fresh = session(pieces, springs=live.springs)
    fresh.solve_all()
    scale = np.abs(fresh.estimates).max()
    assert np.abs(live.estimates - fresh.estimates).max() < AGREEMENT * scale
    # The frames that moved include the spring's frame and lie from the touched segments
    # on (later segments follow the depth of those before them).
    assert 22 in update.frames and update.frames.min() >= 15


def test_removing_the_spring_restores_the_estimate(pieces):
    clip, _ = pieces
    live = session(pieces)
    live.solve_all()
    original = live.track.copy()
    live.update_springs([spring(clip, 40, "right_toe", dx=0.2)])
    assert np.nanmax(np.abs(live.track - original)) > 1e-3
    live.update_springs(removed=[(40, "right_toe")])
    assert np.nanmax(np.abs(live.track - original)) < AGREEMENT * np.nanmax(np.abs(original))
    assert live.springs == []


def test_a_solver_without_warm_starts_serves_as_well(pieces):
    clip, _ = pieces
    live = session(pieces, ClosedFormSolver())
    live.solve_all()
    update = live.update_springs([spring(clip, 0, "head_top")])
    np.testing.assert_array_equal(update.segments, [0])


@pytest.mark.parametrize("bad, message", [
    (lambda clip: Spring("spin", 89, "left_hand", 0.0, 0.0, 0.01, 0), "frames 0 to 88"),
    (lambda clip: Spring("spin", 5, "tail", 0.0, 0.0, 0.01, 0), "unknown marker 'tail'"),
    (lambda clip: Spring("walk", 5, "left_hand", 0.0, 0.0, 0.01, 0), "sequence 'walk'"),
    (lambda clip: Spring("spin", 5, "left_hand", float("nan"), 0.0, 0.01, 0), "finite"),
    (lambda clip: Spring("spin", 5, "left_hand", 0.0, 0.0, 0.0, 0), "std positive"),
])
def test_a_bad_spring_is_refused_and_changes_nothing(pieces, bad, message):
    clip, _ = pieces
    live = session(pieces, springs=[spring(clip, 3, "left_hand")])
    live.solve_all()
    track, springs = live.track.copy(), live.springs
    with pytest.raises(ObservationError, match=message):
        live.update_springs([spring(clip, 30, "left_hand"), bad(clip)])
    np.testing.assert_array_equal(live.track, track)
    assert live.springs == springs
    with pytest.raises(KeyError, match="no spring on frame 7"):
        live.update_springs(removed=[(7, "left_hand")])
    assert live.springs == springs


def test_springs_in_pixels_are_placed_through_the_video_camera(pieces):
    """The same clicks in pixels of the video's camera and in image-plane metres give the
    same estimate: the session binds the springs model to the camera."""
    clip, prior = pieces
    camera = ImageCamera.framing(clip.markers, 0.0, 320, 240)
    metres = [spring(clip, t, "left_hand") for t in (2, 31, 60)]
    pixels = []
    for s in metres:
        u, v = camera.to_pixels(clip.markers[s.frame, clip.marker_names.index(s.marker)])
        pixels.append(Spring(s.sequence, s.frame, s.marker, float(u), float(v),
                             s.std * camera.pixels_per_metre, 0))
    plain = session(pieces, springs=metres)
    plain.solve_all()
    model = SpringsObservation(SpringsConfig(plugin="springs", units="pixels"))
    clicked = Session(prior, OrthographicObservation(OrthographicConfig(
        plugin="orthographic", noise_std=0.02, missing_fraction=0.5)), model,
        GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton")), clip, pixels,
        context=ObservationContext(camera=camera))
    clicked.solve_all()
    scale = np.abs(plain.estimates).max()
    assert np.abs(clicked.estimates - plain.estimates).max() < 1e-6 * scale


def test_covering_the_end_estimates_the_clips_last_frames(pieces):
    """The spin's 89 frames in segments of 10 every 5 end at frame 84; with cover_end one
    more segment (frames 79-88) estimates the last four, as a user's video run does."""
    clip, prior = pieces
    camera = OrthographicObservation(OrthographicConfig(plugin="orthographic", noise_std=0.02))
    springs = SpringsObservation(SpringsConfig(plugin="springs"))
    solver = GaussNewtonSolver(GaussNewtonConfig(plugin="gauss_newton"))
    plain = Session(prior, camera, springs, solver, clip)
    whole = Session(prior, camera, springs, solver, clip, cover_end=True)
    assert plain.segments.start[-1] == 75 and whole.segments.start[-1] == 79
    assert np.isnan(plain.solve_all()[85:]).all()
    assert np.isfinite(whole.solve_all()).all()
