"""A mixture's components chosen along each sequence (framework/inference/component_chain.py):
the exact maximum of the chain, sequences apart, the unseen offset left out, and a run that
reports what it chose."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from bayesmotion.inference.component_chain import choose_along_sequences
from bayesmotion.interfaces.solver import ComponentAnswers
from bayesmotion.segments.cutting import SegmentLayout

LAYOUT = SegmentLayout(4, ("a", "b"))
VIEW = np.array([0.0, 1.0, 0.0])


def _answers(rng, n_components=3, n=5, s=0.05) -> ComponentAnswers:
    segments = rng.normal(0, 0.1, (n_components, n, LAYOUT.dim))
    log_weights = rng.normal(0, 2.0, (n_components, n))
    log_weights -= np.log(np.exp(log_weights).sum(axis=0))
    return ComponentAnswers(segments, rng.normal(size=(n_components, n, 2)), log_weights, s)


def _objective(answers, path, starts, offset_direction) -> float:
    """The chain's energy of one choice along one sequence, written out directly."""
    frames = answers.segments.reshape(answers.segments.shape[:2] + (4, 2, 3))
    total = -sum(answers.log_weights[c, i] for i, c in enumerate(path))
    for i in range(1, len(path)):
        shift = starts[i] - starts[i - 1]
        if shift >= 4:
            continue
        a = frames[path[i - 1], i - 1, shift:]
        b = frames[path[i], i, :4 - shift]
        difference = a - b
        if offset_direction is not None:
            difference = difference - np.mean(difference @ offset_direction) * offset_direction
        total += 0.5 * np.sum(difference ** 2) / (2 * answers.residual_std ** 2)
    return total


@pytest.mark.parametrize("offset_direction", [VIEW, None])
def test_the_choice_is_the_exact_maximum_of_the_chain(offset_direction):
    rng = np.random.default_rng(0)
    answers = _answers(rng)
    starts = np.array([0, 2, 4, 5, 9])            # overlaps of 2, 2, 3 frames, then none
    choice = choose_along_sequences(answers, np.array(["clip"] * 5), starts, LAYOUT,
                                    offset_direction)
    every = {path: _objective(answers, path, starts, offset_direction)
             for path in itertools.product(range(3), repeat=5)}
    best = min(every, key=every.get)
    assert tuple(choice.tolist()) == best
    # Not merely each segment's heaviest: the neighbours changed it here.
    assert tuple(np.argmax(answers.log_weights, axis=0).tolist()) != best


def test_sequences_are_chained_apart_whatever_the_row_order():
    rng = np.random.default_rng(1)
    answers = _answers(rng, n=6)
    sequence = np.array(["a", "b", "a", "b", "a", "b"])
    starts = np.array([0, 0, 2, 2, 4, 4])
    together = choose_along_sequences(answers, sequence, starts, LAYOUT, VIEW)
    for name in ("a", "b"):
        rows = np.flatnonzero(sequence == name)
        alone = ComponentAnswers(answers.segments[:, rows], answers.coeffs[:, rows],
                                 answers.log_weights[:, rows], answers.residual_std)
        np.testing.assert_array_equal(
            together[rows], choose_along_sequences(alone, sequence[rows], starts[rows],
                                                   LAYOUT, VIEW))
    order = rng.permutation(6)
    shuffled = ComponentAnswers(answers.segments[:, order], answers.coeffs[:, order],
                                answers.log_weights[:, order], answers.residual_std)
    np.testing.assert_array_equal(
        choose_along_sequences(shuffled, sequence[order], starts[order], LAYOUT, VIEW),
        together[order])


def test_segments_that_share_no_frame_keep_their_own_heaviest():
    rng = np.random.default_rng(2)
    answers = _answers(rng)
    choice = choose_along_sequences(answers, np.array(["clip"] * 5),
                                    np.arange(5) * 4, LAYOUT, VIEW)
    np.testing.assert_array_equal(choice, np.argmax(answers.log_weights, axis=0))


def test_an_offset_along_the_line_of_sight_costs_nothing():
    """Two segments whose second component is the first's continuation moved 2 m in depth
    (what one view cannot see): along the line of sight it agrees, without the offset left
    out it does not."""
    rng = np.random.default_rng(3)
    first = rng.normal(0, 0.1, (4, 2, 3))
    segments = np.zeros((2, 2, LAYOUT.dim))
    segments[0, 0] = segments[1, 0] = first.ravel()
    segments[0, 1] = (first + 0.3).ravel()                   # disagrees
    segments[1, 1] = (first + 2.0 * VIEW).ravel()            # agrees, 2 m deeper
    log_weights = np.log(np.array([[0.5, 0.6], [0.5, 0.4]]))
    answers = ComponentAnswers(segments, np.zeros((2, 2, 1)), log_weights, 0.05)
    sequence, starts = np.array(["clip", "clip"]), np.array([0, 0])
    assert choose_along_sequences(answers, sequence, starts, LAYOUT, VIEW)[1] == 1
    assert choose_along_sequences(answers, sequence, starts, LAYOUT, None)[1] == 0


def test_a_component_without_an_answer_is_never_chosen():
    rng = np.random.default_rng(4)
    answers = _answers(rng)
    answers.segments[0, 2] = np.nan
    answers.log_weights[:, 2] = [10.0, -1.0, -2.0]
    choice = choose_along_sequences(answers, np.array(["clip"] * 5), np.arange(5), LAYOUT,
                                    VIEW)
    assert choice[2] != 0


def test_bad_answers_are_refused():
    rng = np.random.default_rng(5)
    answers = _answers(rng)
    with pytest.raises(ValueError, match="residual std"):
        choose_along_sequences(ComponentAnswers(answers.segments, answers.coeffs,
                                                answers.log_weights, 0.0),
                               np.array(["c"] * 5), np.arange(5), LAYOUT, VIEW)
    with pytest.raises(ValueError, match="disagree"):
        choose_along_sequences(ComponentAnswers(answers.segments[:, :4], answers.coeffs,
                                                answers.log_weights, 0.05),
                               np.array(["c"] * 5), np.arange(5), LAYOUT, VIEW)


def test_the_solution_takes_the_chosen_answers_and_their_convergence():
    from bayesmotion.interfaces import Solution
    from bayesmotion.pipeline.fold_step import components_along_sequences
    from bayesmotion.segments.cutting import SegmentSet

    rng = np.random.default_rng(6)
    answers = _answers(rng)
    answers = ComponentAnswers(answers.segments, answers.coeffs, answers.log_weights,
                               answers.residual_std, rng.random((3, 5)) > 0.5)
    starts = np.array([0, 2, 4, 5, 9])
    own = np.argmax(answers.log_weights, axis=0)
    rows = np.arange(5)
    solution = Solution(answers.coeffs[own, rows], {}, answers.converged[own, rows], {"a": 1},
                        answers.segments[own, rows], components=answers)
    test = SegmentSet(np.zeros((5, LAYOUT.dim)), np.array(["clip"] * 5), starts, LAYOUT)
    chosen = components_along_sequences(solution, test, VIEW)
    choice = choose_along_sequences(answers, test.sequence, starts, LAYOUT, VIEW)
    np.testing.assert_array_equal(chosen.segments, answers.segments[choice, rows])
    np.testing.assert_array_equal(chosen.coeffs, answers.coeffs[choice, rows])
    np.testing.assert_array_equal(chosen.converged, answers.converged[choice, rows])
    assert chosen.info["a"] == 1
    assert chosen.info["mixture_choice"]["changed_from_heaviest"] == int(np.sum(choice != own))


@pytest.mark.slow
def test_a_run_reports_the_components_chosen_along_its_sequences(cli):
    """The mixture on whole segments (bone lengths): results.json says which component each
    segment took and how many differ from their own heaviest; per_segment keeps those."""
    common = ["experiment=quick", "prior=gmm", "solver=gauss_newton",
              "solver.constraints=[bone_lengths]"]
    done = cli(common)
    assert done.returncode == 0, done.output
    info = json.loads((done.run_dir / "results.json").read_text())["solver"]["info"]
    for fold in info:
        chosen = fold["mixture_choice"]["component_per_segment"]
        own = fold["heaviest_component_per_segment"]
        assert len(chosen) == len(own)
        assert fold["mixture_choice"]["changed_from_heaviest"] == sum(
            a != b for a, b in zip(chosen, own))
    alone = cli([*common, "sequences.mixture=per_segment"])
    assert alone.returncode == 0, alone.output
    info = json.loads((alone.run_dir / "results.json").read_text())["solver"]["info"]
    assert all("mixture_choice" not in fold for fold in info)
