"""A test plugin that reports from the run's typed state once the run is written."""

import json

from bayesmotion import hookimpl


@hookimpl
def bayesmotion_run_complete(run_dir, results, state):
    (run_dir / "reported.json").write_text(json.dumps({
        "folds": len(state.folds),
        "prior_k": [fold.prior.n_components for fold in state.folds],
        "metrics": [metric.name for metric in state.metrics],
        "fps": state.cfg.fps,
        "mpjpe": results["metrics"]["bayes"]["mpjpe_mm"],
    }))
