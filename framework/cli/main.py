"""The ``bayesmotion`` command: Hydra experiment runs, and ``bayesmotion plugins``.

``bayesmotion [OVERRIDES]`` composes the config (``configs/config.yaml`` plus overrides such
as ``prior=pca_gaussian prior.n_components=30``) and runs the experiment into its run
directory; ``-m`` sweeps. ``bayesmotion plugins`` lists the discovered plugins;
``bayesmotion collect SWEEP_DIR`` tabulates a sweep's jobs (:mod:`bayesmotion.cli.collect`);
``bayesmotion studio [PATH]`` opens the interactive correction tool
(:mod:`bayesmotion.cli.studio`).

Every failure the program foresees (bad input, a bad config key or value, an impossible
plugin combination, a busy or unwritable run directory, a full disk) is one line on
stderr and exit status 2, Hydra's own composition errors included; anything else is a
bug and prints its traceback with a line saying where to report it, exit status 1
(:mod:`bayesmotion.cli.console`). A run directory holds only the run that last ended in it:
its outputs, or its ``failure.json`` (:mod:`bayesmotion.outputs.run_directory`). In a sweep each
job runs in a process of its own, so that a job that fails, or whose process is killed,
leaves its failure record and the others go on (:mod:`bayesmotion.pipeline.sweeps`); the command
then lists the failed jobs and exits with status 1.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path
from typing import Any

from bayesmotion.cli import console
from bayesmotion.cli.console import printable
from bayesmotion.errors import ConfigError
from bayesmotion.plugin_manager import PluginRegistry, discover

CONFIG_PATH = "pkg://bayesmotion.configs"
PROGRAM = "bayesmotion"
EXIT_USAGE = console.EXIT_USAGE
EXIT_JOBS_FAILED = 1


def _print_plugins(registry: PluginRegistry, stream=None) -> None:
    stream = stream or sys.stdout
    rows = [(info.kind, info.name, info.distribution,
             ", ".join(sorted(info.capabilities)) or "-",
             "; ".join([f"{kind}: {', '.join(sorted(caps))}"
                        for kind, caps in info.cls.requires.items()]
                       + [f"{kind}: not {', '.join(sorted(caps))}"
                          for kind, caps in getattr(info.cls, "refuses", {}).items()]) or "-")
            for info in registry]
    rows = [tuple(printable(cell) for cell in row) for row in rows]
    header = ("kind", "name", "distribution", "capabilities", "requires")
    widths = [max(len(str(row[i])) for row in rows + [header]) for i in range(4)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  " + header[4], file=stream)
    for row in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)) + "  " + row[4],
              file=stream)
    if registry.marker_sets:
        print("\nmarker sets (markers.set=NAME):", file=stream)
        for name, (marker_set, distribution) in sorted(registry.marker_sets.items()):
            print(printable(f"  {name} ({distribution}): {len(marker_set.markers)} markers, "
                            f"namings {', '.join(marker_set.namings)}; "
                            f"{marker_set.description}"), file=stream)
    if registry.broken:
        print(f"\nbroken plugins ({len(registry.broken)}):", file=stream)
        for broken in registry.broken:
            print(printable(f"  {broken.name} ({broken.distribution}): {broken.reason}"),
                  file=stream)


def plugins_command(argv: list[str]) -> int:
    """``bayesmotion plugins``: list what was discovered; returns the exit status."""
    parser = console.OneLineParser(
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


def _print_matrix(registry: PluginRegistry, stream=None) -> None:
    from bayesmotion.capabilities import compatibility_matrix

    stream = stream or sys.stdout
    rows = [tuple(printable(cell) for cell in row[:3]) + (row[3],)
            for row in compatibility_matrix(registry)]
    header = ("prior", "observation", "solver")
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(3)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  runs", file=stream)
    for prior, observation, solver, problems in rows:
        verdict = "yes" if not problems else "no: " + "; ".join(problems)
        print("  ".join(c.ljust(w) for c, w in zip((prior, observation, solver), widths))
              + "  " + printable(verdict), file=stream)


def collect_command(argv: list[str]) -> int:
    """``bayesmotion collect``: tabulate a sweep's jobs; returns the exit status."""
    from bayesmotion.cli.collect import collect, markdown_table, output_problem, write_csv

    parser = console.OneLineParser(
        prog="bayesmotion collect",
        description="Gather the results of every job of a sweep (bayesmotion -m ...) into "
                    "one table: the swept overrides, the status, the metrics and timings. "
                    "Writes a CSV and prints the table as markdown.")
    parser.add_argument("sweep_dir", type=Path, metavar="SWEEP_DIR",
                        help="the sweep's folder (hydra.sweep.dir, e.g. multirun/DATE/TIME)")
    parser.add_argument("--output", "-o", type=Path, metavar="FILE.csv", default=None,
                        help="where to write the CSV (default: SWEEP_DIR/summary.csv)")
    args = parser.parse_args(argv)
    output_path = args.output or args.sweep_dir / "summary.csv"
    problem = output_problem(output_path)
    if problem:
        parser.error(f"--output {output_path}: {problem}")
    table = collect(args.sweep_dir)
    output = write_csv(table, output_path)
    print(printable(markdown_table(table), keep_newlines=True))
    earlier = (f"; left out {len(table.earlier)} job folder(s) of an earlier sweep into "
               f"this folder ({', '.join(table.earlier)})" if table.earlier else "")
    print(printable(f"bayesmotion collect: {len(table.rows)} jobs, {table.n_failed} failed"
                    f"{earlier}; wrote {output}"), file=sys.stderr)
    return 0


def _report_sweep() -> int:
    """After a sweep: list the jobs that failed (their failure.json) and choose the exit."""
    from bayesmotion.pipeline import sweeps

    outcome, sweeps.last_outcome = sweeps.last_outcome, None
    if outcome is None:
        return 0
    if outcome.busy:                       # a second writer: one line, nothing touched
        folders = ", ".join(str(p.relative_to(outcome.sweep_dir)) for p in outcome.busy)
        console.error_line(PROGRAM, f"job folder(s) {folders} of {outcome.sweep_dir} are in "
                                    f"use by another run; this sweep left them alone (wait "
                                    f"for that run, or choose another hydra.sweep.dir)")
        return EXIT_USAGE
    if not outcome.failed:
        return 0
    print(printable(f"bayesmotion: {len(outcome.failed)} job(s) of the sweep in "
                    f"{outcome.sweep_dir} failed (each left a {sweeps.FAILURE_FILE}):"),
          file=sys.stderr)
    for failed in outcome.failed:
        print(f"  {printable(failed.describe(outcome.sweep_dir))}", file=sys.stderr)
    return EXIT_JOBS_FAILED


def write_hydra_files(folder: Path, cfg: Any, hydra_cfg: Any) -> None:
    """Hydra's record of a job, ``.hydra/config.yaml``, ``hydra.yaml`` and
    ``overrides.yaml`` (what Hydra writes with ``hydra.output_subdir=.hydra``), written
    into the run's staging folder so that it is committed with the run."""
    from omegaconf import OmegaConf

    from bayesmotion.outputs.atomic import write_text

    record = Path(folder) / ".hydra"
    write_text(record / "config.yaml", OmegaConf.to_yaml(cfg))
    write_text(record / "hydra.yaml", OmegaConf.to_yaml(OmegaConf.create({"hydra": hydra_cfg})))
    write_text(record / "overrides.yaml", OmegaConf.to_yaml(hydra_cfg.overrides.task))


def _job_setup(cfg: Any, hydra_cfg: Any, stack: contextlib.ExitStack):
    """What every run adds to its staging folder first: Hydra's record, and the log."""
    from bayesmotion.pipeline.logs import run_log

    def setup(staging: Path) -> None:
        write_hydra_files(staging, cfg, hydra_cfg)
        stack.enter_context(run_log(staging))

    return setup


def _run_hydra(registry: PluginRegistry) -> int:
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.errors import HydraException
    from hydra.types import RunMode
    from omegaconf import DictConfig
    from omegaconf.errors import OmegaConfBaseException

    from bayesmotion.config.checks import group_options, hydra_error, preset_note
    from bayesmotion.config.schema import store_schema
    from bayesmotion.outputs.run_directory import register_resolvers
    from bayesmotion.pipeline import sweeps
    from bayesmotion.pipeline.runner import run_experiment

    # Python's warnings (numpy's overflow warnings among them) go to the run's log, not as
    # extra lines on stderr: a failure stays one line.
    logging.captureWarnings(True)
    register_resolvers()
    store_schema()
    registry.store_configs()
    outcome: dict[str, Any] = {}

    @hydra.main(config_path=CONFIG_PATH, config_name="config", version_base="1.3")
    def experiment(cfg: DictConfig) -> float | None:
        hydra_cfg = HydraConfig.get()
        run_dir = Path(hydra_cfg.runtime.output_dir)
        if hydra_cfg.mode == RunMode.MULTIRUN:
            results = sweeps.run_job(cfg, registry, run_dir, hydra_cfg,
                                     lambda stack: _job_setup(cfg, hydra_cfg, stack))
            return _announce(results, run_dir)
        try:
            with contextlib.ExitStack() as stack:
                results = run_experiment(cfg, registry, run_dir,
                                         setup=_job_setup(cfg, hydra_cfg, stack),
                                         overrides=list(hydra_cfg.overrides.task))
        except BaseException as exc:  # noqa: BLE001 - reported by main(), not by Hydra
            # Raised from here, Hydra would print its own lines about the job first.
            outcome["error"] = exc
            return None
        return _announce(results, run_dir)

    # Hydra's composition errors propagate (instead of Hydra's several lines and exit 1)
    # so that main() prints them as one line like every other input error.
    previous = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        experiment()
    except (HydraException, OmegaConfBaseException) as exc:
        error = hydra_error(exc, group_options(registry),
                            {b.name: b.reason for b in registry.broken})
        if isinstance(error, ConfigError):
            error = preset_note(error, sys.argv[1:], group_options(registry))
        raise error from None
    except (FileExistsError, NotADirectoryError) as exc:
        # Hydra makes the run's (the sweep's) folder before the run can judge it.
        key = ("hydra.sweep.dir" if any(a in ("-m", "--multirun") for a in sys.argv[1:])
               else "hydra.run.dir")
        where = ("a file stands where the folder would be made"
                 if isinstance(exc, FileExistsError) else
                 "Not a directory: a folder on the way is a file")
        raise ConfigError(key, f"{exc.filename}: {where}; choose another {key}") from None
    except RecursionError:          # Hydra's override parser on lists nested thousands deep
        raise ConfigError("overrides", "nested too deeply to parse (lists or dicts inside "
                                       "one another thousands of times)") from None
    finally:
        if previous is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = previous
    if "error" in outcome:
        raise outcome["error"]
    return _report_sweep()


def _announce(results: dict | None, run_dir: Path) -> float | None:
    """Print the run's last line: its headline metric, as the report shows it, and where
    its outputs are; the metric's value (None without one)."""
    from bayesmotion.outputs.report import shown, tracks_label

    if results is None:
        return None
    if "bayes" not in results["metrics"]:
        print(printable(f"bayesmotion: no truth to score against; outputs in {run_dir}"))
        return None
    first = results["metric_definitions"][0]
    value = results["metrics"]["bayes"].get(first["key"])
    if value is None:           # a metric of the posterior, and the estimate has none
        print(printable(f"bayesmotion: no {first['label']} (the estimate has no posterior "
                        f"standard deviations); outputs in {run_dir}"))
        return None
    unit = f" {first['unit']}" if first["unit"] else ""
    tracks = (results.get("track_metrics") or {}).get(first["key"])
    per_frame = ("" if tracks is None else
                 f" ({shown(tracks)} per frame of the {tracks_label(results)})")
    print(printable(f"bayesmotion: {first['label']} {shown(value)}{unit}{per_frame}; outputs "
                    f"in {run_dir}"))
    return value


def plugin_modules(registry: PluginRegistry | None) -> dict[str, str]:
    """Module name -> "'NAME' from DISTRIBUTION" of every third-party plugin, to say
    whose bug an unforeseen exception is."""
    import bayesmotion

    if registry is None:
        return {}
    own = f"bayesmotion {bayesmotion.__version__}"
    names: dict[str, list[str]] = {}
    origin: dict[str, str] = {}
    for info in registry:
        if info.distribution != own:
            names.setdefault(info.module, []).append(f"'{info.name}'")
            origin[info.module] = info.distribution
    # A module may provide several plugins: each is named, since the module is all the
    # traceback tells.
    return {module: f"{' or '.join(listed)} from {origin[module]}"
            for module, listed in names.items()}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bayesmotion`` console script."""
    from bayesmotion.outputs.run_directory import terminate_on_sigterm

    if argv is not None:
        sys.argv = [sys.argv[0] if sys.argv else PROGRAM, *argv]
    args = sys.argv[1:]
    registry = None
    commands = (["plugins"], ["collect"], ["studio"])
    program = PROGRAM if args[:1] not in commands else f"{PROGRAM} {args[0]}"
    try:
        with terminate_on_sigterm():
            if args[:1] == ["plugins"]:
                return plugins_command(args[1:])
            if args[:1] == ["collect"]:
                return collect_command(args[1:])
            if args[:1] == ["studio"]:
                from bayesmotion.cli.studio import studio_command

                return studio_command(args[1:])
            registry = discover()
            return _run_hydra(registry)
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - every failure ends as one line or a report
        return console.handle(program, exc, plugin_modules(registry))
    finally:
        console.flush_quietly()


if __name__ == "__main__":
    sys.exit(main())
