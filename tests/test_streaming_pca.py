"""The streaming scatter accumulator gives the batch PCA prior's mean, variances and basis
(up to each axis's sign), however the rows are chunked."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmotion.inference.streaming_pca import ScatterAccumulator
from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource
from bayesmotion.plugins.pca_gaussian import PcaGaussianConfig, PcaGaussianPrior
from bayesmotion.segments.cutting import augment_by_rotation, cut_segments

K = 50


@pytest.fixture(scope="module")
def segments():
    clips = DeepMimicSource(DeepMimicConfig(plugin="deepmimic")).load(20.0)
    return cut_segments(augment_by_rotation(clips, [0.0, 90.0]), 10, 5).segments


@pytest.mark.parametrize("chunk", [1, 37, 10_000])
def test_streamed_statistics_equal_the_batch_fit(segments, chunk):
    batch = PcaGaussianPrior(PcaGaussianConfig(plugin="pca_gaussian", n_components=K)).fit(
        segments)
    accumulator = ScatterAccumulator(segments.shape[1])
    for start in range(0, len(segments), chunk):
        accumulator.update(segments[start:start + chunk])
    variances, axes = accumulator.principal_axes()
    assert accumulator.count == len(segments)
    np.testing.assert_allclose(accumulator.mean, batch.mean_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(variances[:K], batch.variances_, rtol=1e-8)
    signs = np.sign(np.sum(axes[:, :K] * batch.basis_, axis=0))
    assert np.abs(axes[:, :K] * signs - batch.basis_).max() < 1e-8


def test_bad_chunks_are_refused():
    accumulator = ScatterAccumulator(3)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        accumulator.update(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        accumulator.update(np.array([[0.0, np.nan, 1.0]]))
    accumulator.update(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="at least 2 rows"):
        accumulator.principal_axes()
