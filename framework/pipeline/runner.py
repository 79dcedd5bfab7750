"""The experiment runner: config -> plugins -> data -> folds -> estimates -> outputs.

One run (docs/architecture.md): check the config and select the plugins
(:mod:`~bayesmotion.pipeline.selection`), load the clips and make the folds
(:mod:`~bayesmotion.pipeline.inputs`), compute each fold (:mod:`~bayesmotion.pipeline.fold_step`:
fit the prior, observe, solve, analyse), score the estimates
(:mod:`~bayesmotion.pipeline.evaluation`) and write the outputs. A NaN or an infinity is
caught at the step that made it and named there. Outputs are written only when
everything has been computed and checked, into the run directory's staging folder, which
is then committed (:mod:`bayesmotion.outputs.run_directory`).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from bayesmotion.config.schema import ExperimentConfig
from bayesmotion.errors import ConfigError
from bayesmotion.finite import check_results
from bayesmotion.inference.composite_observation import CompositeObservation
from bayesmotion.interfaces import ObservationBatch
from bayesmotion.outputs.run_directory import Terminated, failure_record, transaction
from bayesmotion.pipeline.evaluation import estimator_metrics
from bayesmotion.pipeline.fold_step import FoldModels, reduced_observations, run_fold
from bayesmotion.pipeline.inputs import load_inputs, load_observations_file, test_segments
from bayesmotion.pipeline.logs import log_tail
from bayesmotion.pipeline.selection import (
    check_config,
    check_exporters,
    check_run_options,
    listed_plugins,
    observation_keys,
    observation_parts,
    select_plugins,
)
from bayesmotion.pipeline.sequence_inference import check_sequence_inference
from bayesmotion.pipeline.state import FoldResult, RunState
from bayesmotion.pipeline.video_input import needs_images
from bayesmotion.plugin_manager import PluginRegistry
from bayesmotion.progress import progress

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1


def run_folds(cfg: DictConfig, registry: PluginRegistry) -> RunState:
    """Compute every fold of the experiment; nothing is written."""
    started = time.perf_counter()
    timings = {"load_s": 0.0, "fit_s": 0.0, "observe_s": 0.0, "solve_s": 0.0,
               "analysis_s": 0.0}
    if registry.broken:
        # Said once, in the run's log; the listing says why (discovery runs before any
        # logging is set up, and a broken plugin must not add lines to every error).
        log.warning("%d installed plugin(s) are broken and left out: %s (`bayesmotion "
                    "plugins` says why)", len(registry.broken),
                    ", ".join(b.name for b in registry.broken))
    config = check_config(cfg, registry)     # from here on, the schema's typed objects
    return _run_folds(config, registry, started, timings)


def _run_folds(cfg: ExperimentConfig, registry: PluginRegistry, started: float,
               timings: dict[str, float]) -> RunState:
    plugins = select_plugins(cfg, registry)
    metrics = listed_plugins(cfg, registry, "metric", "metrics", "metric_options")
    if not metrics:
        raise ConfigError("metrics", f"name at least one metric (installed: "
                                     f"{', '.join(registry.names('metric')) or 'none'})")
    exporters = listed_plugins(cfg, registry, "exporter", "outputs.formats",
                               "outputs.format_options")
    check_exporters(exporters, bool(cfg.outputs.figure_fit))
    check_run_options(cfg, plugins, registry)
    models = fold_models(cfg, plugins, registry)
    models.observation.check_options("observation")
    models.solver.check(models.observation)
    check_sequence_inference(cfg.sequences, models.observation, models.camera_model,
                             models.solver)

    tick = time.perf_counter()
    inputs = load_inputs(cfg, plugins, registry, models.observes_images,
                         models.observation.name, models.camera_model)
    timings["load_s"] = time.perf_counter() - tick
    tests = test_segments(inputs, cfg)
    layout = tests[0][1].layout
    file_batches = _file_batches(cfg, models, tests)
    seeds = np.random.SeedSequence(int(cfg.seed)).spawn(len(tests))
    results: list[FoldResult] = []
    for index, ((fold, test), seed) in enumerate(
            zip(progress(tests, desc="folds", unit="fold"), seeds)):
        results.append(run_fold(index, fold, test, seed, models, inputs, cfg,
                                file_batches[index], timings))
        log.info("fold %d/%d: test %s, %d train / %d test segments", index + 1, len(tests),
                 ", ".join(fold.test), results[-1].n_train, len(test))
    timings["compute_s"] = time.perf_counter() - started
    return RunState(cfg, plugins, models.observation, inputs.train_pool, inputs.test_pool,
                    layout, results, timings, [m.make() for m in metrics],
                    [e.make() for e in exporters])


def fold_models(cfg: ExperimentConfig, plugins: dict, registry: PluginRegistry
                 ) -> FoldModels:
    """The run's plugins made once: the observation models (one, or their sum), the
    solver and the renderers."""
    parts = observation_parts(plugins)
    observation = (parts[0] if len(parts) == 1 else
                   CompositeObservation(parts, observation_keys(plugins)))
    return FoldModels(
        prior=plugins["prior"], solver=plugins["solver"].make(), camera=parts[0],
        observation=observation,
        renderer=plugins["renderer"].make() if "renderer" in plugins else None,
        video_renderer=(plugins["video_renderer"].make() if "video_renderer" in plugins
                        else None),
        image_renderers=registry.providing("renderer", "images"),
        camera_model=plugins["camera"].make() if "camera" in plugins else None,
        camera_plugin=plugins.get("camera"),
        observes_images=needs_images(observation),
        reduced=reduced_observations(cfg, plugins))


def _file_batches(cfg: ExperimentConfig, models: FoldModels, tests: list) -> list:
    """Per fold, its rows of ``observations_file`` (None for every fold without one)."""
    if not cfg.observations_file:
        return [None] * len(tests)
    layout = tests[0][1].layout
    n_values = models.observation.predict(np.zeros((1, layout.dim)), layout).shape[1]
    batch = load_observations_file(cfg.observations_file, sum(len(t) for _, t in tests),
                                   n_values)
    edges = np.cumsum([0] + [len(t) for _, t in tests])
    return [ObservationBatch(batch.values[a:b], batch.mask[a:b])
            for a, b in zip(edges[:-1], edges[1:])]


@contextlib.contextmanager
def blas_threads(threads: int | None):
    """Run with at most ``threads`` BLAS/OpenMP threads (None: the library's own count).

    A fold's problems are small (a few hundred segments of a few hundred values), where a
    multi-threaded BLAS loses more to waking and spinning its threads than it gains
    (benchmarks/README.md has the figures)."""
    if threads is None:
        yield
        return
    if int(threads) < 1:
        raise ConfigError("blas_threads", f"must be at least 1 (or null for the BLAS "
                                          f"library's default), got {threads}")
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(threads)):
        yield


def write_run(cfg: DictConfig, registry: PluginRegistry, directory: Path
              ) -> tuple[dict, RunState]:
    """Compute the experiment of ``cfg`` and write its outputs into ``directory``; returns
    the content of results.json and the run's state. Nothing is written until every number
    is computed and checked to be finite (:func:`bayesmotion.finite.check_results`)."""
    from bayesmotion.outputs import results as run_outputs

    started = time.perf_counter()
    with blas_threads(cfg.get("blas_threads")):
        state = run_folds(cfg, registry)
        metrics = estimator_metrics(state)
        results = run_outputs.build_results(state, metrics)
        results["timings"]["total_s"] = time.perf_counter() - started
        check_results(results)
        run_outputs.write_outputs(state, results, Path(directory))
    return results, state


def run_complete(registry: PluginRegistry, run_dir: Path, results: dict,
                 state: RunState | None = None) -> None:
    """Tell the plugins that a run finished (``bayesmotion_run_complete``); a reporting
    plugin that fails, even by ``sys.exit``, is logged and does not undo the run."""
    try:
        registry.manager.hook.bayesmotion_run_complete(run_dir=Path(run_dir), results=results,
                                                       state=state)
    except (KeyboardInterrupt, Terminated):
        raise
    except BaseException:
        log.exception("a bayesmotion_run_complete hook failed")


def run_experiment(cfg: DictConfig, registry: PluginRegistry, run_dir: Path, *,
                   setup: Callable[[Path], None] | None = None, overrides: Sequence[str] = (),
                   job: int | str | None = None) -> dict:
    """Run the experiment of ``cfg`` into ``run_dir`` and return results.json's content.

    The run directory is locked for the run, the outputs are written into a staging
    folder and committed when all are written (:mod:`bayesmotion.outputs.run_directory`); any
    failure leaves ``failure.json`` alone in ``run_dir`` (with ``overrides`` and ``job``)
    and is re-raised. ``setup(staging)`` adds files of the caller's before the run starts
    (the command line: Hydra's config copy and the run's log).
    """
    run_dir = Path(run_dir)
    with log_tail() as tail:
        def describe(exc: BaseException) -> dict:
            return failure_record(exc, overrides=overrides, job=job, log_tail=tail.lines())

        with transaction(run_dir, describe) as staging:
            if setup is not None:
                setup(staging)
            results, state = write_run(cfg, registry, staging)
    log.info("wrote %s", run_dir)
    run_complete(registry, run_dir, results, state)
    return results


__all__ = ["FoldResult", "RunState", "run_complete", "run_experiment", "run_folds",
           "select_plugins", "write_run"]
