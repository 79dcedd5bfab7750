"""``compare_without``: the run's own method solved again without one observation, so the
comparison differs by that observation alone, whatever ``sequences.inference`` does."""

from __future__ import annotations

import json

import numpy as np
import pytest

BASE = ["experiment=quick", "solver=gauss_newton", "solver.constraints=[bone_lengths]",
        "split.mode=named", "split.test=[walk]"]
SPRINGS = ["+observation@observations.springs=springs", "observations.springs.every_n_frames=5"]


@pytest.mark.parametrize("inference", ["blend_restart", "bone_signs"])
def test_the_comparison_is_a_run_without_that_observation(cli, inference):
    """The springs draw their noise after the markers', so the markers' observations are
    the same in both runs, and the estimate without the springs must be the other run's
    estimate to the last bit: the same solve, restarted or sign-chosen the same way."""
    options = [*BASE, f"sequences.inference={inference}"]
    with_comparison = cli([*options, *SPRINGS, "compare_without=[springs]"])
    without_springs = cli(options)
    for done in (with_comparison, without_springs):
        assert done.returncode == 0, done.output
    compared = np.load(with_comparison.run_dir / "estimates.npz")
    alone = np.load(without_springs.run_dir / "estimates.npz")
    columns = alone["observations"].shape[1]
    np.testing.assert_array_equal(compared["observations"][:, :columns], alone["observations"])
    np.testing.assert_array_equal(compared["without_springs_estimate"], alone["estimate"])
    # ... and not the run's own (the springs moved it), nor its per-segment estimate.
    assert np.abs(compared["estimate"] - alone["estimate"]).max() > 1e-3
    assert np.abs(compared["without_springs_estimate"]
                  - alone["independent_estimate"]).max() > 1e-3
    results = json.loads((with_comparison.run_dir / "results.json").read_text())
    if inference == "blend_restart":
        for fold in results["sequence_inference"]["blend_restart"]:
            report = fold["compare_without"]["without_springs"]
            assert report["rounds"] == 1 and len(report["moved_mm"]) == 1
