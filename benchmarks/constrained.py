"""The default experiment with every constraint (bone lengths, hinges, floor): seconds and
depth-aligned MPJPE of each constrained solve, for the PCA and the mixture prior.

    python benchmarks/constrained.py [--priors pca_gaussian gmm] [--variants ...]

Variants, in one process on the same data (every fold of the default experiment, 116 test
segments), side by side:

``ipopt_classic``
    casadi_ipopt from the four classic starts (prior mean, closed form, the figure and each
    limb mirrored in depth: 8 IPOPT runs a segment), the solver's default before the
    Gauss-Newton start: the yardstick.
``ipopt``
    casadi_ipopt as configured by default now: the batched Gauss-Newton solve from its own
    starts picks each segment's fold, IPOPT polishes it to the exact constraints.
``gauss_newton``
    gauss_newton alone (bone lengths exact by retraction, hinges and floor as penalties).

Printed per prior and variant: the solve's seconds, the whole run's, the depth-aligned
MPJPE, the largest constraint violations, and the speed-up over ``ipopt_classic``.
"""

from __future__ import annotations

import argparse
import time

from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from bayesmotion.config.schema import store_schema
from bayesmotion.pipeline.evaluation import estimator_metrics
from bayesmotion.pipeline.runner import run_folds
from bayesmotion.plugin_manager import discover

EVERY = "[bone_lengths,hinges,floor]"
VARIANTS = {
    "ipopt_classic": ["solver=casadi_ipopt",
                      "solver.starts=[prior_mean,closed_form,mirror_figure,mirror_limbs]"],
    "ipopt": ["solver=casadi_ipopt"],
    "gauss_newton": ["solver=gauss_newton", f"solver.constraints={EVERY}"],
}


def run(registry, overrides: list[str]) -> tuple[float, float, dict]:
    store_schema()
    registry.store_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("bayesmotion.configs", version_base="1.3"):
        cfg = compose("config", overrides=overrides + ["analysis.figures=false"])
    started = time.perf_counter()
    state = run_folds(cfg, registry)
    seconds = time.perf_counter() - started
    error = estimator_metrics(state)["bayes"]["mpjpe_depth_aligned_mm"]
    violations: dict[str, float] = {}
    for fold in state.folds:
        for key, value in fold.solution.info.get("constraint_violations", {}).items():
            violations[key] = max(violations.get(key, 0.0), value)
    return seconds, error, {"solve_s": state.timings["solve_s"], **violations}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--priors", nargs="*", default=["pca_gaussian", "gmm"])
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    args = parser.parse_args()
    registry = discover()
    for prior in args.priors:
        baseline = None
        print(f"prior={prior}, every constraint, the default experiment:")
        for variant in args.variants:
            seconds, error, extra = run(registry, [f"prior={prior}", *VARIANTS[variant]])
            if variant == "ipopt_classic":
                baseline = seconds
            ratio = f"  x{baseline / seconds:5.1f} faster" if baseline else ""
            violations = ", ".join(f"{k} {v:.1e}" for k, v in extra.items() if k != "solve_s")
            print(f"  {variant:14s} run {seconds:7.1f} s (solve {extra['solve_s']:7.1f} s)  "
                  f"depth-aligned MPJPE {error:6.1f} mm{ratio}"
                  + (f"  largest violations: {violations}" if violations else ""), flush=True)


if __name__ == "__main__":
    main()
