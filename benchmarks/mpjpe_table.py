"""Depth-aligned MPJPE of the default experiment per prior, solver and constraint set.

Runs the default experiment (leave-one-clip-out over the 15 DeepMimic clips, orthographic
camera, 5 mm noise) once per combination, in this process, and prints a markdown table with
the seconds each took; the README's table comes from here.

    python benchmarks/mpjpe_table.py [--quick] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.config.schema import store_schema
from bayesmotion.pipeline.runner import run_experiment
from bayesmotion.plugin_manager import discover

COMBINATIONS = {
    "pca + closed form": ["prior=pca_gaussian", "solver=closed_form"],
    "gmm + closed form": ["prior=gmm", "solver=closed_form"],
    "pca + scipy": ["prior=pca_gaussian", "solver=scipy"],
    "gmm + scipy": ["prior=gmm", "solver=scipy"],
    "pca + ipopt, no constraints": ["prior=pca_gaussian", "solver=casadi_ipopt",
                                    "solver.constraints=[]"],
    "pca + ipopt, bone lengths": ["prior=pca_gaussian", "solver=casadi_ipopt",
                                  "solver.constraints=[bone_lengths]"],
    "pca + ipopt, hinges": ["prior=pca_gaussian", "solver=casadi_ipopt",
                            "solver.constraints=[hinges]"],
    "pca + ipopt, floor": ["prior=pca_gaussian", "solver=casadi_ipopt",
                           "solver.constraints=[floor]"],
    "pca + ipopt, bones + hinges + floor": ["prior=pca_gaussian", "solver=casadi_ipopt"],
    "gmm + ipopt, no constraints": ["prior=gmm", "solver=casadi_ipopt",
                                    "solver.constraints=[]"],
    "gmm + ipopt, bones + hinges + floor": ["prior=gmm", "solver=casadi_ipopt"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="four clips instead of 15")
    parser.add_argument("--only", nargs="*", default=None, help="names of combinations")
    args = parser.parse_args()
    registry = discover()
    store_schema()
    registry.store_configs()
    rows = []
    for label, overrides in COMBINATIONS.items():
        if args.only and label not in args.only:
            continue
        GlobalHydra.instance().clear()
        with initialize_config_module("bayesmotion.configs", version_base="1.3"):
            fast = ["analysis.figures=false", "outputs.sequences=false"]
            few = ["source.clips=[walk,run,jump,kick,punch,roll]"] if args.quick else []
            cfg = compose("config", overrides=overrides + fast + few)
        started = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            results = run_experiment(cfg, registry, Path(folder))
        seconds = time.perf_counter() - started
        bayes = results["metrics"]["bayes"]
        failed = len(results["solver"]["failed"])
        rows.append((label, bayes["mpjpe_depth_aligned_mm"], bayes["mpjpe_mm"], failed,
                     results["timings"]["segments_solved"], seconds))
        print(f"{label}: {bayes['mpjpe_depth_aligned_mm']:.1f} mm ({seconds:.0f} s)",
              flush=True)
    print("\n| prior + solver (constraints) | depth-aligned MPJPE (mm) | raw MPJPE (mm) | "
          "not converged | segments | seconds |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for label, aligned, raw, failed, segments, seconds in rows:
        print(f"| {label} | {aligned:.1f} | {raw:.1f} | {failed} | {segments} | "
              f"{seconds:.0f} |")


if __name__ == "__main__":
    main()
