"""Plugin discovery, registry, config store and capability checks, in process."""

from __future__ import annotations

import os
import sys

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.capabilities import check_combination, combination_problems
from bayesmotion.config.schema import store_schema
from bayesmotion.errors import CapabilityError, PluginError
from bayesmotion.interfaces import KINDS
from bayesmotion.plugin_manager import discover

from conftest import HELPER_PLUGINS

BUILTINS = {("source", "deepmimic"), ("prior", "pca_gaussian"),
            ("observation", "orthographic"), ("solver", "closed_form")}


@pytest.fixture
def helper_path(monkeypatch):
    monkeypatch.syspath_prepend(str(HELPER_PLUGINS))
    yield
    for name in list(sys.modules):
        if name.endswith("_plugin") or name == "perspective_observation":
            sys.modules.pop(name, None)


def test_builtins_come_through_this_projects_entry_points():
    registry = discover(os.environ)
    found = {(info.kind, info.name): info for info in registry}
    assert BUILTINS <= set(found)
    for key in BUILTINS:
        assert found[key].distribution.startswith("bayesmotion ")
    assert registry.broken == []


def test_unknown_name_lists_the_available():
    registry = discover(os.environ)
    with pytest.raises(PluginError,
                       match="available prior plugins: bone_directions, gmm, pca_gaussian"):
        registry.get("prior", "pca")


def test_broken_plugins_are_reported_and_the_rest_still_load(helper_path):
    registry = discover({**os.environ,
                         "BAYESMOTION_PLUGINS": "broken_import_plugin, invalid_class_plugin,"
                                                "duplicate_prior_plugin,misspelt_hook_plugin,"
                                                "perspective_observation,no_such_module"})
    reasons = {b.name: b.reason for b in registry.broken}
    assert "ModuleNotFoundError" in reasons["broken_import_plugin"]
    assert "not a subclass" in reasons["not_a_plugin"]
    assert "already provided by bayesmotion" in reasons["pca_gaussian"]
    assert "bayesmotion_plugin" in reasons["misspelt_hook_plugin"]
    assert "no_such_module" in reasons
    assert registry.get("observation", "perspective").name == "perspective"
    assert registry.get("prior", "pca_gaussian").__name__ == "PcaGaussianPrior"
    assert BUILTINS <= {(i.kind, i.name) for i in registry}


def test_an_exporter_may_not_take_an_extension_another_writes(helper_path):
    registry = discover({**os.environ, "BAYESMOTION_PLUGINS": "exporter_extension_plugin"})
    reasons = {b.name: b.reason for b in registry.broken}
    assert reasons["second_csv"] == ("exporter extension '.csv' is already written by "
                                     "exporter 'csv' from " + registry.info("exporter", "csv")
                                     .distribution)
    assert "'XYZ' is not a lower-case file extension" in reasons["shouting"]
    assert registry.get("exporter", "tsv_like").extension == ".tsv"
    assert registry.get("exporter", "csv").__name__ == "CsvExporter"


BROKEN_EVERY_WAY = {
    "unstorable": "UnstorableSolver.Config cannot be used as a config: ValidationError",
    "bad_capabilities": "BadCapabilitiesSolver.capabilities must be a set of strings, got "
                        "'linear'",
    "exit_at_import_plugin": "called sys.exit(3) at import",
    "interrupt_at_import_plugin": "raised KeyboardInterrupt at import",
}


def test_a_plugin_broken_in_any_phase_is_listed_and_the_rest_still_work(cli):
    """A config OmegaConf cannot store, capabilities that are not a set of strings,
    sys.exit or KeyboardInterrupt at import: each is listed with its reason, and both the
    listing and a run go on with every other plugin."""
    plugins = ",".join(["unstorable_config_plugin", "bad_capabilities_plugin",
                        "exit_at_import_plugin", "interrupt_at_import_plugin",
                        "perspective_observation"])
    listing = cli(["plugins"], plugins=plugins)
    assert listing.returncode == 0, listing.output
    broken = listing.stdout.split("broken plugins (4):\n", 1)[1].splitlines()
    for name, reason in BROKEN_EVERY_WAY.items():
        line = next(line for line in broken if line.strip().startswith(name))
        assert reason in line, line
    assert any(line.split()[:2] == ["observation", "perspective"]
               for line in listing.stdout.splitlines())
    matrix = cli(["plugins", "--matrix"], plugins=plugins)
    assert matrix.returncode == 0 and "perspective" in matrix.stdout, matrix.output
    run = cli(["experiment=quick", "analysis.figures=false"], plugins=plugins)
    assert run.returncode == 0, run.output
    assert (run.run_dir / "results.json").is_file()
    refused = cli(["experiment=quick", "solver=unstorable"], plugins=plugins)
    assert refused.returncode == 2 and "Traceback" not in refused.output
    assert refused.stderr.strip() == (
        "bayesmotion: error: config key 'solver': 'unstorable' is installed but broken: "
        + BROKEN_EVERY_WAY["unstorable"] + ": Unexpected type annotation: Tolerances")


def test_capability_refusal_names_both_plugins_and_the_missing_capability(helper_path):
    registry = discover({**os.environ, "BAYESMOTION_PLUGINS": "perspective_observation"})
    selected = {"prior": registry.get("prior", "pca_gaussian"),
                "observation": registry.get("observation", "perspective"),
                "solver": registry.get("solver", "closed_form")}
    (problem,) = combination_problems(selected)
    assert "solver 'closed_form'" in problem and "observation 'perspective'" in problem
    assert "'linear'" in problem and "'gaussian_noise'" not in problem.split("declares")[0]
    with pytest.raises(CapabilityError):
        check_combination(selected)
    selected["observation"] = registry.get("observation", "orthographic")
    check_combination(selected)


def test_configs_are_stored_and_type_checked_by_hydra():
    registry = discover(os.environ)
    store_schema()
    registry.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        cfg = compose("config", overrides=["prior.n_components=7",
                                           "observation.azimuth_deg=30"])
        assert cfg.prior.plugin == "pca_gaussian" and cfg.prior.n_components == 7
        assert cfg.observation.plugin == "orthographic"
        assert cfg.solver.form.value == "auto"
        with pytest.raises(Exception, match="n_componets"):
            compose("config", overrides=["prior.n_componets=7"])
        with pytest.raises(Exception, match="azimuth_deg"):
            compose("config", overrides=["observation.azimuth_deg=north"])
    GlobalHydra.instance().clear()


def test_marker_namings_join_the_sets_they_name_and_bad_ones_are_broken(helper_path):
    """A plugin adds its own naming to a set another plugin provides; a naming of a set no
    one provides, one that leaves markers without an origin, a second naming of a name the
    set has, and an object that is not a naming are each listed as broken."""
    import numpy as np

    from bayesmotion import Clip
    from bayesmotion.plugins.marker_sets import COMMON_MARKERS

    registry = discover({**os.environ, "BAYESMOTION_PLUGINS": "namings_plugin"})
    reasons = {b.name: b.reason for b in registry.broken}
    assert "which no installed plugin provides" in reasons["orphan"]
    assert "no origin for" in reasons["incomplete"] and "'neck'" in reasons["incomplete"]
    assert "already has a naming 'cmu_asf'" in reasons["cmu_asf"]
    assert "is not a bayesmotion.MarkerNaming" in reasons["not a naming"]
    common = registry.marker_set("common")
    assert list(common.namings)[-1] == "upper_case"
    assert set(common.namings["upper_case"]) == set(COMMON_MARKERS)   # extra origin dropped
    # Every built-in source's naming is there, each from its own plugin.
    assert {"deepmimic", "cmu_upleg", "cmu_hip", "cmu_asf", "plug_in_gait"} <= set(
        common.namings)
    names = tuple(m.upper() for m in COMMON_MARKERS)
    points = np.arange(len(names) * 3 * 2, dtype=float).reshape(2, len(names), 3)
    mapped = common.apply(Clip("upper", points[:, ::-1], 30.0, names[::-1], ()))
    assert mapped.metadata["naming"] == "upper_case"
    np.testing.assert_array_equal(mapped.markers, points)


def test_capabilities_come_from_one_vocabulary(helper_path):
    """A misspelt capability or an unknown requirement makes the plugin broken, naming the
    word; a module may add words (collected before any class is checked) and use them; a
    word redefined with another meaning, or for an unknown kind, is refused."""
    registry = discover({**os.environ, "BAYESMOTION_PLUGINS": "vocabulary_plugin"})
    reasons = {b.name: b.reason for b in registry.broken}
    assert reasons["misspelt"].startswith(
        "MisspeltPrior declares unknown prior capabilities 'gaussain'; known: 'casadi', ")
    assert "requires unknown prior capabilities 'telepathy'" in reasons["unknown_need"]
    assert "refuses unknown prior capabilities 'telekinesis'" in reasons["unknown_refusal"]
    assert "refuses must map plugin kinds" in reasons["malformed_refusal"]
    assert "already means 'one Gaussian" in reasons["gaussian"]
    assert "unknown plugin kind 'nonsense_kind'" in reasons["x"]
    assert registry.get("solver", "perspective_ready").name == "perspective_ready"
    assert "perspective" in registry.vocabulary.words("observation")
    # Every built-in declares and requires only words of the vocabulary, each explained.
    for info in registry:
        if info.distribution.startswith("bayesmotion "):
            assert registry.vocabulary.problem(info.cls) is None, info.name
    assert all(registry.vocabulary.words(kind).values() for kind in KINDS)


def test_run_complete_gets_the_typed_run_state(cli):
    """``bayesmotion_run_complete`` sees the finished run directory, results.json's content
    and the typed state the outputs were made from."""
    import json

    result = cli(["experiment=quick", "analysis.figures=false", "outputs.sequences=false"],
                 plugins="run_complete_plugin")
    assert result.returncode == 0, result.output
    reported = json.loads((result.run_dir / "reported.json").read_text())
    results = json.loads((result.run_dir / "results.json").read_text())
    assert reported == {"folds": 4, "prior_k": [20] * 4,
                        "metrics": ["mpjpe_depth_aligned", "mpjpe"], "fps": 20.0,
                        "mpjpe": results["metrics"]["bayes"]["mpjpe_mm"]}


def test_a_refused_combination_names_the_plugins_that_would_do():
    registry = discover(os.environ)
    selected = {"solver": registry.get("solver", "closed_form"),
                "observation": registry.get("observation", "keypoints_2d")}
    problem = next(p for p in combination_problems(selected, registry)
                   if p.startswith("solver 'closed_form' cannot work with observation"))
    assert "it needs 'linear', which 'keypoints_2d' does not declare" in problem
    assert problem.endswith("installed observation plugins that have them: "
                            "keypoints_2d_affine, orthographic, springs")
    assert not any("installed" in p for p in combination_problems(selected))   # no registry
