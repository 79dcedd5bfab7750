"""The ``bayesmotion`` command: Hydra experiment runs, and ``bayesmotion plugins``.

``bayesmotion [OVERRIDES]`` composes the config (``configs/config.yaml`` plus overrides such
as ``prior=pca_gaussian prior.n_components=30``) and runs the experiment into Hydra's run
directory; ``-m`` sweeps. ``bayesmotion plugins`` lists the discovered plugins;
``bayesmotion collect SWEEP_DIR`` tabulates a sweep's jobs (:mod:`framework.collect`).

Errors that are the user's input (:class:`framework.errors.BayesmotionError`) are printed as
one line without a traceback and exit with status 2; Hydra's own config errors exit with 1.
In a sweep, a job that fails (for any exception) writes ``failure.json`` into its run
directory and the other jobs go on (:mod:`framework.sweeps`); the command then lists the
failed jobs and exits with status 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from framework.errors import BayesmotionError
from framework.plugin_manager import PluginRegistry, discover

CONFIG_PATH = "pkg://framework.configs"
EXIT_USAGE = 2
EXIT_JOBS_FAILED = 1


def _print_plugins(registry: PluginRegistry, stream=sys.stdout) -> None:
    rows = [(info.kind, info.name, info.distribution,
             ", ".join(sorted(info.capabilities)) or "-",
             "; ".join(f"{kind}: {', '.join(sorted(caps))}"
                       for kind, caps in info.cls.requires.items()) or "-")
            for info in registry]
    header = ("kind", "name", "distribution", "capabilities", "requires")
    widths = [max(len(str(row[i])) for row in rows + [header]) for i in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  " + header[4], file=stream)
    for row in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)) + "  " + row[4],
              file=stream)
    if registry.marker_sets:
        print("\nmarker sets (markers.set=NAME):", file=stream)
        for name, (marker_set, distribution) in sorted(registry.marker_sets.items()):
            print(f"  {name} ({distribution}): {len(marker_set.markers)} markers, namings "
                  f"{', '.join(marker_set.namings)}; {marker_set.description}", file=stream)
    if registry.broken:
        print(f"\nbroken plugins ({len(registry.broken)}):", file=stream)
        for broken in registry.broken:
            print(f"  {broken.name} ({broken.distribution}): {broken.reason}", file=stream)


def plugins_command(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="bayesmotion plugins",
        description="List the discovered plugins, their distribution and capabilities, and "
                    "the plugins that failed to load.")
    parser.add_argument("--matrix", action="store_true",
                        help="print every (prior, observation, solver) combination and "
                             "whether it runs, or what is missing")
    args = parser.parse_args(argv)
    registry = discover()
    if args.matrix:
        _print_matrix(registry)
    else:
        _print_plugins(registry)
    return 0


def _print_matrix(registry: PluginRegistry, stream=sys.stdout) -> None:
    from framework.capabilities import compatibility_matrix

    rows = compatibility_matrix(registry)
    header = ("prior", "observation", "solver")
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(3)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  runs", file=stream)
    for prior, observation, solver, problems in rows:
        verdict = "yes" if not problems else "no: " + "; ".join(problems)
        print("  ".join(c.ljust(w) for c, w in zip((prior, observation, solver), widths))
              + "  " + verdict, file=stream)


def collect_command(argv: list[str]) -> int:
    from framework.collect import collect, markdown_table, write_csv

    parser = argparse.ArgumentParser(
        prog="bayesmotion collect",
        description="Gather the results of every job of a sweep (bayesmotion -m ...) into "
                    "one table: the swept overrides, the status, the metrics and timings. "
                    "Writes a CSV and prints the table as markdown.")
    parser.add_argument("sweep_dir", type=Path, metavar="SWEEP_DIR",
                        help="the sweep's folder (hydra.sweep.dir, e.g. multirun/DATE/TIME)")
    parser.add_argument("--output", "-o", type=Path, metavar="FILE.csv", default=None,
                        help="where to write the CSV (default: SWEEP_DIR/summary.csv)")
    args = parser.parse_args(argv)
    try:
        table = collect(args.sweep_dir)
        output = write_csv(table, args.output or args.sweep_dir / "summary.csv")
    except BayesmotionError as exc:
        print(f"bayesmotion collect: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(markdown_table(table))
    print(f"bayesmotion collect: {len(table.rows)} jobs, {table.n_failed} failed; wrote "
          f"{output}", file=sys.stderr)
    return 0


def _report_sweep() -> int:
    """After a sweep: list the jobs that failed (their failure.json) and choose the exit."""
    from framework import sweeps

    outcome, sweeps.last_outcome = sweeps.last_outcome, None
    if outcome is None or not outcome.failed:
        return 0
    print(f"bayesmotion: {len(outcome.failed)} job(s) of the sweep in {outcome.sweep_dir} "
          f"failed (each left a {sweeps.FAILURE_FILE}):", file=sys.stderr)
    for failed in outcome.failed:
        print(f"  {failed.describe(outcome.sweep_dir)}", file=sys.stderr)
    return EXIT_JOBS_FAILED


def _run_sweep_job(cfg, registry: PluginRegistry, run_dir: Path, hydra_cfg) -> dict | None:
    """One job of a sweep: its failure is recorded in its run directory, not raised, so
    that the launcher goes on with the other jobs."""
    from framework import sweeps
    from framework.runner import run_experiment

    job = hydra_cfg.job.get("num")
    overrides = list(hydra_cfg.overrides.task)
    sweeps.clear_failure(run_dir)
    sweeps.apply_launcher_threads(job)
    try:
        return run_experiment(cfg, registry, run_dir)
    except Exception as exc:  # every failure, a bug's too: the sweep must go on
        sweeps.record_failure(run_dir, exc, overrides, job)
        return None


def _run_hydra(registry: PluginRegistry) -> None:
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import DictConfig

    from framework.runner import run_experiment
    from framework.schema import store_schema

    store_schema()
    registry.store_configs()

    @hydra.main(config_path=CONFIG_PATH, config_name="config", version_base="1.3")
    def experiment(cfg: DictConfig) -> float | None:
        hydra_cfg = HydraConfig.get()
        run_dir = Path(hydra_cfg.runtime.output_dir)
        if hydra_cfg.mode == RunMode.MULTIRUN:
            results = _run_sweep_job(cfg, registry, run_dir, hydra_cfg)
            if results is None:
                return None
        else:
            try:
                results = run_experiment(cfg, registry, run_dir)
            except BayesmotionError as exc:
                # One line, no traceback: the message names the file, key or plugin to fix.
                print(f"bayesmotion: error: {exc}", file=sys.stderr)
                sys.exit(EXIT_USAGE)
        if "bayes" not in results["metrics"]:
            print(f"bayesmotion: no truth to score against; outputs in {run_dir}")
            return None
        metric = results["metrics"]["bayes"]["mpjpe_depth_aligned_mm"]
        print(f"bayesmotion: depth-aligned MPJPE {metric:.1f} mm; outputs in {run_dir}")
        return metric

    experiment()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bayesmotion`` console script."""
    if argv is not None:
        sys.argv = [sys.argv[0] if sys.argv else "bayesmotion", *argv]
    args = sys.argv[1:]
    if args[:1] == ["plugins"]:
        return plugins_command(args[1:])
    if args[:1] == ["collect"]:
        return collect_command(args[1:])
    _run_hydra(discover())
    return _report_sweep()


if __name__ == "__main__":
    sys.exit(main())
