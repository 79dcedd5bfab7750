"""More motion capture to train on (``sources.NAME``, framework/pipeline/inputs.py): the
clips of every further source join each fold's training clips and are never tested on;
their names, points and plugins are checked where they enter."""

from __future__ import annotations

import json

import pytest

from conftest import cmu_file

QUICK = ["experiment=quick", "markers.set=common"]


def _cmu(label: str, *names: str) -> list[str]:
    paths = ",".join(str(cmu_file(name)) for name in names)
    return [f"+source@sources.{label}=bvh", f"sources.{label}.paths=[{paths}]"]


def test_a_further_source_trains_every_fold_and_is_never_tested(cli):
    alone = cli(QUICK)
    more = cli([*QUICK, *_cmu("cmu", "131_02.bvh", "131_03.bvh")])
    assert alone.returncode == 0 and more.returncode == 0, more.output
    before = json.loads((alone.run_dir / "results.json").read_text())["data"]
    after = json.loads((more.run_dir / "results.json").read_text())["data"]
    assert len(after["folds"]) == len(before["folds"]) == 4
    for fold, own in zip(after["folds"], before["folds"]):
        assert fold["test"] == own["test"]
        assert fold["train"] == own["train"] + ["131_02", "131_03"]
    assert after["train_segments_per_fold_mean"] > before["train_segments_per_fold_mean"]
    assert after["test_segments"] == before["test_segments"]


@pytest.mark.parametrize("extra, key, message", [
    (lambda: ["markers.set=common", *_cmu("a", "131_02.bvh"), *_cmu("b", "131_02.bvh")],
     "sources.b",
     "clip name(s) ['131_02'] are taken by another source's clips"),
    # Hydra resolves the option in the source group: the message names the group.
    (lambda: ["+source@sources.x=nosuch"], "'source'", "no option 'nosuch'"),
    (lambda: _cmu("cmu", "131_02.bvh")[:1] + [f"sources.cmu.paths=[{cmu_file('131_02.bvh')}]",
                                              "markers.set=null"],
     "markers.set", "choose a marker set both map to"),
])
def test_a_bad_further_source_is_one_line_naming_it(cli, extra, key, message):
    done = cli(["experiment=quick", *extra()])
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("bayesmotion: error: ") and "Traceback" not in done.stderr
    assert key in last and (message is None or message in last), last
    assert not (done.run_dir / "results.json").exists()


def test_a_further_sources_own_error_names_its_key(cli, tmp_path):
    """The bvh source names its option ``source.paths``; chosen as ``sources.more`` (or as
    the test source), the error names the key the user wrote."""
    missing = tmp_path / "nowhere.bvh"
    done = cli([*QUICK, "+source@sources.more=bvh", f"sources.more.paths=[{missing}]"])
    assert done.returncode == 2, done.output
    assert done.stderr.strip().startswith("bayesmotion: error: config key "
                                          "'sources.more.paths': "), done.stderr
    done = cli([*QUICK, "test_source=bvh", f"test_source.paths=[{missing}]"])
    assert done.returncode == 2, done.output
    assert "config key 'test_source.paths': " in done.stderr, done.stderr
