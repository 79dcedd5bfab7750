"""``blas_threads``: a run computes with at most that many BLAS threads (one by default,
fastest for a fold's small matrices); bad values name the key."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from bayesmotion.config.schema import ExperimentConfig
from bayesmotion.errors import ConfigError
from bayesmotion.pipeline.runner import blas_threads


def blas_counts() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_the_default_is_one_thread_and_it_is_applied_inside_only():
    assert ExperimentConfig().blas_threads == 1
    with threadpool_limits(limits=2):
        outside = blas_counts()
        with blas_threads(1):
            assert blas_counts() and all(count == 1 for count in blas_counts())
        assert blas_counts() == outside


def test_null_leaves_the_librarys_count():
    before = blas_counts()
    with blas_threads(None):
        assert blas_counts() == before


@pytest.mark.parametrize("threads", [0, -2])
def test_a_count_below_one_names_the_key(threads):
    with pytest.raises(ConfigError, match="blas_threads"):
        with blas_threads(threads):
            pass
