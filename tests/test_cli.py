"""The command line as a user meets it: runs, outputs, and one clear line for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

QUICK = ["experiment=quick"]
FAST = QUICK + ["analysis.figures=false"]   # where the figures are not what is tested
RESULT_FILES = ("results.json", "prior.npz", "estimates.npz", "report.md")


def assert_clean_failure(result, *fragments: str, returncode: int | None = None) -> None:
    """A non-zero exit, no traceback, one line on stderr holding the fragments, no
    results files."""
    assert result.returncode != 0, result.output
    if returncode is not None:
        assert result.returncode == returncode, result.output
    assert "Traceback" not in result.output, result.output
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    for fragment in fragments:
        assert fragment in result.output, result.output
    for name in RESULT_FILES:
        assert not (result.run_dir / name).exists(), name
    assert not (result.run_dir / "figures").exists()


def test_quick_run_leaves_every_output(cli):
    result = cli(QUICK)
    assert result.returncode == 0, result.output
    run = result.run_dir
    for name in RESULT_FILES:
        assert (run / name).is_file(), name
    assert (run / ".hydra" / "config.yaml").is_file()
    figures = sorted(p.name for p in (run / "figures").glob("*.png"))
    assert len(figures) >= 4, figures
    results = json.loads((run / "results.json").read_text())
    assert results["schema_version"] == 1
    assert results["plugins"] == {"source": "deepmimic", "prior": "pca_gaussian",
                                  "observation": "orthographic", "solver": "closed_form"}
    assert results["data"]["sequences"] == ["jump", "kick", "run", "walk"]
    assert len(results["data"]["folds"]) == 4
    assert results["prior"]["n_components"] == 20
    assert set(results["metrics"]) == {"bayes", "likelihood_only"}
    for metric in results["metrics"].values():
        assert metric["mpjpe_depth_aligned_mm"] <= metric["mpjpe_mm"] + 1e-9
    assert results["timings"]["segments_solved"] == results["data"]["test_segments"]
    assert "depth-aligned MPJPE" in result.stdout
    estimates = np.load(run / "estimates.npz")
    assert estimates["coeffs"].shape == (results["data"]["test_segments"], 20)
    assert sorted(set(estimates["fold"].tolist())) == [0, 1, 2, 3]


@pytest.mark.slow
def test_default_run_states_the_papers_findings(cli):
    """The Quickstart's run: the paper's section-3 findings, measured."""
    result = cli([])
    assert result.returncode == 0, result.output
    results = json.loads((result.run_dir / "results.json").read_text())
    assert len(results["data"]["sequences"]) == 15
    assert results["data"]["fps"] == 20.0
    assert results["prior"]["n_components"] == 50
    findings = results["findings"]
    # "The observation reduces the posterior variance of most modes by far more than half."
    assert findings["median_fraction_of_modes_reduced_below_tenth"] > 0.5
    assert findings["most_modes_reduced_by_far_more_than_half"] is True
    # The paper's Fig. 6(a): what stays uncertain is a rigid translation along the line of
    # sight (the paper kept the figure's translation, and so does the default).
    assert findings["most_uncertain_axis_rigid_depth_share_mean"] > 0.9
    assert findings["least_reduced_mode_rigid_depth_share_mean"] > 0.5
    assert findings["log10_volume_ratio_mean"] < -14   # the paper's 1e-14 at K = 50
    assert findings["bayes_no_worse_than_likelihood_only"] is True
    assert len(list((result.run_dir / "figures").glob("*.png"))) >= 4
    saved = np.load(result.run_dir / "estimates.npz")["coeffs"]
    recomputed = recompute_eq5(result.run_dir / "prior.npz", result.run_dir / "estimates.npz")
    np.testing.assert_allclose(saved, recomputed, rtol=1e-8,
                               atol=1e-8 * np.abs(recomputed).max())


def test_same_seed_same_numbers(cli):
    first, second = cli(FAST + ["seed=3"]), cli(FAST + ["seed=3"])
    other = cli(FAST + ["seed=4"])
    a, b, c = (np.load(r.run_dir / "estimates.npz") for r in (first, second, other))
    np.testing.assert_array_equal(a["observations"], b["observations"])
    np.testing.assert_array_equal(a["coeffs"], b["coeffs"])
    assert not np.array_equal(a["observations"], c["observations"])


def test_unknown_plugin_lists_the_available(cli):
    result = cli(QUICK + ["prior=pca_gausian"])
    assert_clean_failure(result, "config key 'prior': no option 'pca_gausian'; did you mean "
                                 "prior=pca_gaussian? (available: bone_directions, gmm, "
                                 "pca_gaussian)", returncode=2)


def test_unknown_plugin_in_a_config_node_lists_the_available(cli):
    result = cli(QUICK + ["prior.plugin=nonexistent"])
    assert_clean_failure(result, "unknown prior plugin 'nonexistent'",
                         "available prior plugins: bone_directions, gmm, pca_gaussian",
                         returncode=2)


def test_misspelt_key_is_refused(cli):
    result = cli(QUICK + ["prior.n_componets=5"])
    assert_clean_failure(result, "n_componets", "prior.n_componets")


def test_mistyped_value_is_refused(cli):
    result = cli(QUICK + ["prior.n_components=many"])
    assert_clean_failure(result, "prior.n_components", "many")


def test_invalid_choice_is_refused(cli):
    result = cli(QUICK + ["segments.normalize=middle"])
    assert_clean_failure(result, "segments.normalize", "none, center")


def test_k_larger_than_the_data_allows(cli):
    result = cli(QUICK + ["prior.n_components=5000"])
    assert_clean_failure(result, "prior.n_components", "K=5000", "rank", returncode=2)
    assert len(result.stderr.strip().splitlines()) == 1


def test_impossible_combination_names_both_plugins(cli):
    result = cli(QUICK + ["observation=perspective"], plugins="perspective_observation")
    assert_clean_failure(result, "solver 'closed_form'", "observation 'perspective'",
                         "'linear'", returncode=2)


def test_nan_in_observations_is_refused(cli, tmp_path):
    first = cli(FAST)
    assert first.returncode == 0, first.output
    saved = np.load(first.run_dir / "estimates.npz")
    observations = saved["observations"].copy()
    observations[1, 7] = np.nan
    bad = tmp_path / "bad_observations.npz"
    np.savez(bad, observations=observations)
    result = cli(QUICK + [f"observations_file={bad}"])
    assert_clean_failure(result, str(bad), "NaN", "segment 1, row 7", returncode=2)


def test_saved_observations_reproduce_the_run(cli):
    """Observations from estimates.npz, solved again, give the same coefficients."""
    first = cli(FAST + ["seed=11"])
    saved = first.run_dir / "estimates.npz"
    again = cli(FAST + ["seed=99", f"observations_file={saved}"])
    assert again.returncode == 0, again.output
    a, b = np.load(saved), np.load(again.run_dir / "estimates.npz")
    np.testing.assert_allclose(b["coeffs"], a["coeffs"], rtol=1e-12, atol=1e-12)


def test_observations_file_of_the_wrong_shape(cli, tmp_path):
    bad = tmp_path / "short.npz"
    np.savez(bad, observations=np.zeros((3, 4)))
    result = cli(QUICK + [f"observations_file={bad}"])
    assert_clean_failure(result, str(bad), "shape (3, 4)", returncode=2)


def test_plugins_command_lists_builtins_and_broken(cli):
    result = cli(["plugins"], plugins="perspective_observation,broken_import_plugin,"
                                      "invalid_class_plugin")
    assert result.returncode == 0, result.output
    lines = result.stdout.splitlines()
    for kind, name in [("source", "deepmimic"), ("prior", "pca_gaussian"),
                       ("observation", "orthographic"), ("solver", "closed_form"),
                       ("observation", "perspective")]:
        assert any(line.split()[:2] == [kind, name] for line in lines), result.stdout
    builtin = next(line for line in lines if line.split()[:2] == ["solver", "closed_form"])
    assert "bayesmotion" in builtin and "exact" in builtin
    assert "broken plugins (2)" in result.stdout
    assert "broken_import_plugin" in result.stdout and "a_module_that_does_not_exist" in \
        result.stdout
    assert "not_a_plugin" in result.stdout and "not a subclass" in result.stdout


def test_broken_plugin_does_not_take_the_others_down(cli):
    result = cli(FAST, plugins="broken_import_plugin")
    assert result.returncode == 0, result.output
    assert (result.run_dir / "results.json").is_file()


def recompute_eq5(prior_npz, estimates_npz) -> np.ndarray:
    """Eq. 5 from the saved files with plain numpy, no project code: the contract."""
    prior, est = np.load(prior_npz), np.load(estimates_npz)
    projection, noise_var = est["projection"], est["noise_std"] ** 2
    coeffs = np.zeros_like(est["coeffs"])
    for i, (y, fold) in enumerate(zip(est["observations"], est["fold"])):
        lam = np.diag(prior["variances"][fold])
        a = projection @ prior["basis"][fold]
        innovation = a @ lam @ a.T + np.diag(noise_var)
        coeffs[i] = lam @ a.T @ np.linalg.solve(innovation,
                                                 y - projection @ prior["mean"][fold])
    return coeffs


def test_coefficients_recompute_outside_the_project(cli):
    result = cli(FAST + ["observation.noise_std=0.01"])
    assert result.returncode == 0, result.output
    saved = np.load(result.run_dir / "estimates.npz")["coeffs"]
    recomputed = recompute_eq5(result.run_dir / "prior.npz", result.run_dir / "estimates.npz")
    # Two exact formulas in float64 on well-conditioned systems: agreement far below 1e-8.
    np.testing.assert_allclose(saved, recomputed, rtol=1e-8,
                               atol=1e-8 * np.abs(recomputed).max())
    estimates = np.load(result.run_dir / "estimates.npz")
    prior = np.load(result.run_dir / "prior.npz")
    for fold in range(len(prior["mean"])):
        rows = estimates["fold"] == fold
        np.testing.assert_allclose(
            estimates["estimate"][rows],
            prior["mean"][fold] + estimates["coeffs"][rows] @ prior["basis"][fold].T,
            atol=1e-9)


def test_the_last_line_shows_a_fraction_as_the_report_does(capsys, tmp_path):
    from bayesmotion.cli.main import _announce

    results = {"metrics": {"bayes": {"within_1sd": 0.0153}},
               "metric_definitions": [{"key": "within_1sd", "unit": "",
                                       "label": "within 1 posterior std"}],
               "track_metrics": {"within_1sd": 0.1224}}
    assert _announce(results, tmp_path) == 0.0153
    line = capsys.readouterr().out
    assert "within 1 posterior std 0.015 (0.122 per frame of the exported tracks)" in line


def test_a_file_where_the_run_folder_would_be_names_the_key(tmp_path):
    from conftest import run_cli

    blocker = tmp_path / "taken"
    blocker.write_text("mine")
    done = run_cli(["experiment=quick"], blocker)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == (f"bayesmotion: error: config key 'hydra.run.dir': {blocker}: "
                                   f"a file stands where the folder would be made; choose "
                                   f"another hydra.run.dir")
    assert blocker.read_text() == "mine"


def test_a_module_of_several_plugins_is_blamed_as_all_of_them():
    from types import SimpleNamespace

    from bayesmotion.cli.main import plugin_modules

    infos = [SimpleNamespace(module="lab_plugins", name=name, distribution="lab 1.0")
             for name in ("raising_prior", "raising_metric")]
    assert plugin_modules(infos) == {"lab_plugins": "'raising_prior' or 'raising_metric' "
                                                    "from lab 1.0"}


def test_an_unknown_key_inside_an_option_names_the_part_that_is_unknown(tmp_path):
    from conftest import run_cli

    done = run_cli(["experiment=quick", "+observation@observations.springs=springs",
                    "observations.springs.keypoints.path=x.csv"], tmp_path / "run")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("bayesmotion: error: config key 'observations.springs.keypoints': "
                           "no such key in 'observations.springs'; its keys are: "), line
    assert "did you mean observations.springs.keypoints.path" not in line
    assert "set by experiment=quick" not in line
