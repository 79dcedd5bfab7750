"""The PCA prior fitted from a stream (issue 6): ``partial_fit`` over chunks gives the batch
fit's state, the chunk generator gives the batch cut, and the runner's
``segments.fit_chunk`` gives the batch run's results; bad chunks and a prior that does not
stream are refused clearly."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.config.schema import store_schema
from bayesmotion.data.clip import Clip
from bayesmotion.errors import ConfigError
from bayesmotion.interfaces import Solver
from bayesmotion.pipeline.fold_step import fit_prior
from bayesmotion.pipeline.runner import run_experiment, run_folds
from bayesmotion.plugin_manager import discover
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.gmm import GmmPrior
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import (
    augment_by_rotation,
    concatenate_segment_sets,
    cut_segments,
    iter_segment_chunks,
)

K = 50
ANGLES = [0.0, 90.0]
REGISTRY = discover(os.environ)


def prior(**options) -> PcaGaussianPrior:
    return PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", **options))


def streamed(segments: np.ndarray, sizes, **options) -> PcaGaussianPrior:
    """partial_fit over consecutive chunks of the given sizes (the rest in the last)."""
    p = prior(**options)
    edges = np.cumsum([0, *sizes])
    for first, last in zip(edges[:-1], edges[1:]):
        p.partial_fit(segments[first:last])
    if edges[-1] < len(segments):
        p.partial_fit(segments[edges[-1]:])
    return p


def assert_same_prior(stream: PcaGaussianPrior, batch: PcaGaussianPrior) -> None:
    assert stream.n_components == batch.n_components
    assert stream.n_samples_ == batch.n_samples_
    assert stream.singular_values_.shape == batch.singular_values_.shape
    np.testing.assert_allclose(stream.mean_, batch.mean_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(stream.variances_, batch.variances_, rtol=1e-8)
    # Every non-zero singular value (the last of N <= D rows centred is zero in both).
    rank = int(np.sum(batch.singular_values_ > 1e-6 * batch.singular_values_[0]))
    np.testing.assert_allclose(stream.singular_values_[:rank],
                               batch.singular_values_[:rank], rtol=1e-8)
    np.testing.assert_allclose(stream.explained_variance_ratio_,
                               batch.explained_variance_ratio_, rtol=0, atol=1e-12)
    signs = np.sign(np.sum(stream.basis_ * batch.basis_, axis=0))
    assert np.abs(stream.basis_ * signs - batch.basis_).max() < 1e-8


@pytest.fixture(scope="module")
def clips():
    return DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)


@pytest.fixture(scope="module")
def segments(clips):
    """Every embedded clip and its copy turned by 90 degrees: 232 segments, D = 540."""
    return cut_segments(augment_by_rotation(clips, ANGLES), 10, 5).segments


# ----------------------------------------------------------------- partial_fit = fit
@pytest.mark.parametrize("sizes", [[51] * 4, [100, 100], [232], [60, 1, 2, 97, 13]],
                         ids=["51s", "100s", "one", "uneven"])
def test_partial_fit_over_chunks_equals_fit(segments, sizes):
    assert segments.shape == (232, 540)
    assert_same_prior(streamed(segments, sizes, n_components=K),
                      prior(n_components=K).fit(segments))


@pytest.mark.parametrize("fraction", [0.9, 0.99, 1.0])
def test_explained_variance_chooses_the_same_k(segments, fraction):
    batch = prior(n_components=None, explained_variance=fraction).fit(segments)
    stream = streamed(segments, [2, 30, 70], n_components=None, explained_variance=fraction)
    assert_same_prior(stream, batch)


def test_the_state_after_each_call_is_the_fit_on_everything_seen(segments):
    p = prior(n_components=K)
    for last in (60, 120, 180, 232):
        assert p.partial_fit(segments[last - 60 if last < 232 else 180:last]) is p
        assert_same_prior(p, prior(n_components=K).fit(segments[:last]))
    assert "partial_fit" in PcaGaussianPrior.capabilities
    assert p.accumulator_.count == 232


def test_too_few_segments_so_far_is_fits_error_and_the_next_chunk_succeeds(segments):
    p = prior(n_components=K)
    with pytest.raises(ConfigError) as streaming_error:
        p.partial_fit(segments[:30])
    with pytest.raises(ConfigError) as batch_error:
        prior(n_components=K).fit(segments[:30])
    assert streaming_error.value.key == batch_error.value.key == "prior.n_components"
    assert str(streaming_error.value) == str(batch_error.value)
    p.partial_fit(segments[30:])            # the refused chunk was kept
    assert_same_prior(p, prior(n_components=K).fit(segments))
    with pytest.raises(ConfigError, match="at least 2 training segments"):
        prior(n_components=1).partial_fit(segments[:1])
    with pytest.raises(ConfigError, match="all the same"):
        prior(n_components=1).partial_fit(np.ones((5, 540)))


def test_bad_chunks_are_refused_and_leave_the_state_as_it_was(segments):
    p = prior(n_components=K).partial_fit(segments[:100])
    before = p.basis_.copy(), p.accumulator_.scatter.copy()
    with pytest.raises(ValueError, match=r"\(n, 540\)"):
        p.partial_fit(segments[100:110, :539])
    with pytest.raises(ValueError, match=r"n >= 1, got shape \(0, 540\)"):
        p.partial_fit(segments[:0])
    with pytest.raises(ValueError, match=r"n >= 1, got shape \(540,\)"):
        p.partial_fit(segments[0])
    for bad in (np.nan, np.inf):
        chunk = segments[100:110].copy()
        chunk[3, 7] = bad
        with pytest.raises(ValueError, match="NaN or infinite"):
            p.partial_fit(chunk)
    assert p.accumulator_.count == 100
    np.testing.assert_array_equal(p.basis_, before[0])
    np.testing.assert_array_equal(p.accumulator_.scatter, before[1])
    # fit keeps no scatter: continuing it would forget its segments.
    fitted = prior(n_components=K).fit(segments)
    with pytest.raises(ValueError, match="fitted by fit"):
        fitted.partial_fit(segments[:10])
    # A refit by fit discards the stream; a fresh stream starts over.
    assert p.fit(segments).accumulator_ is None


def test_a_prior_that_does_not_stream_says_so(segments):
    assert "partial_fit" not in GmmPrior.capabilities
    with pytest.raises(NotImplementedError, match="'gmm' cannot be fitted from a stream"):
        GmmPrior().partial_fit(segments)


# ----------------------------------------------------------------- the chunk generator
@pytest.mark.parametrize("chunk_rows", [1, 7, 100, 10_000])
def test_chunks_are_the_batch_cut_in_order(clips, chunk_rows):
    batch = cut_segments(augment_by_rotation(clips, ANGLES), 10, 5)
    chunks = list(iter_segment_chunks(clips, ANGLES, 10, 5, chunk_rows))
    assert [len(c) for c in chunks[:-1]] == [chunk_rows] * (len(chunks) - 1)
    assert 0 < len(chunks[-1]) <= chunk_rows
    joined = concatenate_segment_sets(chunks, batch.layout)
    np.testing.assert_array_equal(joined.segments, batch.segments)
    np.testing.assert_array_equal(joined.sequence, batch.sequence)
    np.testing.assert_array_equal(joined.start, batch.start)
    assert joined.layout == batch.layout


def test_chunks_keep_their_size_when_the_transform_drops_rows(clips):
    def odd_starts(piece):
        return piece.select(piece.start % 10 == 5)

    chunks = list(iter_segment_chunks(clips, ANGLES, 10, 5, 9, odd_starts))
    assert all(len(c) == 9 for c in chunks[:-1])
    batch = cut_segments(augment_by_rotation(clips, ANGLES), 10, 5)
    joined = concatenate_segment_sets(chunks, batch.layout)
    np.testing.assert_array_equal(joined.segments, batch.segments[batch.start % 10 == 5])


def test_the_generator_refuses_what_the_batch_cut_refuses(clips):
    with pytest.raises(ValueError, match="chunk_rows"):
        next(iter_segment_chunks(clips, ANGLES, 10, 5, 0))
    with pytest.raises(ValueError, match="at least one angle"):
        next(iter_segment_chunks(clips, [], 10, 5, 10))
    with pytest.raises(ValueError, match="no clips"):
        next(iter_segment_chunks([], ANGLES, 10, 5, 10))
    other = Clip("other", np.zeros((20, 1, 3)), 20.0, ("x",))
    with pytest.raises(ValueError, match="one marker set"):
        next(iter_segment_chunks([clips[0], other], ANGLES, 10, 5, 10))


# ----------------------------------------------------------------- the runner
class PlainSolver(Solver):
    """A solver that learns nothing from the training segments (no prepare)."""

    name = "plain"

    def solve(self, prior, observation, batch, layout):
        raise NotImplementedError


class RecordingSolver(PlainSolver):
    """A solver that learns from the training segments: what does prepare see?"""

    name = "recording"

    def prepare(self, train, layout):
        self.train = np.array(train)


def fit_config(fit_chunk, normalize="none"):
    from bayesmotion.config.schema import Normalization, SegmentsConfig

    return SegmentsConfig(length=10, stride=5, normalize=Normalization(normalize),
                          fit_chunk=fit_chunk)


@pytest.mark.parametrize("normalize", ["none", "center"])
def test_fit_prior_streams_what_the_batch_fits_and_counts_the_same(clips, normalize):
    clips = list(clips[:6])
    holed = clips[0].markers.copy()
    holed[12, 3] = np.nan                # one missing marker: two segments left out
    clips[0] = Clip(clips[0].name, holed, clips[0].fps, clips[0].marker_names,
                    clips[0].sticks)
    layout = cut_segments(clips, 10, 5).layout
    batch, batch_solver = prior(n_components=20), RecordingSolver()
    counts = fit_prior(batch, batch_solver, clips, ANGLES, fit_config(None, normalize),
                       layout, np.random.default_rng(0))
    stream = prior(n_components=20)
    assert fit_prior(stream, PlainSolver(), clips, ANGLES, fit_config(23, normalize), layout,
                     np.random.default_rng(0)) == counts
    assert counts[1] == 4                # two segments in each of the two angles
    assert_same_prior(stream, batch)
    # A solver that learns in prepare still gets the stacked training segments.
    stacked, stacked_solver = prior(n_components=20), RecordingSolver()
    assert fit_prior(stacked, stacked_solver, clips, ANGLES, fit_config(23, normalize),
                     layout, np.random.default_rng(0)) == counts
    np.testing.assert_array_equal(stacked_solver.train, batch_solver.train)
    assert_same_prior(stacked, batch)


@pytest.mark.parametrize("fit_chunk", [None, 23])
def test_a_marker_missing_everywhere_is_named_not_a_segment_count(clips, fit_chunk):
    from bayesmotion.errors import ConfigError

    clips = list(clips[:3])
    hand = clips[0].marker_names.index("left_hand")
    for index, clip in enumerate(clips):
        markers = clip.markers.copy()
        markers[:, hand] = np.nan        # never seen: every training segment has a hole
        clips[index] = Clip(clip.name, markers, clip.fps, clip.marker_names, clip.sticks)
    layout = cut_segments(clips, 10, 5).layout
    with pytest.raises(ConfigError) as refused:
        fit_prior(prior(n_components=5), PlainSolver(), clips, ANGLES, fit_config(fit_chunk),
                  layout, np.random.default_rng(0))
    assert refused.value.key == "markers.set"
    assert "left out, 0 left to fit the prior on (2 at least): left_hand missing in every " \
        "frame of the training clips; choose a marker set without them" in str(refused.value)


def composed(*overrides):
    store_schema()
    REGISTRY.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        return compose("config", overrides=["experiment=quick", "analysis.figures=false",
                                            "outputs.sequences=false", *overrides])


def mpjpe_numbers(results: dict) -> dict[str, float]:
    """Every MPJPE in results.json, by its path."""
    numbers = {}

    def walk(node, path):
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{path}.{key}")
        elif "mpjpe" in path:
            numbers[path] = float(node)

    walk(results["metrics"], "metrics")
    return numbers


def test_the_runner_option_gives_the_batch_runs_results(tmp_path):
    """The tolerance, from the contract above: the streamed priors agree with the batch
    ones to 1e-8 (variances, relative; basis entries, up to each axis's sign, which the
    estimates do not depend on). An estimate is ``m + U mu``; with K = 5 coefficients of at
    most about 10 (a few standard deviations; the largest variance here is about 75), a
    basis change of 1e-8 per entry moves a coordinate by at most 5 * 1e-8 * 10 = 5e-7 m,
    and a relative change of 1e-8 in the variances moves mu (the information form's gain,
    its noise term fixed) by about 1e-8 of it, another 1e-7 m. An MPJPE is a mean of
    marker distances, so it moves by at most the largest marker move: 1e-3 mm bounds it
    (the runs agree to about 1e-11 mm)."""
    options = ["prior.n_components=5"]
    batch = run_experiment(composed(*options), REGISTRY, tmp_path / "batch")
    stream = run_experiment(composed(*options, "segments.fit_chunk=7"), REGISTRY,
                            tmp_path / "stream")
    on_disk = json.loads(Path(tmp_path / "stream" / "results.json").read_text())
    a, b = mpjpe_numbers(batch), mpjpe_numbers(on_disk)
    assert a.keys() == b.keys() and len(a) > 4
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=0, abs=1e-3), key
    assert stream["data"]["folds"] == batch["data"]["folds"]
    for mine, theirs in zip(on_disk["prior"]["folds"], batch["prior"]["folds"]):
        assert mine["n_components"] == theirs["n_components"] == 5
        assert mine["explained_variance"] == pytest.approx(theirs["explained_variance"],
                                                           abs=1e-12)


def test_the_option_on_a_prior_that_does_not_stream_names_the_key():
    with pytest.raises(ConfigError) as info:
        run_folds(composed("prior=gmm", "segments.fit_chunk=100"), REGISTRY)
    assert info.value.key == "segments.fit_chunk"
    assert "'gmm'" in str(info.value) and "pca_gaussian" in str(info.value)
    with pytest.raises(ConfigError, match=r"at least 21, the fewest segments prior "
                                          r"'pca_gaussian' can fit") as info:
        run_folds(composed("segments.fit_chunk=20"), REGISTRY)
    assert info.value.key == "segments.fit_chunk"


@pytest.mark.parametrize("options, fewest", [
    ({"n_components": 20}, 21), ({"n_components": 1}, 2),
    ({"n_components": 20, "explained_variance": 0.9}, 2)])
def test_the_prior_says_how_few_segments_it_can_fit(options, fewest, segments):
    """The runner asks the prior (no reading of its config): K + 1 for a fixed K, 2 when K
    follows the data; and a fit from exactly that many succeeds."""
    p = prior(**options)
    assert p.min_fit_segments() == fewest
    p.fit(segments[:fewest])
    with pytest.raises(ConfigError):
        prior(**options).fit(segments[:fewest - 1]) if fewest > 2 else prior(**options).fit(
            segments[:1])
