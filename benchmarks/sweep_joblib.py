"""The four-job sweep of README "Sweeps", run three ways, with each way's wall time:

* ``sequential``: the four runs as four commands one after another (what a user does by hand);
* ``basic``: ``bayesmotion -m ...`` with Hydra's default launcher (the jobs one after another
  in one process);
* ``joblib``: ``bayesmotion -m hydra/launcher=joblib ...`` (the jobs in parallel loky
  worker processes, each capped by loky at max(cores // n_jobs, 1) BLAS threads);
* ``joblib_oversubscribed`` (with ``--oversubscribed``): the same with every job forced to
  as many BLAS threads as there are cores, which is what the cap prevents.

The machine's load average is printed beside each time: other processes on the cores make
the numbers meaningless, so compare rows of one run on an otherwise idle machine.

    python benchmarks/sweep_joblib.py [--repeat 1] [--oversubscribed] [EXTRA_OVERRIDES...]
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PRIORS = ("pca_gaussian", "gmm")
SOLVERS = ("closed_form", "scipy")
BLAS_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def command(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "bayesmotion", *args], env=env,
                          capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"failed ({done.returncode}): {' '.join(args)}\n"
                         f"{done.stderr[-2000:]}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--oversubscribed", action="store_true")
    parser.add_argument("extra", nargs="*",
                        help="overrides for every job, e.g. experiment=quick")
    args = parser.parse_args()
    env = {k: v for k, v in os.environ.items() if k not in BLAS_VARS}
    cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else os.cpu_count())
    sweep = [f"prior={','.join(PRIORS)}", f"solver={','.join(SOLVERS)}", *args.extra]
    print(f"{cores} cores; the sweep: {' '.join(sweep)}")
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch)
        for round_ in range(args.repeat):
            ways = {
                "sequential": lambda: sum(
                    command([f"prior={p}", f"solver={s}", *args.extra,
                             f"hydra.run.dir={out / f'seq{round_}_{p}_{s}'}"], env)
                    for p, s in itertools.product(PRIORS, SOLVERS)),
                "basic": lambda: command(
                    ["-m", *sweep, f"hydra.sweep.dir={out / f'basic{round_}'}"], env),
                "joblib": lambda: command(
                    ["-m", "hydra/launcher=joblib", *sweep,
                     f"hydra.sweep.dir={out / f'joblib{round_}'}"], env),
            }
            if args.oversubscribed:
                forced = dict(env, **{var: str(cores) for var in BLAS_VARS})
                ways["joblib_oversubscribed"] = lambda: command(
                    ["-m", "hydra/launcher=joblib", *sweep,
                     f"hydra.sweep.dir={out / f'over{round_}'}"], forced)
            for name, way in ways.items():
                before = os.getloadavg()[0]
                seconds = way()
                print(f"{name:>22}: {seconds:6.1f} s   (load average {before:.1f} before, "
                      f"{os.getloadavg()[0]:.1f} after)", flush=True)


if __name__ == "__main__":
    main()
