"""Not-a-number caught where it arises and named (bayesmotion.finite)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayesmotion.errors import NumericalError
from bayesmotion.finite import check_array, check_results, first_nonfinite, nonfinite_rows


def test_an_array_with_nan_names_its_owner_the_count_and_the_first_index():
    values = np.zeros((3, 4))
    values[1, 2] = np.nan
    values[2, 0] = np.inf
    with pytest.raises(NumericalError, match=r"prior 'x': mean_: 2 of 12 values are NaN or "
                                             r"infinite \(first at index \(1, 2\)\)"):
        check_array(values, "prior 'x': mean_")
    with pytest.raises(NumericalError, match=r"first at index 3\)"):
        check_array([0.0, 1.0, 2.0, -np.inf], "v")
    with pytest.raises(NumericalError, match=r"v: 1 of 1 values are NaN or infinite \(first "
                                             r"at index \(\)\)"):
        check_array(np.float64("nan"), "v")             # a 0-d array has the empty index
    check_array(np.ones((2, 2)), "fine")
    check_array(np.zeros(0), "empty")


def test_rows_with_any_bad_value_are_found():
    values = np.ones((4, 3))
    values[2, 1] = np.nan
    values[3] = np.inf
    assert nonfinite_rows(values).tolist() == [2, 3]
    assert nonfinite_rows(np.ones((5, 2, 2))).tolist() == []
    assert nonfinite_rows(np.float64(np.nan)).tolist() == [0]


@pytest.mark.parametrize("value, where", [
    ({"metrics": {"bayes": {"mpjpe_mm": float("nan")}}}, "metrics.bayes.mpjpe_mm"),
    ({"a": [1.0, {"b": [0.0, float("inf")]}]}, "a[1].b[1]"),
    ({"a": np.array([[1.0, 2.0], [3.0, np.nan]])}, "a[1, 1]"),
    ({"a": np.array([[1.0, np.inf], [3.0, np.nan]])}, "a[0, 1]"),      # the first of two
    ({"a": np.float32("inf")}, "a"),
    ({"a": 1, "b": "nan", "c": None, "d": True, "e": np.array(["x"])}, None),
])
def test_the_first_nan_in_a_results_structure_is_named_by_its_path(value, where):
    found = first_nonfinite(value)
    assert found == where


def test_results_that_strict_json_cannot_hold_are_refused():
    with pytest.raises(NumericalError, match=r"at timings\.solve_s; nothing was written"):
        check_results({"timings": {"fit_s": 1.0, "solve_s": float("inf")}})
    results = {"metrics": {"bayes": {"mpjpe_mm": 12.5}}, "n": 3}
    check_results(results)
    json.dumps(results, allow_nan=False)


def test_a_prior_with_a_mode_of_no_variance_is_refused_naming_it():
    """A coordinate the training never moves, with a prior that adds nothing to its
    variance (docs/plugins.md's example with min_variance=0): refused when fitted, not a
    singular matrix in the solve or a NaN in the report."""
    from types import SimpleNamespace

    from bayesmotion.errors import NumericalError
    from bayesmotion.interfaces import GaussianMixture
    from bayesmotion.pipeline.fold_step import check_prior

    def fitted(variances):
        mixture = GaussianMixture(np.ones(1), np.zeros((1, 3)), np.diag(variances)[None])
        return SimpleNamespace(name="independent_gaussian", mean_=np.zeros(3),
                               basis_=np.eye(3), learnt_arrays=dict,
                               capabilities=frozenset({"gaussian_mixture"}),
                               gaussian_mixture=lambda: mixture)

    check_prior(fitted([1.0, 2.0, 3.0]), 0)
    with pytest.raises(NumericalError, match=r"prior 'independent_gaussian' fitted for fold "
                                             r"1: gaussian_mixture\(\).covariances\[0\] is not "
                                             r"positive definite \(its smallest variance 0 on "
                                             r"mode 1\)"):
        check_prior(fitted([1.0, 0.0, 3.0]), 0)
