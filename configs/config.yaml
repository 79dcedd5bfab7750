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
  - camera: null
  - recording_camera: null
  # This file's own values come before the experiment's, so that a preset (experiment=...)
  # can change any of them (metrics, outputs.formats, ...).
  - _self_
  - experiment: null
  - override hydra/job_logging: bayesmotion

seed: 0
fps: 20.0
# Scored with both MPJPEs; the first is the headline (a single view cannot see depth, so
# the depth-aligned error is the one that measures the recovered motion).
metrics: [mpjpe_depth_aligned, mpjpe]
outputs:
  formats: [npz, csv, c3d]

hydra:
  job:
    chdir: false
  # Each run gets a folder no other run has (TIME, or TIME-2 for a second command started
  # in the same second); a folder given with hydra.run.dir is locked while a run uses it,
  # and holds only the last run that ended in it (framework/outputs/run_directory.py).
  run:
    dir: ${bayesmotion.new_dir:outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  sweep:
    dir: ${bayesmotion.new_dir:multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  # The run writes .hydra/ (config.yaml, hydra.yaml, overrides.yaml) and run.log itself,
  # into its staging folder, so that they describe the run that finished in the folder.
  output_subdir: null
  # In a sweep (-m), a job that fails leaves failure.json in its folder and the others go
  # on; this callback lists the failed jobs afterwards and makes the command exit 1.
  callbacks:
    sweep_failures:
      _target_: bayesmotion.pipeline.sweeps.SweepFailures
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
