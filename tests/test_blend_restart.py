"""``sequences.inference=blend_restart``: every segment solved again from its piece of the
blended track (bayesmotion.pipeline.blend_restart), in pieces and in a run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.data.clip import Clip
from bayesmotion.interfaces import Solution
from bayesmotion.pipeline.blend_restart import (
    blended_pieces,
    overlap_disagreement,
    restart_from_blend,
)
from bayesmotion.segments.cutting import SegmentLayout, cut_segments
from bayesmotion.segments.sequences import assemble_all

N_FRAMES, STRIDE = 10, 5


def _cut(n_frames: int = 20, seed: int = 0, cover_end: bool = False):
    rng = np.random.default_rng(seed)
    clips = [Clip(name, rng.normal(size=(n_frames, 2, 3)), 30.0, ("a", "b"))
             for name in ("one", "two")]
    return cut_segments(clips, N_FRAMES, STRIDE, cover_end)


def test_disagreement_is_the_rms_difference_on_shared_frames():
    test = _cut()                                          # starts 0, 5, 10 per clip
    exact = overlap_disagreement(test.segments, test, test.layout, None)
    assert exact == 0.0                                    # cut from one track: they agree
    moved = test.layout.unflatten(test.segments.copy())
    moved[1] += np.array([0.0, 0.0, 0.03])                 # segment 1 of clip one, 3 cm up
    # Four pairs share 5 frames each; the two pairs with segment 1 differ by 3 cm in z.
    expected = np.sqrt(2 * 5 * 2 * 0.03 ** 2 / (4 * 5 * 2 * 3))
    got = overlap_disagreement(moved.reshape(len(moved), -1), test, test.layout, None)
    assert got == pytest.approx(expected, rel=1e-12)
    # An offset along the line of sight is what the blend aligns away (one view cannot see it).
    assert overlap_disagreement(moved.reshape(len(moved), -1), test, test.layout,
                                np.array([0.0, 0.0, 2.0])) == pytest.approx(0.0, abs=1e-12)


def test_a_segment_overlapping_no_other_has_no_disagreement():
    test = _cut(n_frames=10)
    assert len(test) == 2 and overlap_disagreement(test.segments, test, test.layout,
                                                   None) is None


def test_the_pieces_are_the_blended_tracks_frames():
    test = _cut(n_frames=23, cover_end=True)               # starts 0, 5, 10, 13
    noisy = test.segments + np.random.default_rng(1).normal(0, 0.01, test.segments.shape)
    frames = {"one": 23, "two": 23}
    tracks = assemble_all(noisy, test.sequence, test.start, test.layout, frames, None)
    pieces = test.layout.unflatten(blended_pieces(noisy, test, test.layout, frames, None))
    for row, (name, start) in enumerate(zip(test.sequence, test.start)):
        np.testing.assert_array_equal(pieces[row], tracks[name][start:start + N_FRAMES])
    # Blending averages the overlaps: the pieces are closer to each other than the segments.
    assert overlap_disagreement(pieces.reshape(len(pieces), -1), test, test.layout, None) < \
        0.8 * overlap_disagreement(noisy, test, test.layout, None)


class _IdentityPrior:
    """A prior whose coefficients are the segments themselves."""

    def encode(self, segments):
        return np.asarray(segments, dtype=np.float64).copy()

    def decode(self, coeffs):
        return np.asarray(coeffs, dtype=np.float64).copy()


def test_each_round_solves_from_the_blend_of_the_last_and_keeps_its_answer():
    test = _cut()
    frames = {"one": 20, "two": 20}
    rng = np.random.default_rng(2)
    first = Solution(test.segments + rng.normal(0, 0.02, test.segments.shape))
    seen, answers = [], []

    def solve_from(initial):
        seen.append(initial)
        # A "solver" that moves each start by a known amount (what the restart must keep,
        # whatever its energy).
        answers.append(initial + 0.001)
        return Solution(answers[-1])

    solution, report = restart_from_blend(solve_from, _IdentityPrior(), first, test,
                                          test.layout, frames, None, rounds=3)
    assert len(seen) == 3
    np.testing.assert_allclose(seen[0], blended_pieces(first.coeffs, test, test.layout,
                                                       frames, None))
    np.testing.assert_allclose(seen[1], blended_pieces(answers[0], test, test.layout,
                                                       frames, None))
    np.testing.assert_array_equal(solution.coeffs, answers[-1])
    assert report.summary()["rounds"] == 3 and len(report.disagreement_mm) == 4
    assert report.disagreement_mm[0] == pytest.approx(
        1000 * overlap_disagreement(first.coeffs, test, test.layout, None))
    assert report.moved_mm[0] == pytest.approx(
        1000 * np.sqrt(np.mean((answers[0] - first.coeffs) ** 2)))


def _results(run_dir):
    return json.loads((run_dir / "results.json").read_text())


def test_a_run_restarts_from_the_blend_keeps_the_posterior_and_beats_the_segments_alone(cli):
    """The held-out walk's keypoints with bone lengths: measured 62.6 mm PA-MPJPE against
    75.5 for the segments alone (seed 0), the disagreement on shared frames 79 -> 63 mm."""
    done = cli(["experiment=keypoints", "solver.constraints=[bone_lengths]",
                "sequences.inference=blend_restart"])
    assert done.returncode == 0, done.output
    out = _results(done.run_dir)
    report = out["sequence_inference"]["blend_restart"]
    assert len(report) == 1 and report[0]["rounds"] == 1
    assert report[0]["moved_mm"][0] > 1.0
    metrics = out["metrics"]
    assert metrics["bayes"]["pa_mpjpe_mm"] < 0.9 * metrics["independent"]["pa_mpjpe_mm"]
    # Each restarted segment is the solver's own answer: its Laplace posterior is reported.
    assert 0.3 < metrics["bayes"]["within_1sd"] < 1.0
    estimates = np.load(done.run_dir / "estimates.npz")
    assert np.abs(estimates["estimate"] - estimates["independent_estimate"]).max() > 0.01
    report_md = (done.run_dir / "report.md").read_text()
    assert (f"1 round(s), the segments moved {report[0]['moved_mm'][0]:.1f} mm"
            in report_md), report_md
    # The track exported is the restarted segments' blend (a perspective camera: no depth
    # alignment), not the independent ones'.
    track = np.load(done.run_dir / "sequences" / "walk.npz")["markers"]
    assert out["sequences"]["walk"]["frames"] == len(track)
    layout = SegmentLayout(int(estimates["frames_per_segment"]),
                           tuple(str(n) for n in estimates["marker_names"]))
    frames = {"walk": len(track)}

    def blend(name):
        return assemble_all(estimates[name], estimates["sequence"], estimates["start"], layout,
                            frames, None)["walk"]

    covered = np.isfinite(track).all(axis=(1, 2))
    np.testing.assert_allclose(track[covered], blend("estimate")[covered], atol=1e-9)
    assert np.abs(track[covered] - blend("independent_estimate")[covered]).max() > 0.01


def test_where_the_energy_has_one_minimum_the_restart_lands_on_it_again(cli):
    """Orthographic markers with no constraints: each segment's energy is quadratic in its
    coefficients, so from any start Gauss-Newton returns its one minimum."""
    done = cli(["experiment=quick", "solver=gauss_newton", "sequences.inference=blend_restart"])
    assert done.returncode == 0, done.output
    out = _results(done.run_dir)
    for fold in out["sequence_inference"]["blend_restart"]:
        assert fold["moved_mm"][0] < 1e-3
        assert fold["disagreement_mm"][1] == pytest.approx(fold["disagreement_mm"][0],
                                                           abs=1e-3)
    metrics = out["metrics"]
    assert metrics["bayes"]["mpjpe_depth_aligned_mm"] == pytest.approx(
        metrics["independent"]["mpjpe_depth_aligned_mm"], abs=1e-3)


def test_two_rounds_are_two_restarts(cli):
    done = cli(["experiment=keypoints", "solver.constraints=[bone_lengths]",
                "sequences.inference=blend_restart", "sequences.restart_rounds=2"])
    assert done.returncode == 0, done.output
    report = _results(done.run_dir)["sequence_inference"]["blend_restart"][0]
    assert report["rounds"] == 2 and len(report["moved_mm"]) == 2
    assert len(report["disagreement_mm"]) == 3


@pytest.mark.parametrize("args, named", [
    (["solver=closed_form", "sequences.inference=blend_restart"], "closed_form"),
    (["sequences.inference=blend_restart", "sequences.restart_rounds=0"],
     "sequences.restart_rounds"),
])
def test_what_cannot_restart_is_refused_before_any_work(cli, args, named):
    done = cli(args)
    assert done.returncode != 0
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    assert lines[-1].startswith("bayesmotion: ") and named in lines[-1], done.output
    assert "Traceback" not in done.output
    assert not (done.run_dir / "results.json").exists()
