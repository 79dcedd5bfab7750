# The default experiment: the paper's sections 2-3 on the embedded DeepMimic clips.
# Leave-one-sequence-out: for each clip, a PCA Gaussian prior is fitted on the others
# (plus copies turned by 90 degrees), the clip is observed orthographically with 5 mm noise,
# and its motion is recovered by the closed-form posterior mean (Eq. 5).
#
# Every group below is a plugin kind; choose another plugin with `prior=NAME`, change an
# option with `prior.n_components=30`; `bayesmotion plugins` lists what is installed.
defaults:
  - experiment_schema
  - source: deepmimic
  - prior: pca_gaussian
  - observation: orthographic
  - solver: closed_form
  - test_source: null
  - renderer: null
  - video_renderer: null
  - experiment: null
  - _self_

seed: 0
fps: 20.0

hydra:
  job:
    chdir: false
  # In a sweep (-m), a job that fails leaves failure.json in its folder and the others go
  # on; this callback lists the failed jobs afterwards and makes the command exit 1.
  callbacks:
    sweep_failures:
      _target_: framework.sweeps.SweepFailures
  help:
    app_name: bayesmotion
    header: |
      bayesmotion: 3-D human motion from a single camera's 2-D view, by Bayesian
      inference with a motion prior learned from motion capture.

      `bayesmotion plugins` lists the installed plugins and their capabilities.
    footer: |
      Examples:
        bayesmotion                                  the default experiment
        bayesmotion prior.n_components=30 observation.noise_std=0.01
        bayesmotion experiment=quick
        bayesmotion -m observation.azimuth_deg=0,45,90   a sweep
        bayesmotion -m hydra/launcher=joblib prior=pca_gaussian,gmm   a parallel sweep
        bayesmotion collect multirun/DATE/TIME       a sweep's results as one table
