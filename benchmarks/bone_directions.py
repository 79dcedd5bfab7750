"""The bone-direction prior beside the marker-position PCA, on the default experiment.

    python benchmarks/bone_directions.py

The default experiment (15 DeepMimic clips, leave-one-clip-out, orthographic markers with
5 mm noise), solved by Gauss-Newton under each prior: ``pca_gaussian`` (K = 50) without and
with bone lengths held (the retraction) and knee hinges, ``bone_directions`` (K = 50), whose
bones keep their lengths by construction, without and with hinges, and the last followed
by ``sequences.inference=bone_signs``. Printed per row: depth-aligned MPJPE and PA-MPJPE
(mm), the bone-length error of the estimated segments' frames against the training
lengths, mean and largest (mm; one DeepMimic figure, so the walk clip's lengths), and the
run's seconds (one process each, results.json and estimates.npz read back).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from sequences import METRICS, run  # the sibling benchmark's: one run in its own process

RUNS = {
    "pca_gaussian": ["solver=gauss_newton"],
    "pca_gaussian (bone lengths, hinges)": ["solver=gauss_newton",
                                            "solver.constraints=[bone_lengths,hinges]"],
    "bone_directions": ["prior=bone_directions", "solver=gauss_newton"],
    "bone_directions (hinges)": ["prior=bone_directions", "solver=gauss_newton",
                                 "solver.constraints=[hinges]"],
    "bone_directions (hinges) + bone_signs": ["prior=bone_directions", "solver=gauss_newton",
                                              "solver.constraints=[hinges]",
                                              "sequences.inference=bone_signs"],
}


def bone_error_mm(estimates: np.ndarray) -> tuple[float, float]:
    from bayesmotion.plugins.deepmimic.source import DeepMimicConfig, DeepMimicSource

    walk = DeepMimicSource(DeepMimicConfig(plugin="deepmimic", clips=["walk"])).load(20.0)[0]
    parent, child = np.array(walk.sticks).T
    own = np.linalg.norm(walk.markers[0, child] - walk.markers[0, parent], axis=-1)
    frames = estimates.reshape(len(estimates), -1, len(walk.marker_names), 3)
    found = np.linalg.norm(frames[..., child, :] - frames[..., parent, :], axis=-1)
    error = np.abs(found - own) * 1000.0
    return float(error.mean()), float(error.max())


def main() -> None:
    print("| prior (gauss_newton constraints) | depth-aligned MPJPE | PA-MPJPE | bone length "
          "error, mean / largest | seconds |")
    print("| --- | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as scratch:
        for index, (label, args) in enumerate(RUNS.items()):
            folder = Path(scratch) / str(index)
            results, seconds = run([*args, METRICS], folder)
            metrics = results["metrics"]["bayes"]
            estimates = np.load(folder / "estimates.npz")["estimate"]
            mean, largest = bone_error_mm(estimates)
            print(f"| {label} | {metrics['mpjpe_depth_aligned_mm']:.1f} | "
                  f"{metrics['pa_mpjpe_mm']:.1f} | {mean:.1f} / {largest:.1f} | "
                  f"{seconds:.0f} |")


if __name__ == "__main__":
    main()
