"""The two files of CMU trial 01_01 (BVH and ASF/AMC), read by this project's own sources.

Both describe the same motion. The BVH conversion leaves out two ASF segments (the thorax,
and the wrists: see plugins/asf_amc/cmu.py), so the legs and spine coincide as they are and
the upper body once those segments are taken out of the ASF points. The agreement reached
is the BVH's own precision: it prints angles and offsets with four decimals.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from bayesmotion.plugins.asf_amc.cmu import BVH_TO_ASF
from bayesmotion.plugins.asf_amc.source import AsfAmcConfig, AsfAmcSource
from bayesmotion.plugins.bvh.source import BvhConfig, BvhSource

from conftest import SHARED_DATA

CMU = SHARED_DATA / "cmu"
pytestmark = pytest.mark.needs_cmu


@pytest.fixture(scope="module")
def both():
    bvh = BvhSource(BvhConfig(plugin="bvh", cache=False)).load_file(CMU / "01_01.bvh")
    amc = AsfAmcSource(AsfAmcConfig(plugin="asf_amc", cache=False)).load_file(
        CMU / "01_01.amc")
    return bvh, amc


def test_the_two_loaders_agree_to_the_bvh_precision(both):
    bvh, amc = both
    # The BVH starts with one extra (reference) frame: its frame k + 1 is AMC frame k.
    assert bvh.n_frames == amc.n_frames + 1 == 2752
    assert bvh.fps == amc.fps == 120.0
    where = {name: i for i, name in enumerate(amc.marker_names)}
    errors = {}
    for name in bvh.marker_names:
        point, missing = BVH_TO_ASF[name]
        expected = amc.markers[:, where[point]].copy()
        for bone in missing:   # the segments the BVH conversion leaves out
            parent = amc.marker_names[next(a for a, b in amc.sticks if b == where[bone])]
            expected -= amc.markers[:, where[bone]] - amc.markers[:, where[parent]]
        errors[name] = np.linalg.norm(bvh.markers[1:, bvh.marker_names.index(name)] - expected,
                                      axis=-1) * 1000.0
    every = np.concatenate(list(errors.values()))
    direct = np.concatenate([errors[n] for n, (_, m) in BVH_TO_ASF.items() if not m])
    # Measured: max 0.0052 mm, RMS 0.0020 mm over 2751 frames and 38 points.
    assert every.max() < 0.006 and np.sqrt(np.mean(every**2)) < 0.0025
    assert direct.max() < 0.006


def test_both_map_to_the_same_common_markers_in_the_legs(both):
    from bayesmotion.plugin_manager import discover

    common = discover(os.environ).marker_set("common")
    bvh, amc = (common.apply(clip) for clip in both)
    assert bvh.metadata["naming"] == "cmu_upleg" and amc.metadata["naming"] == "cmu_asf"
    legs = [i for i, name in enumerate(common.markers)
            if name.split("_")[-1] in ("hip", "knee", "ankle", "toe")]
    difference = np.linalg.norm(bvh.markers[1:, legs] - amc.markers[:, legs], axis=-1)
    assert difference.max() < 1e-5        # metres: the same places
